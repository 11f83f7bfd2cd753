//! What the figures show: one series of curves per law, from a log or from `asv sim` runs.
//!
//! A log is read from its files message by message, twice (the first pass finds the last
//! plant run, its length and time span; the second pairs its states with their references and
//! commands and reduces each curve as it comes, see [`super::reduce`]), so that memory does not
//! grow with the log.

use std::collections::HashMap;
use std::path::PathBuf;

use asv_recorder::Log;
use asv_recorder::reader::Payload;
use asv_shared::DaemonError;
use asv_shared::config::LawKind;
use asv_shared::messages::{ReferenceMsg, ThrustCommand, VesselState};
use plotters::style::RGBColor;

use super::reduce::{Keep, PathReducer, Polylines, Reducer, plottable};
use crate::log::pairing::{PAIRING_WINDOW, RunCounter, Runs, TrackingJoin};
use crate::log::stats::{ModeTracker, SettingsTracker};
use crate::log::stream::{Files, InMemory, Messages};
use crate::sim::SimRun;

/// The time buckets a series longer than this is reduced to (a shorter one keeps every
/// sample): 4 × 1200 px, the width of the widest figure, so at least 4 buckets per pixel of
/// every plot area (the widest, the time-series panels', is about 1070 px wide).
pub const BUCKETS: usize = 4800;

/// Marks of each kind (mode changes, law changes) drawn: a run with more has them thinned to
/// the first of each of this many time buckets (one per 4 px or so; each is a labelled line
/// across every time panel).
pub const MARKS_MAX: usize = 256;

/// Distinct controller ids counted to name the law of a log.
const LAW_IDS_MAX: usize = 64;

/// One time step of a series: the pose, and the reference and thrust where known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub eta: [f64; 3],
    pub eta_d: Option<[f64; 3]>,
    pub tau: Option<[f64; 3]>,
}

/// The curves of one series, each as continuous pieces (a missing or unplottable value breaks
/// a line), every sample kept or reduced by time bucket.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Curves {
    /// The x–y path, and the reference's.
    pub path: Polylines,
    pub ref_path: Polylines,
    /// x, y, ψ against time, and the reference's.
    pub pose: [Polylines; 3],
    pub ref_pose: [Polylines; 3],
    /// The tracking errors η − η_d against time.
    pub error: [Polylines; 3],
    /// The thrust τ against time, and over the zoom window (from `zoom_from_s`).
    pub thrust: [Polylines; 3],
    pub zoom: [Polylines; 3],
}

/// The curves of a series made as its samples come, in time order.
pub struct CurveBuilder {
    path: PathReducer,
    ref_path: PathReducer,
    pose: [Reducer; 3],
    ref_pose: [Reducer; 3],
    error: [Reducer; 3],
    thrust: [Reducer; 3],
    zoom: [Reducer; 3],
    zoom_from_s: f64,
    has_reference: bool,
}

impl CurveBuilder {
    /// A builder for a series of `samples` samples spanning `span` (the least and greatest
    /// plottable time), its zoom window `zoom` (`from..=to`, s): every sample kept if there
    /// are at most [`BUCKETS`], else each curve reduced to that many time buckets.
    pub fn new(samples: usize, span: (f64, f64), zoom: (f64, f64)) -> Self {
        Self::keeping(samples <= BUCKETS, span, zoom)
    }

    /// A builder that keeps every sample (the series is in memory already).
    pub fn every(zoom: (f64, f64)) -> Self {
        Self::keeping(true, (0.0, 0.0), zoom)
    }

    fn keeping(every: bool, span: (f64, f64), zoom: (f64, f64)) -> Self {
        let keep = |(t0, t1): (f64, f64)| {
            if every {
                Keep::Every
            } else {
                Keep::Buckets { t0, t1, n: BUCKETS }
            }
        };
        let r = || Reducer::new(keep(span));
        Self {
            path: PathReducer::new(),
            ref_path: PathReducer::new(),
            pose: [r(), r(), r()],
            ref_pose: [r(), r(), r()],
            error: [r(), r(), r()],
            thrust: [r(), r(), r()],
            zoom: std::array::from_fn(|_| Reducer::new(keep(zoom))),
            zoom_from_s: zoom.0,
            has_reference: false,
        }
    }

