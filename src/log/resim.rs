//! `asv log resim`: runs a control law offline over a log's states (open loop: the recorded
//! states, whatever law produced them). With the recorded configuration and law it must
//! reproduce the recorded commands bit for bit; with another law or configuration it reports
//! what that law would have commanded and how the SPEC §5 metrics differ.
//!
//! The law steps on exactly the states the recorded controller answered (the commands'
//! `state_seq`, in order), so a real-time log, where the controller may skip states, is
//! reproduced as well as a lockstep one. A plant restart resets the law, as the daemon does.
//!
//! The log is read in two passes over its files ([`ResimLog`]), in memory that does not grow
//! with it: the pairing of `asv log stats` ([`super::pairing::AnswerJoin`]) and the streaming
//! metrics ([`MetricsAccumulator`]); [`resim`] is the same over a [`Log`] in memory.

use std::fmt::Write as _;
use std::path::PathBuf;

use asv_controller::{ControlInput, Controller};
use asv_recorder::reader::Payload;
use asv_recorder::{Log, LogError};
use asv_shared::config::{Config, LawKind};
use asv_shared::messages::{PlantMode, ThrustCommand, VesselState};
use asv_shared::metrics::{Metrics, MetricsAccumulator, RunOutcome, TrackingSample};
use asv_shared::model::Vec3;
use asv_shared::operator::OperatorScript;
use serde::Serialize;

use super::pairing::{AnswerJoin, RunCounter, Runs, Window};
use super::stream::{Files, InMemory, Messages, Meta};

/// The first field in which a re-simulated command differs from the recorded one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Difference {
    pub command_seq: u64,
    pub state_seq: u64,
    pub field: String,
    pub recorded: f64,
    pub resim: f64,
}

/// The outcome of a re-simulation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResimReport {
    /// The law re-simulated.
    pub controller: String,
    /// The law that produced the recorded commands.
    pub recorded_controller: Option<String>,
    /// Whether this is a reproduction check (recorded law and configuration).
    pub reproduce: bool,
    /// Control steps re-simulated.
    pub steps: u64,
    /// Commands that differ from the recorded ones in any compared field.
    pub differing: u64,
    /// The first of them.
    pub first_difference: Option<Difference>,
    /// max |Δτ| per axis between re-simulated and recorded thrust `[N, N, N·m]`.
    pub max_abs_tau_difference: [f64; 3],
    /// RMS of Δτ per axis.
    pub rms_tau_difference: [f64; 3],
    /// SPEC §5 metrics of the recorded thrust over these steps.
    pub metrics_recorded: Option<Metrics>,
    /// The same with the re-simulated thrust (the errors are the recorded ones: open loop).
    pub metrics_resim: Option<Metrics>,
    /// `metrics_resim - metrics_recorded`, field by field.
    pub metrics_difference: Option<serde_json::Value>,
    /// Messages too far from their partners in the log to be paired (more than
    /// [`RESIM_WINDOW`]'s messages or restarts apart): their commands are not
    /// re-simulated. Omitted when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub overflow: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

fn compare(rec: &ThrustCommand, sim: &ThrustCommand) -> Option<(String, f64, f64)> {
    let scalars = [
        (
            "state_seq",
            rec.state_seq as f64,
            sim.state_seq as f64,
            rec.state_seq == sim.state_seq,
        ),
        ("t", rec.t, sim.t, rec.t.to_bits() == sim.t.to_bits()),
        (
            "controller_id",
            f64::from(rec.controller_id),
            f64::from(sim.controller_id),
            rec.controller_id == sim.controller_id,
        ),
        (
            "saturated",
            f64::from(rec.saturated),
            f64::from(sim.saturated),
            rec.saturated == sim.saturated,
        ),
    ];
    if let Some((name, a, b, _)) = scalars.into_iter().find(|x| !x.3) {
        return Some((name.to_owned(), a, b));
    }
    let vectors = [
        ("tau", rec.tau, sim.tau),
        ("tau_unsaturated", rec.tau_unsaturated, sim.tau_unsaturated),
        ("error", rec.error, sim.error),
        ("sigma", rec.sigma, sim.sigma),
        ("z", rec.z, sim.z),
    ];
    for (name, a, b) in vectors {
        for i in 0..3 {
            if a[i].to_bits() != b[i].to_bits() {
                return Some((format!("{name}[{i}]"), a[i], b[i]));
            }
        }
    }
    None
}

