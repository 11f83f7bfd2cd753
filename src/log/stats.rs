//! `asv log stats`: message counts and loss, loop timing percentiles, latency, deadline misses
//! and the SPEC §5 tracking metrics, from a log alone.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use asv_recorder::format::{LogMessage, POSE_TOPIC};
use asv_recorder::reader::Payload;
use asv_recorder::seq::{SeqCounts, TopicSeq};
use asv_recorder::{Log, LogError};
use asv_shared::config::Config;
use asv_shared::estimation::{EstimationReport, EstimationTally};
use asv_shared::messages::{
    OperatorAuditMsg, PlantMode, ReferenceMsg, Source, ThrustCommand, VesselState, mode_name,
};
use asv_shared::metrics::{Metrics, MetricsAccumulator, RunOutcome, TrackingSample};
use asv_shared::operator::RequestSource;
use serde::Serialize;

use super::disturbance::DisturbanceTally;
pub use super::pairing::PAIRING_WINDOW;
use super::pairing::{
    AnswerJoin, PAIRING_RUNS, PairedJoins, RunCounter, Runs, TrackingJoin, Window,
};
use super::percentiles::{NsHistogram, Percentiles, ValueCounts};
use super::stream::{AlsoFirst, Files, InMemory, Messages};

/// Entries kept per list of the report (mode changes, settings changes, operator requests):
/// the rest are counted (`*_more` in JSON, "... N more" in text).
pub const LIST_MAX: usize = 1000;

/// Distinct QP statuses named; beyond, an unknown status counts as `unknown (other)`.
const QP_STATUS_MAX: usize = 64;

