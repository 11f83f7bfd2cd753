//! `asv log replay`: republishes a log's topics onto iceoryx2 on their original schedule, so a
//! controller, a recorder or the operator API can run against a recorded voyage.
//!
//! The schedule is the senders' stamps (`publish_time`), scaled by the rate, kept with absolute
//! deadlines on CLOCK_MONOTONIC (no drift: a late message does not delay the next ones). Equal
//! stamps keep file order, so a replay is deterministic. Payloads are republished unchanged,
//! sequence numbers and stamps included.
//!
//! Memory does not grow with the log: a first pass ([`plan`]) finds the selection's size, its
//! first and last stamp and its topics, and refuses an empty one before anything is published;
//! each pass then reads the file again and publishes while reading. The file is in receive
//! order, in which the stamps are only locally out of order: a [`Reorder`] buffer of
//! [`REORDER_WINDOW`] messages puts them back in stamp order. A message displaced by more than
//! that goes out as soon as it is read, at the latest deadline so far, and is counted
//! (`reordered_late` in the report, `max_late_ns` leaves it out).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::io::IsTerminal;
use std::path::Path;

use asv_shared::ipc::{Ipc, Message, Pub, TopicSettings, live_node_pid};
use asv_shared::messages::topic;
use asv_shared::timing::{mono_ns, sleep_until_ns, stop_requested};
use serde::Serialize;

use asv_recorder::LogError;
use asv_recorder::format::POSE_TOPIC;
use asv_recorder::reader::{Payload, Timed, scan};

/// The topics a replay can publish (`/asv/pose` is derived by the recorder, not an IPC topic).
pub const REPLAY_TOPICS: [&str; 5] = [
    topic::STATE,
    topic::COMMAND,
    topic::REFERENCE,
    topic::EVENTS,
    topic::LOOP_STATS,
];

/// How to replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// Speed factor: 2 replays twice as fast as recorded.
    pub rate: f64,
    /// Topics to publish (empty: all of [`REPLAY_TOPICS`]).
    pub topics: Vec<String>,
    /// Start again from the beginning after the end, until stopped.
    pub looped: bool,
    /// IPC instance to publish on (default: the one recorded, else `asv`).
    pub instance: Option<String>,
    /// Lossless topics (the subscribers' processes must use the same mode).
    pub lockstep: bool,
    /// Only messages at least this long after the first (s, log time).
    pub from_s: Option<f64>,
    /// Only messages at most this long after the first (s, log time).
    pub to_s: Option<f64>,
    /// Publish states or commands even where a live plant or controller publishes them.
    pub force: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            rate: 1.0,
            topics: Vec::new(),
            looped: false,
            instance: None,
            lockstep: false,
            from_s: None,
            to_s: None,
            force: false,
        }
    }
}

/// What a replay did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ReplayReport {
    /// Messages published.
    pub published: u64,
    /// Passes over the log (more than one with `looped`).
    pub passes: u64,
    /// The latest a message went out behind its deadline (ns).
    pub max_late_ns: u64,
    /// Messages published after one with a later stamp: displaced in the file by more than
    /// [`REORDER_WINDOW`] messages, so sent as soon as they were read (see [`Reorder`]).
    pub reordered_late: u64,
    /// Stopped by SIGINT/SIGTERM before the end.
    pub interrupted: bool,
}

/// Messages a replay holds to put the log's receive order back into the senders' stamp order:
/// a message displaced by fewer than this many goes out in order.
pub const REORDER_WINDOW: usize = 4096;

/// Puts items that are only locally out of order into the order of their stamps while holding
/// at most `capacity` of them: a min-heap keyed by (stamp, arrival), so that equal stamps keep
/// their arrival order. An item that arrives after one with a later stamp has gone out is
/// displaced beyond the buffer: it goes out next, late, and is counted ([`Reorder::late`]).
/// Where none is late, the items come out exactly as a stable sort by stamp puts them.
pub struct Reorder<T> {
    capacity: usize,
    heap: BinaryHeap<Reverse<Held<T>>>,
    arrived: u64,
    last_out: Option<u64>,
    late: u64,
}

