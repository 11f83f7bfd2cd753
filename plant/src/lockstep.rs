//! The lockstep stepper: tick by tick, the state message, then the command answering it applied
//! over the whole step. `asv sim` (in process) and the lockstep plant daemon (over IPC) both
//! step with it, so "lockstep = sim" holds by construction; they differ only in where the
//! command comes from and in what they do after a divergence.
//!
//! The config's `[[operator]]` script is played here too ([`LockstepPlant::play_script`]), so
//! a scripted run is the same in both: mode requests change the plant's mode (estop: zero
//! thrust from the next substep whatever the command; hold: the state says hold and the
//! controller keeps the pose; auto: commands again), settings changes come back to the driver,
//! which hands them to the controller (`Controller::adopt`) before it answers the state.

use asv_shared::config::Config;
use asv_shared::messages::{MODE_ESTOP, MODE_HOLD, PlantMode, ThrustCommand, VesselState};
use asv_shared::model::Vec3;
use asv_shared::operator::{OperatorMode, OperatorScript, Request, ScriptStep, Settings};

use crate::{Health, Plant, ThrustRejected};

/// What applying one answer did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answered {
    /// The command was refused (non-finite); the previous thrust was held over the step.
    pub rejected: Option<ThrustRejected>,
    /// The physics after the step.
    pub health: Health,
    /// The state diverged during this step (it had not before).
    pub newly_diverged: bool,
}

/// A plant advanced one control period per answered state.
#[derive(Debug, Clone)]
pub struct LockstepPlant {
    plant: Plant,
    substeps: u32,
    ticks: u64,
    seq: u64,
    tau_applied: Vec3,
    cmd_seq: u64,
    diverged: bool,
    /// The operator mode (`VesselState::mode` while not diverged).
    mode: u32,
    script: OperatorScript,
}

/// What the script did at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScriptOutcome {
    /// Requests that fell due.
    pub requests: u32,
    /// Requests refused (none for a validated config).
    pub refused: u32,
    /// The newest settings, if they changed: the controller adopts them before answering.
    pub settings: Option<Settings>,
}

impl LockstepPlant {
    /// The plant of a validated `cfg` at tick 0.
    pub fn new(cfg: &Config) -> Self {
        let mut plant = Plant::new(cfg);
        plant.sample_sensors(0);
        Self {
            plant,
            substeps: cfg.substeps(),
            ticks: cfg.control_steps(),
            seq: 0,
            tau_applied: Vec3::zeros(),
            cmd_seq: u64::MAX,
            diverged: false,
            mode: PlantMode::Auto as u32,
            script: OperatorScript::new(cfg).unwrap_or_else(|_| OperatorScript::empty(cfg)),
        }
    }

    /// Plays the `[[operator]]` requests due at the current tick's time (call before
    /// [`LockstepPlant::state`]); `observe` sees each one with its outcome.
    pub fn play_script(&mut self, mut observe: impl FnMut(&ScriptStep)) -> ScriptOutcome {
        let t = self.plant.t_s();
        let mut out = ScriptOutcome::default();
        while let Some(step) = self.script.next_due(t) {
            out.requests += 1;
            match (&step.request, &step.outcome) {
                (_, Err(_)) => out.refused += 1,
                (Request::Mode(m), _) => self.set_mode(*m),
                (_, Ok(Some(s))) => out.settings = Some(*s),
                (_, Ok(None)) => {}
            }
            observe(&step);
        }
        out
    }

    /// Enters an operator mode (as the supervisor does for a request).
    pub fn set_mode(&mut self, mode: OperatorMode) {
        self.mode = match mode {
            OperatorMode::Auto => PlantMode::Auto as u32,
            OperatorMode::Hold => MODE_HOLD,
            OperatorMode::Estop => MODE_ESTOP,
        };
    }

    /// Plant time of the current tick (s).
    pub fn t_s(&self) -> f64 {
        self.plant.t_s()
    }

    /// The current tick's number, `seq` of its state.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Whether every configured tick has been answered (never, for a run until stopped).
    pub fn finished(&self) -> bool {
        self.ticks != 0 && self.seq >= self.ticks
    }

    /// The state message of the current tick (clock stamps zero; the caller stamps them).
    pub fn state(&self) -> VesselState {
        let mut state = self.plant.state_message(self.seq, self.tau_applied);
        state.cmd_seq = self.cmd_seq;
        if !self.diverged {
            state.mode = self.mode;
        }
        state
    }

    /// Holds `cmd` (the answer to the current state) over the next control period, or the
    /// previous thrust if `cmd` is refused, integrates the substeps and moves to the next tick.
    /// In estop the thrust is zero whatever `cmd` says (it is still checked and counted).
    pub fn answer(&mut self, cmd: &ThrustCommand) -> Answered {
        let estop = self.mode == MODE_ESTOP;
        let tau = if estop && cmd.tau.iter().all(|x| x.is_finite()) {
            Vec3::zeros()
        } else {
            Vec3::from(cmd.tau)
        };
        let rejected = match self.plant.set_thrust(tau) {
            Ok(applied) => {
                self.tau_applied = applied;
                self.cmd_seq = cmd.seq;
                None
            }
            Err(e) => Some(e),
        };
        let health = self.plant.run_steps(self.substeps);
        let newly_diverged = health == Health::Diverged && !self.diverged;
        self.diverged |= newly_diverged;
        self.seq += 1;
        self.plant.sample_sensors(self.seq);
        Answered {
            rejected,
            health,
            newly_diverged,
        }
    }
}