fn is_zero(n: &u64) -> bool {
    *n == 0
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
    /// Mode changes beyond the first [`LIST_MAX`] (omitted when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub mode_changes_more: u64,
    /// Every change of the controller's operator settings (`settings_seq` of the commands):
    /// where a law, gain or reference request took effect.
    pub settings_changes: Vec<SettingsChange>,
    /// Settings changes beyond the first [`LIST_MAX`] (omitted when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub settings_changes_more: u64,
    /// Every operator request of the audit trail (`/asv/operator`), in log order.
    pub requests: Vec<RequestRecord>,
    /// Requests beyond the first [`LIST_MAX`] (omitted when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub requests_more: u64,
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

/// The QP statistics tallied one command at a time.
#[derive(Default)]
struct QpTally {
    solves: u64,
    status: BTreeMap<String, u64>,
    solve: Option<NsHistogram>,
    iterations: ValueCounts,
    fallbacks: u64,
}

impl QpTally {
    fn record(&mut self, c: &ThrustCommand) {
        if c.qp_status == 0 {
            return;
        }
        self.solves += 1;
        let mut name = asv_controller::qp::QpStatus::from_u32(c.qp_status)
            .map_or_else(|| format!("unknown ({})", c.qp_status), |s| s.name().into());
        if self.status.len() >= QP_STATUS_MAX && !self.status.contains_key(&name) {
            name = "unknown (other)".into();
        }
        *self.status.entry(name).or_insert(0) += 1;
        if c.qp_iterations > 0 {
            self.solve
                .get_or_insert_with(NsHistogram::new)
                .record(c.qp_solve_ns);
            self.iterations.add(f64::from(c.qp_iterations));
        }
        self.fallbacks = c.qp_fallbacks;
    }

    fn finish(self) -> Option<QpSolveStats> {
        (self.solves > 0).then(|| QpSolveStats {
            iterations: self.iterations.percentiles(),
            solve_us: self.solve.and_then(|h| h.percentiles()),
            status: self.status,
            fallbacks: self.fallbacks,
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

/// The request of one audit record.
fn request(a: &OperatorAuditMsg) -> RequestRecord {
    RequestRecord {
        t_s: a.t,
        source: RequestSource::from_u32(a.source).map_or("unknown", RequestSource::name),
        request: a.request().to_owned(),
        accepted: a.accepted == 1,
        reason: a.reason().to_owned(),
        mode: mode_name(a.mode),
        settings_seq: a.settings_seq,
    }
}

/// The requests of an audit trail.
pub fn requests(audit: &[OperatorAuditMsg]) -> Vec<RequestRecord> {
    audit.iter().map(request).collect()
}

/// Follows the plant's mode along the states (the first state's mode is not a change, unless
/// it is not running).
pub(crate) struct ModeTracker(u32);

impl Default for ModeTracker {
    fn default() -> Self {
        Self(PlantMode::Auto as u32)
    }
}

impl ModeTracker {
    pub(crate) fn next(&mut self, s: &VesselState) -> Option<ModeChange> {
        if s.mode == self.0 {
            return None;
        }
        let change = ModeChange {
            t_s: s.t,
            seq: s.seq,
            from: mode_name(self.0),
            to: mode_name(s.mode),
        };
        self.0 = s.mode;
        Some(change)
    }
}

/// Follows the operator settings along the commands.
#[derive(Default)]
pub(crate) struct SettingsTracker(u64);

impl SettingsTracker {
    pub(crate) fn next(&mut self, c: &ThrustCommand) -> Option<SettingsChange> {
        if c.settings_seq == self.0 {
            return None;
        }
        self.0 = c.settings_seq;
        Some(SettingsChange {
            t_s: c.t,
            command_seq: c.seq,
            settings_seq: c.settings_seq,
            law: asv_shared::config::LawKind::from_id(c.controller_id).map_or_else(
                || format!("id {}", c.controller_id),
                |l| l.name().to_owned(),
            ),
        })
    }
}

/// The mode changes along `states` (the first state's mode is not a change, unless it is not
/// running).
pub fn mode_changes(states: &[VesselState]) -> Vec<ModeChange> {
    let mut t = ModeTracker::default();
    states.iter().filter_map(|s| t.next(s)).collect()
}

/// The settings changes along `commands`.
pub fn settings_changes(commands: &[ThrustCommand]) -> Vec<SettingsChange> {
    let mut t = SettingsTracker::default();
    commands.iter().filter_map(|c| t.next(c)).collect()
}

/// A list of the report: the first [`LIST_MAX`] entries and how many followed.
struct Capped<T> {
    items: Vec<T>,
    more: u64,
}

impl<T> Default for Capped<T> {
    fn default() -> Self {
        Self {
            items: Vec::new(),
            more: 0,
        }
    }
}

impl<T> Capped<T> {
    fn push(&mut self, item: Option<T>) {
        match item {
            Some(x) if self.items.len() < LIST_MAX => self.items.push(x),
            Some(_) => self.more += 1,
            None => {}
        }
    }
}

/// The first pass: everything that needs nothing from later in the log.
#[derive(Default)]
struct FirstPass {
    states: TopicSeq,
    commands: TopicSeq,
    events: TopicSeq,
    loop_stats: TopicSeq,
    operator: TopicSeq,
    references: u64,
    state_runs: RunCounter,
    command_runs: RunCounter,
    reference_runs: RunCounter,
    /// The previous state's seq, plant time and wake time.
    prev_state: Option<(u64, f64, u64)>,
    period: Option<NsHistogram>,
    wake: Option<NsHistogram>,
    compute: Option<NsHistogram>,
    /// Deadline misses: the most of the current plant run, and the sum over earlier runs.
    run_misses: u64,
    earlier_misses: u64,
    plant_loop_misses: u64,
    first_t: Option<f64>,
    last_t: f64,
    last_law: Option<u32>,
    dts: ValueCounts,
    qp: QpTally,
    mode: ModeTracker,
    settings: SettingsTracker,
    mode_changes: Capped<ModeChange>,
    settings_changes: Capped<SettingsChange>,
    requests: Capped<RequestRecord>,
}

impl FirstPass {
    fn add(&mut self, m: &Payload) {
        match m {
            Payload::State(s) => {
                self.states.observe(0, s.seq);
                if self.state_runs.next(s.seq).1 {
                    self.earlier_misses += std::mem::take(&mut self.run_misses);
                }
                self.run_misses = self.run_misses.max(u64::from(s.deadline_misses));
                let prev = self.prev_state.replace((s.seq, s.t, s.tick_wake_ns));
                if let Some((seq, t, wake)) = prev
                    && seq.checked_add(1) == Some(s.seq)
                {
                    if s.tick_wake_ns >= wake {
                        self.period
                            .get_or_insert_with(NsHistogram::new)
                            .record(s.tick_wake_ns - wake);
                    }
                    let dt = s.t - t;
                    if dt > 0.0 {
                        self.dts.add(dt);
                    }
                }
                if prev.is_none_or(|(seq, _, _)| seq != s.seq) {
                    self.wake
                        .get_or_insert_with(NsHistogram::new)
                        .record(s.tick_wake_ns.saturating_sub(s.tick_target_ns));
                }
                self.first_t.get_or_insert(s.t);
                self.last_t = s.t;
                let change = self.mode.next(s);
                self.mode_changes.push(change);
            }
            Payload::Command(c) => {
                self.commands.observe(0, c.seq);
                self.command_runs.next(c.state_seq);
                self.compute
                    .get_or_insert_with(NsHistogram::new)
                    .record(c.compute_ns);
                self.qp.record(c);
                self.last_law = Some(c.controller_id);
                let change = self.settings.next(c);
                self.settings_changes.push(change);
            }
            Payload::Reference(r) => {
                self.references += 1;
                self.reference_runs.next(r.seq);
            }
            Payload::Event(e) => {
                self.events.observe(e.source, e.seq);
            }
            Payload::LoopStats(l) => {
                self.loop_stats.observe(l.source, l.seq);
                if l.source == Source::Plant as u32 {
                    self.plant_loop_misses = self.plant_loop_misses.max(l.deadline_misses);
                }
            }
            Payload::Operator(a) => {
                self.operator.observe(0, a.seq);
                self.requests.push(Some(request(a)));
            }
            Payload::Pose(_) => {}
        }
    }
}

/// Where the last plant run's states meet their references and commands, and what is made of
/// them: the tracking metrics, the disturbance and the estimation figures.
struct LastRunTally {
    metrics: Option<MetricsAccumulator>,
    diverged: bool,
    disturbance: Option<DisturbanceTally>,
    sensed: bool,
    estimation: EstimationTally,
}

impl LastRunTally {
    fn add(&mut self, s: &VesselState, r: Option<&ReferenceMsg>, c: Option<&ThrustCommand>) {
        // Each state once, in seq order, until divergence, with the reference of the same seq
        // and the command answering it.
        self.diverged |= s.mode == PlantMode::Diverged as u32;
        if let (false, Some(m), Some(r), Some(c)) = (self.diverged, &mut self.metrics, r, c) {
            m.push(&TrackingSample {
                t_s: s.t,
                eta: s.eta,
                eta_d: r.eta_d,
                tau: c.tau,
            });
        }
        self.sensed |= s.sensors_enabled != 0;
        if let Some(c) = c {
            if let Some(d) = &mut self.disturbance {
                d.record(s, c);
            }
            self.estimation.record(s, &c.eta_est, &c.nu_est);
        }
    }
}

/// A latency result: the command's publication and that of the state it answers.
fn latency_result<'a>(
    hist: &'a mut Option<NsHistogram>,
    unmatched: &'a mut u64,
) -> impl FnMut(u64, Option<u64>) + 'a {
    move |command_ns, state_ns| match state_ns.and_then(|s| command_ns.checked_sub(s)) {
        Some(ns) => hist.get_or_insert_with(NsHistogram::new).record(ns),
        None => *unmatched += 1,
    }
}

/// A reference result: whether the reference of a command's state is in the log (the state
/// of the pair: whether the previous one was missing).
fn reference_result(counts: &mut SeqCounts) -> impl FnMut(&mut bool, (), Option<()>) + '_ {
    move |in_gap, (), found| {
        let missing = found.is_none();
        counts.missing += u64::from(missing);
        counts.gaps += u64::from(missing && !*in_gap);
        *in_gap = missing;
    }
}

/// The second pass: the pairings, which need the run structure and the control period.
struct SecondPass {
    runs: Runs,
    reference_runs: RunCounter,
    /// Per controller run: its commands with the states of the paired plant run (their
    /// publication stamps) ...
    latency: AnswerJoin<u64, u64>,
    latency_ns: Option<NsHistogram>,
    unmatched: u64,
    /// ... and with the references of the paired reference run (once per state answered).
    references: PairedJoins<(), (), bool>,
    reference_counts: SeqCounts,
    last_reference: Option<u64>,
    last_command: Option<u64>,
    /// The last plant run: its states (once per seq) with the last runs' references, then
    /// with their commands.
    last_state: Option<u64>,
    tracking: TrackingJoin,
    tally: LastRunTally,
}

impl SecondPass {
    fn new(runs: Runs, window: Window, tally: LastRunTally) -> Self {
        Self {
            runs,
            reference_runs: RunCounter::default(),
            latency: AnswerJoin::new(runs, window),
            latency_ns: None,
            unmatched: 0,
            references: PairedJoins::new(window.messages, window.runs),
            reference_counts: SeqCounts::default(),
            last_reference: None,
            last_command: None,
            last_state: None,
            tracking: TrackingJoin::new(window.messages, &runs),
            tally,
        }
    }

    fn add(&mut self, m: &Payload) {
        match m {
            Payload::State(s) => {
                let mut latency = latency_result(&mut self.latency_ns, &mut self.unmatched);
                let (i, _) = self.latency.state(s.seq, s.publish_ns, &mut latency);
                if i + 1 == self.runs.states && self.last_state != Some(s.seq) {
                    self.last_state = Some(s.seq);
                    let tally = &mut self.tally;
                    self.tracking.state(s, &mut |(s, r, c)| tally.add(s, r, c));
                }
            }
            Payload::Command(c) => {
                let mut latency = latency_result(&mut self.latency_ns, &mut self.unmatched);
                let (j, new_run) = self
                    .latency
                    .command(c.state_seq, c.publish_ns, &mut latency);
                if new_run {
                    self.references.left_ended(j - 1);
                }
                let to_references = self.runs.commands_paired(j).1;
                let first_of_state = self.last_command != Some(c.state_seq);
                self.last_command = Some(c.state_seq);
                if to_references && first_of_state {
                    let mut result = reference_result(&mut self.reference_counts);
                    self.references.left(j, c.state_seq, (), &mut result);
                }
                if j + 1 == self.runs.commands {
                    let tally = &mut self.tally;
                    self.tracking
                        .command(c, &mut |(s, r, c)| tally.add(s, r, c));
                }
            }
            Payload::Reference(r) => {
                let (i, new_run) = self.reference_runs.next(r.seq);
                if new_run && let Some(j) = self.runs.commands_of_references(i - 1) {
                    let mut result = reference_result(&mut self.reference_counts);
                    self.references.right_ended(j, &mut result);
                }
                if let Some(j) = self.runs.commands_of_references(i) {
                    self.reference_counts.duplicates +=
                        u64::from(self.last_reference == Some(r.seq));
                    let mut result = reference_result(&mut self.reference_counts);
                    self.references.right(j, r.seq, (), &mut result);
                }
                self.last_reference = Some(r.seq);
                if i + 1 == self.runs.references {
                    let tally = &mut self.tally;
                    self.tracking
                        .reference(r, &mut |(s, r, c)| tally.add(s, r, c));
                }
            }
            _ => {}
        }
    }

    /// The end of the log: every pairing finished. Returns the items let go.
    fn finish(&mut self) -> u64 {
        let mut latency = latency_result(&mut self.latency_ns, &mut self.unmatched);
        self.latency.finish(&mut latency);
        let mut result = reference_result(&mut self.reference_counts);
        self.references.finish(&mut result);
        let tally = &mut self.tally;
        let tracking = self.tracking.finish(&mut |(s, r, c)| tally.add(s, r, c));
        self.latency.overflow() + self.references.overflow + tracking
    }
}

impl LogStats {
    /// Computes the statistics of `log`.
    pub fn compute(log: &Log) -> Self {
        let Ok(stats) = Self::analyse(&mut InMemory(log), Window::UNBOUNDED);
        stats
    }

    /// The statistics of the files of one run, `files` in order (as [`super::inputs`] puts
    /// them), read message by message: memory does not grow with the log (the pairings'
    /// windows, [`PAIRING_WINDOW`], bound it).
    pub fn of_files(files: &[PathBuf]) -> Result<Self, LogError> {
        Self::analyse(&mut Files(files), Window::FILES)
    }

    /// [`Self::of_files`], with every message also shown once to `also`, in order (the first
    /// pass's): the `asv run` summary folds its own figures without another read.
    pub fn of_files_also(
        files: &[PathBuf],
        also: &mut dyn FnMut(&Payload),
    ) -> Result<Self, LogError> {
        let mut source = AlsoFirst {
            source: Files(files),
            also: Some(also),
        };
        Self::analyse(&mut source, Window::FILES)
    }

    fn analyse<M: Messages>(source: &mut M, window: Window) -> Result<Self, M::Error> {
        let mut first = FirstPass::default();
        let meta = source.each(&mut |m| first.add(m))?;
        let mut notes = Vec::new();
        let cfg = match meta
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
        let state_counts = first.states.counts;
        let mut topics: BTreeMap<String, SeqCounts> = BTreeMap::new();
        for (topic, t) in [
            (VesselState::TOPIC, &first.states),
            (ThrustCommand::TOPIC, &first.commands),
            (asv_shared::messages::topic::EVENTS, &first.events),
            (asv_shared::messages::topic::LOOP_STATS, &first.loop_stats),
            (OperatorAuditMsg::TOPIC, &first.operator),
        ] {
            topics.insert(topic.to_owned(), t.counts);
        }

        let runs = Runs {
            states: first.state_runs.runs,
            commands: first.command_runs.runs,
            references: first.reference_runs.runs,
        };
        let ts_s = cfg
            .as_ref()
            .map(Config::control_period_s)
            .or_else(|| first.dts.median());
        let nominal = cfg.as_ref().map(Config::nominal_model);
        let second = |lags: &[usize], source: &mut M| -> Result<SecondPass, M::Error> {
            let tally = LastRunTally {
                metrics: ts_s.map(MetricsAccumulator::new),
                diverged: false,
                disturbance: match (&nominal, ts_s) {
                    (Some(n), Some(ts)) => Some(DisturbanceTally::new(n, ts, lags)),
                    _ => None,
                },
                sensed: false,
                estimation: EstimationTally::default(),
            };
            let mut pass = SecondPass::new(runs, window, tally);
            source.each(&mut |m| pass.add(m))?;
            Ok(pass)
        };
        let mut pass = second(
            &ts_s.map(DisturbanceTally::lags_for).unwrap_or_default(),
            source,
        )?;
        let overflow = pass.finish();
        let disturbance = match pass
            .tally
            .disturbance
            .as_ref()
            .map(DisturbanceTally::finish)
        {
            None => None,
            Some(Ok(found)) => found,
            // The lag search wandered off the lags tallied: once more over the log for them.
            Some(Err(lags)) => {
                let mut again = second(&lags, source)?;
                again.finish();
                again
                    .tally
                    .disturbance
                    .as_ref()
                    .and_then(|d| d.finish().ok().flatten())
            }
        };

        let mut references = pass.reference_counts;
        references.count = first.references;
        references.restarts = runs.references.saturating_sub(1) as u64;
        topics.insert(
            asv_shared::messages::topic::REFERENCE.to_owned(),
            references,
        );
        for (topic, &count) in &meta.topic_counts {
            let entry = topics.entry(topic.clone()).or_default();
            if topic == POSE_TOPIC {
                // A pose per state: its loss is the state's.
                let s = state_counts.count;
                *entry = SeqCounts {
                    count,
                    ..state_counts
                };
                if count != s {
                    notes.push(format!("{POSE_TOPIC} has {count} messages for {s} states"));
                }
            } else {
                entry.count = count;
            }
        }

        if runs.states > 1 {
            notes.push(format!(
                "the plant restarted {} times; tracking metrics cover its last run",
                runs.states - 1
            ));
        }
        let deadline_misses = if runs.states == 0 {
            first.plant_loop_misses
        } else {
            first.earlier_misses + first.run_misses
        };
        if pass.unmatched > 0 {
            notes.push(format!(
                "{} commands answer a state that is not in the log",
                pass.unmatched
            ));
        }
        if overflow > 0 {
            notes.push(format!(
                "{overflow} messages were too far from their partners in the log to be paired (more than {PAIRING_WINDOW} messages or {PAIRING_RUNS} plant or controller restarts apart); the pairings, tracking metrics and latency leave them out"
            ));
        }

        let tally = &pass.tally;
        let outcome = RunOutcome::from_diverged(tally.diverged);
        let (tracking, tracking_samples) = match &tally.metrics {
            Some(m) if !m.is_empty() => (Some(m.finish(outcome)), m.len() as u64),
            _ => (None, 0),
        };
        let sensed = tally.sensed || cfg.as_ref().is_some_and(|c| c.estimator.enabled);
        let estimator = sensed.then(|| tally.estimation.report()).flatten();
        let duration_s = first.first_t.map_or(0.0, |a| (first.last_t - a).max(0.0));
        let controller = first
            .last_law
            .and_then(asv_shared::config::LawKind::from_id)
            .or(cfg.as_ref().map(|c| c.controller.law))
            .map(|l| l.name().to_owned());
        Ok(Self {
            topics,
            period_us: first.period.and_then(|h| h.percentiles()),
            wake_jitter_us: first.wake.and_then(|h| h.percentiles()),
            state_to_command_us: pass.latency_ns.as_ref().and_then(NsHistogram::percentiles),
            compute_us: first.compute.and_then(|h| h.percentiles()),
            qp: first.qp.finish(),
            deadline_misses,
            tracking,
            tracking_samples,
            ts_s,
            duration_s,
            controller,
            disturbance,
            estimator,
            lockstep: cfg.as_ref().map(|c| c.runtime.lockstep),
            version: meta.version,
            mode_changes: first.mode_changes.items,
            mode_changes_more: first.mode_changes.more,
            settings_changes: first.settings_changes.items,
            settings_changes_more: first.settings_changes.more,
            requests: first.requests.items,
            requests_more: first.requests.more,
            notes,
        })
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
        if self.mode_changes_more > 0 {
            let _ = writeln!(s, "... {} more mode changes", self.mode_changes_more);
        }
        for c in &self.settings_changes {
            let _ = writeln!(
                s,
                "operator settings {} in effect at t = {:.3} s (command {}), law {}",
                c.settings_seq, c.t_s, c.command_seq, c.law
            );
        }
        if self.settings_changes_more > 0 {
            let _ = writeln!(
                s,
                "... {} more operator settings changes",
                self.settings_changes_more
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
        if self.requests_more > 0 {
            let _ = writeln!(s, "... {} more operator requests", self.requests_more);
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
