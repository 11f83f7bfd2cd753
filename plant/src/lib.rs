//! The vessel simulator: fixed-step RK4 over the 6-state model of SPEC §1 with zero-order-hold
//! thrust, actuator saturation and divergence detection. Pure: no I/O, no clocks, no allocation
//! in a step. The daemon that runs it on a clock is in [`daemon`].

pub mod daemon;
mod lanes;
pub mod lockstep;
pub mod operator;
mod rk4;
pub mod sensors;
pub mod supervisor;

use asv_shared::config::Config;
use asv_shared::messages::{MEAS_ALL, PlantMode, VesselState};
use asv_shared::model::{Vec3, VesselModel, disturbance_with_sin};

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

/// The sines and cosines a step hands to the next: valid at step number `steps` for the heading
/// `psi_rad` (bit for bit; `set_state` to another heading invalidates them).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Carried {
    steps: u64,
    psi_rad: f64,
    heading: rk4::SinCos,
    time: rk4::SinCos,
}

/// The simulated vessel.
#[derive(Debug, Clone)]
pub struct Plant {
    model: VesselModel,
    rhs: rk4::Rhs<lanes::Fast>,
    time_turns: rk4::TimeTurns,
    /// The sines and cosines of ψ and t after the last step, for the next (see [`rk4`]).
    carried: Option<Carried>,
    disturbance_scale: f64,
    limit: Option<Vec3>,
    max_speed: f64,
    dt_s: f64,
    steps: u64,
    /// `[η, ν]`.
    x: rk4::State,
    thrust: Vec3,
    diverged: bool,
    sensors: sensors::Sensors,
}

impl Plant {
    /// The plant of a validated `cfg` at its initial state, with zero thrust.
    pub fn new(cfg: &Config) -> Self {
        let model = cfg.plant_model();
        let [x, y, psi] = cfg.plant.initial_eta;
        let [u, v, r] = cfg.plant.initial_nu;
        Self {
            model,
            rhs: rk4::Rhs::new(&model, cfg.plant.disturbance_scale),
            time_turns: rk4::TimeTurns::new(cfg.physics_dt_s()),
            carried: None,
            disturbance_scale: cfg.plant.disturbance_scale,
            limit: cfg.actuator.thrust_limit.map(Vec3::from),
            max_speed: cfg.plant.max_speed,
            dt_s: cfg.physics_dt_s(),
            steps: 0,
            x: [x, y, psi, u, v, r],
            thrust: Vec3::zeros(),
            diverged: false,
            sensors: sensors::Sensors::new(&cfg.sensors, cfg.rates.control_hz),
        }
    }

    /// Replaces the physics step (s); plant time keeps counting from where it is.
    pub fn with_dt(mut self, dt_s: f64) -> Self {
        self.dt_s = dt_s;
        self.time_turns = rk4::TimeTurns::new(dt_s);
        self.carried = None;
        self
    }

    /// Plant time (s): physics steps taken × step.
    pub fn t_s(&self) -> f64 {
        self.steps as f64 * self.dt_s
    }
    pub fn eta(&self) -> Vec3 {
        Vec3::new(self.x[0], self.x[1], self.x[2])
    }
    pub fn nu(&self) -> Vec3 {
        Vec3::new(self.x[3], self.x[4], self.x[5])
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
        self.x = [eta[0], eta[1], eta[2], nu[0], nu[1], nu[2]];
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
    /// valid one, and every later step reports it). The steps run on a copy of the state in
    /// registers and store it once at the end; `n` single steps give the same bits.
    pub fn run_steps(&mut self, n: u32) -> Health {
        if self.diverged {
            return Health::Diverged;
        }
        let accel = self.rhs.thrust_accel(&[self.thrust[0], self.thrust[1], self.thrust[2]]);
        let dt = (self.dt_s, &self.time_turns);
        let (heading, mut time) = self.trig();
        let mut heading = heading.lanes::<lanes::Fast>();
        let mut x = rk4::LaneState::new(&self.x);
        let mut steps = self.steps;
        let mut health = Health::Ok;
        for _ in 0..n {
            if steps.is_multiple_of(rk4::ANCHOR_STEPS) {
                let (h, t) = trig_from_libm(x.psi(), steps as f64 * self.dt_s);
                (heading, time) = (h.lanes(), t);
            }
            let stepped = rk4::step(&self.rhs, &x, (heading, time), dt, &accel);
            if !stepped.x.is_valid(self.max_speed) {
                self.diverged = true;
                health = Health::Diverged;
                break;
            }
            (x, heading, time) = (stepped.x, stepped.heading, stepped.time);
            steps += 1;
        }
        let x = x.state();
        (self.x, self.steps) = (x, steps);
        self.carried = Some(Carried {
            steps,
            psi_rad: x[2],
            heading: rk4::SinCos::from_lanes(heading),
            time,
        });
        health
    }

    /// `(sin ψ, cos ψ)` and `(sin t, cos t)` of the current state: those the last step carried,
    /// unless the state was set since.
    fn trig(&self) -> (rk4::SinCos, rk4::SinCos) {
        match self.carried {
            Some(c) if c.steps == self.steps && c.psi_rad.to_bits() == self.x[2].to_bits() => {
                (c.heading, c.time)
            }
            _ => trig_from_libm(self.x[2], self.t_s()),
        }
    }

    /// Body-frame disturbance force `M Rᵀ Γ` at the current state (simulator ground truth).
    pub fn disturbance_force(&self) -> Vec3 {
        let (heading, time) = self.trig();
        let g = disturbance_with_sin(time.sin, &self.nu(), self.disturbance_scale);
        let (s, c) = (heading.sin, heading.cos);
        // M Rᵀ(ψ) Γ.
        self.model.mass() * Vec3::new(c * g[0] + s * g[1], -s * g[0] + c * g[1], g[2])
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
            eta: [self.x[0], self.x[1], self.x[2]],
            nu: [self.x[3], self.x[4], self.x[5]],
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

/// `(sin ψ, cos ψ)` and `(sin t, cos t)` from libm (out of line and cold: a call inside the
/// step loop would make LLVM keep the stage values on the stack around it).
#[cold]
#[inline(never)]
fn trig_from_libm(psi_rad: f64, t_s: f64) -> (rk4::SinCos, rk4::SinCos) {
    (rk4::SinCos::of(psi_rad), rk4::SinCos::of(t_s))
}

#[cfg(test)]
mod tests;