struct Held<T> {
    stamp: u64,
    arrival: u64,
    item: T,
}

impl<T> PartialEq for Held<T> {
    fn eq(&self, other: &Self) -> bool {
        (self.stamp, self.arrival) == (other.stamp, other.arrival)
    }
}
impl<T> Eq for Held<T> {}
impl<T> PartialOrd for Held<T> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> Ord for Held<T> {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.stamp, self.arrival).cmp(&(other.stamp, other.arrival))
    }
}

impl<T> Reorder<T> {
    /// A buffer of `capacity` items (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            capacity,
            heap: BinaryHeap::with_capacity(capacity + 1),
            arrived: 0,
            last_out: None,
            late: 0,
        }
    }

    /// Takes `item`, stamped `stamp`; returns the item due out, if the buffer is over its
    /// capacity: the one with the smallest stamp (the earliest arrived among equal stamps).
    pub fn push(&mut self, stamp: u64, item: T) -> Option<(u64, T)> {
        self.heap.push(Reverse(Held {
            stamp,
            arrival: self.arrived,
            item,
        }));
        self.arrived += 1;
        if self.heap.len() > self.capacity {
            self.pop()
        } else {
            None
        }
    }

    /// The next item held, in stamp order (at the end of the input: until none is left).
    pub fn pop(&mut self) -> Option<(u64, T)> {
        let Reverse(h) = self.heap.pop()?;
        if self.last_out.is_some_and(|t| h.stamp < t) {
            self.late += 1;
        } else {
            self.last_out = Some(h.stamp);
        }
        Some((h.stamp, h.item))
    }

    /// Items that went out after one with a later stamp.
    pub fn late(&self) -> u64 {
        self.late
    }
}

/// What a replay needs to know before it publishes, from a first pass over the log.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Messages selected (topics and window).
    pub messages: u64,
    /// The smallest and largest stamp (`publish_time`) of the selection (ns).
    pub first_publish_ns: u64,
    pub last_publish_ns: u64,
    /// The first message's receive time: where `--from`/`--to` count from (ns).
    pub first_log_time_ns: u64,
    /// Which of [`REPLAY_TOPICS`] the selection has messages of, in that order.
    pub topics: [bool; 5],
    /// The IPC instance the log was recorded on, if stored.
    pub recorded_instance: Option<String>,
}

/// What to publish when, collected (for tests and small logs: [`replay`] streams it).
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// The messages in schedule order, each with its offset from the first (ns, at rate 1).
    pub messages: Vec<(u64, Timed)>,
    /// The IPC instance the log was recorded on, if stored.
    pub recorded_instance: Option<String>,
    /// Messages put out of stamp order (see [`ReplayReport::reordered_late`]).
    pub reordered_late: u64,
}

/// Where a message goes in [`REPLAY_TOPICS`] (`None`: not replayed).
fn topic_index(p: &Payload) -> Option<usize> {
    match p {
        Payload::State(_) => Some(0),
        Payload::Command(_) => Some(1),
        Payload::Reference(_) => Some(2),
        Payload::Event(_) => Some(3),
        Payload::LoopStats(_) => Some(4),
        Payload::Pose(_) | Payload::Operator(_) => None,
    }
}

fn check_options(opts: &ReplayOptions) -> Result<(), LogError> {
    if !(opts.rate.is_finite() && (1e-3..=1e6).contains(&opts.rate)) {
        return Err(LogError::Invalid(format!(
            "--rate {}: must be a number from 0.001 to 1000000",
            opts.rate
        )));
    }
    for t in &opts.topics {
        if !REPLAY_TOPICS.contains(&t.as_str()) {
            let hint = if t == POSE_TOPIC {
                " (derived from /asv/state by the recorder)"
            } else {
                ""
            };
            return Err(LogError::Invalid(format!(
                "--topics: cannot replay {t}{hint}; choose from {}",
                REPLAY_TOPICS.join(", ")
            )));
        }
    }
    Ok(())
}

