//! `asv-bridge` and `asv-shore`: the shore link over Zenoh, never in the loop.
//!
//! On the vessel, [`vessel`] reads the iceoryx2 topics as a plain (lossy) subscriber and
//! publishes decimated telemetry under `asv/<instance>/...` with the log's CDR payloads and the
//! ros2msg type name in the Zenoh encoding ([`keys`]); events go through a bounded, numbered
//! [`events::EventQueue`] that a shore can replay after a partition; operator requests arrive on
//! a queryable, authenticated by the gateway's token. On the shore, [`shore`] watches a fleet and
//! sends requests. Zenoh stays in this crate (docs/shore.md).

pub mod args;
pub mod error;
pub mod events;
pub mod keys;
pub mod session;
pub mod shore;
pub mod vessel;

pub use error::BridgeError;
