//! The vessel simulator: fixed-step RK4 over the 6-state model of SPEC §1 with zero-order-hold
//! thrust, actuator saturation and divergence detection. Pure: no I/O, no clocks, no allocation
//! in a step. The daemon that runs it on a clock is in [`daemon`].

pub mod daemon;
pub mod disturbance;
pub mod lockstep;
pub mod operator;
pub mod physics;
pub mod sensors;
pub mod supervisor;

use asv_shared::config::Config;
use asv_shared::messages::{MEAS_ALL, PlantMode, VesselState};
use asv_shared::model::{Vec3, VesselModel, disturbance_force_body};

use crate::disturbance::{Disturbance, Sea};
use crate::physics::{State, rk4_step};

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
    disturbance: Sea,
    limit: Option<Vec3>,
    max_speed: f64,
    dt_s: f64,
    steps: u64,
    x: State,
    thrust: Vec3,
    diverged: bool,
    sensors: sensors::Sensors,
}

impl Plant {
    /// The plant of a validated `cfg` at its initial state, with zero thrust.
    pub fn new(cfg: &Config) -> Self {
        let model = cfg.plant_model();
        Self {
            model,
            disturbance: Sea::new(cfg, model),
            limit: cfg.actuator.thrust_limit.map(Vec3::from),
            max_speed: cfg.plant.max_speed,
            dt_s: cfg.physics_dt_s(),
            steps: 0,
            x: State {
                eta: cfg.plant.initial_eta.into(),
                nu: cfg.plant.initial_nu.into(),
            },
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
        self.x.eta
    }
    pub fn nu(&self) -> Vec3 {
        self.x.nu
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
        self.x = State { eta, nu };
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

    /// One RK4 step of `dt_s`. After divergence the state is frozen and every step reports it.
    pub fn step(&mut self) -> Health {
        self.run_steps(1)
    }

    /// `n` RK4 steps with the held thrust, stopping at a divergence (the state is then the last
    /// valid one, and every later step reports it).
    pub fn run_steps(&mut self, n: u32) -> Health {
        for _ in 0..n {
            if self.diverged {
                return Health::Diverged;
            }
            let next = rk4_step(
                &self.model,
                &self.disturbance,
                self.t_s(),
                &self.x,
                &self.thrust,
                self.dt_s,
            );
            if !next.is_valid(self.max_speed) {
                self.diverged = true;
                return Health::Diverged;
            }
            self.x = next;
            self.steps += 1;
            self.disturbance.advance(self.dt_s);
        }
        if self.diverged {
            Health::Diverged
        } else {
            Health::Ok
        }
    }

    /// Body-frame disturbance force `M Rᵀ Γ` at the current state (simulator ground truth).
    pub fn disturbance_force(&self) -> Vec3 {
        let gamma = self
            .disturbance
            .acceleration(self.t_s(), &self.x.eta, &self.x.nu);
        disturbance_force_body(&self.model, self.x.eta[2], &gamma)
    }

    /// Samples the sensors at tick `k` from the current state (once per tick, before
    /// [`Plant::state_message`]; the channels not due hold their last sample).
    pub fn sample_sensors(&mut self, k: u64) -> sensors::Measurement {
        self.sensors.sample(k, &self.eta(), &self.nu())
    }

    /// The state message for tick `seq` (stamps, `cmd_seq` and counters left to the caller).
    pub fn state_message(&self, seq: u64, tau_applied: Vec3) -> VesselState {
        // Off, the measurement is the truth whether or not the sensors were sampled.
        let meas = match self.sensors.enabled() {
            true => self.sensors.last(),
            false => sensors::Measurement {
                eta: self.eta(),
                nu: self.nu(),
                fresh: MEAS_ALL,
            },
        };
        VesselState {
            seq,
            t: self.t_s(),
            eta: self.x.eta.into(),
            nu: self.x.nu.into(),
            tau_applied: tau_applied.into(),
            tau_disturbance: self.disturbance_force().into(),
            cmd_seq: u64::MAX,
            mode: if self.diverged {
                PlantMode::Diverged
            } else {
                PlantMode::Auto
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
