//! `asv log resim`: runs a control law offline over a log's states (open loop: the recorded
//! states, whatever law produced them). With the recorded configuration and law it must
//! reproduce the recorded commands bit for bit; with another law or configuration it reports
//! what that law would have commanded and how the SPEC §5 metrics differ.
//!
//! The law steps on exactly the states the recorded controller answered (the commands'
//! `state_seq`, in order), so a real-time log, where the controller may skip states, is
//! reproduced as well as a lockstep one. A plant restart resets the law, as the daemon does.

use std::fmt::Write as _;

use asv_controller::{ControlInput, Controller};
use asv_shared::config::{Config, LawKind};
use asv_shared::messages::{PlantMode, ThrustCommand, VesselState};
use asv_shared::metrics::{Metrics, RunOutcome, TrackingSample};
use asv_shared::model::Vec3;
use asv_shared::operator::OperatorScript;
use serde::Serialize;

use asv_recorder::{Log, LogError};

use super::pairing::answers;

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

/// Re-simulates `cfg`'s law over `log` for `purpose`.
pub fn resim(log: &Log, cfg: &Config, purpose: ResimPurpose) -> Result<ResimReport, LogError> {
    // The states each recorded command answered, in command order; without commands, every
    // state once.
    let mut steps: Vec<(&VesselState, Option<&ThrustCommand>)> = Vec::new();
    if log.commands.is_empty() {
        let mut last = None;
        for s in &log.states {
            if last != Some(s.seq) {
                steps.push((s, None));
            }
            last = Some(s.seq);
        }
    } else {
        // Plant runs (split at restarts) paired from the end, as in the statistics.
        let answered = answers(&log.states, &log.commands);
        let missing = answered.unpaired + answered.unmatched;
        steps.extend(
            answered
                .pairs
                .iter()
                .map(|&(i, j)| (&log.states[i], Some(&log.commands[j]))),
        );
        if steps.is_empty() {
            return Err(LogError::Invalid(format!(
                "none of the {} commands' states is in the log ({missing} missing)",
                log.commands.len()
            )));
        }
    }
    if steps.is_empty() {
        return Err(LogError::Invalid(
            "the log has no states to re-simulate".into(),
        ));
    }

    let mut controller = Controller::new(cfg);
    let reproduce = purpose == ResimPurpose::Reproduce;
    let mut script = OperatorScript::new(cfg).map_err(|e| LogError::Invalid(e.to_string()))?;
    let mut report = ResimReport {
        controller: cfg.controller.law.name().to_owned(),
        recorded_controller: log
            .commands
            .first()
            .and_then(|c| LawKind::from_id(c.controller_id))
            .map(|l| l.name().to_owned()),
        reproduce,
        steps: 0,
        differing: 0,
        first_difference: None,
        max_abs_tau_difference: [0.0; 3],
        rms_tau_difference: [0.0; 3],
        metrics_recorded: None,
        metrics_resim: None,
        metrics_difference: None,
    };
    let mut sum_sq = [0.0; 3];
    let mut compared = 0u64;
    let (mut rec_samples, mut sim_samples) = (Vec::new(), Vec::new());
    let mut diverged = false;
    let mut last_seq: Option<u64> = None;
    let diverged_mode = PlantMode::Diverged as u32;
    for (k, (s, recorded)) in steps.iter().enumerate() {
        if last_seq.is_some_and(|p| s.seq < p) {
            controller.reset();
            rec_samples.clear();
            sim_samples.clear();
            diverged = false;
        }
        last_seq = Some(s.seq);
        // The plant's reported thrust is the recorded law's: it says whether that law's command
        // saturated, nothing about another law's.
        let input = ControlInput {
            tau_applied: reproduce.then_some(Vec3::from(s.tau_applied)),
            ..controller.observe(s)
        };
        // The run's scripted operator requests, as the plant played them; its modes are in
        // the recorded states.
        controller.set_mode(s.mode);
        while let Some(step) = script.next_due(s.t) {
            if let Ok(Some(settings)) = &step.outcome {
                controller.adopt(settings, &input);
            }
        }
        let out = controller.step(&input);
        let seq = recorded.map_or(k as u64, |c| c.seq);
        let sim = controller.command_message(&out, seq, s.seq, s.t);
        report.steps += 1;
        let eta_d: [f64; 3] = out.reference.eta_d.into();
        diverged |= s.mode == diverged_mode;
        if let Some(rec) = recorded {
            compared += 1;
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
                .zip(&mut sum_sq)
                .zip(sim.tau.iter().zip(&rec.tau))
            {
                let d = a - b;
                *max = max.max(d.abs());
                *sq += d * d;
            }
            if !diverged {
                rec_samples.push(TrackingSample {
                    t_s: s.t,
                    eta: s.eta,
                    eta_d,
                    tau: rec.tau,
                });
            }
        }
        if !diverged {
            sim_samples.push(TrackingSample {
                t_s: s.t,
                eta: s.eta,
                eta_d,
                tau: sim.tau,
            });
        }
    }
    if compared > 0 {
        report.rms_tau_difference = sum_sq.map(|x| (x / compared as f64).sqrt());
    }
    let ts = cfg.control_period_s();
    if !sim_samples.is_empty() {
        report.metrics_resim = Some(Metrics::compute(
            &sim_samples,
            ts,
            RunOutcome::from_diverged(diverged),
        ));
    }
    if !rec_samples.is_empty() {
        report.metrics_recorded = Some(Metrics::compute(
            &rec_samples,
            ts,
            RunOutcome::from_diverged(diverged),
        ));
    }
    if let (Some(a), Some(b)) = (&report.metrics_resim, &report.metrics_recorded) {
        let (a, b) = (serde_json::to_value(a).ok(), serde_json::to_value(b).ok());
        report.metrics_difference = a.zip(b).map(|(a, b)| diff_json(&a, &b));
    }
    Ok(report)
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
        s
    }
}