    /// The next sample.
    pub fn push(&mut self, s: &Sample) {
        let t = s.t;
        self.path.push(Some((s.eta[0], s.eta[1])));
        self.ref_path.push(s.eta_d.map(|d| (d[0], d[1])));
        self.has_reference |= s.eta_d.is_some();
        for i in 0..3 {
            self.pose[i].push(t, Some((t, s.eta[i])));
            self.ref_pose[i].push(t, s.eta_d.map(|d| (t, d[i])));
            self.error[i].push(t, s.eta_d.map(|d| (t, s.eta[i] - d[i])));
            self.thrust[i].push(t, s.tau.map(|u| (t, u[i])));
            if t >= self.zoom_from_s - 1e-9 {
                self.zoom[i].push(t, s.tau.map(|u| (t, u[i])));
            }
        }
    }

    /// The curves, and whether any sample had a reference.
    pub fn finish(self) -> (Curves, bool) {
        let all = |r: [Reducer; 3]| r.map(Reducer::finish);
        let curves = Curves {
            path: self.path.finish(),
            ref_path: self.ref_path.finish(),
            pose: all(self.pose),
            ref_pose: all(self.ref_pose),
            error: all(self.error),
            thrust: all(self.thrust),
            zoom: all(self.zoom),
        };
        (curves, self.has_reference)
    }
}

/// One vessel trajectory to draw (one law), with its legend name and colour.
#[derive(Debug, Clone)]
pub struct LawSeries {
    pub label: String,
    pub color: RGBColor,
    pub curves: Curves,
    /// Whether it has a reference (drawn with the first series that has one).
    pub has_reference: bool,
}

/// What the figures show: one series per law, and what they are of (for the titles).
#[derive(Debug, Clone)]
pub struct PlotData {
    pub subject: String,
    pub series: Vec<LawSeries>,
    /// The time axis of every time panel (s), and where the zoom window starts.
    pub time_range: (f64, f64),
    /// Instants marked on every time axis, in time order: the plant's mode changes
    /// (`(t, new mode)`) and the controller's operator settings changes (`(t, "law NAME")`).
    pub marks: Vec<(f64, String)>,
}

/// The legend name of a law, as the paper calls them.
pub fn law_label(law: LawKind) -> &'static str {
    match law {
        LawKind::MpStsmc => "MP-STSMC",
        LawKind::SmMpc => "SM-MPC",
        LawKind::Stsmc => "STSMC",
        LawKind::Lmpc => "MPC (lmpc)",
        LawKind::Cmpc => "constrained MPC (cmpc)",
        LawKind::MpStsmcQp => "MP-STSMC-QP",
    }
}

/// The colour of a law, the same in every figure.
pub fn law_color(law: LawKind) -> RGBColor {
    match law {
        LawKind::MpStsmc => RGBColor(214, 39, 40),
        LawKind::SmMpc => RGBColor(255, 127, 14),
        LawKind::Stsmc => RGBColor(31, 119, 180),
        LawKind::Lmpc => RGBColor(44, 160, 44),
        LawKind::Cmpc => RGBColor(148, 103, 189),
        LawKind::MpStsmcQp => RGBColor(140, 86, 75),
    }
}

const UNKNOWN_LAW_COLOR: RGBColor = RGBColor(148, 103, 189);

/// The least and greatest plottable times (`None`: none).
#[derive(Debug, Clone, Copy, Default)]
struct Span(Option<(f64, f64)>);

impl Span {
    fn add(&mut self, t: f64) {
        if plottable(t) {
            let (lo, hi) = self.0.get_or_insert((t, t));
            *lo = lo.min(t);
            *hi = hi.max(t);
        }
    }
    fn of(self) -> (f64, f64) {
        self.0.unwrap_or((0.0, 0.0))
    }
}

/// The time axis of the series spanning `spans` and its zoom window (`from..=to`, s).
fn time_axes(spans: impl Iterator<Item = Span>) -> ((f64, f64), (f64, f64)) {
    let time_range = super::figure::data_range(
        spans.flat_map(|s| s.0.into_iter().flat_map(|(lo, hi)| [lo, hi])),
        0.0,
    );
    let (from, _) = super::figure::zoom_window(time_range);
    (time_range, (from, time_range.1.max(from + 1e-3)))
}

