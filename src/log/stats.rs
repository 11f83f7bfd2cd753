//! `asv log stats`: message counts and loss, loop timing percentiles, latency, deadline misses
//! and the SPEC §5 tracking metrics, from a log alone.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use asv_recorder::Log;
use asv_recorder::format::{LogMessage, POSE_TOPIC};
use asv_recorder::seq::{SeqCounts, TopicSeq};
use asv_shared::config::Config;
use asv_shared::estimation::{EstimationReport, EstimationTally};
use asv_shared::messages::{
    OperatorAuditMsg, PlantMode, Source, ThrustCommand, VesselState, mode_name,
};
use asv_shared::metrics::{Metrics, RunOutcome, TrackingSample};
use asv_shared::operator::RequestSource;
use serde::Serialize;

use super::pairing::{LastRun, answers, command_runs, last_run, reference_runs, state_runs};
use super::percentiles::{NsHistogram, Percentiles};

/// The statistics of one log. Timing entries are `None` when the log has no sample of them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogStats {
    /// Per channel topic: messages, and sequence gaps/missing messages (per sender).
    pub topics: BTreeMap<String, SeqCounts>,
    /// Plant tick period: `tick_wake_ns` difference of consecutive states.
    pub period_us: Option<Percentiles>,
    /// Plant wake latency: `tick_wake_ns - tick_target_ns`.
    pub wake_jitter_us: Option<Percentiles>,
    /// Command `publish_ns` minus the `publish_ns` of the state it answers.
    pub state_to_command_us: Option<Percentiles>,
    /// Controller `compute_ns`.
    pub compute_us: Option<Percentiles>,
    /// The QP laws' solver statistics (`None` when no command carries a QP solve).
    pub qp: Option<QpSolveStats>,
    /// Deadline misses reported by the plant.
    pub deadline_misses: u64,
    /// SPEC §5 metrics over the states, references and commands matched by sequence number.
    pub tracking: Option<Metrics>,
    /// States that entered the tracking metrics.
    pub tracking_samples: u64,
    /// The control period used for the metrics (s).
    pub ts_s: Option<f64>,
    /// Plant time covered by the states (s).
    pub duration_s: f64,
    /// The controller that ran (from the commands, else the config).
    pub controller: Option<String>,
    /// The super-twisting integrator as a disturbance estimate against the plant's ground
    /// truth (integrating laws, with the config stored in the log for the nominal model).
    pub disturbance: Option<super::disturbance::DisturbanceEstimate>,
    /// How well the controller knew the state (docs/estimation.md): the commands' `eta_est`,
    /// `nu_est` and the states' measurements against the truth, over the last plant run
    /// (`None` unless the states say `sensors_enabled` or the stored config has the estimator
    /// on).
    pub estimator: Option<EstimationReport>,
    /// Whether the run was in lockstep (from the stored config).
    pub lockstep: Option<bool>,
    /// The version of the software that wrote the log.
    pub version: Option<String>,
    /// Every change of the plant's mode (running, safe, diverged, estop, hold), in log order.
    pub mode_changes: Vec<ModeChange>,
    /// Every change of the controller's operator settings (`settings_seq` of the commands):
    /// where a law, gain or reference request took effect.
    pub settings_changes: Vec<SettingsChange>,
    /// Every operator request of the audit trail (`/asv/operator`), in log order.
    pub requests: Vec<RequestRecord>,
    /// Caveats (missing config, plant restarts, ...).
    pub notes: Vec<String>,
}

/// What the QP laws' commands say about their solves (`qp_*` fields of `ThrustCommand`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QpSolveStats {
    /// Commands per solve status (by name; `unconstrained` = no limits, closed form).
    pub status: BTreeMap<String, u64>,
    /// Solver iterations per solve (as µs-free counts in the percentile type).
    pub iterations: Percentiles,
    /// Solver wall time per solve.
    pub solve_us: Option<Percentiles>,
    /// Steps that fell back to the clipped unconstrained law (the last command's count).
    pub fallbacks: u64,
}

