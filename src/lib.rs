//! The `asv` command's library: the in-process simulator, the launcher and the tools.

pub mod bench;
pub mod cli;
pub mod launcher;
pub mod loop_analysis;
pub mod plot;
pub mod report;
pub mod sim;
pub mod summary;
