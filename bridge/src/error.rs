//! The bridge's one error type.

use asv_shared::ConfigError;
use asv_shared::auth::TokenError;
use asv_shared::ipc::IpcError;

/// Why the bridge or the shore tool could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The token file is unusable.
    #[error(transparent)]
    Token(#[from] TokenError),
    /// A name that cannot be one chunk of a Zenoh key.
    #[error(
        "{what} {name:?} cannot name a vessel in the Zenoh key space (1-64 characters of \
         A-Z a-z 0-9 - _ .); set shore.instance"
    )]
    Instance { what: &'static str, name: String },
    /// An endpoint option is not a Zenoh endpoint.
    #[error("{option}: {value:?} is not a Zenoh endpoint (tcp/HOST:PORT or udp/HOST:PORT)")]
    Endpoint { option: &'static str, value: String },
    /// A command-line request the shore cannot express.
    #[error("request {words:?}: {reason}")]
    Request { words: String, reason: String },
    /// Zenoh refused something.
    #[error("zenoh: {what}: {source}")]
    Zenoh { what: String, source: zenoh::Error },
    /// No vessel answered a request in time.
    #[error("no answer from vessel {vessel:?} within {timeout_s} s (is its asv-bridge reachable?)")]
    NoAnswer { vessel: String, timeout_s: f64 },
    /// The vessel refused a request.
    #[error("vessel {vessel:?} refused the request: {reason}")]
    Refused { vessel: String, reason: String },
    /// A file or thread operation failed.
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    /// Writing the shore's MCAP failed.
    #[error("recording {path}: {reason}")]
    Record { path: String, reason: String },
    /// The IPC side failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The sd_notify environment is unusable.
    #[error(transparent)]
    Notify(#[from] asv_shared::notify::NotifyError),
}

impl BridgeError {
    /// Process exit code: 2 for configuration and usage errors, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_)
            | Self::Token(_)
            | Self::Instance { .. }
            | Self::Endpoint { .. }
            | Self::Request { .. } => 2,
            _ => 1,
        }
    }

    /// A Zenoh failure while doing `what`.
    pub fn zenoh(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> Self {
        let what = what.into();
        move |source| Self::Zenoh { what, source }
    }

    /// An I/O failure while doing `what`.
    pub fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| Self::Io { what, source }
    }
}