impl QpSolveStats {
    fn of(commands: &[ThrustCommand]) -> Option<Self> {
        let solves: Vec<&ThrustCommand> = commands.iter().filter(|c| c.qp_status != 0).collect();
        if solves.is_empty() {
            return None;
        }
        let mut status = BTreeMap::new();
        let mut solve = NsHistogram::new();
        let mut iterations = Vec::with_capacity(solves.len());
        for c in &solves {
            let name = asv_controller::qp::QpStatus::from_u32(c.qp_status)
                .map_or_else(|| format!("unknown ({})", c.qp_status), |s| s.name().into());
            *status.entry(name).or_insert(0) += 1;
            if c.qp_iterations > 0 {
                solve.record(c.qp_solve_ns);
                iterations.push(f64::from(c.qp_iterations));
            }
        }
        Some(Self {
            status,
            iterations: Percentiles::of(&mut iterations),
            solve_us: solve.percentiles(),
            fallbacks: solves.last().map_or(0, |c| c.qp_fallbacks),
        })
    }
}

/// The plant's mode changed at a state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeChange {
    /// Plant time and seq of the first state in the new mode.
    pub t_s: f64,
    pub seq: u64,
    pub from: &'static str,
    pub to: &'static str,
}

/// The controller ran with new operator settings from this command on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SettingsChange {
    /// Plant time of the state the first such command answered, and the command's seq.
    pub t_s: f64,
    pub command_seq: u64,
    pub settings_seq: u64,
    /// The law from then on.
    pub law: String,
}

/// One operator request and its outcome, from the audit trail.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RequestRecord {
    /// Plant time of the latest tick when the plant decided it (s).
    pub t_s: f64,
    /// `client` (`asv ctl`, the gateway) or `script` (the config's `[[operator]]`).
    pub source: &'static str,
    /// The request in the `asv ctl` grammar (routes summarised).
    pub request: String,
    pub accepted: bool,
    /// Why it was refused (empty when accepted).
    pub reason: String,
    /// The plant's mode and the settings' seq after it.
    pub mode: &'static str,
    pub settings_seq: u64,
}

/// The requests of an audit trail.
pub fn requests(audit: &[OperatorAuditMsg]) -> Vec<RequestRecord> {
    audit
        .iter()
        .map(|a| RequestRecord {
            t_s: a.t,
            source: RequestSource::from_u32(a.source).map_or("unknown", RequestSource::name),
            request: a.request().to_owned(),
            accepted: a.accepted == 1,
            reason: a.reason().to_owned(),
            mode: mode_name(a.mode),
            settings_seq: a.settings_seq,
        })
        .collect()
}

/// The mode changes along `states` (the first state's mode is not a change, unless it is not
/// running).
pub fn mode_changes(states: &[VesselState]) -> Vec<ModeChange> {
    let mut prev = PlantMode::Running as u32;
    let mut out = Vec::new();
    for s in states {
        if s.mode != prev {
            out.push(ModeChange {
                t_s: s.t,
                seq: s.seq,
                from: mode_name(prev),
                to: mode_name(s.mode),
            });
            prev = s.mode;
        }
    }
    out
}

/// The settings changes along `commands`.
pub fn settings_changes(commands: &[ThrustCommand]) -> Vec<SettingsChange> {
    let mut prev = 0;
    let mut out = Vec::new();
    for c in commands {
        if c.settings_seq != prev {
            out.push(SettingsChange {
                t_s: c.t,
                command_seq: c.seq,
                settings_seq: c.settings_seq,
                law: asv_shared::config::LawKind::from_id(c.controller_id).map_or_else(
                    || format!("id {}", c.controller_id),
                    |l| l.name().to_owned(),
                ),
            });
            prev = c.settings_seq;
        }
    }
    out
}

