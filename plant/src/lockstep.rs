//! The lockstep stepper: tick by tick, the state message, then the command answering it applied
//! over the whole step. `asv sim` (in process) and the lockstep plant daemon (over IPC) both
//! step with it, so "lockstep = sim" holds by construction; they differ only in where the
//! command comes from and in what they do after a divergence.

use asv_shared::config::Config;
use asv_shared::messages::{ThrustCommand, VesselState};
use asv_shared::model::Vec3;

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
}

impl LockstepPlant {
    /// The plant of a validated `cfg` at tick 0.
    pub fn new(cfg: &Config) -> Self {
        Self {
            plant: Plant::new(cfg),
            substeps: cfg.substeps(),
            ticks: cfg.control_steps(),
            seq: 0,
            tau_applied: Vec3::zeros(),
            cmd_seq: u64::MAX,
            diverged: false,
        }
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
        state
    }

    /// Holds `cmd` (the answer to the current state) over the next control period, or the
    /// previous thrust if `cmd` is refused, integrates the substeps and moves to the next tick.
    pub fn answer(&mut self, cmd: &ThrustCommand) -> Answered {
        let rejected = match self.plant.set_thrust(Vec3::from(cmd.tau)) {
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
        Answered {
            rejected,
            health,
            newly_diverged,
        }
    }
}
