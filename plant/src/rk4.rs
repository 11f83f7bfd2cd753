//! One fixed RK4 step of the 6-state model of SPEC §1, written on plain arrays: the state
//! `x = [x, y, ψ, u, v, r]` (earth-fixed η, then body-fixed ν), the thrust held over the step
//! (zero-order hold), and the model's coefficients copied out of the [`VesselModel`] once, with
//! M⁻¹ precomputed. The arithmetic follows [`VesselModel::nu_dot_rotated`] and
//! [`asv_shared::model::disturbance_with_sin`] term by term, in the same order.
//!
//! The sines and cosines are not taken from libm at every stage: ψ moves by r h/2 or r h
//! between stages, and t by h/2 or h, so each stage's `(sin, cos)` comes from the step's own by
//! the angle-sum formulas (the small heading increments through their Taylor series, the time
//! increments through `sin` and `1 − cos` of h/2 and h computed once). The caller carries the
//! result into the next step and takes them from libm again every [`ANCHOR_STEPS`] steps, so the
//! rounding of the sums cannot accumulate: each value is within a few units in the last place of
//! libm's (see the tests), and the integrator is the same fixed-step RK4.

use asv_shared::model::{Coeff, VesselModel};

/// The state `[x m, y m, ψ rad, u m/s, v m/s, r rad/s]`.
pub(crate) type State = [f64; 6];

/// The carried sines and cosines are taken from libm again at every step number divisible by this.
pub(crate) const ANCHOR_STEPS: u64 = 64;

/// The largest angle increment turned through the Taylor series (rad); a larger one (a long
/// step at a high yaw rate) takes libm's `sin_cos`. Up to it the series below are exact to
/// better than 1e-17 relative.
const SMALL_ANGLE_RAD: f64 = 1.0 / 32.0;

/// `(sin a, cos a)` of an angle `a`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SinCos {
    pub(crate) sin: f64,
    pub(crate) cos: f64,
}

/// A turn by an angle `d`, kept as `sin d` and `1 − cos d` (the versine: cos d itself would
/// round away what makes the sum accurate when d is small).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Turn {
    sin: f64,
    vers: f64,
}

impl Turn {
    /// By libm, for any `d`.
    pub(crate) fn exact(d_rad: f64) -> Self {
        let half = (d_rad / 2.0).sin();
        Self {
            sin: d_rad.sin(),
            vers: 2.0 * half * half,
        }
    }

    /// By the Taylor series, for `|d| <= SMALL_ANGLE_RAD`: sin d to the d⁷ term, 1 − cos d to
    /// the d⁸ term (the first terms left out are below 1e-17 of the result).
    #[inline(always)]
    fn small(d: f64) -> Self {
        let z = d * d;
        Self {
            sin: d + d * z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0))),
            vers: z * (0.5 + z * (-1.0 / 24.0 + z * (1.0 / 720.0 + z * (-1.0 / 40320.0)))),
        }
    }
}

impl SinCos {
    /// By libm.
    pub(crate) fn of(a_rad: f64) -> Self {
        let (sin, cos) = a_rad.sin_cos();
        Self { sin, cos }
    }

    /// The angle turned by `t`: sin(a + d) = sin a + (cos a sin d − sin a (1 − cos d)), and
    /// likewise for cos.
    #[inline(always)]
    fn turned(self, t: &Turn) -> Self {
        Self {
            sin: self.sin + (self.cos * t.sin - self.sin * t.vers),
            cos: self.cos - (self.sin * t.sin + self.cos * t.vers),
        }
    }

    /// From these of the angle `from_rad` to those of the angle `to_rad`.
    #[inline(always)]
    pub(crate) fn moved(self, from_rad: f64, to_rad: f64) -> Self {
        let d = to_rad - from_rad;
        if d.abs() <= SMALL_ANGLE_RAD {
            self.turned(&Turn::small(d))
        } else {
            Self::of(to_rad)
        }
    }
}

/// The turns of the time argument within a step of `h`: by h/2 and by h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TimeTurns {
    half: Turn,
    full: Turn,
}

impl TimeTurns {
    pub(crate) fn new(h_s: f64) -> Self {
        Self {
            half: Turn::exact(h_s / 2.0),
            full: Turn::exact(h_s),
        }
    }
}

