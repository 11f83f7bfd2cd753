//! The vessel's equations of motion, SPEC §1, as the paper writes them, and one classical RK4
//! step over them with the thrust held (zero-order hold):
//!
//! ```text
//!     M ν̇ + C(ν) ν + D(ν) ν = τ + M Rᵀ(ψ) Γ(t, η, ν)        (eq. 1)
//!     η̇ = R(ψ) ν
//! ```
//!
//! so `ν̇ = M⁻¹ (τ − C(ν) ν − D(ν) ν) + Rᵀ(ψ) Γ`. M, C(ν) and D(ν) are the vessel model's
//! ([`VesselModel::nu_dot_rotated`], the same code the controller's nominal model and the
//! estimator use); Γ, the earth-frame disturbance acceleration, is a [`Disturbance`].

use asv_shared::model::{Vec3, VesselModel};

use crate::disturbance::Disturbance;

/// The state `x = [η, ν]`: earth-fixed pose `[x m, y m, ψ rad]`, body-fixed velocity
/// `[u m/s, v m/s, r rad/s]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub eta: Vec3,
    pub nu: Vec3,
}

impl State {
    /// `self + h k`, for a stage of RK4.
    fn plus(&self, h: f64, k: &State) -> State {
        State {
            eta: self.eta + k.eta * h,
            nu: self.nu + k.nu * h,
        }
    }

    /// Finite, and |ν| within `max_speed`.
    pub fn is_valid(&self, max_speed: f64) -> bool {
        self.eta.iter().all(|x| x.is_finite()) && self.nu.norm() <= max_speed
    }
}

/// `ẋ = f(t, x)`: eq. 1 and the kinematics, under body thrust `tau`.
pub fn derivative<D: Disturbance + ?Sized>(
    model: &VesselModel,
    disturbance: &D,
    t_s: f64,
    x: &State,
    tau: &Vec3,
) -> State {
    // R(ψ) from one sin_cos; `nu_dot_rotated` is `nu_dot` given the same pair.
    let (sin, cos) = x.eta[2].sin_cos();
    let (u, v, r) = (x.nu[0], x.nu[1], x.nu[2]);
    let gamma = disturbance.acceleration(t_s, &x.eta, &x.nu);
    State {
        eta: Vec3::new(cos * u - sin * v, sin * u + cos * v, r),
        nu: model.nu_dot_rotated((sin, cos), &x.nu, tau, &gamma),
    }
}

/// One RK4 step of `h` seconds from `(t, x)`.
pub fn rk4_step<D: Disturbance + ?Sized>(
    model: &VesselModel,
    disturbance: &D,
    t_s: f64,
    x: &State,
    tau: &Vec3,
    h: f64,
) -> State {
    let f = |t: f64, x: &State| derivative(model, disturbance, t, x, tau);
    let k1 = f(t_s, x);
    let k2 = f(t_s + h / 2.0, &x.plus(h / 2.0, &k1));
    let k3 = f(t_s + h / 2.0, &x.plus(h / 2.0, &k2));
    let k4 = f(t_s + h, &x.plus(h, &k3));
    State {
        eta: x.eta + (k1.eta + 2.0 * k2.eta + 2.0 * k3.eta + k4.eta) * (h / 6.0),
        nu: x.nu + (k1.nu + 2.0 * k2.nu + 2.0 * k3.nu + k4.nu) * (h / 6.0),
    }
}