impl LogStats {
    /// Computes the statistics of `log`.
    pub fn compute(log: &Log) -> Self {
        let mut notes = Vec::new();
        let cfg = match log
            .config_toml
            .as_deref()
            .map(|t| Config::from_toml(t, "the stored config"))
        {
            Some(Ok(c)) => Some(c),
            Some(Err(e)) => {
                notes.push(format!(
                    "stored config not usable ({e}); control period inferred from the states"
                ));
                None
            }
            None => {
                notes.push("no stored config; control period inferred from the states".into());
                None
            }
        };

        // Counts and loss per topic.
        let mut topics: BTreeMap<String, SeqCounts> = BTreeMap::new();
        let mut track = |topic: &str, it: &mut dyn Iterator<Item = (u32, u64)>| {
            let mut t = TopicSeq::default();
            for (src, seq) in it {
                t.observe(src, seq);
            }
            topics.insert(topic.to_owned(), t.counts);
        };
        track(
            VesselState::TOPIC,
            &mut log.states.iter().map(|m| (0, m.seq)),
        );
        track(
            ThrustCommand::TOPIC,
            &mut log.commands.iter().map(|m| (0, m.seq)),
        );
        track(
            asv_shared::messages::topic::EVENTS,
            &mut log.events.iter().map(|m| (m.source, m.seq)),
        );
        track(
            asv_shared::messages::topic::LOOP_STATS,
            &mut log.loop_stats.iter().map(|m| (m.source, m.seq)),
        );
        track(
            OperatorAuditMsg::TOPIC,
            &mut log.operator.iter().map(|m| (0, m.seq)),
        );
        topics.insert(
            asv_shared::messages::topic::REFERENCE.to_owned(),
            reference_counts(log),
        );
        for (topic, &count) in &log.topic_counts {
            let entry = topics.entry(topic.clone()).or_default();
            if topic == POSE_TOPIC {
                // A pose per state: its loss is the state's.
                let s = log.states.len() as u64;
                *entry = SeqCounts {
                    count,
                    ..topics_state_counts(&log.states)
                };
                if count != s {
                    notes.push(format!("{POSE_TOPIC} has {count} messages for {s} states"));
                }
            } else {
                entry.count = count;
            }
        }

        // Plant timing, per restart segment.
        let mut period = NsHistogram::new();
        let mut wake = NsHistogram::new();
        let plant_runs = state_runs(&log.states);
        if plant_runs.len() > 1 {
            notes.push(format!(
                "the plant restarted {} times; tracking metrics cover its last run",
                plant_runs.len() - 1
            ));
        }
        let mut deadline_misses = 0u64;
        for run in &plant_runs {
            let states = &log.states[run.clone()];
            for w in states.windows(2) {
                if w[0].seq.checked_add(1) == Some(w[1].seq)
                    && w[1].tick_wake_ns >= w[0].tick_wake_ns
                {
                    period.record(w[1].tick_wake_ns - w[0].tick_wake_ns);
                }
            }
            let mut last_seq = None;
            for s in states {
                if last_seq != Some(s.seq) {
                    wake.record(s.tick_wake_ns.saturating_sub(s.tick_target_ns));
                }
                last_seq = Some(s.seq);
            }
            deadline_misses += states
                .iter()
                .map(|s| u64::from(s.deadline_misses))
                .max()
                .unwrap_or(0);
        }
        if log.states.is_empty() {
            deadline_misses = log
                .loop_stats
                .iter()
                .filter(|l| l.source == Source::Plant as u32)
                .map(|l| l.deadline_misses)
                .max()
                .unwrap_or(0);
        }

        // Controller timing; commands paired with the states of the same run (from the end).
        let mut latency = NsHistogram::new();
        let mut compute = NsHistogram::new();
        for c in &log.commands {
            compute.record(c.compute_ns);
        }
        let answered = answers(&log.states, &log.commands);
        let mut unmatched = answered.unmatched;
        for &(i, j) in &answered.pairs {
            let (s, c) = (&log.states[i], &log.commands[j]);
            match c.publish_ns.checked_sub(s.publish_ns) {
                Some(ns) => latency.record(ns),
                None => unmatched += 1,
            }
        }
        if unmatched > 0 {
            notes.push(format!(
                "{unmatched} commands answer a state that is not in the log"
            ));
        }

        // Tracking metrics over the last plant run.
        let ts_s = cfg
            .as_ref()
            .map(Config::control_period_s)
            .or_else(|| median_dt(&log.states));
        let run = last_run(log);
        let (samples, outcome) = tracking_samples(&run);
        let disturbance = match (&cfg, ts_s) {
            (Some(cfg), Some(ts)) => super::disturbance::of_run(&run, &cfg.nominal_model(), ts),
            _ => None,
        };
        let sensed = run.states.iter().any(|a| a.state.sensors_enabled != 0)
            || cfg.as_ref().is_some_and(|c| c.estimator.enabled);
        let estimator = sensed
            .then(|| {
                let mut tally = EstimationTally::default();
                for a in &run.states {
                    if let Some(c) = a.command {
                        tally.record(a.state, &c.eta_est, &c.nu_est);
                    }
                }
                tally.report()
            })
            .flatten();
        let (tracking, tracking_samples) = match ts_s {
            Some(ts) if !samples.is_empty() => (
                Some(Metrics::compute(&samples, ts, outcome)),
                samples.len() as u64,
            ),
            _ => (None, 0),
        };

        let duration_s = match (log.states.first(), log.states.last()) {
            (Some(a), Some(b)) => (b.t - a.t).max(0.0),
            _ => 0.0,
        };
        let controller = log
            .commands
            .last()
            .and_then(|c| asv_shared::config::LawKind::from_id(c.controller_id))
            .or(cfg.as_ref().map(|c| c.controller.law))
            .map(|l| l.name().to_owned());
        Self {
            topics,
            period_us: period.percentiles(),
            wake_jitter_us: wake.percentiles(),
            state_to_command_us: latency.percentiles(),
            compute_us: compute.percentiles(),
            qp: QpSolveStats::of(&log.commands),
            deadline_misses,
            tracking,
            tracking_samples,
            ts_s,
            duration_s,
            controller,
            disturbance,
            estimator,
            lockstep: cfg.as_ref().map(|c| c.runtime.lockstep),
            version: log.version.clone(),
            mode_changes: mode_changes(&log.states),
            settings_changes: settings_changes(&log.commands),
            requests: requests(&log.operator),
            notes,
        }
    }

