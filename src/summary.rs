//! The summary `asv run` prints at the end, from the run's own log: SPEC §5 metrics next to
//! `asv sim` on the same config, deadline misses, and state-to-command latency.

use std::path::Path;

use asv_recorder::{read_log, LogStats};
use asv_shared::config::Config;
use asv_shared::metrics::Metrics;
use asv_shared::DaemonError;
use serde::Serialize;

/// What `asv run --json` prints.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    pub log: String,
    pub stats: LogStats,
    /// `asv sim` on the same config, for comparison.
    pub sim: Metrics,
}

/// Reads the log at `path` and summarises it.
pub fn summarise(path: &Path, cfg: &Config) -> Result<RunSummary, DaemonError> {
    let log = read_log(path).map_err(|e| DaemonError::Failed(format!("reading the run's log {}: {e}", path.display())))?;
    Ok(RunSummary { log: path.display().to_string(), stats: LogStats::compute(&log), sim: crate::sim::simulate(cfg).metrics })
}

/// Prints the summary of the log at `path`, as text or JSON on stdout.
pub fn print(path: &str, cfg: &Config, json: bool) -> Result<(), DaemonError> {
    let s = summarise(Path::new(path), cfg)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&s).map_err(|e| DaemonError::Failed(e.to_string()))?);
        return Ok(());
    }
    println!("log: {}", s.log);
    print!("{}", s.stats.to_text());
    if let Some(m) = &s.stats.tracking {
        println!();
        print!("{}", crate::report::metrics_table(&format!("{} (this run vs asv sim)", cfg.name), &[("this run", *m), ("asv sim", s.sim)]));
    }
    Ok(())
}
