//! The pure core of the ASV stack: the vessel model (SPEC §1), references and routes, control
//! metrics, operator requests and settings, and the configuration schema with its validation.
//!
//! No IPC, no network, no threads, no logging set-up: every process and every tool builds on
//! it, and a user can take the model and the laws' inputs without the daemons. The only I/O is
//! reading the text of a scenario — the config file and the route files it names
//! ([`config::Config::load`], [`operator::Route::load`]) — so that a config is validated in
//! one place, here, with its routes.

pub mod config;
pub mod metrics;
pub mod model;
pub mod operator;
pub mod reference;
pub mod thrusters;

pub use config::{Config, ConfigError, LawKind};
pub use model::{Mat3, Vec3, VesselModel};
