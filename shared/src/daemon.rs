//! Conventions every daemon and tool follows: one error type that decides the exit code.

use std::process::ExitStatus;
use std::time::Duration;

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
    /// IPC failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A file or process operation failed; `what` says which.
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    /// A report could not be serialised as JSON.
    #[error("serialising JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A log could not be read, written or analysed (the log crate's own error, kept as the
    /// source: this crate cannot name its type).
    #[error(transparent)]
    Log(Box<dyn std::error::Error + Send + Sync + 'static>),
    /// A log holds none of the messages a tool needs (`subject` names the log or run, `topic`
    /// the missing messages).
    #[error("{subject}: the log has no {topic} messages: nothing to {action}")]
    NoData {
        subject: String,
        topic: &'static str,
        action: &'static str,
    },
    /// A figure could not be drawn or encoded (the plotting backend's error as the source).
    #[error("drawing {figure}: {source}")]
    Render {
        figure: String,
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// Re-simulating a log did not reproduce its recorded commands; `detail` names the first
    /// difference.
    #[error("{log}: {differing} of {steps} commands not reproduced; first: {detail}")]
    NotReproduced {
        log: std::path::PathBuf,
        differing: u64,
        steps: u64,
        detail: String,
    },
    /// A child process (`asv run`'s daemons, a benchmark's peer) exited before announcing
    /// readiness.
    #[error("{name} exited during start-up ({status})")]
    ChildExitedEarly { name: String, status: ExitStatus },
    /// A child process did not announce readiness within `waited` (it was killed).
    #[error("{name} did not become ready within {waited:?}{}", killed_status(.status))]
    ChildNotReady {
        name: String,
        waited: Duration,
        status: Option<ExitStatus>,
    },
    /// The readiness/watchdog settings in the environment are unusable.
    #[error(transparent)]
    Notify(#[from] crate::notify::NotifyError),
    /// A child process ended with a failure.
    #[error("{name} ended with {status}")]
    ChildFailed { name: String, status: ExitStatus },
    /// A benchmark could not measure what it was asked to (`--strict`).
    #[error("{0}")]
    Incomplete(String),
    /// A child process did not finish its run within `waited` (it was stopped).
    #[error("{name} did not finish its run within {waited:?}")]
    ChildTimedOut { name: String, waited: Duration },
}

fn killed_status(status: &Option<ExitStatus>) -> String {
    status.map_or_else(String::new, |s| format!(" ({s})"))
}

impl DaemonError {
    /// The process exit code for this failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::Usage(_) => 2,
            _ => 1,
        }
    }

    /// A failure of the log crate, kept as the source.
    pub fn log(source: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Log(Box::new(source))
    }

    /// An I/O error with what was being done.
    pub fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            what: what.into(),
            source,
        }
    }
}

/// The process names of the three daemons: their binaries, what `ps -o comm`, `top` and the
/// journal show (at most 15 bytes, the kernel's limit for a thread name).
pub mod process_name {
    pub const PLANT: &str = "asv-plant";
    pub const CONTROLLER: &str = "asv-controller";
    pub const RECORDER: &str = "asv-recorder";
}

/// Sets the calling thread's name, which for the main thread is the process name (`comm`) that
/// `ps`, `top` and the journal show; threads started later inherit it. Longer names are cut to
/// 15 bytes by the kernel; a name with a NUL byte is ignored.
pub fn set_process_name(name: &str) {
    if let Ok(name) = std::ffi::CString::new(name) {
        // SAFETY: PR_SET_NAME reads a NUL-terminated string, which `name` is, for the call.
        unsafe { libc::prctl(libc::PR_SET_NAME, name.as_ptr() as libc::c_ulong, 0, 0, 0) };
    }
}

/// Environment variable that asks a daemon to announce readiness on stdout (set by `asv run`).
pub const READY_ENV: &str = "ASV_NOTIFY_READY";

/// Tells the supervisor that this process is ready: the `READY=1` datagram of the sd_notify
/// protocol when `$NOTIFY_SOCKET` is set (see [`crate::notify`]), and the line `READY <detail>`
/// on stdout when [`READY_ENV`] is. For helpers without a loop of their own; the daemons keep a
/// [`crate::notify::Heartbeat`] and beat it from their loop.
pub fn notify_ready(detail: &str) {
    match crate::notify::Heartbeat::from_env(detail, detail) {
        Ok(heartbeat) => heartbeat.beat(crate::timing::mono_ns()),
        Err(e) => tracing::warn!("{e}"),
    }
}
