//! The log tools behind `asv log`, the `asv run` summary and the loop analysis of
//! `asv bench loop`: everything that analyses a log (or the messages of a run) lives here. The
//! log format itself — writing, reading, recovering, sequence tracking — is the recorder's
//! (`asv_recorder`).
//!
//! - [`stats::LogStats`]: counts, loss, timing and tracking metrics of a log (`asv log stats`).
//! - [`resim::resim`]: a control law re-run over a log's states (`asv log resim`).
//! - [`replay::replay`]: a log republished over IPC on its schedule (`asv log replay`).
//! - [`plot`]: the paper's figures (`asv log plot`, `asv sim --plot`).
//! - [`summary`]: what `asv run` prints at the end.
//! - [`loops`]: loop timing from the states and commands of a live run.
//! - [`pairing`]: the one pairing of commands with the states they answer;
//!   [`Percentiles`]: the one order-statistics type.
//! - [`inputs`]: the files of one run, in order (`stats` and `plot` take several);
//!   [`stream`]: a log read message by message, in passes (`stats`, `resim`, `plot` and the
//!   `asv run` summary).
//! - [`LogCommand`] and [`run`]: the `asv log` command line.

mod command;
pub mod disturbance;
pub mod inputs;
pub mod loops;
pub mod pairing;
pub mod percentiles;
pub mod plot;
pub mod replay;
pub mod resim;
pub mod stats;
pub mod stream;
pub mod summary;

pub use command::{LogCommand, run};
pub use loops::{LoopAnalysis, analyse};
pub use percentiles::Percentiles;
pub use stats::LogStats;
