//! `asv log replay`: republishes a log's topics onto iceoryx2 on their original schedule, so a
//! controller, a recorder or the operator API can run against a recorded voyage.
//!
//! The schedule is the senders' stamps (`publish_time`), scaled by the rate, kept with absolute
//! deadlines on CLOCK_MONOTONIC (no drift: a late message does not delay the next ones). Equal
//! stamps keep file order, so a replay is deterministic. Payloads are republished unchanged,
//! sequence numbers and stamps included.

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
    /// Stopped by SIGINT/SIGTERM before the end.
    pub interrupted: bool,
}

/// What to publish when.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// The messages in schedule order, each with its offset from the first (ns, at rate 1).
    pub messages: Vec<(u64, Timed)>,
    /// The IPC instance the log was recorded on, if stored.
    pub recorded_instance: Option<String>,
}

/// The messages of `path` to replay.
pub fn schedule(path: &Path, opts: &ReplayOptions) -> Result<Schedule, LogError> {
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
    let wanted = |p: &Payload| {
        let name = match p {
            Payload::State(_) => topic::STATE,
            Payload::Command(_) => topic::COMMAND,
            Payload::Reference(_) => topic::REFERENCE,
            Payload::Event(_) => topic::EVENTS,
            Payload::LoopStats(_) => topic::LOOP_STATS,
            Payload::Pose(_) | Payload::Operator(_) => return false,
        };
        opts.topics.is_empty() || opts.topics.iter().any(|t| t == name)
    };
    let file = std::fs::File::open(path).map_err(|source| LogError::Io {
        path: path.to_owned(),
        what: "opening",
        source,
    })?;
    let mut msgs = Vec::new();
    let mut first_log_time = None;
    let summary = scan(file, path, |m| {
        first_log_time.get_or_insert(m.log_time_ns);
        if wanted(&m.payload) {
            msgs.push(m);
        }
        Ok(())
    })?;
    let start = first_log_time.unwrap_or(0);
    let in_window = |m: &Timed| {
        let t = m.log_time_ns.saturating_sub(start) as f64 * 1e-9;
        opts.from_s.is_none_or(|f| t >= f) && opts.to_s.is_none_or(|e| t <= e)
    };
    msgs.retain(in_window);
    if msgs.is_empty() {
        return Err(LogError::Invalid(format!(
            "{}: no messages to replay on the chosen topics and window",
            path.display()
        )));
    }
    // Stable: equal stamps keep file order.
    msgs.sort_by_key(|m| m.publish_time_ns);
    let first = msgs[0].publish_time_ns;
    Ok(Schedule {
        messages: msgs
            .into_iter()
            .map(|m| (m.publish_time_ns - first, m))
            .collect(),
        recorded_instance: summary.info.map(|i| i.instance).filter(|i| !i.is_empty()),
    })
}

struct Publishers {
    state: Option<Pub<asv_shared::messages::VesselState>>,
    command: Option<Pub<asv_shared::messages::ThrustCommand>>,
    reference: Option<Pub<asv_shared::messages::ReferenceMsg>>,
    events: Option<Pub<asv_shared::messages::Event>>,
    loop_stats: Option<Pub<asv_shared::messages::LoopStats>>,
}

fn open<T: Message>(
    ipc: &Ipc,
    name: &'static str,
    msgs: &[(u64, Timed)],
    has: impl Fn(&Payload) -> bool,
) -> Result<Option<Pub<T>>, LogError> {
    if msgs.iter().any(|(_, m)| has(&m.payload)) {
        Ok(Some(ipc.publisher::<T>(name)?))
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

/// Replays `path` until its end (or forever with `looped`), or until SIGINT/SIGTERM (install
/// the stop handler first).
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

pub fn replay(path: &Path, opts: &ReplayOptions) -> Result<ReplayReport, LogError> {
    let Schedule {
        messages: msgs,
        recorded_instance,
    } = schedule(path, opts)?;
    let instance = opts
        .instance
        .clone()
        .or(recorded_instance)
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
        state: open(&ipc, topic::STATE, &msgs, |p| {
            matches!(p, Payload::State(_))
        })?,
        command: open(&ipc, topic::COMMAND, &msgs, |p| {
            matches!(p, Payload::Command(_))
        })?,
        reference: open(&ipc, topic::REFERENCE, &msgs, |p| {
            matches!(p, Payload::Reference(_))
        })?,
        events: open(&ipc, topic::EVENTS, &msgs, |p| {
            matches!(p, Payload::Event(_))
        })?,
        loop_stats: open(&ipc, topic::LOOP_STATS, &msgs, |p| {
            matches!(p, Payload::LoopStats(_))
        })?,
    };
    // Offsets at the replay rate, computed once.
    let offsets: Vec<u64> = msgs
        .iter()
        .map(|(off, _)| (*off as f64 / opts.rate) as u64)
        .collect();
    let span = offsets.last().copied().unwrap_or(0);
    // A loop restarts one mean message interval after the last message.
    let gap = span / (msgs.len() as u64).max(1);
    let progress = std::io::stderr().is_terminal();
    tracing::info!(file = %path.display(), instance = %instance, messages = msgs.len(), rate = opts.rate, "replaying");

    let mut report = ReplayReport::default();
    let mut t0 = mono_ns() + 1_000_000;
    'passes: loop {
        report.passes += 1;
        let mut next_progress = mono_ns() + 1_000_000_000;
        for ((_, m), off) in msgs.iter().zip(&offsets) {
            let target = t0.saturating_add(*off);
            sleep_until_ns(target);
            if stop_requested() {
                report.interrupted = true;
                break 'passes;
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
                    100.0 * (*off as f64) / (span.max(1) as f64)
                );
            }
        }
        if !opts.looped {
            break;
        }
        t0 += span + gap;
    }
    if progress {
        eprintln!();
    }
    Ok(report)
}