/// Whether `m` is replayed: on a chosen topic, in the window counted from `start_ns` (the
/// first message's receive time).
fn selected(opts: &ReplayOptions, start_ns: u64, m: &Timed) -> bool {
    let Some(i) = topic_index(&m.payload) else {
        return false;
    };
    let name = REPLAY_TOPICS[i];
    let t = m.log_time_ns.saturating_sub(start_ns) as f64 * 1e-9;
    (opts.topics.is_empty() || opts.topics.iter().any(|x| x == name))
        && opts.from_s.is_none_or(|f| t >= f)
        && opts.to_s.is_none_or(|e| t <= e)
}

fn open_file(path: &Path) -> Result<std::fs::File, LogError> {
    std::fs::File::open(path).map_err(|source| LogError::Io {
        path: path.to_owned(),
        what: "opening",
        source,
    })
}

/// The first pass: checks the options and finds what [`replay`] needs up front; an error if
/// nothing is selected.
pub fn plan(path: &Path, opts: &ReplayOptions) -> Result<Plan, LogError> {
    check_options(opts)?;
    let mut first_log_time = None;
    let mut plan = Plan {
        messages: 0,
        first_publish_ns: u64::MAX,
        last_publish_ns: 0,
        first_log_time_ns: 0,
        topics: [false; 5],
        recorded_instance: None,
    };
    let summary = scan(open_file(path)?, path, |m| {
        let start = *first_log_time.get_or_insert(m.log_time_ns);
        if selected(opts, start, &m)
            && let Some(i) = topic_index(&m.payload)
        {
            plan.messages += 1;
            plan.first_publish_ns = plan.first_publish_ns.min(m.publish_time_ns);
            plan.last_publish_ns = plan.last_publish_ns.max(m.publish_time_ns);
            plan.topics[i] = true;
        }
        Ok(())
    })?;
    if plan.messages == 0 {
        return Err(LogError::Invalid(format!(
            "{}: no messages to replay on the chosen topics and window",
            path.display()
        )));
    }
    plan.first_log_time_ns = first_log_time.unwrap_or(0);
    plan.recorded_instance = summary.info.map(|i| i.instance).filter(|i| !i.is_empty());
    Ok(plan)
}

/// One pass over the log as `plan` selected it: each message in stamp order (through a
/// [`Reorder`] of [`REORDER_WINDOW`]) with its offset from the first stamp (ns, at rate 1),
/// while the file is read. `f` may end the pass early with [`LogError::Stopped`], which is
/// returned. Returns the messages put out of stamp order.
pub fn each_scheduled(
    path: &Path,
    opts: &ReplayOptions,
    plan: &Plan,
    mut f: impl FnMut(u64, &Timed) -> Result<(), LogError>,
) -> Result<u64, LogError> {
    let mut order = Reorder::new(REORDER_WINDOW);
    let first = plan.first_publish_ns;
    scan(open_file(path)?, path, |m| {
        if selected(opts, plan.first_log_time_ns, &m)
            && let Some((stamp, m)) = order.push(m.publish_time_ns, m)
        {
            f(stamp.saturating_sub(first), &m)?;
        }
        Ok(())
    })?;
    while let Some((stamp, m)) = order.pop() {
        f(stamp.saturating_sub(first), &m)?;
    }
    Ok(order.late())
}

/// The messages of `path` to replay, collected: [`plan`] and one [`each_scheduled`] pass.
pub fn schedule(path: &Path, opts: &ReplayOptions) -> Result<Schedule, LogError> {
    let plan = plan(path, opts)?;
    let mut messages = Vec::new();
    let reordered_late = each_scheduled(path, opts, &plan, |off, m| {
        messages.push((off, *m));
        Ok(())
    })?;
    Ok(Schedule {
        messages,
        recorded_instance: plan.recorded_instance,
        reordered_late,
    })
}

