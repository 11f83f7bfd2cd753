//! `asv-gateway`: the network face of a running system, never in the loop. A blocking thread
//! reads the iceoryx2 topics as a plain subscriber ([`bus`]) into a shared [`hub::Hub`] and the
//! Foxglove live view ([`live`]); an axum HTTP API ([`http`]) serves status, events and
//! Prometheus metrics from the hub and forwards operator requests to the plant through a
//! dedicated request-response thread ([`rpc`]). Everything network-facing runs on one tokio
//! current-thread runtime; a watchdog thread ([`watchdog`]) pings the supervisor only while
//! both servers answer and the bus thread runs.

pub mod args;
pub mod auth;
pub mod bus;
pub mod error;
pub mod http;
pub mod hub;
pub mod live;
pub mod rpc;
pub mod run;
pub mod watchdog;

pub use error::GatewayError;
