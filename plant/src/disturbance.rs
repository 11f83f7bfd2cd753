//! The environment's disturbance Γ: an earth-frame acceleration (m/s², m/s², rad/s²) on the
//! vessel, whose body-frame force is eq. 1's `M Rᵀ(ψ) Γ`. The stepper sees it only through
//! [`Disturbance`], so another sea state is another implementation, not an edit of the stepper.
//! Two ship, chosen by `[plant.disturbance]` ([`Sea::new`]): the paper's eq. 3
//! ([`PaperDisturbance`]) and a current with a slowly varying wind and wave force
//! ([`CurrentWind`]).

use asv_shared::config::Config;
use asv_shared::model::{Vec3, VesselModel, disturbance, rotation};

use crate::sensors::Rng;

/// A disturbance acceleration as a function of time and the vessel's state.
pub trait Disturbance {
    /// Γ at plant time `t_s` for a vessel at `eta` (earth frame) moving at `nu` (body frame).
    fn acceleration(&self, t_s: f64, eta: &Vec3, nu: &Vec3) -> Vec3;

    /// Moves any state of the disturbance's own on by one physics step of `h_s` seconds (after
    /// the step: Γ is held within a step, as the thrust is).
    fn advance(&mut self, _h_s: f64) {}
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

/// A constant, irrotational current `V_c` (earth frame) and a force `b` (earth frame: north N,
/// east N, yaw N·m) that is first-order Gauss–Markov on each axis, `ḃ = −b/T + w` (Fossen,
/// *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021: the current in
/// the equations of relative motion; wind and wave drift as a slowly varying bias).
///
/// The current enters eq. 1 through the relative velocity `ν_r = ν − ν_c`,
/// `ν_c = Rᵀ(ψ) [V_c; 0]`: `M ν̇_r + C(ν_r) ν_r + D(ν_r) ν_r = τ + Rᵀ(ψ) b`, so in the stepper's
/// form
///
/// ```text
///     Rᵀ Γ = M⁻¹ (C(ν) ν + D(ν) ν − C(ν_r) ν_r − D(ν_r) ν_r) + ν̇_c + M⁻¹ Rᵀ b,
///     ν̇_c = d/dt Rᵀ(ψ) V_c = [r ν_c,v, −r ν_c,u, 0],
/// ```
///
/// which is zero for a vessel drifting with the water (`ν = ν_c`, `r = 0`) in no wind. `b` is
/// advanced once per step by the exact discretisation `b ← a b + σ √(1 − a²) n`,
/// `a = e^(−h/T)`, `n` standard normal, and starts from its steady distribution, so its
/// standard deviation is σ from the first step.
#[derive(Debug, Clone, PartialEq)]
pub struct CurrentWind {
    model: VesselModel,
    current: Vec3,
    std: Vec3,
    time_constant_s: f64,
    force: Vec3,
    rng: Rng,
}

impl CurrentWind {
    /// The disturbance on a vessel of `model`; `current_m_s` is `[north, east]`.
    pub fn new(
        model: VesselModel,
        current_m_s: [f64; 2],
        std: [f64; 3],
        time_constant_s: f64,
        seed: u64,
    ) -> Self {
        let mut rng = Rng::new(seed);
        let std = Vec3::from(std);
        let force = Vec3::from_fn(|i, _| std[i] * rng.normal());
        Self {
            model,
            current: Vec3::new(current_m_s[0], current_m_s[1], 0.0),
            std,
            time_constant_s,
            force,
            rng,
        }
    }

    /// The earth-frame force `b` held over the current step (N, N, N·m).
    pub fn force(&self) -> Vec3 {
        self.force
    }
}

impl Disturbance for CurrentWind {
    fn acceleration(&self, _t_s: f64, eta: &Vec3, nu: &Vec3) -> Vec3 {
        let r = rotation(eta[2]);
        // R(ψ)'s (sin ψ, cos ψ), for the model's ν̇ (one sin_cos per evaluation, not three).
        let sin_cos = (r[(1, 0)], r[(0, 0)]);
        let nu_c = r.transpose() * self.current;
        let nu_r = nu - nu_c;
        let none = Vec3::zeros();
        // M⁻¹ (f(ν) − f(ν_r)), f = C(·)· + D(·)·, from the model's own ν̇ with τ = Γ = 0.
        let relative = self.model.nu_dot_rotated(sin_cos, &nu_r, &none, &none)
            - self.model.nu_dot_rotated(sin_cos, nu, &none, &none);
        let nu_c_dot = Vec3::new(nu[2] * nu_c[1], -nu[2] * nu_c[0], 0.0);
        let wind = self.model.mass_inv() * (r.transpose() * self.force);
        r * (relative + nu_c_dot + wind)
    }

    fn advance(&mut self, h_s: f64) {
        let a = (-h_s / self.time_constant_s).exp();
        let kick = (1.0 - a * a).sqrt();
        for i in 0..3 {
            self.force[i] = a * self.force[i] + self.std[i] * kick * self.rng.normal();
        }
    }
}

/// The configured disturbance (`[plant.disturbance]`).
#[derive(Debug, Clone, PartialEq)]
pub enum Sea {
    Paper(PaperDisturbance),
    CurrentWind(CurrentWind),
}

impl Sea {
    /// The sea of a validated `cfg` on a vessel of `model` (the plant's).
    pub fn new(cfg: &Config, model: VesselModel) -> Self {
        match cfg.plant.disturbance.current_wind() {
            None => Self::Paper(PaperDisturbance {
                scale: cfg.plant.disturbance_scale,
            }),
            Some(c) => Self::CurrentWind(CurrentWind::new(
                model,
                c.current_m_s,
                c.wind_std,
                c.wind_time_constant_s,
                c.seed,
            )),
        }
    }
}

impl Disturbance for Sea {
    fn acceleration(&self, t_s: f64, eta: &Vec3, nu: &Vec3) -> Vec3 {
        match self {
            Self::Paper(d) => d.acceleration(t_s, eta, nu),
            Self::CurrentWind(d) => d.acceleration(t_s, eta, nu),
        }
    }

    fn advance(&mut self, h_s: f64) {
        match self {
            Self::Paper(d) => d.advance(h_s),
            Self::CurrentWind(d) => d.advance(h_s),
        }
    }
}
