//! The `asv-recorder` daemon: subscribes to every topic, writes the run into MCAP files
//! (split by size or age, old ones deleted over a budget), detects loss from sequence gaps, and
//! finishes the file on SIGINT/SIGTERM.
//!
//! The disk may fail it: below `recorder.min_free_mb` it finishes the file and waits; a failed
//! write (full disk, file-size limit) cuts the file back to its last complete chunk (or
//! removes it if it holds none). Either way it raises an event on `/asv/events`, keeps
//! draining its subscribers and tries the disk again at a doubling back-off (1 s to 30 s).
//!
//! The loop drains every subscriber (the publishers never wait for it in real time; in
//! lockstep they wait only while its buffer is full), writes what it got, closes a
//! chunk at least every `recorder.chunk_interval_s`, then waits briefly for the next tick's
//! reference (the end of a tick, off the state-to-command path).

use std::fmt::Debug;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::ipc::{Ipc, Pub, Sub, TopicSettings};
use asv_shared::messages::{Event, EventCode, ReferenceMsg, Severity, Source, topic};
use asv_shared::notify::Heartbeat;
use asv_shared::timing::{install_stop_handler, mono_ns, stop_requested, wall_ns};
use iceoryx2::prelude::ZeroCopySend;
use tracing::{error, info, warn};

use crate::LogError;
use crate::format::LogMessage;
use crate::seq::{AnswerTracker, SeqCounts, SeqEvent, TopicSeq};
use crate::storage::{Syncer, check_free, enforce_retention};
use crate::topics::RecordedSubs;
use crate::writer::{Abandoned, LogWriter, RunInfo};

/// Options of `asv recorder` / `asv-recorder`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecorderArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Directory for the MCAP file (overrides recorder.out_dir)
    #[arg(long, value_name = "DIR")]
    pub out: Option<std::path::PathBuf>,
}

/// How long the loop waits for a reference notification when there was nothing to read.
const IDLE_WAIT: Duration = Duration::from_millis(2);
/// Samples taken from one subscriber before the others get their turn.
const BATCH: usize = 1024;
/// The longest the recorder drains after a stop request.
const FINAL_DRAIN_NS: u64 = 2_000_000_000;

pub use crate::storage::{log_file_path, utc_stamp};

/// The first wait before the disk is tried again after a failure; it doubles up to
/// [`RETRY_MAX_NS`] while the disk stays unusable.
const RETRY_FIRST_NS: u64 = 1_000_000_000;
/// The longest wait between two tries of the disk.
const RETRY_MAX_NS: u64 = 30_000_000_000;
const MIB: f64 = 1024.0 * 1024.0;

/// Where and how the recorder writes its files (fixed at start).
struct Storage {
    dir: PathBuf,
    instance: String,
    info: RunInfo,
    chunk_interval_s: f64,
    min_free_mb: f64,
    /// Split at this size (bytes; 0 = never).
    max_file_bytes: u64,
    /// Split at this age (ns; 0 = never).
    max_file_ns: u64,
    keep_total_mb: f64,
}

/// The file being written.
struct Current {
    writer: LogWriter<File>,
    opened_mono_ns: u64,
}

/// Everything the loop keeps between iterations.
struct Recorder {
    storage: Storage,
    /// `None` while the disk is unusable (full, failed): messages are drained and counted.
    current: Option<Current>,
    /// Files started so far (the next one's `part`).
    files: u32,
    /// When the disk is tried again while `current` is `None` (monotonic ns).
    retry_at_ns: u64,
    retry_wait_ns: u64,
    /// Messages taken while no file was open, since the last file opened / in total.
    unrecorded: u64,
    unrecorded_total: u64,
    syncer: Option<Syncer>,
    /// The recorder's own events also go out on `/asv/events`: on a full disk only there.
    events_out: Pub<Event>,
    /// Sequence tracking of state, command, events and loop statistics (per sender).
    seqs: [TopicSeq; 7],
    /// References carry the state's seq; they are expected for each command's state_seq.
    references: AnswerTracker,
    event_seq: u64,
    unreported_loss: u64,
    last_loss_report_ns: u64,
}

const STATE: usize = 0;
const COMMAND: usize = 1;
const EVENTS: usize = 2;
const LOOP_STATS: usize = 3;
const STATUS: usize = 4;
const OPERATOR: usize = 5;
const SETTINGS: usize = 6;

