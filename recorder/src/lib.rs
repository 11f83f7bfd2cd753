//! The recorder daemon `asv-recorder` (MCAP writer) and the log tools behind `asv log`.
//!
//! - [`writer::LogWriter`] writes a log, [`reader::read_log`] reads one back into the message
//!   structs, [`recover::recover`] repairs a damaged one, [`stats::LogStats`] analyses one.
//! - [`format`] is the log format (topics, schemas, CDR layout); `docs/log-format.md`
//!   describes it for users.
//! - [`daemon`] is the recorder, [`tools`] the `asv log` commands.

pub mod cdr;
pub mod daemon;
mod error;
pub mod format;
pub mod reader;
pub mod recover;
pub mod replay;
pub mod resim;
pub mod seq;
pub mod stats;
pub mod tools;
pub mod writer;

pub use error::LogError;
pub use reader::{Log, read_log, read_log_bytes};
pub use recover::{RecoverReport, recover, recover_bytes};
pub use stats::LogStats;
pub use writer::{LogWriter, RunInfo};
