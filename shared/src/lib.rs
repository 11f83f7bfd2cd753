//! What every ASV process agrees on: the vessel model, reference trajectories, the
//! configuration schema, control metrics, the IPC message types and topics, and timing.
//!
//! Depends on nothing of ours; every other crate depends on it.

pub mod auth;
pub mod cli;
pub mod config;
pub mod daemon;
pub mod estimation;
pub mod ipc;
pub mod messages;
pub mod metrics;
pub mod model;
pub mod notify;
pub mod operator;
pub mod reference;
pub mod timing;

pub use config::{Config, ConfigError, LawKind};
pub use daemon::DaemonError;
pub use model::{Mat3, Vec3, VesselModel};
