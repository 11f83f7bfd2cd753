//! In-process lockstep simulation: the same plant and controller code as the daemons, with no
//! IPC and no clock, as fast as the machine allows.

use asv_controller::{ControlOutput, Controller};
use asv_plant::Health;
use asv_plant::lockstep::LockstepPlant;
use asv_shared::DaemonError;
use asv_shared::config::{Config, LawKind};
use asv_shared::estimation::{EstimationReport, EstimationTally};
use asv_shared::messages::{ThrustCommand, VesselState};
use asv_shared::metrics::{Metrics, MetricsAccumulator, RunOutcome, TrackingSample};
use asv_shared::model::Vec3;
use serde::Serialize;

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
    /// How the last waypoint route flown went (`None`: no route was active).
    pub route: Option<RouteReport>,
    /// How well the law knew the state, against the truth (`None` unless `[sensors]` or
    /// `[estimator]` is on).
    pub estimation: Option<EstimationReport>,
}

/// One waypoint of a route report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WaypointReached {
    pub index: usize,
    /// Plant time its leg completed (s).
    pub reached_s: f64,
    /// The vessel's distance from the waypoint then (m).
    pub distance_m: f64,
}

/// A flown route: waypoints reached in order, and how far off the legs the vessel was.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RouteReport {
    pub legs: usize,
    pub arrival_radius_m: f64,
    /// Every waypoint reached before the end of the run.
    pub done: bool,
    pub waypoints: Vec<WaypointReached>,
    /// RMS and largest |cross-track distance| over the steps a leg was being flown (m).
    pub cross_track_rms_m: f64,
    pub cross_track_max_m: f64,
}

/// Builds a [`RouteReport`] step by step.
#[derive(Debug, Default)]
struct RouteTally {
    report: Option<RouteReport>,
    sum_sq: f64,
    steps: u64,
}

impl RouteTally {
    fn record(&mut self, controller: &Controller, state: &VesselState, out: &ControlOutput) {
        let (Some(p), Some(route)) = (out.route, controller.route()) else {
            return;
        };
        let restarted = self
            .report
            .as_ref()
            .is_none_or(|r| p.leg < r.waypoints.len() || r.legs != p.legs);
        if restarted {
            *self = Self::default();
        }
        let r = self.report.get_or_insert_with(|| RouteReport {
            legs: p.legs,
            arrival_radius_m: route.arrival_radius_m,
            done: false,
            waypoints: Vec::with_capacity(p.legs),
            cross_track_rms_m: 0.0,
            cross_track_max_m: 0.0,
        });
        while r.waypoints.len() < p.leg {
            let index = r.waypoints.len();
            let w = route.points()[index];
            let (dx, dy) = (state.eta[0] - w.x, state.eta[1] - w.y);
            r.waypoints.push(WaypointReached {
                index,
                reached_s: state.t,
                distance_m: dx.hypot(dy),
            });
        }
        r.done = p.done;
        if !p.done {
            self.steps += 1;
            self.sum_sq += p.cross_track_m * p.cross_track_m;
            r.cross_track_max_m = r.cross_track_max_m.max(p.cross_track_m.abs());
            r.cross_track_rms_m = (self.sum_sq / self.steps as f64).sqrt();
        }
    }
}

/// A simulation runs a fixed number of steps: `duration_s = 0` (until stopped) is for the
/// daemons, and `asv sim` refuses it (a usage error, exit 2) rather than running forever.
pub fn check_bounded(cfg: &Config) -> Result<(), DaemonError> {
    if cfg.control_steps() == 0 {
        return Err(DaemonError::Usage(
            "asv sim: duration 0 means \"run until stopped\", which a simulation cannot do \
             (it has no operator to stop it); give --duration in seconds (> 0)"
                .into(),
        ));
    }
    Ok(())
}

/// What a lockstep step hands back to its caller.
pub struct StepRecord<'a> {
    pub state: &'a VesselState,
    pub command: &'a ThrustCommand,
    pub eta_d: Vec3,
    /// The controller's full output, and the controller after the step.
    pub output: &'a ControlOutput,
    pub controller: &'a Controller,
}

