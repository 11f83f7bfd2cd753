//! The `asv` command's library: the in-process simulator, the launcher, the benchmarks and the
//! log tools ([`log`]).

pub mod bench;
pub mod cli;
pub mod ctl;
pub mod launcher;
pub mod log;
pub mod report;
pub mod sim;
