//! `asv log stats`: message counts and loss, loop timing percentiles, latency, deadline misses
//! and the SPEC §5 tracking metrics, from a log alone.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

use asv_shared::config::Config;
use asv_shared::messages::{PlantMode, Source, ThrustCommand, VesselState};
use asv_shared::metrics::{Metrics, TrackingSample};
use hdrhistogram::Histogram;
use serde::Serialize;

use crate::format::{LogMessage, POSE_TOPIC};
use crate::reader::Log;
use crate::seq::{SeqCounts, TopicSeq};

/// Order statistics of one quantity (µs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
}

/// Collects nanosecond samples up to an hour (longer ones count as an hour); reports
/// microseconds with 3 significant digits.
struct NsHistogram {
    h: Option<Histogram<u64>>,
}

impl NsHistogram {
    fn new() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, 3_600_000_000_000, 3).ok(),
        }
    }

    fn record(&mut self, ns: u64) {
        if let Some(h) = &mut self.h {
            h.saturating_record(ns);
        }
    }

    fn percentiles(&self) -> Option<Percentiles> {
        let h = self.h.as_ref().filter(|h| !h.is_empty())?;
        let us = |ns: u64| ns as f64 / 1e3;
        Some(Percentiles {
            count: h.len(),
            p50: us(h.value_at_quantile(0.5)),
            p90: us(h.value_at_quantile(0.9)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
            mean: h.mean() / 1e3,
        })
    }
}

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
    /// Whether the run was in lockstep (from the stored config).
    pub lockstep: Option<bool>,
    /// The version of the software that wrote the log.
    pub version: Option<String>,
    /// Caveats (missing config, plant restarts, ...).
    pub notes: Vec<String>,
}

/// Splits `seqs` where the sequence goes back (a restarted sender); returns index ranges.
pub(crate) fn segments(len: usize, seq: impl Fn(usize) -> u64) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..len {
        if seq(i) < seq(i - 1) {
            out.push(start..i);
            start = i;
        }
    }
    if len > 0 {
        out.push(start..len);
    }
    out
}

/// Each command matched to the state it answers. Plant runs (states split where seq goes back)
/// are paired with the controller's runs (commands split where state_seq goes back) from the
/// end, so the latest runs always pair.
pub(crate) struct Answers {
    /// (state index, command index) into the log, in log order.
    pub pairs: Vec<(usize, usize)>,
    /// Commands of runs with no plant run to pair with.
    pub unpaired: u64,
    /// Commands of paired runs whose state is not in the log.
    pub unmatched: u64,
}

