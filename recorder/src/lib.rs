//! The recorder daemon `asv-recorder` (MCAP writer) and the log format.
//!
//! - [`writer::LogWriter`] writes a log, [`reader::read_log`] reads one back into the message
//!   structs, [`recover::recover`] repairs a damaged one, [`seq`] tracks sequence gaps.
//! - [`format`] is the log format (topics, schemas, CDR layout); `docs/log-format.md`
//!   describes it for users.
//! - [`daemon`] is the recorder. The tools that analyse logs (`asv log stats`, resim, replay,
//!   plot) are the `asv` crate's `log` module.

pub mod cdr;
pub mod daemon;
mod error;
pub mod format;
pub mod reader;
pub mod recover;
pub mod schema;
pub mod seq;
pub mod storage;
pub mod topics;
pub mod writer;

pub use error::{ChunkLimit, LogError};
pub use reader::{Log, read_log, read_log_bytes};
pub use recover::{RecoverReport, recover, recover_bytes};
pub use writer::{LogWriter, RunInfo};
