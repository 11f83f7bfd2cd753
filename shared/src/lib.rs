//! What the ASV processes share beyond the pure core ([`asv_core`], re-exported here under its
//! module names): the IPC message types and topics, the iceoryx2 wrapper, readiness and
//! watchdog notification, timing and real-time set-up, the daemons' common start-up, the
//! operator requests' wire and JSON forms, tokens and the command-line options.
//!
//! Depends on `asv-core` only of ours; every daemon and tool depends on it.

pub use asv_core::{config, metrics, model, reference, thrusters};

pub mod auth;
pub mod cli;
pub mod daemon;
pub mod estimation;
pub mod ipc;
pub mod messages;
pub mod notify;
pub mod operator;
pub mod timing;

pub use config::{Config, ConfigError, LawKind};
pub use daemon::DaemonError;
pub use model::{Mat3, Vec3, VesselModel};