fn diff_json(a: &serde_json::Value, b: &serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            serde_json::json!(x.as_f64().unwrap_or(f64::NAN) - y.as_f64().unwrap_or(f64::NAN))
        }
        (Value::Array(x), Value::Array(y)) => {
            Value::Array(x.iter().zip(y).map(|(p, q)| diff_json(p, q)).collect())
        }
        (Value::Object(x), Value::Object(y)) => Value::Object(
            x.iter()
                .filter_map(|(k, v)| y.get(k).map(|w| (k.clone(), diff_json(v, w))))
                .collect(),
        ),
        (Value::Bool(x), Value::Bool(y)) => Value::Bool(x != y),
        _ => Value::Null,
    }
}

/// What a re-simulation is for (the caller decides; see [`ResimReport::reproduce`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResimPurpose {
    /// The recorded law and configuration: every command must come out bit for bit.
    Reproduce,
    /// Another law or configuration: the differences are the result.
    Compare,
}

/// How far the pairing of a log file may wait: 4096 messages one topic ahead of the other
/// (40 s at 100 Hz; a recorder's topics are a few messages apart) and 4 runs of each topic at
/// once (a recorder's log has two open at a restart). Tighter than the statistics'
/// [`Window::FILES`], since the items are whole messages (a few hundred bytes, where the
/// statistics pair 8-byte stamps): the pairing holds at most about 12 MiB whatever the input
/// (see the test).
pub const RESIM_WINDOW: Window = Window {
    messages: 1 << 12,
    runs: 4,
};

/// What a re-simulation needs to know of a log before it steps, from a first pass: how its
/// runs pair, whether it has commands, which law recorded them.
#[derive(Debug, Clone, Copy, Default)]
struct Survey {
    runs: Runs,
    state_runs: RunCounter,
    command_runs: RunCounter,
    states: u64,
    commands: u64,
    /// The first command's `controller_id`.
    recorded_law: Option<u32>,
}

impl Survey {
    fn add(&mut self, m: &Payload) {
        match m {
            Payload::State(s) => {
                self.states += 1;
                self.state_runs.next(s.seq);
            }
            Payload::Command(c) => {
                self.commands += 1;
                self.command_runs.next(c.state_seq);
                self.recorded_law.get_or_insert(c.controller_id);
            }
            _ => {}
        }
    }

    fn of<M: Messages>(source: &mut M) -> Result<(Self, Meta), M::Error> {
        let mut survey = Self::default();
        let meta = source.each(&mut |m| survey.add(m))?;
        survey.runs = Runs {
            states: survey.state_runs.runs,
            commands: survey.command_runs.runs,
            references: 0,
        };
        Ok((survey, meta))
    }

    fn recorded_law(&self) -> Option<LawKind> {
        self.recorded_law.and_then(LawKind::from_id)
    }
}

/// A log to re-simulate, read from its files message by message: a first pass has found its
/// stored configuration, the law that recorded it and how its runs pair; each
/// [`ResimLog::resim`] is one more pass. Memory does not grow with the log (the pairing's
/// window, [`RESIM_WINDOW`], bounds it).
#[derive(Debug, Clone)]
pub struct ResimLog {
    files: Vec<PathBuf>,
    survey: Survey,
    meta: Meta,
}

impl ResimLog {
    /// Surveys the files of one run, `files` in order.
    pub fn open(files: &[PathBuf]) -> Result<Self, LogError> {
        let (survey, meta) = Survey::of(&mut Files(files))?;
        Ok(Self {
            files: files.to_vec(),
            survey,
            meta,
        })
    }

    /// The configuration (TOML) stored in the log, if any.
    pub fn config_toml(&self) -> Option<&str> {
        self.meta.config_toml.as_deref()
    }

    /// The law of the log's first command, if it has commands.
    pub fn recorded_law(&self) -> Option<LawKind> {
        self.survey.recorded_law()
    }

    /// Re-simulates `cfg`'s law over the log for `purpose`.
    pub fn resim(&self, cfg: &Config, purpose: ResimPurpose) -> Result<ResimReport, LogError> {
        run(
            &mut Files(&self.files),
            &self.survey,
            cfg,
            purpose,
            RESIM_WINDOW,
        )?
    }
}

/// Re-simulates `cfg`'s law over `log` (in memory) for `purpose`: what [`ResimLog::resim`]
/// does over files.
pub fn resim(log: &Log, cfg: &Config, purpose: ResimPurpose) -> Result<ResimReport, LogError> {
    let Ok((survey, _)) = Survey::of(&mut InMemory(log));
    let Ok(report) = run(&mut InMemory(log), &survey, cfg, purpose, Window::UNBOUNDED);
    report
}

/// The re-simulation, one state at a time: the law, the comparison with the recorded commands
/// and the two metric sets.
struct Stepper {
    controller: Controller,
    script: OperatorScript,
    reproduce: bool,
    ts_s: f64,
    report: ResimReport,
    sum_sq: [f64; 3],
    compared: u64,
    /// The metrics of the recorded and of the re-simulated thrust, since the last restart.
    recorded: MetricsAccumulator,
    resimulated: MetricsAccumulator,
    diverged: bool,
    last_seq: Option<u64>,
}

