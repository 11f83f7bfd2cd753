//! The environment's disturbance Γ: an earth-frame acceleration (m/s², m/s², rad/s²) on the
//! vessel, whose body-frame force is eq. 1's `M Rᵀ(ψ) Γ`. The stepper sees it only through
//! [`Disturbance`], so another sea state is another implementation, not an edit of the stepper.

use asv_shared::model::{Vec3, disturbance};

/// A disturbance acceleration as a function of time and the vessel's state.
pub trait Disturbance {
    /// Γ at plant time `t_s` for a vessel at `eta` (earth frame) moving at `nu` (body frame).
    fn acceleration(&self, t_s: f64, eta: &Vec3, nu: &Vec3) -> Vec3;
}

/// The paper's eq. 3, scaled (1 = as printed, 0 = calm water):
/// `Γ = [0.1 v³ + 0.06 u + 0.01 sin t, u r + 0.1 u + 0.01 sin t, 0.4 u r + v² + 0.01 sin t]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperDisturbance {
    pub scale: f64,
}

impl Disturbance for PaperDisturbance {
    fn acceleration(&self, t_s: f64, _eta: &Vec3, nu: &Vec3) -> Vec3 {
        disturbance(t_s, nu, self.scale)
    }
}
