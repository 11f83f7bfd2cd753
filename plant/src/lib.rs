//! The vessel simulator: fixed-step RK4 over the 6-state model of SPEC §1 with zero-order-hold
//! thrust, actuator saturation and divergence detection. Pure: no I/O, no clocks, no allocation
//! in a step. The daemon that runs it on a clock is in [`daemon`].

pub mod daemon;
pub mod lockstep;
pub mod operator;
pub mod sensors;
pub mod supervisor;

use asv_shared::config::Config;
use asv_shared::messages::{MEAS_ALL, PlantMode, VesselState};
use asv_shared::model::{
    Vec3, VesselModel, disturbance, disturbance_force_body, disturbance_with_sin,
};

/// A thrust command the plant refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("thrust command rejected: non-finite component in {0:?}")]
pub struct ThrustRejected(pub [f64; 3]);

/// The outcome of a physics step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    Ok,
    /// The state became non-finite or |ν| exceeded the bound; the last valid state is kept.
    Diverged,
}

/// The simulated vessel.
#[derive(Debug, Clone)]
pub struct Plant {
    model: VesselModel,
    disturbance_scale: f64,
    limit: Option<Vec3>,
    max_speed: f64,
    dt_s: f64,
    steps: u64,
    eta: Vec3,
    nu: Vec3,
    thrust: Vec3,
    diverged: bool,
    sensors: sensors::Sensors,
}

impl Plant {
    /// The plant of a validated `cfg` at its initial state, with zero thrust.
    pub fn new(cfg: &Config) -> Self {
        Self {
            model: cfg.plant_model(),
            disturbance_scale: cfg.plant.disturbance_scale,
            limit: cfg.actuator.thrust_limit.map(Vec3::from),
            max_speed: cfg.plant.max_speed,
            dt_s: cfg.physics_dt_s(),
            steps: 0,
            eta: Vec3::from(cfg.plant.initial_eta),
            nu: Vec3::from(cfg.plant.initial_nu),
            thrust: Vec3::zeros(),
            diverged: false,
            sensors: sensors::Sensors::new(&cfg.sensors, cfg.rates.control_hz),
        }
    }

    /// Replaces the physics step (s); plant time keeps counting from where it is.
    pub fn with_dt(mut self, dt_s: f64) -> Self {
        self.dt_s = dt_s;
        self
    }

    /// Plant time (s): physics steps taken × step.
    pub fn t_s(&self) -> f64 {
        self.steps as f64 * self.dt_s
    }
    pub fn eta(&self) -> Vec3 {
        self.eta
    }
    pub fn nu(&self) -> Vec3 {
        self.nu
    }
    pub fn model(&self) -> &VesselModel {
        &self.model
    }
    /// The thrust held over the next steps (after saturation).
    pub fn thrust(&self) -> Vec3 {
        self.thrust
    }

    /// Sets the state directly (tests, restarts).
    pub fn set_state(&mut self, eta: Vec3, nu: Vec3) {
        self.eta = eta;
        self.nu = nu;
    }

    /// Holds `tau_body` from now on (zero-order hold), saturated at the actuator limits.
    /// A non-finite command is rejected and the previous thrust is kept.
    pub fn set_thrust(&mut self, tau_body: Vec3) -> Result<Vec3, ThrustRejected> {
        if !tau_body.iter().all(|x| x.is_finite()) {
            return Err(ThrustRejected(tau_body.into()));
        }
        self.thrust = match &self.limit {
            Some(l) => Vec3::from_fn(|i, _| tau_body[i].clamp(-l[i], l[i])),
            None => tau_body,
        };
        Ok(self.thrust)
    }