impl Stepper {
    /// Steps the law on state `s`, which the recorded command `recorded` (if any) answered.
    fn step(&mut self, s: &VesselState, recorded: Option<&ThrustCommand>) {
        let controller = &mut self.controller;
        let report = &mut self.report;
        if self.last_seq.is_some_and(|p| s.seq < p) {
            // A plant restart resets the law, as the daemon does; the metrics start again.
            controller.reset();
            self.recorded = MetricsAccumulator::new(self.ts_s);
            self.resimulated = MetricsAccumulator::new(self.ts_s);
            self.diverged = false;
        }
        self.last_seq = Some(s.seq);
        // The plant's reported thrust is the recorded law's: it says whether that law's command
        // saturated, nothing about another law's.
        let input = ControlInput {
            tau_applied: self.reproduce.then_some(Vec3::from(s.tau_applied)),
            ..controller.observe(s)
        };
        // The run's scripted operator requests, as the plant played them; its modes are in
        // the recorded states.
        controller.set_mode(s.mode);
        while let Some(step) = self.script.next_due(s.t) {
            if let Ok(Some(settings)) = &step.outcome {
                controller.adopt(settings, &input);
            }
        }
        let out = controller.step(&input);
        let seq = recorded.map_or(report.steps, |c| c.seq);
        let sim = controller.command_message(&out, seq, s.seq, s.t);
        report.steps += 1;
        let eta_d: [f64; 3] = out.reference.eta_d.into();
        self.diverged |= s.mode == PlantMode::Diverged as u32;
        if let Some(rec) = recorded {
            self.compared += 1;
            if let Some((field, a, b)) = compare(rec, &sim) {
                report.differing += 1;
                if report.first_difference.is_none() {
                    report.first_difference = Some(Difference {
                        command_seq: rec.seq,
                        state_seq: rec.state_seq,
                        field,
                        recorded: a,
                        resim: b,
                    });
                }
            }
            for ((max, sq), (a, b)) in report
                .max_abs_tau_difference
                .iter_mut()
                .zip(&mut self.sum_sq)
                .zip(sim.tau.iter().zip(&rec.tau))
            {
                let d = a - b;
                *max = max.max(d.abs());
                *sq += d * d;
            }
            if !self.diverged {
                self.recorded.push(&TrackingSample {
                    t_s: s.t,
                    eta: s.eta,
                    eta_d,
                    tau: rec.tau,
                });
            }
        }
        if !self.diverged {
            self.resimulated.push(&TrackingSample {
                t_s: s.t,
                eta: s.eta,
                eta_d,
                tau: sim.tau,
            });
        }
    }

    fn finish(self) -> ResimReport {
        let mut report = self.report;
        if self.compared > 0 {
            report.rms_tau_difference = self.sum_sq.map(|x| (x / self.compared as f64).sqrt());
        }
        let outcome = RunOutcome::from_diverged(self.diverged);
        if !self.resimulated.is_empty() {
            report.metrics_resim = Some(self.resimulated.finish(outcome));
        }
        if !self.recorded.is_empty() {
            report.metrics_recorded = Some(self.recorded.finish(outcome));
        }
        if let (Some(a), Some(b)) = (&report.metrics_resim, &report.metrics_recorded) {
            let (a, b) = (serde_json::to_value(a).ok(), serde_json::to_value(b).ok());
            report.metrics_difference = a.zip(b).map(|(a, b)| diff_json(&a, &b));
        }
        report
    }
}

