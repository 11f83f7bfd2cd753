//! One fixed RK4 step of the 6-state model of SPEC §1, written on plain arrays: the state
//! `x = [x, y, ψ, u, v, r]` (earth-fixed η, then body-fixed ν), the thrust held over the step
//! (zero-order hold), and the model's coefficients copied out of the [`VesselModel`] once, with
//! M⁻¹ precomputed. The arithmetic follows [`VesselModel::nu_dot_rotated`] and
//! [`asv_shared::model::disturbance_with_sin`] term by term, in the same order.

use asv_shared::model::{Coeff, VesselModel};

/// The state `[x m, y m, ψ rad, u m/s, v m/s, r rad/s]`.
pub(crate) type State = [f64; 6];

/// The coefficients of the right-hand side, laid out flat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rhs {
    m11: f64,
    m22: f64,
    m23: f64,
    d11: Coeff,
    d22: Coeff,
    d23: Coeff,
    d32: Coeff,
    d33: Coeff,
    /// The nonzero entries of M⁻¹ (M is block-diagonal: surge apart from sway–yaw).
    mi00: f64,
    mi11: f64,
    mi12: f64,
    mi21: f64,
    mi22: f64,
    /// The scale of Γ (eq. 3).
    disturbance_scale: f64,
}

impl Rhs {
    pub(crate) fn new(model: &VesselModel, disturbance_scale: f64) -> Self {
        let p = &model.params;
        let d = &p.damping;
        let mi = model.mass_inv();
        Self {
            m11: p.m11,
            m22: p.m22,
            m23: p.m23,
            d11: d.d11,
            d22: d.d22,
            d23: d.d23,
            d32: d.d32,
            d33: d.d33,
            mi00: mi[(0, 0)],
            mi11: mi[(1, 1)],
            mi12: mi[(1, 2)],
            mi21: mi[(2, 1)],
            mi22: mi[(2, 2)],
            disturbance_scale,
        }
    }

    /// `ẋ` at state `x` with `(sin ψ, cos ψ)` of its heading, `sin t` of the stage time and the
    /// held body thrust `tau`.
    #[inline(always)]
    pub(crate) fn derivative(
        &self,
        x: &State,
        (s, c): (f64, f64),
        sin_t: f64,
        tau: &[f64; 3],
    ) -> State {
        let (u, v, r) = (x[3], x[4], x[5]);
        // Γ(t, ν) of eq. 3, earth-fixed.
        let w = 0.01 * sin_t;
        let k = self.disturbance_scale;
        let g0 = k * (0.1 * v * v * v + 0.06 * u + w);
        let g1 = k * (u * r + 0.1 * u + w);
        let g2 = k * (0.4 * u * r + v * v + w);
        // C(ν) ν + D(ν) ν over their nonzero entries.
        let (ua, va, ra) = (u.abs(), v.abs(), r.abs());
        let lin = |k: &Coeff| k[0] + k[1] * va + k[2] * ra;
        let a = self.m22 * v + self.m23 * r;
        let b = self.m11 * u;
        let d11 = self.d11[0] + self.d11[1] * ua + self.d11[2] * ua * ua;
        let f0 = -a * r + d11 * u;
        let f1 = b * r + (lin(&self.d22) * v + lin(&self.d23) * r);
        let f2 = (a * u + -b * v) + (lin(&self.d32) * v + lin(&self.d33) * r);
        let (x0, x1, x2) = (tau[0] - f0, tau[1] - f1, tau[2] - f2);
        [
            // η̇ = R(ψ) ν.
            c * u + -s * v,
            s * u + c * v,
            r,
            // ν̇ = M⁻¹ (τ − C ν − D ν) + Rᵀ Γ.
            self.mi00 * x0 + (c * g0 + s * g1),
            (self.mi11 * x1 + self.mi12 * x2) + (-s * g0 + c * g1),
            (self.mi21 * x1 + self.mi22 * x2) + g2,
        ]
    }
}

/// `x + k a` componentwise.
#[inline(always)]
fn axpy(x: &State, k: &State, a: f64) -> State {
    std::array::from_fn(|i| x[i] + k[i] * a)
}

/// One RK4 step of `h` seconds from `x` at time `t`.
#[inline]
pub(crate) fn step(rhs: &Rhs, x: &State, t: f64, h: f64, tau: &[f64; 3]) -> State {
    let sin_mid = (t + h / 2.0).sin();
    let k1 = rhs.derivative(x, x[2].sin_cos(), t.sin(), tau);
    let x2 = axpy(x, &k1, h / 2.0);
    let k2 = rhs.derivative(&x2, x2[2].sin_cos(), sin_mid, tau);
    let x3 = axpy(x, &k2, h / 2.0);
    let k3 = rhs.derivative(&x3, x3[2].sin_cos(), sin_mid, tau);
    let x4 = axpy(x, &k3, h);
    let k4 = rhs.derivative(&x4, x4[2].sin_cos(), (t + h).sin(), tau);
    std::array::from_fn(|i| x[i] + (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) * (h / 6.0))
}