    /// Time derivative of `(η, ν)` under the held thrust, given `sin t` at the stage time
    /// (stages 2 and 3 share it).
    fn derivative(&self, sin_t: f64, eta: &Vec3, nu: &Vec3) -> (Vec3, Vec3) {
        let gamma = disturbance_with_sin(sin_t, nu, self.disturbance_scale);
        let (s, c) = eta[2].sin_cos();
        let (u, v) = (nu[0], nu[1]);
        (
            // R(ψ) ν over its nonzero entries.
            Vec3::new(c * u + -s * v, s * u + c * v, nu[2]),
            self.model.nu_dot_rotated((s, c), nu, &self.thrust, &gamma),
        )
    }

    /// One RK4 step of `dt_s`. After divergence the state is frozen and every step reports it.
    pub fn step(&mut self) -> Health {
        if self.diverged {
            return Health::Diverged;
        }
        let (h, t) = (self.dt_s, self.t_s());
        let (e, n) = (self.eta, self.nu);
        let sin_mid = (t + h / 2.0).sin();
        let (k1e, k1n) = self.derivative(t.sin(), &e, &n);
        let (k2e, k2n) = self.derivative(sin_mid, &(e + k1e * (h / 2.0)), &(n + k1n * (h / 2.0)));
        let (k3e, k3n) = self.derivative(sin_mid, &(e + k2e * (h / 2.0)), &(n + k2n * (h / 2.0)));
        let (k4e, k4n) = self.derivative((t + h).sin(), &(e + k3e * h), &(n + k3n * h));
        let eta = e + (k1e + 2.0 * k2e + 2.0 * k3e + k4e) * (h / 6.0);
        let nu = n + (k1n + 2.0 * k2n + 2.0 * k3n + k4n) * (h / 6.0);
        let valid =
            eta.iter().chain(nu.iter()).all(|x| x.is_finite()) && nu.norm() <= self.max_speed;
        if !valid {
            self.diverged = true;
            return Health::Diverged;
        }
        self.eta = eta;
        self.nu = nu;
        self.steps += 1;
        Health::Ok
    }

    /// `n` RK4 steps with the held thrust, stopping at a divergence.
    pub fn run_steps(&mut self, n: u32) -> Health {
        for _ in 0..n {
            if self.step() == Health::Diverged {
                return Health::Diverged;
            }
        }
        Health::Ok
    }

    /// Body-frame disturbance force `M Rᵀ Γ` at the current state (simulator ground truth).
    pub fn disturbance_force(&self) -> Vec3 {
        let gamma = disturbance(self.t_s(), &self.nu, self.disturbance_scale);
        disturbance_force_body(&self.model, self.eta[2], &gamma)
    }

    /// Samples the sensors at tick `k` from the current state (once per tick, before
    /// [`Plant::state_message`]; the channels not due hold their last sample).
    pub fn sample_sensors(&mut self, k: u64) -> sensors::Measurement {
        self.sensors.sample(k, &self.eta, &self.nu)
    }

    /// The state message for tick `seq` (stamps, `cmd_seq` and counters left to the caller).
    pub fn state_message(&self, seq: u64, tau_applied: Vec3) -> VesselState {
        // Off, the measurement is the truth whether or not the sensors were sampled.
        let meas = match self.sensors.enabled() {
            true => self.sensors.last(),
            false => sensors::Measurement {
                eta: self.eta,
                nu: self.nu,
                fresh: MEAS_ALL,
            },
        };
        VesselState {
            seq,
            t: self.t_s(),
            eta: self.eta.into(),
            nu: self.nu.into(),
            tau_applied: tau_applied.into(),
            tau_disturbance: self.disturbance_force().into(),
            cmd_seq: u64::MAX,
            mode: if self.diverged {
                PlantMode::Diverged
            } else {
                PlantMode::Running
            } as u32,
            eta_meas: meas.eta.into(),
            nu_meas: meas.nu.into(),
            meas_fresh: meas.fresh,
            sensors_enabled: u32::from(self.sensors.enabled()),
            ..VesselState::default()
        }
    }
}

#[cfg(test)]
mod tests;
