//! Writing a log: [`LogWriter`] turns messages into MCAP records, closes a chunk at least every
//! `chunk_interval`, and finishes the file with its summary and index.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use asv_shared::messages::{
    Event, LoopStats, OperatorAuditMsg, ReferenceMsg, SettingsMsg, StatusMsg, ThrustCommand,
    VesselState,
};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions};

use crate::LogError;
use crate::format::{
    CONFIG_ATTACHMENT, LogMessage, MESSAGE_ENCODING, METADATA_NAME, PROFILE, PoseStamped,
    SCHEMA_ENCODING,
};

/// What a log records about the run besides its messages (the `asv` metadata record).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunInfo {
    /// The full configuration of the run as TOML.
    pub config_toml: String,
    /// The software version that wrote the log.
    pub version: String,
    /// The IPC instance recorded.
    pub instance: String,
    /// When recording started (wall clock ns since the Unix epoch): the same in every file of
    /// one recorder's run.
    pub start_wall_ns: u64,
    /// Which file of the run this is, from 0 (the recorder splits its log into several).
    pub part: u32,
}

impl RunInfo {
    /// The info of a run of `cfg` starting now, written by this build.
    pub fn new(cfg: &asv_shared::Config, start_wall_ns: u64) -> Self {
        Self {
            config_toml: cfg.to_toml(),
            version: env!("CARGO_PKG_VERSION").to_owned(),
            instance: cfg.runtime.instance.clone(),
            start_wall_ns,
            part: 0,
        }
    }

    pub(crate) fn to_metadata(&self) -> Metadata {
        let mut m = BTreeMap::new();
        m.insert("config_toml".to_owned(), self.config_toml.clone());
        m.insert("version".to_owned(), self.version.clone());
        m.insert("instance".to_owned(), self.instance.clone());
        m.insert("start_wall_ns".to_owned(), self.start_wall_ns.to_string());
        m.insert("part".to_owned(), self.part.to_string());
        m.insert(
            "writer".to_owned(),
            format!("asv-recorder {}", self.version),
        );
        Metadata {
            name: METADATA_NAME.to_owned(),
            metadata: m,
        }
    }

    pub(crate) fn from_metadata(m: &BTreeMap<String, String>) -> Self {
        let get = |k: &str| m.get(k).cloned().unwrap_or_default();
        Self {
            config_toml: get("config_toml"),
            version: get("version"),
            instance: get("instance"),
            start_wall_ns: m
                .get("start_wall_ns")
                .and_then(|s| s.parse().ok())
                .unwrap_or(0),
            part: m.get("part").and_then(|s| s.parse().ok()).unwrap_or(0),
        }
    }
}

/// The channel id of each topic in a log written by [`LogWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ChannelIds {
    pub state: u16,
    pub pose: u16,
    pub command: u16,
    pub reference: u16,
    pub events: u16,
    pub loop_stats: u16,
    pub status: u16,
    pub operator: u16,
    pub settings: u16,
}

/// The sink under the MCAP writer: counts the bytes the underlying writer accepted, so that
/// the log knows where its last complete record ends.
struct Counted<W> {
    inner: W,
    written: Arc<AtomicU64>,
}

impl<W: Write> Write for Counted<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Counted<W> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

/// What became of a log abandoned after a failed write ([`LogWriter::abandon`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Abandoned {
    /// Cut back to its last complete record: a valid MCAP without summary, holding every
    /// message of its complete chunks (`asv log recover` indexes it).
    Kept { bytes: u64 },
    /// It held no complete chunk of messages and was removed.
    Removed,
    /// Neither cutting nor removing it worked (the reason); its tail may be a partial record,
    /// which `asv log recover` skips.
    LeftAsIs(String),
}

/// An MCAP log being written. Dropping it without [`LogWriter::finish`] still tries to finish
/// the file, but reports nothing.
pub struct LogWriter<W: Write + Seek> {
    mcap: mcap::Writer<Counted<W>>,
    /// Bytes the sink accepted so far.
    written: Arc<AtomicU64>,
    /// Where the last complete record ends: after every successful call all records handed to
    /// the sink are complete (the chunks are built in memory and written whole).
    complete_len: u64,
    /// The end of the header, definitions and run info: a file not longer holds no message.
    header_len: u64,
    /// A second handle on the file (for syncing, cutting back and removing), if it is one.
    file: Option<Arc<File>>,
    path: PathBuf,
    ids: ChannelIds,
    buf: Vec<u8>,
    chunk_interval_ns: u64,
    chunk_opened_ns: Option<u64>,
    messages: u64,
}

/// WriteOptions of every log: zstd chunks built in memory and written whole (a crash leaves
/// complete chunks, at most one partly written), no compression threads (the machine's cores
/// belong to the control loop).
pub(crate) fn write_options() -> WriteOptions {
    WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .profile(PROFILE)
        .library(format!(
            "asv-recorder {} / {}",
            env!("CARGO_PKG_VERSION"),
            mcap::LIBRARY_IDENTIFIER
        ))
        .disable_seeking(true)
        .compression_threads(0)
}

