//! Operator requests ([`asv_core::operator`]: the types, the grammar, the checks) with what
//! needs the IPC messages: their wire form ([`wire`]) and the HTTP API's JSON ([`json`]).

pub use asv_core::operator::*;

pub mod json;
pub mod wire;

pub use wire::{RequestWire, SettingsWire, Wire};