    /// A human-readable report.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "topic                    messages   gaps  missing  duplicates  restarts"
        );
        for (topic, c) in &self.topics {
            let _ = writeln!(
                s,
                "{topic:<22} {:>10} {:>6} {:>8} {:>11} {:>9}",
                c.count, c.gaps, c.missing, c.duplicates, c.restarts
            );
        }
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "timing (µs)                 count       p50       p90       p99     p99.9       max      mean"
        );
        for (name, p) in [
            ("plant period", &self.period_us),
            ("wake jitter", &self.wake_jitter_us),
            ("state → command", &self.state_to_command_us),
            ("controller compute", &self.compute_us),
            ("QP solve", &self.qp.as_ref().and_then(|q| q.solve_us)),
        ] {
            match p {
                Some(p) => {
                    let _ = writeln!(
                        s,
                        "{name:<22} {:>10} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                        p.count, p.p50, p.p90, p.p99, p.p999, p.max, p.mean
                    );
                }
                None => {
                    let _ = writeln!(s, "{name:<22} {:>10}", "no data");
                }
            }
        }
        let _ = writeln!(s);
        let _ = writeln!(s, "deadline misses: {}", self.deadline_misses);
        if let Some(q) = &self.qp {
            let statuses: Vec<String> = q.status.iter().map(|(k, v)| format!("{k} {v}")).collect();
            let i = &q.iterations;
            let _ = writeln!(
                s,
                "QP solves: {}; iterations p50 {} p99 {} max {}; fallbacks to the clipped law: {}",
                statuses.join(", "),
                i.p50,
                i.p99,
                i.max,
                q.fallbacks
            );
        }
        let _ = writeln!(s, "plant time covered: {:.2} s", self.duration_s);
        if let Some(c) = &self.controller {
            let _ = writeln!(s, "controller: {c}");
        }
        for m in &self.mode_changes {
            let _ = writeln!(
                s,
                "mode change at t = {:.3} s (state {}): {} -> {}",
                m.t_s, m.seq, m.from, m.to
            );
        }
        for c in &self.settings_changes {
            let _ = writeln!(
                s,
                "operator settings {} in effect at t = {:.3} s (command {}), law {}",
                c.settings_seq, c.t_s, c.command_seq, c.law
            );
        }
        for r in &self.requests {
            let outcome = if r.accepted {
                "accepted".to_owned()
            } else {
                format!("refused: {}", r.reason)
            };
            let _ = writeln!(
                s,
                "operator request at t = {:.3} s ({}): {}: {outcome}",
                r.t_s, r.source, r.request
            );
        }
        if let Some(m) = &self.tracking {
            let ax = crate::report::axes;
            let _ = writeln!(
                s,
                "\ntracking (SPEC §5, {} samples, Ts = {} s)   x / surge   y / sway   psi / yaw",
                self.tracking_samples,
                self.ts_s.unwrap_or(0.0)
            );
            let _ = writeln!(s, "stable: {}", m.stable);
            let _ = writeln!(s, "rms_error              {}", ax(Some(m.rms_error)));
            let _ = writeln!(s, "rms_error_steady       {}", ax(m.rms_error_steady));
            let _ = writeln!(s, "max_error_steady       {}", ax(m.max_error_steady));
            let _ = writeln!(s, "settling_time (s)      {}", ax(m.settling_time));
            let _ = writeln!(s, "effort                 {}", ax(Some(m.effort)));
            let _ = writeln!(s, "peak_thrust            {}", ax(Some(m.peak_thrust)));
            let _ = writeln!(s, "tv_rate_steady         {}", ax(m.tv_rate_steady));
            let _ = writeln!(s, "chatter_rms_steady     {}", ax(m.chatter_rms_steady));
            let _ = writeln!(s, "overshoot_x (m)        {:>11.4e}", m.overshoot_x);
        } else {
            let _ = writeln!(s, "\ntracking: no matched state/reference/command samples");
        }
        if let Some(d) = &self.disturbance {
            let ax = crate::report::axes;
            let _ = writeln!(
                s,
                "\ndisturbance estimate −M̂Rᵀz vs truth (t ≥ 20 s, {} samples)   surge      sway       yaw",
                d.samples
            );
            let _ = writeln!(s, "rms truth              {}", ax(Some(d.rms_truth)));
            let _ = writeln!(s, "rms error              {}", ax(Some(d.rms_error)));
            let _ = writeln!(
                s,
                "rms error at lag {:.2} s {}",
                d.lag_s,
                ax(Some(d.rms_error_at_lag))
            );
        }
        if let Some(e) = &self.estimator {
            let row = |c: &asv_shared::estimation::Components| {
                c.to_array().map(|v| format!("{v:>11.4e}")).join(" ")
            };
            let _ = writeln!(
                s,
                "\nestimator vs truth ({} states)    x           y           psi         u           v           r",
                e.samples
            );
            let _ = writeln!(s, "estimate rms       {}", row(&e.estimate_rms));
            let _ = writeln!(s, "measurement rms    {}", row(&e.measurement_rms));
        }
        for n in &self.notes {
            let _ = writeln!(s, "note: {n}");
        }
        s
    }
}