/// The state after a step, with the sines and cosines of its heading and time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Stepped {
    pub(crate) x: State,
    pub(crate) heading: SinCos,
    pub(crate) time: SinCos,
}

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
        SinCos { sin: s, cos: c }: SinCos,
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

/// One RK4 step of `h` seconds from `x` at time t, given the sines and cosines of its heading
/// and of t, and the turns of t by h/2 and h.
#[inline]
pub(crate) fn step(
    rhs: &Rhs,
    x: &State,
    (heading, time): (SinCos, SinCos),
    (h, turns): (f64, &TimeTurns),
    tau: &[f64; 3],
) -> Stepped {
    let mid = time.turned(&turns.half);
    let end = time.turned(&turns.full);
    let psi = x[2];
    // k1 + 2 k2 + 2 k3 + k4 summed stage by stage, left to right as written.
    let k = rhs.derivative(x, heading, time.sin, tau);
    let mut sum = k;
    let xs = axpy(x, &k, h / 2.0);
    let k = rhs.derivative(&xs, heading.moved(psi, xs[2]), mid.sin, tau);
    sum = std::array::from_fn(|i| sum[i] + 2.0 * k[i]);
    let xs = axpy(x, &k, h / 2.0);
    let k = rhs.derivative(&xs, heading.moved(psi, xs[2]), mid.sin, tau);
    sum = std::array::from_fn(|i| sum[i] + 2.0 * k[i]);
    let xs = axpy(x, &k, h);
    let k = rhs.derivative(&xs, heading.moved(psi, xs[2]), end.sin, tau);
    let next: State = std::array::from_fn(|i| x[i] + (sum[i] + k[i]) * (h / 6.0));
    Stepped {
        x: next,
        heading: heading.moved(psi, next[2]),
        time: end,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Units in the last place of `b` by which `a` misses it (for |b| in [2^-1074, 1]).
    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (b.abs().max(f64::MIN_POSITIVE) * f64::EPSILON)
    }

    #[test]
    fn small_turns_agree_with_libm() {
        let mut worst = 0.0_f64;
        for i in 0..400 {
            let a = -7.0 + 0.0351 * i as f64;
            let from = SinCos::of(a);
            for d in [
                0.0,
                1e-12,
                -3.7e-7,
                2.5e-4,
                -1.0e-3,
                0.0099,
                -0.02,
                SMALL_ANGLE_RAD,
                -SMALL_ANGLE_RAD,
            ] {
                let b = a + d;
                let got = from.moved(a, b);
                let want = SinCos::of(b);
                // Absolute error against 1: the sum formula is accurate to the unit of the
                // result's magnitude class, and near a zero of sin the relative error is not
                // meaningful.
                let err = (got.sin - want.sin).abs().max((got.cos - want.cos).abs());
                worst = worst.max(err / f64::EPSILON);
            }
        }
        assert!(worst <= 2.0, "worst error {worst} × 2^-52");
    }

    #[test]
    fn large_increments_fall_back_to_libm() {
        let from = SinCos::of(0.4);
        assert_eq!(from.moved(0.4, 1.9), SinCos::of(1.9));
        assert_eq!(from.moved(0.4, 0.4 - 0.5), SinCos::of(0.4 - 0.5));
        let nan = from.moved(0.4, f64::NAN);
        assert!(nan.sin.is_nan() && nan.cos.is_nan());
    }

    #[test]
    fn exact_turns_by_the_step_agree_with_libm() {
        for h in [1e-5, 1e-3, 0.01, 0.5, 1.0] {
            let turns = TimeTurns::new(h);
            let mut t = SinCos::of(0.0);
            let mut worst = 0.0_f64;
            // As carried between anchors: ANCHOR_STEPS turns in a row.
            for k in 1..=ANCHOR_STEPS {
                t = t.turned(&turns.full);
                let want = SinCos::of(k as f64 * h);
                worst = worst.max((t.sin - want.sin).abs().max((t.cos - want.cos).abs()));
            }
            assert!(worst <= 64.0 * f64::EPSILON, "h = {h}: {worst:e}");
            let mid = SinCos::of(0.3).turned(&turns.half);
            assert!(ulps(mid.sin, (0.3 + h / 2.0).sin()) <= 2.0, "h = {h}");
        }
    }
}