/// Runs `cfg` in process, calling `observe` with each state and the command answering it, and
/// returns whether the state diverged. Tick k: the plant's state at t = k Ts, the controller's
/// command for it, then the physics substeps to (k+1) Ts with that command held (the stepper of
/// the lockstep plant daemon). The config's `[[operator]]` requests due at tick k are played
/// first (modes in the plant, settings adopted by the controller at that state). Stops at a
/// divergence. A run until stopped (`duration_s = 0`, see [`check_bounded`]) runs no step.
pub fn run_observed(cfg: &Config, mut observe: impl FnMut(StepRecord<'_>)) -> bool {
    if cfg.control_steps() == 0 {
        return false;
    }
    let mut plant = LockstepPlant::new(cfg);
    let mut controller = Controller::new(cfg);
    while !plant.finished() {
        let script = plant.play_script(|_| {});
        let state = plant.state();
        let input = controller.observe(&state);
        controller.set_mode(state.mode);
        if let Some(settings) = &script.settings {
            controller.adopt(settings, &input);
        }
        let out = controller.step(&input);
        let command = controller.command_message(&out, state.seq, state.seq, state.t);
        observe(StepRecord {
            state: &state,
            command: &command,
            eta_d: out.reference.eta_d,
            output: &out,
            controller: &controller,
        });
        if plant.answer(&command).health == Health::Diverged {
            return true;
        }
    }
    false
}

/// The SPEC §5 metrics of [`simulate`] (the same to the bit), accumulated step by step without
/// keeping the trajectory: memory that does not grow with `cfg.duration_s` (the `asv run`
/// summary simulates the plant time its run covered, which may be days).
pub fn simulate_metrics(cfg: &Config) -> Metrics {
    simulate_with(cfg, Trajectory::Drop).metrics
}

/// Whether a run keeps its trajectory ([`SimRun::samples`]) or only what it measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trajectory {
    Keep,
    /// `samples` stays empty; the metrics are the same to the bit.
    Drop,
}

/// Simulates `cfg` with its configured law and computes the SPEC §5 metrics.
pub fn simulate(cfg: &Config) -> SimRun {
    simulate_with(cfg, Trajectory::Keep)
}

/// [`simulate`], keeping the trajectory or not: the metrics are accumulated as the run goes
/// (as [`Metrics::compute`] does over the samples), so a run that only reports them, such as
/// `asv sim` without `--plot`, does not hold 4,000 samples a 40 s run.
pub fn simulate_with(cfg: &Config, trajectory: Trajectory) -> SimRun {
    let mut samples = match trajectory {
        Trajectory::Keep => Vec::with_capacity(cfg.control_steps().min(1 << 20) as usize),
        Trajectory::Drop => Vec::new(),
    };
    let mut metrics = MetricsAccumulator::new(cfg.control_period_s());
    let mut route = RouteTally::default();
    let mut estimation = EstimationTally::default();
    let diverged = run_observed(cfg, |r| {
        estimation.record(r.state, &r.command.eta_est, &r.command.nu_est);
        let sample = TrackingSample {
            t_s: r.state.t,
            eta: r.state.eta,
            eta_d: r.eta_d.into(),
            tau: r.command.tau,
        };
        metrics.push(&sample);
        if trajectory == Trajectory::Keep {
            samples.push(sample);
        }
        route.record(r.controller, r.state, r.output);
    });
    SimRun {
        law: cfg.controller.law,
        samples,
        diverged,
        metrics: metrics.finish(RunOutcome::from_diverged(diverged)),
        route: route.report,
        estimation: (cfg.sensors.enabled || cfg.estimator.enabled)
            .then(|| estimation.report())
            .flatten(),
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
    compare_with(cfg, Trajectory::Keep)
}

/// [`compare`], keeping the trajectories or not.
pub fn compare_with(cfg: &Config, trajectory: Trajectory) -> Vec<SimRun> {
    LawKind::ALL
        .iter()
        .map(|&law| {
            let mut c = cfg.clone();
            c.controller.law = law;
            simulate_with(&c, trajectory)
        })
        .collect()
}