struct Publishers {
    state: Option<Pub<asv_shared::messages::VesselState>>,
    command: Option<Pub<asv_shared::messages::ThrustCommand>>,
    reference: Option<Pub<asv_shared::messages::ReferenceMsg>>,
    events: Option<Pub<asv_shared::messages::Event>>,
    loop_stats: Option<Pub<asv_shared::messages::LoopStats>>,
}

fn open<T: Message>(ipc: &Ipc, plan: &Plan, index: usize) -> Result<Option<Pub<T>>, LogError> {
    if plan.topics[index] {
        Ok(Some(ipc.publisher::<T>(REPLAY_TOPICS[index])?))
    } else {
        Ok(None)
    }
}

fn send<T: Message>(p: &Option<Pub<T>>, v: T) -> Result<(), LogError> {
    match p {
        Some(p) => Ok(p.send(v)?),
        None => Ok(()),
    }
}

/// A replayed state or command would reach the live plant or controller of `instance` as if
/// its peer had sent it: refused, naming the process.
fn refuse_live_publishers(instance: &str, opts: &ReplayOptions) -> Result<(), LogError> {
    let publishes = |t: &str| opts.topics.is_empty() || opts.topics.iter().any(|x| x == t);
    for (topic, role) in [(topic::STATE, "plant"), (topic::COMMAND, "controller")] {
        let node = format!("{instance}-{role}");
        if publishes(topic)
            && let Some(pid) = live_node_pid(&node)
        {
            return Err(LogError::Invalid(format!(
                "instance {instance:?} has a live {role} (pid {pid}) publishing {topic}: replaying \
                 it there would feed its peer; use another --instance, --topics without {topic}, \
                 or --force"
            )));
        }
    }
    Ok(())
}