impl PlotData {
    /// The series of simulated runs (one per law, as `asv sim` made them), every sample kept
    /// (the runs are in memory already).
    pub fn from_runs(subject: &str, runs: &[SimRun]) -> Self {
        let spans: Vec<Span> = runs
            .iter()
            .map(|r| {
                let mut span = Span::default();
                r.samples.iter().for_each(|s| span.add(s.t_s));
                span
            })
            .collect();
        let (time_range, zoom) = time_axes(spans.iter().copied());
        let series = runs
            .iter()
            .map(|r| {
                let mut b = CurveBuilder::every(zoom);
                for s in &r.samples {
                    b.push(&Sample {
                        t: s.t_s,
                        eta: s.eta,
                        eta_d: Some(s.eta_d),
                        tau: Some(s.tau),
                    });
                }
                let (curves, has_reference) = b.finish();
                LawSeries {
                    label: law_label(r.law).to_owned(),
                    color: law_color(r.law),
                    curves,
                    has_reference,
                }
            })
            .collect();
        Self {
            subject: subject.to_owned(),
            series,
            time_range,
            marks: Vec::new(),
        }
    }

    /// The series of a log in memory (as [`PlotData::of_files`] reads files).
    pub fn from_log(subject: &str, log: &Log) -> Result<Self, DaemonError> {
        let Ok(data) = Self::read(subject, &mut InMemory(log), usize::MAX);
        data
    }

    /// The series of the files of one run, `files` in order (as [`crate::log::inputs`] puts
    /// them): each state of the last plant run (the plant's sequence restarts with the plant)
    /// with the reference of the same sequence number and the command answering it, read
    /// message by message in two passes; memory does not grow with the log. Fails if the log
    /// has no state.
    pub fn of_files(subject: &str, files: &[PathBuf]) -> Result<Self, DaemonError> {
        Self::read(subject, &mut Files(files), PAIRING_WINDOW).map_err(DaemonError::from)?
    }

    fn read<M: Messages>(
        subject: &str,
        source: &mut M,
        window: usize,
    ) -> Result<Result<Self, DaemonError>, M::Error> {
        let mut first = FirstPass::default();
        source.each(&mut |m| first.add(m))?;
        if first.state_runs.runs == 0 {
            return Ok(Err(DaemonError::NoData {
                subject: subject.to_owned(),
                topic: asv_shared::messages::topic::STATE,
                action: "plot",
            }));
        }
        if first.state_runs.runs > 1 {
            tracing::warn!("{subject}: the plant restarted during the log; plotting its last run");
        }
        let (time_range, zoom) = time_axes(std::iter::once(first.span));
        let builder = CurveBuilder::new(first.states, first.span.of(), zoom);
        let runs = Runs {
            states: first.state_runs.runs,
            commands: first.command_runs.runs,
            references: first.reference_runs.runs,
        };
        let span = first.span.of();
        let marks = (
            Marks::new(first.mode_changes, span),
            Marks::new(first.law_changes, span),
        );
        let mut second = SecondPass::new(runs, window, builder, marks);
        source.each(&mut |m| second.add(m))?;
        let overflow = second.finish();
        if overflow > 0 {
            tracing::warn!(
                "{subject}: {overflow} messages were too far from their partners in the log to be paired (more than {PAIRING_WINDOW} messages apart); they are plotted without them"
            );
        }
        let law = first
            .law_counts
            .into_iter()
            .max_by_key(|&(id, n)| (n, std::cmp::Reverse(id)))
            .and_then(|(id, _)| LawKind::from_id(id));
        let (label, color) = match law {
            Some(l) => (law_label(l).to_owned(), law_color(l)),
            None if first.commands == 0 => (
                "vessel (no commands in the log)".to_owned(),
                UNKNOWN_LAW_COLOR,
            ),
            None => ("unknown controller".to_owned(), UNKNOWN_LAW_COLOR),
        };
        if first.mode_changes.max(first.law_changes) > MARKS_MAX {
            tracing::warn!(
                "{subject}: {} mode changes and {} law changes; marked: the first of each of {MARKS_MAX} time buckets",
                first.mode_changes,
                first.law_changes
            );
        }
        let mut marks = second.mode_marks.marks;
        marks.extend(second.law_marks.marks);
        marks.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (curves, has_reference) = second.builder.finish();
        Ok(Ok(Self {
            subject: subject.to_owned(),
            series: vec![LawSeries {
                label,
                color,
                curves,
                has_reference,
            }],
            time_range,
            marks,
        }))
    }
}

/// The first pass: the runs, and what is needed of the last plant and controller runs
/// before their samples are paired (every tally restarts with its run).
#[derive(Default)]
struct FirstPass {
    state_runs: RunCounter,
    command_runs: RunCounter,
    reference_runs: RunCounter,
    /// Of the last plant run: its states (once per seq), their time span, the mode changes.
    states: usize,
    last_seq: Option<u64>,
    span: Span,
    mode: ModeTracker,
    mode_changes: usize,
    /// Of the last controller run: its commands, by law, and the law changes.
    commands: usize,
    law_counts: HashMap<u32, usize>,
    settings: SettingsTracker,
    law_changes: usize,
}