/// The second pass: the law stepped on the states each recorded command answered, in command
/// order (paired as the statistics pair them: plant runs split at restarts, paired from the
/// end); without commands, on every state once. The outer error is the source's.
fn run<M: Messages>(
    source: &mut M,
    survey: &Survey,
    cfg: &Config,
    purpose: ResimPurpose,
    window: Window,
) -> Result<Result<ResimReport, LogError>, M::Error> {
    if survey.states == 0 && survey.commands == 0 {
        return Ok(Err(LogError::Invalid(
            "the log has no states to re-simulate".into(),
        )));
    }
    let script = match OperatorScript::new(cfg) {
        Ok(s) => s,
        Err(e) => return Ok(Err(LogError::Invalid(e.to_string()))),
    };
    let ts_s = cfg.control_period_s();
    let mut stepper = Stepper {
        controller: Controller::new(cfg),
        script,
        reproduce: purpose == ResimPurpose::Reproduce,
        ts_s,
        report: ResimReport {
            controller: cfg.controller.law.name().to_owned(),
            recorded_controller: survey.recorded_law().map(|l| l.name().to_owned()),
            reproduce: purpose == ResimPurpose::Reproduce,
            steps: 0,
            differing: 0,
            first_difference: None,
            max_abs_tau_difference: [0.0; 3],
            rms_tau_difference: [0.0; 3],
            metrics_recorded: None,
            metrics_resim: None,
            metrics_difference: None,
            overflow: 0,
        },
        sum_sq: [0.0; 3],
        compared: 0,
        recorded: MetricsAccumulator::new(ts_s),
        resimulated: MetricsAccumulator::new(ts_s),
        diverged: false,
        last_seq: None,
    };
    if survey.commands == 0 {
        let mut last = None;
        source.each(&mut |m| {
            if let Payload::State(s) = m {
                if last != Some(s.seq) {
                    stepper.step(s, None);
                }
                last = Some(s.seq);
            }
        })?;
        return Ok(Ok(stepper.finish()));
    }
    let mut join = AnswerJoin::<ThrustCommand, VesselState>::new(survey.runs, window);
    let mut unmatched = 0u64;
    {
        let mut answered = |c: ThrustCommand, s: Option<VesselState>| match s {
            Some(s) => stepper.step(&s, Some(&c)),
            None => unmatched += 1,
        };
        source.each(&mut |m| match m {
            Payload::State(s) => {
                join.state(s.seq, *s, &mut answered);
            }
            Payload::Command(c) => {
                join.command(c.state_seq, *c, &mut answered);
            }
            _ => {}
        })?;
        join.finish(&mut answered);
    }
    if stepper.report.steps == 0 {
        let missing = join.unpaired + unmatched;
        return Ok(Err(LogError::Invalid(format!(
            "none of the {} commands' states is in the log ({missing} missing)",
            survey.commands
        ))));
    }
    stepper.report.overflow = join.overflow();
    Ok(Ok(stepper.finish()))
}

impl ResimReport {
    /// A human-readable report.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let recorded = self.recorded_controller.as_deref().unwrap_or("none");
        let _ = writeln!(
            s,
            "re-simulated {} over {} recorded states (recorded controller: {recorded})",
            self.controller, self.steps
        );
        if self.reproduce {
            match &self.first_difference {
                None => {
                    let _ = writeln!(s, "every recorded command reproduced bit for bit");
                }
                Some(d) => {
                    let _ = writeln!(
                        s,
                        "{} commands differ; first: command {} (state {}): {} recorded {:e}, re-simulated {:e}",
                        self.differing, d.command_seq, d.state_seq, d.field, d.recorded, d.resim
                    );
                }
            }
        }
        let ax = |v: [f64; 3]| format!("{:>11.4e} {:>11.4e} {:>11.4e}", v[0], v[1], v[2]);
        let _ = writeln!(
            s,
            "thrust difference             surge        sway         yaw"
        );
        let _ = writeln!(
            s,
            "max |Δτ|                {}",
            ax(self.max_abs_tau_difference)
        );
        let _ = writeln!(s, "rms Δτ                  {}", ax(self.rms_tau_difference));
        if let (Some(a), Some(b)) = (&self.metrics_recorded, &self.metrics_resim) {
            let _ = writeln!(
                s,
                "\nmetrics (open loop)     recorded → re-simulated, per axis"
            );
            for (name, x, y) in [
                ("effort", Some(a.effort), Some(b.effort)),
                ("peak_thrust", Some(a.peak_thrust), Some(b.peak_thrust)),
                ("tv_rate_steady", a.tv_rate_steady, b.tv_rate_steady),
                (
                    "chatter_rms_steady",
                    a.chatter_rms_steady,
                    b.chatter_rms_steady,
                ),
            ] {
                let (x, y) = (crate::report::axes(x), crate::report::axes(y));
                let _ = writeln!(s, "{name:<22} {x} → {y}");
            }
            let _ = writeln!(s, "rms_error (recorded states) {}", ax(a.rms_error));
        }
        if self.overflow > 0 {
            let _ = writeln!(
                s,
                "note: {} messages were too far from their partners in the log to be paired (more than {} messages or {} plant or controller restarts apart); their commands were not re-simulated",
                self.overflow, RESIM_WINDOW.messages, RESIM_WINDOW.runs
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pairing_of_a_file_holds_a_bounded_memory() {
        // Each open run pair waits on one side at a time, for at most its window of items plus
        // the one that overflows it, in a VecDeque that may double past that; one pair more
        // than the window's runs is open before the oldest is let go.
        let item = size_of::<(u64, ThrustCommand)>().max(size_of::<(u64, VesselState)>());
        let per_pair = item * (RESIM_WINDOW.messages + 1).next_power_of_two();
        let bound = per_pair * (RESIM_WINDOW.runs + 1);
        assert!(bound <= 16 << 20, "{item} B per item: {bound} B");
    }
}