pub(crate) fn answers(log: &Log) -> Answers {
    let state_runs = segments(log.states.len(), |i| log.states[i].seq);
    let command_runs = segments(log.commands.len(), |i| log.commands[i].state_seq);
    let skip = command_runs.len().saturating_sub(state_runs.len());
    let mut a = Answers {
        pairs: Vec::new(),
        unpaired: command_runs.iter().take(skip).map(|r| r.len() as u64).sum(),
        unmatched: 0,
    };
    let runs = state_runs
        .iter()
        .skip(state_runs.len().saturating_sub(command_runs.len()))
        .zip(command_runs.iter().skip(skip));
    for (sr, cr) in runs {
        let mut by_seq: HashMap<u64, usize> = HashMap::with_capacity(sr.len());
        for i in sr.clone() {
            by_seq.entry(log.states[i].seq).or_insert(i);
        }
        for j in cr.clone() {
            match by_seq.get(&log.commands[j].state_seq) {
                Some(&i) => a.pairs.push((i, j)),
                None => a.unmatched += 1,
            }
        }
    }
    a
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
        let state_segments = segments(log.states.len(), |i| log.states[i].seq);
        if state_segments.len() > 1 {
            notes.push(format!(
                "the plant restarted {} times; tracking metrics cover its last run",
                state_segments.len() - 1
            ));
        }
        let mut deadline_misses = 0u64;
        for seg in &state_segments {
            let states = &log.states[seg.clone()];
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

        // Controller timing; commands paired with the states of the same segment (from the end).
        let mut latency = NsHistogram::new();
        let mut compute = NsHistogram::new();
        for c in &log.commands {
            compute.record(c.compute_ns);
        }
        let answered = answers(log);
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

        // Tracking metrics over the last segment.
        let ts_s = cfg
            .as_ref()
            .map(Config::control_period_s)
            .or_else(|| median_dt(&log.states));
        let command_segments = segments(log.commands.len(), |i| log.commands[i].state_seq);
        let last_runs = state_segments.last().zip(command_segments.last());
        let (tracking, tracking_samples) = match (last_runs, ts_s) {
            (Some((ss, cs)), Some(ts)) => {
                let (samples, diverged) = tracking_samples(log, ss, cs);
                if samples.is_empty() {
                    (None, 0)
                } else {
                    (
                        Some(Metrics::compute(&samples, ts, diverged)),
                        samples.len() as u64,
                    )
                }
            }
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
            deadline_misses,
            tracking,
            tracking_samples,
            ts_s,
            duration_s,
            controller,
            lockstep: cfg.as_ref().map(|c| c.runtime.lockstep),
            version: log.version.clone(),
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
        let _ = writeln!(s, "plant time covered: {:.2} s", self.duration_s);
        if let Some(c) = &self.controller {
            let _ = writeln!(s, "controller: {c}");
        }
        if let Some(m) = &self.tracking {
            let ax = |v: [f64; 3]| format!("{:>11.4e} {:>11.4e} {:>11.4e}", v[0], v[1], v[2]);
            let _ = writeln!(
                s,
                "\ntracking (SPEC §5, {} samples, Ts = {} s)   x / surge   y / sway   psi / yaw",
                self.tracking_samples,
                self.ts_s.unwrap_or(0.0)
            );
            let _ = writeln!(s, "stable: {}", m.stable);
            let _ = writeln!(s, "rms_error              {}", ax(m.rms_error));
            let _ = writeln!(s, "rms_error_steady       {}", ax(m.rms_error_steady));
            let _ = writeln!(s, "max_error_steady       {}", ax(m.max_error_steady));
            let _ = writeln!(s, "settling_time (s)      {}", ax(m.settling_time));
            let _ = writeln!(s, "effort                 {}", ax(m.effort));
            let _ = writeln!(s, "peak_thrust            {}", ax(m.peak_thrust));
            let _ = writeln!(s, "tv_rate_steady         {}", ax(m.tv_rate_steady));
            let _ = writeln!(s, "chatter_rms_steady     {}", ax(m.chatter_rms_steady));
            let _ = writeln!(s, "overshoot_x (m)        {:>11.4e}", m.overshoot_x);
        } else {
            let _ = writeln!(s, "\ntracking: no matched state/reference/command samples");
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
    let refs = segments(log.references.len(), |i| log.references[i].seq);
    let cmds = segments(log.commands.len(), |i| log.commands[i].state_seq);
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

/// The tracking samples of one plant run: each state (once, in seq order, until divergence)
/// with the reference of the same seq and the command answering it.
fn tracking_samples(
    log: &Log,
    states: &std::ops::Range<usize>,
    commands: &std::ops::Range<usize>,
) -> (Vec<TrackingSample>, bool) {
    let mut sts: Vec<&VesselState> = log.states[states.clone()].iter().collect();
    sts.sort_by_key(|s| s.seq);
    sts.dedup_by_key(|s| s.seq);
    let mut cmd_by_state: HashMap<u64, &ThrustCommand> = HashMap::with_capacity(commands.len());
    for c in &log.commands[commands.clone()] {
        cmd_by_state.entry(c.state_seq).or_insert(c);
    }
    // References restart with the plant too: the last run's are those after the last decrease.
    let ref_start = segments(log.references.len(), |i| log.references[i].seq)
        .last()
        .map_or(0, |r| r.start);
    let mut ref_by_seq = HashMap::with_capacity(log.references.len() - ref_start);
    for r in &log.references[ref_start..] {
        ref_by_seq.entry(r.seq).or_insert(r);
    }
    let diverged_mode = PlantMode::Diverged as u32;
    let diverged = sts.iter().any(|s| s.mode == diverged_mode);
    let samples = sts
        .iter()
        .take_while(|s| s.mode != diverged_mode)
        .filter_map(|s| {
            let r = ref_by_seq.get(&s.seq)?;
            let c = cmd_by_state.get(&s.seq)?;
            Some(TrackingSample {
                t_s: s.t,
                eta: s.eta,
                eta_d: r.eta_d,
                tau: c.tau,
            })
        })
        .collect();
    (samples, diverged)
}
