//! The one error type of the log crate.

use std::path::{Path, PathBuf};

use asv_shared::DaemonError;

/// Why a log could not be written, read, recovered or analysed. Every reading error names the
/// file; none of them is ever a panic.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be opened, read, created or written.
    #[error("{path}: {what}: {source}")]
    Io {
        path: PathBuf,
        what: &'static str,
        source: std::io::Error,
    },
    /// The file has no bytes at all.
    #[error("{path}: the file is empty (not an MCAP log)")]
    Empty { path: PathBuf },
    /// The file does not start with the MCAP magic bytes.
    #[error("{path}: not an MCAP file (bad magic bytes at the start)")]
    NotMcap { path: PathBuf },
    /// The file ends before its footer: the recorder was killed, or the copy is incomplete.
    #[error("{path}: truncated MCAP ({detail}); `asv log recover` rewrites what is complete")]
    Truncated { path: PathBuf, detail: String },
    /// A record is malformed: bad length, bad CRC, undecodable compression, conflicting
    /// definitions.
    #[error("{path}: corrupted MCAP: {detail}")]
    Corrupt { path: PathBuf, detail: String },
    /// A chunk declares more decoded data than a log of the recorder can hold; refused before
    /// it is decompressed (see [`crate::reader::CHUNK_LIMIT`] and
    /// [`crate::reader::INFLATION_LIMIT`]).
    #[error(
        "{path}: chunk at byte {offset} refused: it declares {uncompressed_size} bytes uncompressed from {compressed_size} compressed, {limit} (the recorder's chunks hold about 1 MiB and inflate at most about 8 times)"
    )]
    ChunkTooLarge {
        path: PathBuf,
        /// Where the chunk record starts in the file.
        offset: u64,
        /// The chunk's declared uncompressed size, bytes.
        uncompressed_size: u64,
        /// Its compressed size, bytes.
        compressed_size: u64,
        /// Which limit it is over.
        limit: ChunkLimit,
    },
    /// A message does not decode with its schema (or the schema is not the one expected on
    /// that topic).
    #[error("{path}: {topic} message {index}: {reason}")]
    Decode {
        path: PathBuf,
        topic: String,
        index: u64,
        reason: String,
    },
    /// The MCAP library refused a write.
    #[error("{path}: writing MCAP: {source}")]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
    /// The log directory's filesystem has less free space than `recorder.min_free_mb`.
    #[error(
        "{dir}: only {free_mb:.1} MiB free, below recorder.min_free_mb = {min_free_mb} MiB; free some space or lower the floor"
    )]
    LowDisk {
        dir: PathBuf,
        free_mb: f64,
        min_free_mb: f64,
    },
    /// IPC failed (replay).
    #[error(transparent)]
    Ipc(#[from] asv_shared::ipc::IpcError),
    /// A request that cannot be carried out (bad option value, nothing to do).
    #[error("{0}")]
    Invalid(String),
    /// A reader's caller ended it early: returned by a [`crate::reader::scan`] message
    /// callback to stop the scan there (replay on SIGINT/SIGTERM). Not a fault of the log; the
    /// caller that returned it handles it.
    #[error("stopped before the end of the log")]
    Stopped,
}

/// The limit a refused chunk is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkLimit {
    /// More than [`crate::reader::CHUNK_LIMIT`] bytes uncompressed.
    Size,
    /// More than [`crate::reader::INFLATION_LIMIT`] uncompressed bytes per compressed byte.
    Inflation,
}

impl std::fmt::Display for ChunkLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use crate::reader::{CHUNK_LIMIT, INFLATION_LIMIT};
        match self {
            Self::Size => write!(f, "over the limit of {} MiB", CHUNK_LIMIT >> 20),
            Self::Inflation => write!(
                f,
                "inflating more than {INFLATION_LIMIT} times (the limit, with {} bytes of slack)",
                crate::reader::INFLATION_SLACK
            ),
        }
    }
}

impl LogError {
    pub(crate) fn io(path: &Path, what: &'static str, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            what,
            source,
        }
    }

    pub(crate) fn write(path: &Path, source: mcap::McapError) -> Self {
        match source {
            mcap::McapError::Io(e) => Self::Io {
                path: path.to_owned(),
                what: "writing",
                source: e,
            },
            source => Self::Write {
                path: path.to_owned(),
                source,
            },
        }
    }
}

impl From<LogError> for DaemonError {
    fn from(e: LogError) -> Self {
        match e {
            LogError::Invalid(msg) => DaemonError::Usage(msg),
            LogError::Ipc(e) => DaemonError::Ipc(e),
            e => DaemonError::log(e),
        }
    }
}