/// The file name of `path` for messages (the directory is in the recorder's start-up log).
fn name_of(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The OS error of a write failure, without the path (an event holds 120 bytes).
fn cause(e: &LogError) -> String {
    match e {
        LogError::Io { source, .. } => source.to_string(),
        e => e.to_string(),
    }
}

fn describe(outcome: &Abandoned) -> String {
    match outcome {
        Abandoned::Kept { bytes } => format!("kept {} KiB", bytes / 1024),
        Abandoned::Removed => "no complete chunk: removed".to_owned(),
        Abandoned::LeftAsIs(why) => format!("left as is ({why})"),
    }
}

impl Recorder {
    /// An event of the recorder itself: written into the log if a file is open, and
    /// published on `/asv/events` (its echo is not recorded again).
    fn own_event(&mut self, severity: Severity, code: EventCode, text: &str) {
        let mut e = Event::new(Source::Recorder, severity, code, text);
        e.seq = self.event_seq;
        self.event_seq += 1;
        e.stamp_ns = mono_ns();
        e.stamp_wall_ns = wall_ns();
        if let Err(err) = self.events_out.send(e) {
            warn!("recorder event not published: {err}");
        }
        self.record(|w| w.write_event(&e, e.stamp_wall_ns, e.stamp_ns));
    }

    /// Writes through `write` into the open file; a failure abandons the file and pauses
    /// recording. With no file open the message is only counted.
    fn record(&mut self, write: impl FnOnce(&mut LogWriter<File>) -> Result<(), LogError>) {
        match &mut self.current {
            Some(c) => {
                if let Err(e) = write(&mut c.writer) {
                    self.write_failed(&e);
                }
            }
            None => {
                self.unrecorded += 1;
                self.unrecorded_total += 1;
            }
        }
    }

    /// The current file could not be written: keep what is complete, tell, try again later.
    fn write_failed(&mut self, e: &LogError) {
        let Some(c) = self.current.take() else { return };
        let path = c.writer.path().to_owned();
        let outcome = c.writer.abandon();
        self.failed_with(&path, e, &outcome);
    }

    fn failed_with(&mut self, path: &Path, e: &LogError, outcome: &Abandoned) {
        let wait_s = self.schedule_retry(mono_ns());
        error!(file = %path.display(), error = %e, outcome = %describe(outcome), retry_in_s = wait_s, "writing the log failed; recording paused");
        let text = format!(
            "{}: {}; {}; retry in {wait_s} s",
            name_of(path),
            cause(e),
            describe(outcome)
        );
        self.own_event(Severity::Error, EventCode::WriteFailed, &text);
    }

    /// Sets the next try of the disk; returns the wait in whole seconds.
    fn schedule_retry(&mut self, now: u64) -> u64 {
        self.retry_at_ns = now + self.retry_wait_ns;
        let wait_s = self.retry_wait_ns / 1_000_000_000;
        self.retry_wait_ns = (self.retry_wait_ns * 2).min(RETRY_MAX_NS);
        wait_s
    }

    /// Creates the next file (checking the free space first).
    fn open_file(&mut self, now: u64) -> Result<(), LogError> {
        let st = &self.storage;
        check_free(&st.dir, st.min_free_mb)?;
        let path = log_file_path(&st.dir, wall_ns(), &st.instance);
        let info = RunInfo {
            part: self.files,
            ..st.info.clone()
        };
        let writer = LogWriter::create(&path, &info, st.chunk_interval_s)?;
        self.files += 1;
        self.current = Some(Current {
            writer,
            opened_mono_ns: now,
        });
        Ok(())
    }

    /// Finishes the current file (summary, index, footer); a file that holds no message is
    /// removed instead.
    fn finish_current(&mut self) -> Result<(), LogError> {
        let Some(c) = self.current.take() else {
            return Ok(());
        };
        let path = c.writer.path().to_owned();
        let empty = c.writer.messages() == 0;
        match c.writer.close() {
            Ok(messages) => {
                info!(file = %path.display(), messages, "log file finished");
                if empty {
                    let _ = std::fs::remove_file(&path);
                }
                Ok(())
            }
            Err((e, outcome)) => {
                self.failed_with(&path, &e, &outcome);
                Err(e)
            }
        }
    }

    /// Deletes old files over the retention budget (never `current`).
    fn retention(&self) {
        let st = &self.storage;
        let current = self.current.as_ref().map(|c| c.writer.path());
        match enforce_retention(&st.dir, &st.instance, st.keep_total_mb, current) {
            Ok(removed) => {
                for r in removed {
                    info!(file = %r.path.display(), bytes = r.bytes, "removed (recorder.keep_total_mb)");
                }
            }
            Err(e) => warn!("retention: {e}"),
        }
    }

    /// Sequence bookkeeping of one received message; a gap becomes a MessageLoss event.
    fn check_seq<M: LogMessage>(&mut self, index: usize, m: &M) {
        let event = self.seqs[index].observe(m.source(), m.seq());
        self.on_seq_event::<M>(event, m.seq());
    }

    fn on_seq_event<M: LogMessage>(&mut self, event: SeqEvent, seq: u64) {
        match event {
            SeqEvent::Gap {
                first_missing,
                missing,
            } => {
                self.unreported_loss += missing;
                let text = format!(
                    "{}: {missing} message(s) lost, seq {first_missing}..={}",
                    M::TOPIC,
                    first_missing + missing - 1
                );
                self.own_event(Severity::Warning, EventCode::MessageLoss, &text);
            }
            SeqEvent::Restart { previous } => {
                info!(
                    topic = M::TOPIC,
                    previous, seq, "sender restarted (sequence went back)"
                );
            }
            _ => {}
        }
    }

    /// Takes up to [`BATCH`] samples from every subscriber; returns how many it took.
    fn drain(&mut self, subs: &RecordedSubs) -> Result<usize, DaemonError> {
        let now = mono_ns();
        let mut n = 0;
        n += take(&subs.state, |s| {
            self.check_seq(STATE, &s);
            self.record(|w| w.write_state(&s, wall_ns(), now));
        })?;
        n += take(&subs.command, |c| {
            self.check_seq(COMMAND, &c);
            self.references.expect(c.state_seq);
            self.record(|w| w.write_command(&c, wall_ns(), now));
        })?;
        // After the commands, so that the references of this batch's commands are expected.
        n += take(&subs.reference, |r| {
            let event = self.references.observe(r.seq);
            self.on_seq_event::<ReferenceMsg>(event, r.seq);
            self.record(|w| w.write_reference(&r, wall_ns(), now));
        })?;
        n += take(&subs.events, |e| {
            // The recorder's own events are in the log already (or could not be).
            if e.source != Source::Recorder as u32 {
                self.check_seq(EVENTS, &e);
                self.record(|w| w.write_event(&e, wall_ns(), now));
            }
        })?;
        n += take(&subs.loop_stats, |l| {
            self.check_seq(LOOP_STATS, &l);
            self.record(|w| w.write_loop_stats(&l, wall_ns(), now));
        })?;
        n += take(&subs.status, |st| {
            self.check_seq(STATUS, &st);
            self.record(|w| w.write_status(&st, wall_ns(), now));
        })?;
        n += take(&subs.operator, |a| {
            self.check_seq(OPERATOR, &a);
            self.record(|w| w.write_operator(&a, wall_ns(), now));
        })?;
        n += take(&subs.settings, |st| {
            self.check_seq(SETTINGS, &st);
            self.record(|w| w.write_settings(&st, wall_ns(), now));
        })?;
        Ok(n)
    }

    /// Whether the current file is due to be split (and holds something).
    fn split_due(&self, now: u64) -> bool {
        let st = &self.storage;
        self.current.as_ref().is_some_and(|c| {
            c.writer.messages() > 0
                && ((st.max_file_ns > 0 && now.saturating_sub(c.opened_mono_ns) >= st.max_file_ns)
                    || (st.max_file_bytes > 0 && c.writer.complete_len() >= st.max_file_bytes))
        })
    }

    /// Periodic work: split the file or close the chunk when due, check the disk after each
    /// chunk, try the disk again when paused, report loss at most once a second.
    fn housekeeping(&mut self) {
        let now = mono_ns();
        if self.split_due(now) {
            self.split(now);
        } else if let Some(c) = &mut self.current {
            match c.writer.close_chunk_if_due(now) {
                Ok(true) => self.chunk_closed(now),
                Ok(false) => {}
                Err(e) => self.write_failed(&e),
            }
        } else if now >= self.retry_at_ns {
            self.resume(now);
        }
        if self.unreported_loss > 0 && now.saturating_sub(self.last_loss_report_ns) >= 1_000_000_000
        {
            warn!(
                lost = self.unreported_loss,
                "messages lost (sequence gaps) since the last report"
            );
            self.unreported_loss = 0;
            self.last_loss_report_ns = now;
        }
    }

    /// A chunk reached the file: sync it off this thread, and stop writing (finishing the
    /// file while there is room for its summary) when the disk is below the floor.
    fn chunk_closed(&mut self, now: u64) {
        self.retry_wait_ns = RETRY_FIRST_NS;
        if let (Some(syncer), Some(c)) = (&self.syncer, &self.current)
            && let Some(handle) = c.writer.sync_handle()
        {
            syncer.request(handle);
        }
        match check_free(&self.storage.dir, self.storage.min_free_mb) {
            Ok(()) => {}
            Err(low @ LogError::LowDisk { .. }) => {
                let finished = self.finish_current().is_ok();
                let wait_s = self.schedule_retry(now);
                warn!("{low}; recording paused, retry in {wait_s} s");
                let text = format!(
                    "{}; file {}; retry in {wait_s} s",
                    short_low_disk(&low),
                    if finished { "finished" } else { "cut back" }
                );
                self.own_event(Severity::Error, EventCode::LowDisk, &text);
            }
            Err(e) => warn!("{e}"),
        }
    }

    /// Finishes the current file and starts the next; nothing is received in between, so
    /// nothing is lost (the sequence numbers continue in the next file).
    fn split(&mut self, now: u64) {
        if self.finish_current().is_err() {
            return;
        }
        self.retention();
        if let Err(e) = self.open_file(now) {
            self.open_failed(now, &e);
        }
        self.retention();
    }

    fn open_failed(&mut self, now: u64, e: &LogError) {
        let wait_s = self.schedule_retry(now);
        if let LogError::LowDisk { .. } = e {
            warn!("{e}; retry in {wait_s} s");
            let text = format!("{}; retry in {wait_s} s", short_low_disk(e));
            self.own_event(Severity::Error, EventCode::LowDisk, &text);
        } else {
            error!("{e}; retry in {wait_s} s");
            let text = format!("new file: {}; retry in {wait_s} s", cause(e));
            self.own_event(Severity::Error, EventCode::WriteFailed, &text);
        }
    }

    /// Tries the disk again after a failure: a new file if there is room.
    fn resume(&mut self, now: u64) {
        self.retention();
        match self.open_file(now) {
            Ok(()) => {
                let missed = std::mem::take(&mut self.unrecorded);
                let name = self
                    .current
                    .as_ref()
                    .map(|c| name_of(c.writer.path()))
                    .unwrap_or_default();
                info!(file = %name, not_recorded = missed, "recording again");
                self.own_event(
                    Severity::Warning,
                    EventCode::WriteResumed,
                    &format!("recording again into {name}; {missed} message(s) not recorded"),
                );
            }
            Err(e) => {
                // Still unusable: say so in the daemon's log only (the event was raised).
                let wait_s = self.schedule_retry(now);
                warn!("disk still unusable: {e}; retry in {wait_s} s");
            }
        }
    }

    fn counts(&self) -> Vec<(&'static str, SeqCounts)> {
        vec![
            (topic::STATE, self.seqs[STATE].counts),
            (topic::COMMAND, self.seqs[COMMAND].counts),
            (topic::REFERENCE, self.references.counts),
            (topic::EVENTS, self.seqs[EVENTS].counts),
            (topic::LOOP_STATS, self.seqs[LOOP_STATS].counts),
            (topic::STATUS, self.seqs[STATUS].counts),
            (topic::OPERATOR, self.seqs[OPERATOR].counts),
            (topic::SETTINGS, self.seqs[SETTINGS].counts),
        ]
    }
}

/// "`<free>` MiB free < min_free_mb `<floor>`" of a [`LogError::LowDisk`].
fn short_low_disk(e: &LogError) -> String {
    match e {
        LogError::LowDisk {
            free_mb,
            min_free_mb,
            ..
        } => format!("low disk: {free_mb:.1} MiB free < min_free_mb {min_free_mb}"),
        e => cause(e),
    }
}

fn take<T: Debug + ZeroCopySend + Copy + 'static>(
    sub: &Sub<T>,
    mut write: impl FnMut(T),
) -> Result<usize, DaemonError> {
    let mut n = 0;
    while n < BATCH {
        match sub.try_recv()? {
            Some(v) => write(v),
            None => break,
        }
        n += 1;
    }
    Ok(n)
}

