//! The gateway's one error type.

use asv_shared::ConfigError;
use asv_shared::ipc::IpcError;

/// Why the gateway could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// An address option is not `host:port`.
    #[error("{option}: {value:?} is not an IP address and port (e.g. 127.0.0.1:7070)")]
    Address { option: &'static str, value: String },
    /// A non-loopback address with no token configured.
    #[error(
        "refusing to listen on {addr} (not loopback) with no token: set gateway.token_file or \
         ASV_GATEWAY_TOKEN"
    )]
    NoTokenOffLoopback { addr: std::net::SocketAddr },
    /// The token file is unusable.
    #[error("token file {path}: {reason}")]
    TokenFile { path: String, reason: String },
    /// Binding or serving a socket failed.
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    /// The Foxglove server failed.
    #[error("Foxglove live view: {0}")]
    Foxglove(#[from] foxglove::FoxgloveError),
    /// The IPC side failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// `ASV_GATEWAY_FAULT` is set to something other than `http@S` or `ws@S`.
    #[error("ASV_GATEWAY_FAULT={value:?}: expected http@SECONDS or ws@SECONDS (0 to 3600)")]
    Fault { value: String },
    /// The sd_notify environment is unusable.
    #[error(transparent)]
    Notify(#[from] asv_shared::notify::NotifyError),
}

impl GatewayError {
    /// Process exit code: 2 for configuration and usage errors, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_)
            | Self::Address { .. }
            | Self::NoTokenOffLoopback { .. }
            | Self::TokenFile { .. }
            | Self::Fault { .. } => 2,
            _ => 1,
        }
    }
}