/// References carry the seq of the state they were computed for, and one follows each
/// command: the ones missing are the commands' states without a reference (per plant run).
fn reference_counts(log: &Log) -> SeqCounts {
    let mut counts = SeqCounts {
        count: log.references.len() as u64,
        ..SeqCounts::default()
    };
    let refs = reference_runs(&log.references);
    let cmds = command_runs(&log.commands);
    counts.restarts = refs.len().saturating_sub(1) as u64;
    for (rs, cs) in refs.iter().rev().zip(cmds.iter().rev()) {
        let have: std::collections::HashSet<u64> =
            log.references[rs.clone()].iter().map(|r| r.seq).collect();
        let mut in_gap = false;
        let mut last = None;
        for c in &log.commands[cs.clone()] {
            if last == Some(c.state_seq) {
                continue;
            }
            last = Some(c.state_seq);
            let missing = !have.contains(&c.state_seq);
            counts.missing += u64::from(missing);
            counts.gaps += u64::from(missing && !in_gap);
            in_gap = missing;
        }
        let mut prev = None;
        for r in &log.references[rs.clone()] {
            counts.duplicates += u64::from(prev == Some(r.seq));
            prev = Some(r.seq);
        }
    }
    counts
}

fn topics_state_counts(states: &[VesselState]) -> SeqCounts {
    let mut t = TopicSeq::default();
    for s in states {
        t.observe(0, s.seq);
    }
    t.counts
}

/// The median time step of the states (s), if there are two distinct ones.
fn median_dt(states: &[VesselState]) -> Option<f64> {
    let mut dts: Vec<f64> = states
        .windows(2)
        .filter(|w| w[0].seq.checked_add(1) == Some(w[1].seq))
        .map(|w| w[1].t - w[0].t)
        .filter(|d| *d > 0.0)
        .collect();
    if dts.is_empty() {
        return None;
    }
    let mid = dts.len() / 2;
    let (_, m, _) = dts.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

/// The tracking samples of the last plant run: each state (once, in seq order, until
/// divergence) with the reference of the same seq and the command answering it; and how the
/// run ended.
fn tracking_samples(run: &LastRun<'_>) -> (Vec<TrackingSample>, RunOutcome) {
    let diverged_mode = PlantMode::Diverged as u32;
    let diverged = run.states.iter().any(|a| a.state.mode == diverged_mode);
    let samples = run
        .states
        .iter()
        .take_while(|a| a.state.mode != diverged_mode)
        .filter_map(|a| {
            let (s, r, c) = (a.state, a.reference?, a.command?);
            Some(TrackingSample {
                t_s: s.t,
                eta: s.eta,
                eta_d: r.eta_d,
                tau: c.tau,
            })
        })
        .collect();
    (samples, RunOutcome::from_diverged(diverged))
}
