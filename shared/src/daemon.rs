//! Conventions every daemon and tool follows: one error type that decides the exit code.

use crate::config::ConfigError;
use crate::ipc::IpcError;

/// Why a daemon or tool stopped with a failure. Exit code 2 for [`DaemonError::Config`] and
/// [`DaemonError::Usage`], 1 for everything else.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration: exit code 2.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad command-line input other than the config: exit code 2.
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    /// Any other runtime failure, described.
    #[error("{0}")]
    Failed(String),
}

impl DaemonError {
    /// The process exit code for this failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::Usage(_) => 2,
            _ => 1,
        }
    }

    /// An I/O error with what was being done.
    pub fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            what: what.into(),
            source,
        }
    }
}

/// Environment variable that asks a daemon to announce readiness on stdout (set by `asv run`).
pub const READY_ENV: &str = "ASV_NOTIFY_READY";

/// Tells a supervisor that started this daemon with [`READY_ENV`] set that its IPC is up: one
/// line `READY <detail>` on stdout. Does nothing otherwise.
pub fn notify_ready(detail: &str) {
    if std::env::var_os(READY_ENV).is_some() {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "READY {detail}");
        let _ = out.flush();
    }
}