/// The marks of one kind, all of them or the first of each time bucket.
struct Marks {
    keep: Keep,
    marks: Vec<(f64, String)>,
    last_bucket: Option<usize>,
}

impl Marks {
    /// For `count` marks over the time span `(t0, t1)`.
    fn new(count: usize, (t0, t1): (f64, f64)) -> Self {
        let keep = if count <= MARKS_MAX {
            Keep::Every
        } else {
            Keep::Buckets {
                t0,
                t1,
                n: MARKS_MAX,
            }
        };
        Self {
            keep,
            marks: Vec::new(),
            last_bucket: None,
        }
    }

    fn push(&mut self, t: f64, label: impl FnOnce() -> String) {
        let bucket = match self.keep {
            Keep::Every => None,
            Keep::Buckets { .. } => {
                let k = super::reduce::bucket_index(self.keep, t);
                if self.last_bucket.is_some_and(|last| k <= last) {
                    return;
                }
                Some(k)
            }
        };
        if self.marks.len() < MARKS_MAX {
            self.last_bucket = bucket;
            self.marks.push((t, label()));
        }
    }
}

impl FirstPass {
    fn add(&mut self, m: &Payload) {
        match m {
            Payload::State(s) => {
                if self.state_runs.next(s.seq).1 {
                    self.states = 0;
                    self.last_seq = None;
                    self.span = Span::default();
                    self.mode = ModeTracker::default();
                    self.mode_changes = 0;
                }
                if self.last_seq == Some(s.seq) {
                    return;
                }
                self.last_seq = Some(s.seq);
                self.states += 1;
                self.span.add(s.t);
                self.mode_changes += usize::from(self.mode.next(s).is_some());
            }
            Payload::Command(c) => {
                if self.command_runs.next(c.state_seq).1 {
                    self.commands = 0;
                    self.law_counts.clear();
                    self.settings = SettingsTracker::default();
                    self.law_changes = 0;
                }
                self.commands += 1;
                let known = self.law_counts.len() < LAW_IDS_MAX;
                if let Some(n) = self.law_counts.get_mut(&c.controller_id) {
                    *n += 1;
                } else if known {
                    self.law_counts.insert(c.controller_id, 1);
                }
                self.law_changes += usize::from(self.settings.next(c).is_some());
            }
            Payload::Reference(r) => {
                self.reference_runs.next(r.seq);
            }
            _ => {}
        }
    }
}

/// The second pass: the last plant run's states (once per seq) with the last runs'
/// references, then with their commands, into the curves.
struct SecondPass {
    runs: Runs,
    state_runs: RunCounter,
    command_runs: RunCounter,
    reference_runs: RunCounter,
    last_state: Option<u64>,
    tracking: TrackingJoin,
    builder: CurveBuilder,
    mode: ModeTracker,
    mode_marks: Marks,
    settings: SettingsTracker,
    law_marks: Marks,
}

fn sample(s: &VesselState, r: Option<&ReferenceMsg>, c: Option<&ThrustCommand>) -> Sample {
    Sample {
        t: s.t,
        eta: s.eta,
        eta_d: r.map(|r| r.eta_d),
        tau: c.map(|c| c.tau),
    }
}

impl SecondPass {
    fn new(
        runs: Runs,
        window: usize,
        builder: CurveBuilder,
        (mode_marks, law_marks): (Marks, Marks),
    ) -> Self {
        Self {
            runs,
            state_runs: RunCounter::default(),
            command_runs: RunCounter::default(),
            reference_runs: RunCounter::default(),
            last_state: None,
            tracking: TrackingJoin::new(window, &runs),
            builder,
            mode: ModeTracker::default(),
            mode_marks,
            settings: SettingsTracker::default(),
            law_marks,
        }
    }

