//! In-process lockstep simulation: the same plant and controller code as the daemons, with no
//! IPC and no clock, as fast as the machine allows.

use asv_controller::{ControlInput, Controller};
use asv_plant::Health;
use asv_plant::lockstep::LockstepPlant;
use asv_shared::config::{Config, LawKind};
use asv_shared::messages::{ThrustCommand, VesselState};
use asv_shared::metrics::{Metrics, RunOutcome, TrackingSample};
use asv_shared::model::Vec3;

/// The messages of a lockstep run (stamps zero), as the daemons would publish them.
#[derive(Debug, Clone, Default)]
pub struct LockstepMessages {
    pub states: Vec<VesselState>,
    pub commands: Vec<ThrustCommand>,
}

/// The outcome of one simulated run.
#[derive(Debug, Clone)]
pub struct SimRun {
    pub law: LawKind,
    pub samples: Vec<TrackingSample>,
    pub diverged: bool,
    pub metrics: Metrics,
}

/// What a lockstep step hands back to its caller.
pub struct StepRecord<'a> {
    pub state: &'a VesselState,
    pub command: &'a ThrustCommand,
    pub eta_d: Vec3,
}

/// Runs `cfg` in process, calling `observe` with each state and the command answering it, and
/// returns whether the state diverged. Tick k: the plant's state at t = k Ts, the controller's
/// command for it, then the physics substeps to (k+1) Ts with that command held (the stepper of
/// the lockstep plant daemon). Stops at a divergence.
pub fn run_observed(cfg: &Config, mut observe: impl FnMut(StepRecord<'_>)) -> bool {
    let mut plant = LockstepPlant::new(cfg);
    let mut controller = Controller::new(cfg);
    while !plant.finished() {
        let state = plant.state();
        let out = controller.step(&ControlInput::from_state(&state));
        let command = controller.command_message(&out, state.seq, state.seq, state.t);
        observe(StepRecord {
            state: &state,
            command: &command,
            eta_d: out.reference.eta_d,
        });
        if plant.answer(&command).health == Health::Diverged {
            return true;
        }
    }
    false
}

/// Simulates `cfg` with its configured law and computes the SPEC §5 metrics.
pub fn simulate(cfg: &Config) -> SimRun {
    let mut samples = Vec::with_capacity(cfg.control_steps().min(1 << 20) as usize);
    let diverged = run_observed(cfg, |r| {
        samples.push(TrackingSample {
            t_s: r.state.t,
            eta: r.state.eta,
            eta_d: r.eta_d.into(),
            tau: r.command.tau,
        });
    });
    let metrics = Metrics::compute(
        &samples,
        cfg.control_period_s(),
        RunOutcome::from_diverged(diverged),
    );
    SimRun {
        law: cfg.controller.law,
        samples,
        diverged,
        metrics,
    }
}

/// The messages of a lockstep run, for comparison with the daemons' logs.
pub fn messages(cfg: &Config) -> LockstepMessages {
    let mut m = LockstepMessages::default();
    run_observed(cfg, |r| {
        m.states.push(*r.state);
        m.commands.push(*r.command);
    });
    m
}

/// Simulates every law on `cfg` (each with its own gains from the config).
pub fn compare(cfg: &Config) -> Vec<SimRun> {
    LawKind::ALL
        .iter()
        .map(|&law| {
            let mut c = cfg.clone();
            c.controller.law = law;
            simulate(&c)
        })
        .collect()
}