/// Runs the recorder until SIGINT/SIGTERM.
pub fn run(args: &RecorderArgs) -> Result<(), DaemonError> {
    let cfg = args.config.load()?;
    install_stop_handler();
    // (It also ignores SIGXFSZ: over RLIMIT_FSIZE a write fails with EFBIG, handled below.)
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(&cfg.recorder.out_dir));
    std::fs::create_dir_all(&dir)
        .map_err(|e| DaemonError::io(format!("creating the log directory {}", dir.display()), e))?;

    let settings = TopicSettings::for_runtime(&cfg.runtime);
    let ipc = Ipc::open_exclusive(&cfg.runtime.instance, "recorder", settings)?;
    let buffer = settings.subscriber_max_buffer;
    let subs = RecordedSubs::open(&ipc, buffer)?;

    let r = &cfg.recorder;
    let start_wall_ns = wall_ns();
    let mut rec = Recorder {
        storage: Storage {
            dir: dir.clone(),
            instance: cfg.runtime.instance.clone(),
            info: RunInfo::new(&cfg, start_wall_ns),
            chunk_interval_s: r.chunk_interval_s,
            min_free_mb: r.min_free_mb,
            max_file_bytes: (r.max_file_mb * MIB) as u64,
            max_file_ns: (r.max_file_s * 1e9) as u64,
            keep_total_mb: r.keep_total_mb,
        },
        current: None,
        files: 0,
        retry_at_ns: 0,
        retry_wait_ns: RETRY_FIRST_NS,
        unrecorded: 0,
        unrecorded_total: 0,
        syncer: if r.sync_chunks {
            Some(Syncer::start()?)
        } else {
            None
        },
        events_out: ipc.publisher(topic::EVENTS)?,
        seqs: Default::default(),
        references: AnswerTracker::default(),
        event_seq: 0,
        unreported_loss: 0,
        last_loss_report_ns: 0,
    };
    // Old files over the budget go first; then the start needs the floor of free space.
    rec.retention();
    rec.open_file(mono_ns())?;
    let path = rec
        .current
        .as_ref()
        .map(|c| c.writer.path().to_owned())
        .unwrap_or_default();
    rec.own_event(
        Severity::Info,
        EventCode::Started,
        &format!(
            "recorder started ({})",
            if cfg.runtime.lockstep {
                "lockstep"
            } else {
                "real time"
            }
        ),
    );
    info!(file = %path.display(), instance = %cfg.runtime.instance, lockstep = cfg.runtime.lockstep, "recording");
    let heartbeat = Heartbeat::from_env(
        &format!("recording to {}", path.display()),
        &path.display().to_string(),
    )?;

    let looped = record_loop(&mut rec, &subs, &heartbeat);
    // Whatever ended the loop, finish the file so that it is valid and indexed.
    let drained = looped.and_then(|()| {
        // What the publishers sent before they stopped; bounded, in case one is still running.
        let deadline = mono_ns() + FINAL_DRAIN_NS;
        while rec.drain(&subs)? > 0 && mono_ns() < deadline {}
        rec.own_event(Severity::Info, EventCode::Stopped, "recorder stopped");
        Ok(())
    });
    let counts = rec.counts();
    // A file that cannot be finished is cut back to its last chunk and reported (an event and
    // an error line) like any failed write: the recorder itself still stops cleanly.
    let _ = rec.finish_current();
    for (topic, c) in &counts {
        info!(
            topic,
            count = c.count,
            gaps = c.gaps,
            missing = c.missing,
            duplicates = c.duplicates,
            restarts = c.restarts,
            "recorded"
        );
    }
    if let Some(s) = rec.syncer.take() {
        let stats = std::sync::Arc::clone(&s.stats);
        drop(s);
        let syncs = stats.syncs.load(Ordering::Relaxed);
        let total_ns = stats.total_ns.load(Ordering::Relaxed);
        info!(
            syncs,
            mean_us = total_ns / syncs.max(1) / 1000,
            max_us = stats.max_ns.load(Ordering::Relaxed) / 1000,
            failures = stats.failures.load(Ordering::Relaxed),
            coalesced = stats.coalesced.load(Ordering::Relaxed),
            "fdatasync after each chunk"
        );
    }
    drained?;
    let lost: u64 = counts.iter().map(|(_, c)| c.missing).sum();
    let gaps: u64 = counts.iter().map(|(_, c)| c.gaps).sum();
    info!(
        files = rec.files,
        not_recorded = rec.unrecorded_total,
        gaps,
        lost,
        "log finished"
    );
    heartbeat.stopping();
    Ok(())
}

fn record_loop(
    rec: &mut Recorder,
    subs: &RecordedSubs,
    heartbeat: &Heartbeat,
) -> Result<(), DaemonError> {
    while !stop_requested() {
        let n = rec.drain(subs)?;
        rec.housekeeping();
        if n == 0 {
            // Wake on the reference, the last message of a tick: waking on the state would put
            // the recorder on a CPU exactly when the controller needs one.
            subs.reference.wait(IDLE_WAIT)?;
            // Wake-ups of the other topics are not waited for; consume them so they do not pile up.
            subs.drain_wakeups()?;
        }
        heartbeat.beat(mono_ns());
    }
    Ok(())
}