    fn add(&mut self, m: &Payload) {
        match m {
            Payload::State(s) => {
                let (i, _) = self.state_runs.next(s.seq);
                if i + 1 == self.runs.states && self.last_state != Some(s.seq) {
                    self.last_state = Some(s.seq);
                    if let Some(c) = self.mode.next(s) {
                        self.mode_marks.push(c.t_s, || c.to.to_owned());
                    }
                    let builder = &mut self.builder;
                    self.tracking
                        .state(s, &mut |(s, r, c)| builder.push(&sample(s, r, c)));
                }
            }
            Payload::Command(c) => {
                let (j, _) = self.command_runs.next(c.state_seq);
                if j + 1 == self.runs.commands {
                    if let Some(change) = self.settings.next(c) {
                        let law = change.law;
                        self.law_marks.push(change.t_s, || format!("law {law}"));
                    }
                    let builder = &mut self.builder;
                    self.tracking
                        .command(c, &mut |(s, r, c)| builder.push(&sample(s, r, c)));
                }
            }
            Payload::Reference(r) => {
                let (i, _) = self.reference_runs.next(r.seq);
                if i + 1 == self.runs.references {
                    let builder = &mut self.builder;
                    self.tracking
                        .reference(r, &mut |(s, r, c)| builder.push(&sample(s, r, c)));
                }
            }
            _ => {}
        }
    }

    /// The end of the log: both pairings finished. Returns the messages let go.
    fn finish(&mut self) -> u64 {
        let builder = &mut self.builder;
        self.tracking
            .finish(&mut |(s, r, c)| builder.push(&sample(s, r, c)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_and_law_changes_are_marked_in_time_order() {
        let mut log = Log::default();
        for k in 0..100u64 {
            let t = k as f64 / 100.0;
            log.states.push(VesselState {
                seq: k,
                t,
                mode: if (40..60).contains(&k) { 3 } else { 0 },
                ..VesselState::default()
            });
            log.commands.push(ThrustCommand {
                seq: k,
                state_seq: k,
                t,
                controller_id: if k < 70 {
                    LawKind::MpStsmc
                } else {
                    LawKind::Stsmc
                }
                .id(),
                settings_seq: u64::from(k >= 70),
                ..ThrustCommand::default()
            });
        }
        let data = PlotData::from_log("test", &log).expect("plot data");
        let marks: Vec<(f64, &str)> = data.marks.iter().map(|(t, l)| (*t, l.as_str())).collect();
        assert_eq!(
            marks,
            [(0.4, "estop"), (0.6, "auto"), (0.7, "law stsmc")]
        );
    }

    /// A log of `n` states with references and commands; `tau_u` of state `spike` is 50.
    fn log_of(n: u64, spike: u64) -> Log {
        let mut log = Log::default();
        for k in 0..n {
            let t = k as f64 / 100.0;
            log.states.push(VesselState {
                seq: k,
                t,
                eta: [t.sin(), t.cos(), 0.1 * t],
                ..VesselState::default()
            });
            if k % 7 != 3 {
                log.references.push(ReferenceMsg {
                    seq: k,
                    eta_d: [0.0, 1.0, 0.0],
                    ..ReferenceMsg::default()
                });
            }
            log.commands.push(ThrustCommand {
                seq: k,
                state_seq: k,
                t,
                tau: [if k == spike { 50.0 } else { (3.0 * t).cos() }, 0.0, 0.0],
                ..ThrustCommand::default()
            });
        }
        log
    }

    #[test]
    fn a_log_no_longer_than_the_bucket_count_plots_every_sample() {
        let log = log_of(BUCKETS as u64, 10);
        let data = PlotData::from_log("test", &log).expect("plot data");
        let c = &data.series[0].curves;
        // Every state with a reference (6 in 7) in the error curve, broken where one is missing.
        assert_eq!(c.error[0].concat().len(), BUCKETS - BUCKETS.div_ceil(7));
        assert!(c.error[0].len() > BUCKETS / 8);
        assert_eq!(c.thrust[0].concat().len(), BUCKETS);
        assert_eq!(c.path.concat().len(), BUCKETS);
        assert!(c.thrust[0][0].contains(&(0.1, 50.0)));
    }

    #[test]
    fn a_long_log_is_reduced_and_keeps_a_one_sample_spike() {
        let n = 20 * BUCKETS as u64;
        let spike = 12_345;
        let data = PlotData::from_log("test", &log_of(n, spike)).expect("plot data");
        let c = &data.series[0].curves;
        let thrust = c.thrust[0].concat();
        assert!(thrust.len() <= 4 * BUCKETS, "{} points", thrust.len());
        assert!(
            thrust.contains(&(spike as f64 / 100.0, 50.0)),
            "the spike is kept"
        );
        assert!(c.zoom[0].concat().contains(&(spike as f64 / 100.0, 50.0)));
        assert!(c.path.concat().len() <= super::super::reduce::PATH_POINTS_MAX);
        // Every 7th reference missing: less than a bucket apart, the gaps are kept per bucket.
        assert!(c.error[0].len() <= 2 * BUCKETS + 1);
        assert_eq!(data.time_range, (0.0, (n - 1) as f64 / 100.0));
    }
}