/// Adds the schema of `M` (its `.msg` text as is) and its channel; returns the channel id.
fn add_channel<M: LogMessage, W: Write + Seek>(
    mcap: &mut mcap::Writer<W>,
) -> Result<u16, mcap::McapError> {
    let schema_id = mcap.add_schema(M::SCHEMA_NAME, SCHEMA_ENCODING, M::SCHEMA.as_bytes())?;
    mcap.add_channel(schema_id, M::TOPIC, MESSAGE_ENCODING, &BTreeMap::new())
}

impl LogWriter<File> {
    /// Creates `path` (which must not exist) and writes the header, schemas, channels and run
    /// info. The file is written unbuffered: the MCAP writer hands it whole chunks. If the start
    /// cannot be written (a full disk), the file is removed again.
    pub fn create(path: &Path, info: &RunInfo, chunk_interval_s: f64) -> Result<Self, LogError> {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| LogError::io(path, "creating the log", e))?;
        let started = file
            .try_clone()
            .map_err(|e| LogError::io(path, "opening a second handle on the log", e))
            .and_then(|handle| {
                let mut w = Self::new(file, path, info, chunk_interval_s)?;
                w.file = Some(Arc::new(handle));
                Ok(w)
            });
        if started.is_err() {
            let _ = std::fs::remove_file(path);
        }
        started
    }

    /// Finishes the file (summary, index, footer) and syncs it to disk.
    pub fn finish(self) -> Result<u64, LogError> {
        let path = self.path.clone();
        let messages = self.messages;
        let file = self.finish_inner()?;
        file.sync_all()
            .map_err(|e| LogError::io(&path, "syncing the log", e))?;
        Ok(messages)
    }

    /// Finishes the file like [`LogWriter::finish`]; if the summary cannot be written, cuts
    /// the file back to its last complete record instead ([`LogWriter::abandon`]).
    pub fn close(mut self) -> Result<u64, (LogError, Abandoned)> {
        if let Err(e) = self.mcap.finish() {
            let err = LogError::write(&self.path, e);
            return Err((err, self.abandon()));
        }
        let (path, messages) = (self.path.clone(), self.messages);
        let file = self.mcap.into_inner().inner;
        let len = file.metadata().map(|m| m.len()).unwrap_or(0);
        file.sync_all().map_err(|e| {
            (
                LogError::io(&path, "syncing the log", e),
                Abandoned::Kept { bytes: len },
            )
        })?;
        Ok(messages)
    }

    /// The file's handle for `fdatasync` off the writing thread (shared, never written
    /// through).
    pub fn sync_handle(&self) -> Option<Arc<File>> {
        self.file.clone()
    }

    /// Gives up on the file after a failed write, without writing anything more: cuts it back
    /// to the end of its last complete record (a valid MCAP without summary), or removes it if
    /// no chunk of messages was complete.
    pub fn abandon(self) -> Abandoned {
        let (path, keep, header_len, file) = (
            self.path.clone(),
            self.complete_len,
            self.header_len,
            self.file.clone(),
        );
        // Takes the sink out without finishing (a failed writer is not finished on drop).
        drop(self.mcap.into_inner());
        if keep <= header_len {
            return match std::fs::remove_file(&path) {
                Ok(()) => Abandoned::Removed,
                Err(e) => Abandoned::LeftAsIs(format!("removing it: {e}")),
            };
        }
        match file.map(|f| f.set_len(keep)) {
            Some(Ok(())) => Abandoned::Kept { bytes: keep },
            Some(Err(e)) => Abandoned::LeftAsIs(format!("cutting it to {keep} bytes: {e}")),
            None => Abandoned::LeftAsIs("no file handle".to_owned()),
        }
    }
}

