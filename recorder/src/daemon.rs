//! The `asv-recorder` daemon: subscribes to every topic, writes one MCAP per run, detects loss
//! from sequence gaps, and finishes the file on SIGINT/SIGTERM.
//!
//! The loop drains every subscriber (the publishers never wait for it in real time; in
//! lockstep they wait only while its buffer is full), writes what it got, closes a
//! chunk at least every `recorder.chunk_interval_s`, then waits briefly for the next tick's
//! reference (the end of a tick, off the state-to-command path).

use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::ipc::{Ipc, Sub, TopicSettings};
use asv_shared::messages::{Event, EventCode, ReferenceMsg, Severity, Source, topic};
use asv_shared::notify::Heartbeat;
use asv_shared::timing::{install_stop_handler, mono_ns, stop_requested, wall_ns};
use iceoryx2::prelude::ZeroCopySend;
use tracing::{info, warn};

use crate::LogError;
use crate::format::LogMessage;
use crate::seq::{AnswerTracker, SeqCounts, SeqEvent, TopicSeq};
use crate::topics::RecordedSubs;
use crate::writer::{LogWriter, RunInfo};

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

/// `<dir>/<UTC start time>_<instance>.mcap`, e.g. `logs/20240131T120000Z_asv.mcap`, with
/// `-1`, `-2`, ... appended if that exists.
pub fn log_file_path(dir: &Path, start_wall_ns: u64, instance: &str) -> PathBuf {
    let stem = format!("{}_{instance}", utc_stamp(start_wall_ns / 1_000_000_000));
    let mut path = dir.join(format!("{stem}.mcap"));
    let mut k = 1;
    while path.exists() {
        path = dir.join(format!("{stem}-{k}.mcap"));
        k += 1;
    }
    path
}

/// `YYYYMMDDTHHMMSSZ` of Unix seconds (proleptic Gregorian calendar).
pub fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // Days to civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// Everything the loop keeps between iterations.
struct Recorder {
    writer: LogWriter<std::io::BufWriter<std::fs::File>>,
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

impl Recorder {
    /// Writes an event of the recorder itself into the log (not onto IPC).
    fn own_event(
        &mut self,
        severity: Severity,
        code: EventCode,
        text: &str,
    ) -> Result<(), LogError> {
        let mut e = Event::new(Source::Recorder, severity, code, text);
        e.seq = self.event_seq;
        self.event_seq += 1;
        e.stamp_ns = mono_ns();
        e.stamp_wall_ns = wall_ns();
        self.writer.write_event(&e, e.stamp_wall_ns, e.stamp_ns)
    }

    /// Sequence bookkeeping of one received message; a gap becomes a MessageLoss event.
    fn check_seq<M: LogMessage>(&mut self, index: usize, m: &M) -> Result<(), LogError> {
        let event = self.seqs[index].observe(m.source(), m.seq());
        self.on_seq_event::<M>(event, m.seq())
    }

    fn on_seq_event<M: LogMessage>(&mut self, event: SeqEvent, seq: u64) -> Result<(), LogError> {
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
                self.own_event(Severity::Warning, EventCode::MessageLoss, &text)
            }
            SeqEvent::Restart { previous } => {
                info!(
                    topic = M::TOPIC,
                    previous, seq, "sender restarted (sequence went back)"
                );
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Takes up to [`BATCH`] samples from every subscriber; returns how many it took.
    fn drain(&mut self, subs: &RecordedSubs) -> Result<usize, DaemonError> {
        let now = mono_ns();
        let mut n = 0;
        n += take(&subs.state, |s| {
            self.check_seq(STATE, &s)?;
            self.writer.write_state(&s, wall_ns(), now)
        })?;
        n += take(&subs.command, |c| {
            self.check_seq(COMMAND, &c)?;
            self.references.expect(c.state_seq);
            self.writer.write_command(&c, wall_ns(), now)
        })?;
        // After the commands, so that the references of this batch's commands are expected.
        n += take(&subs.reference, |r| {
            let event = self.references.observe(r.seq);
            self.on_seq_event::<ReferenceMsg>(event, r.seq)?;
            self.writer.write_reference(&r, wall_ns(), now)
        })?;
        n += take(&subs.events, |e| {
            self.check_seq(EVENTS, &e)?;
            self.writer.write_event(&e, wall_ns(), now)
        })?;
        n += take(&subs.loop_stats, |l| {
            self.check_seq(LOOP_STATS, &l)?;
            self.writer.write_loop_stats(&l, wall_ns(), now)
        })?;
        n += take(&subs.status, |st| {
            self.check_seq(STATUS, &st)?;
            self.writer.write_status(&st, wall_ns(), now)
        })?;
        n += take(&subs.operator, |a| {
            self.check_seq(OPERATOR, &a)?;
            self.writer.write_operator(&a, wall_ns(), now)
        })?;
        n += take(&subs.settings, |st| {
            self.check_seq(SETTINGS, &st)?;
            self.writer.write_settings(&st, wall_ns(), now)
        })?;
        Ok(n)
    }

    /// Periodic work: close the chunk when due, report loss at most once a second.
    fn housekeeping(&mut self) -> Result<(), LogError> {
        let now = mono_ns();
        self.writer.close_chunk_if_due(now)?;
        if self.unreported_loss > 0 && now.saturating_sub(self.last_loss_report_ns) >= 1_000_000_000
        {
            warn!(
                lost = self.unreported_loss,
                "messages lost (sequence gaps) since the last report"
            );
            self.unreported_loss = 0;
            self.last_loss_report_ns = now;
        }
        Ok(())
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

fn take<T: Debug + ZeroCopySend + Copy + 'static>(
    sub: &Sub<T>,
    mut write: impl FnMut(T) -> Result<(), LogError>,
) -> Result<usize, DaemonError> {
    let mut n = 0;
    while n < BATCH {
        match sub.try_recv()? {
            Some(v) => write(v)?,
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

    let start_wall_ns = wall_ns();
    let path = log_file_path(&dir, start_wall_ns, &cfg.runtime.instance);
    let writer = LogWriter::create(
        &path,
        &RunInfo::new(&cfg, start_wall_ns),
        cfg.recorder.chunk_interval_s,
    )?;
    let mut rec = Recorder {
        writer,
        seqs: Default::default(),
        references: AnswerTracker::default(),
        event_seq: 0,
        unreported_loss: 0,
        last_loss_report_ns: 0,
    };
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
    )?;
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
        rec.own_event(Severity::Info, EventCode::Stopped, "recorder stopped")?;
        Ok(())
    });
    let counts = rec.counts();
    let messages = rec.writer.messages();
    let finished = rec.writer.finish();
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
    drained?;
    finished?;
    let lost: u64 = counts.iter().map(|(_, c)| c.missing).sum();
    let gaps: u64 = counts.iter().map(|(_, c)| c.gaps).sum();
    info!(file = %path.display(), messages, gaps, lost, "log finished");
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
        rec.housekeeping()?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_706_702_400 + 3_723), "20240131T130203Z");
    }
}