/// Replays `path` until its end (or forever with `looped`), or until SIGINT/SIGTERM (install
/// the stop handler first): stopped at the next message, `interrupted` in the report.
pub fn replay(path: &Path, opts: &ReplayOptions) -> Result<ReplayReport, LogError> {
    let plan = plan(path, opts)?;
    let instance = opts
        .instance
        .clone()
        .or_else(|| plan.recorded_instance.clone())
        .unwrap_or_else(|| "asv".to_owned());
    let settings = if opts.lockstep {
        TopicSettings::lockstep()
    } else {
        TopicSettings::real_time()
    };
    if !opts.force {
        refuse_live_publishers(&instance, opts)?;
    }
    let ipc = Ipc::open_exclusive(&instance, "replay", settings)?;
    let pubs = Publishers {
        state: open(&ipc, &plan, 0)?,
        command: open(&ipc, &plan, 1)?,
        reference: open(&ipc, &plan, 2)?,
        events: open(&ipc, &plan, 3)?,
        loop_stats: open(&ipc, &plan, 4)?,
    };
    // An offset at the replay rate.
    let at_rate = |off: u64| (off as f64 / opts.rate) as u64;
    let span = at_rate(plan.last_publish_ns - plan.first_publish_ns);
    // A loop restarts one mean message interval after the last message.
    let gap = span / plan.messages.max(1);
    let progress = std::io::stderr().is_terminal();
    tracing::info!(file = %path.display(), instance = %instance, messages = plan.messages, rate = opts.rate, "replaying");

    let mut report = ReplayReport::default();
    // The schedule starts when the first message is ready (the reorder buffer filled).
    let mut start: Option<u64> = None;
    loop {
        report.passes += 1;
        let mut next_progress = mono_ns() + 1_000_000_000;
        // A message put out of stamp order is due at the latest deadline so far: it goes out
        // at once, its displacement counted in `reordered_late`, not in `max_late_ns`.
        let mut due = 0;
        let pass = each_scheduled(path, opts, &plan, |off, m| {
            let off = at_rate(off);
            let t0 = *start.get_or_insert_with(|| mono_ns() + 1_000_000);
            let target = t0.saturating_add(off).max(due);
            due = target;
            sleep_until_ns(target);
            if stop_requested() {
                return Err(LogError::Stopped);
            }
            let now = mono_ns();
            report.max_late_ns = report.max_late_ns.max(now.saturating_sub(target));
            match m.payload {
                Payload::State(s) => send(&pubs.state, s)?,
                Payload::Command(c) => send(&pubs.command, c)?,
                Payload::Reference(r) => send(&pubs.reference, r)?,
                Payload::Event(e) => send(&pubs.events, e)?,
                Payload::LoopStats(l) => send(&pubs.loop_stats, l)?,
                Payload::Pose(_) | Payload::Operator(_) => {}
            }
            report.published += 1;
            if progress && now >= next_progress {
                next_progress = now + 1_000_000_000;
                eprint!(
                    "\rreplay pass {}: {:>5.1} % ",
                    report.passes,
                    100.0 * (off as f64) / (span.max(1) as f64)
                );
            }
            Ok(())
        });
        match pass {
            Ok(late) => report.reordered_late += late,
            Err(LogError::Stopped) => {
                report.interrupted = true;
                break;
            }
            Err(e) => return Err(e),
        }
        if !opts.looped {
            break;
        }
        start = start.map(|t0| t0 + span + gap);
    }
    if progress {
        eprintln!();
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::Reorder;

    /// Everything pushed, then the rest drained: (stamp, tag) in the order they came out.
    fn through(capacity: usize, input: &[(u64, char)]) -> (Vec<(u64, char)>, u64) {
        let mut order = Reorder::new(capacity);
        let mut out: Vec<(u64, char)> = input
            .iter()
            .filter_map(|&(stamp, tag)| order.push(stamp, tag))
            .collect();
        while let Some(x) = order.pop() {
            out.push(x);
        }
        (out, order.late())
    }

    #[test]
    fn a_message_displaced_within_the_buffer_goes_out_in_stamp_order() {
        // 10 arrives three places late, 40 two places early; 20 twice keeps file order (a, b).
        let input = [
            (20, 'a'),
            (40, 'x'),
            (30, 'c'),
            (20, 'b'),
            (10, 'y'),
            (50, 'd'),
            (60, 'e'),
        ];
        let (out, late) = through(4, &input);
        let mut sorted = input.to_vec();
        sorted.sort_by_key(|&(stamp, _)| stamp); // stable: equal stamps keep file order
        assert_eq!(out, sorted);
        assert_eq!(late, 0);
    }

    #[test]
    fn a_message_displaced_beyond_the_buffer_goes_out_as_soon_as_read_and_is_counted() {
        // With room for 2, stamp 5 arrives after 10, 20 and 30 have been read: 10 is already
        // out, so 5 goes out next (late), then the rest in order.
        let input = [(10, 'a'), (20, 'b'), (30, 'c'), (5, 'z'), (40, 'd')];
        let (out, late) = through(2, &input);
        assert_eq!(out, [(10, 'a'), (5, 'z'), (20, 'b'), (30, 'c'), (40, 'd')]);
        assert_eq!(late, 1);
        // One more place and it is back in order.
        let (out, late) = through(3, &input);
        assert_eq!(out, [(5, 'z'), (10, 'a'), (20, 'b'), (30, 'c'), (40, 'd')]);
        assert_eq!(late, 0);
    }

    #[test]
    fn the_buffer_holds_at_most_its_capacity() {
        let mut order = Reorder::new(3);
        for k in (0..100u64).rev() {
            order.push(k, ());
            assert!(order.heap.len() <= 3);
        }
        // Fully reversed input: from the 4th on, each is out at once; the first of those (96)
        // sets the pace and the 96 after it are late; 97, 98 and 99 were held.
        let mut drained = Vec::new();
        while let Some((stamp, ())) = order.pop() {
            drained.push(stamp);
        }
        assert_eq!(drained, [97, 98, 99]);
        assert_eq!(order.late(), 96);
    }
}