impl<W: Write + Seek> LogWriter<W> {
    /// Starts a log on `w`; `path` only names it in errors.
    pub fn new(w: W, path: &Path, info: &RunInfo, chunk_interval_s: f64) -> Result<Self, LogError> {
        let err = |e: mcap::McapError| LogError::write(path, e);
        let written = Arc::new(AtomicU64::new(0));
        let sink = Counted {
            inner: w,
            written: Arc::clone(&written),
        };
        let mut mcap = write_options().create(sink).map_err(err)?;
        let ids = ChannelIds {
            state: add_channel::<VesselState, _>(&mut mcap).map_err(err)?,
            pose: add_channel::<PoseStamped, _>(&mut mcap).map_err(err)?,
            command: add_channel::<ThrustCommand, _>(&mut mcap).map_err(err)?,
            reference: add_channel::<ReferenceMsg, _>(&mut mcap).map_err(err)?,
            events: add_channel::<Event, _>(&mut mcap).map_err(err)?,
            loop_stats: add_channel::<LoopStats, _>(&mut mcap).map_err(err)?,
            status: add_channel::<StatusMsg, _>(&mut mcap).map_err(err)?,
            operator: add_channel::<OperatorAuditMsg, _>(&mut mcap).map_err(err)?,
            settings: add_channel::<SettingsMsg, _>(&mut mcap).map_err(err)?,
        };
        // The metadata record closes the chunk holding schemas and channels, so a crash at any
        // later point leaves a file whose definitions and run info are complete.
        mcap.write_metadata(&info.to_metadata()).map_err(err)?;
        mcap.attach(&Attachment {
            log_time: info.start_wall_ns,
            create_time: info.start_wall_ns,
            name: CONFIG_ATTACHMENT.to_owned(),
            media_type: "application/toml".to_owned(),
            data: info.config_toml.as_bytes().into(),
        })
        .map_err(err)?;
        mcap.flush().map_err(err)?;
        let chunk_interval_ns = (chunk_interval_s.max(1e-3) * 1e9) as u64;
        let header_len = written.load(Ordering::Relaxed);
        Ok(Self {
            mcap,
            written,
            complete_len: header_len,
            header_len,
            file: None,
            path: path.to_owned(),
            ids,
            buf: Vec::with_capacity(512),
            chunk_interval_ns,
            chunk_opened_ns: None,
            messages: 0,
        })
    }

    /// The file's path (as given).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far (poses included).
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Bytes of the file up to the end of its last complete record (its size but for the
    /// chunk being built in memory).
    pub fn complete_len(&self) -> u64 {
        self.complete_len
    }

    /// The record boundary after a successful call.
    fn completed(&mut self) {
        self.complete_len = self.written.load(Ordering::Relaxed);
    }

    fn put<M: LogMessage>(
        &mut self,
        channel_id: u16,
        m: &M,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        m.encode(&mut self.buf);
        let header = MessageHeader {
            channel_id,
            // MCAP sequences are 32 bits: the sender's seq modulo 2^32.
            sequence: m.seq() as u32,
            log_time: log_time_ns,
            publish_time: m.publish_wall_ns(),
        };
        self.mcap
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| LogError::write(&self.path, e))?;
        self.completed();
        self.chunk_opened_ns.get_or_insert(now_mono_ns);
        self.messages += 1;
        Ok(())
    }

    /// Writes a state and its pose. `log_time_ns`: when the recorder received it (wall clock);
    /// `now_mono_ns`: the monotonic time, for the chunk interval.
    pub fn write_state(
        &mut self,
        s: &VesselState,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.state, s, log_time_ns, now_mono_ns)?;
        self.put(
            self.ids.pose,
            &PoseStamped::of_state(s),
            log_time_ns,
            now_mono_ns,
        )
    }

    pub fn write_command(
        &mut self,
        c: &ThrustCommand,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.command, c, log_time_ns, now_mono_ns)
    }

    pub fn write_reference(
        &mut self,
        r: &ReferenceMsg,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.reference, r, log_time_ns, now_mono_ns)
    }

    pub fn write_event(
        &mut self,
        e: &Event,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.events, e, log_time_ns, now_mono_ns)
    }

    pub fn write_loop_stats(
        &mut self,
        l: &LoopStats,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.loop_stats, l, log_time_ns, now_mono_ns)
    }

    pub fn write_status(
        &mut self,
        st: &StatusMsg,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.status, st, log_time_ns, now_mono_ns)
    }

    pub fn write_operator(
        &mut self,
        a: &OperatorAuditMsg,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.operator, a, log_time_ns, now_mono_ns)
    }

    pub fn write_settings(
        &mut self,
        s: &SettingsMsg,
        log_time_ns: u64,
        now_mono_ns: u64,
    ) -> Result<(), LogError> {
        self.put(self.ids.settings, s, log_time_ns, now_mono_ns)
    }

    /// Closes the open chunk if its first message is at least the chunk interval old at
    /// `now_mono_ns`. Returns whether it did.
    pub fn close_chunk_if_due(&mut self, now_mono_ns: u64) -> Result<bool, LogError> {
        match self.chunk_opened_ns {
            Some(t0) if now_mono_ns.saturating_sub(t0) >= self.chunk_interval_ns => {
                self.close_chunk()?;
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    /// Closes the open chunk (if any) and flushes it to the operating system.
    pub fn close_chunk(&mut self) -> Result<(), LogError> {
        self.mcap
            .flush()
            .map_err(|e| LogError::write(&self.path, e))?;
        self.completed();
        self.chunk_opened_ns = None;
        Ok(())
    }

    /// Finishes the file and hands back the underlying writer.
    pub fn finish_inner(mut self) -> Result<W, LogError> {
        self.mcap
            .finish()
            .map_err(|e| LogError::write(&self.path, e))?;
        Ok(self.mcap.into_inner().inner)
    }
}
