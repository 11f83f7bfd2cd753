//! The `asv` command's library: the in-process simulator, the launcher, the benchmarks (loop and gateway) and the
//! log tools ([`log`]).

pub mod bench;
pub mod cli;
pub mod ctl;
pub mod gateway_bench;
pub mod hostile_bench;
pub mod launcher;
pub mod log;
pub mod report;
pub mod sim;
pub mod soak_bench;
pub mod tune;
