//! The summary `asv run` prints from the run's log.

use asv_shared::config::Config;
use asv_shared::DaemonError;

/// Prints the summary of the log at `path`.
pub fn print(path: &str, _cfg: &Config, _json: bool) -> Result<(), DaemonError> {
    println!("log: {path}");
    Ok(())
}
