//! The summary `asv run` prints at the end, from the run's own log: SPEC §5 metrics beside
//! `asv sim` on the same config, timing and deadline misses, each daemon's live loop statistics,
//! and the warnings and errors the daemons reported.

use std::path::Path;

use asv_recorder::Log;
use asv_shared::DaemonError;
use asv_shared::config::Config;
use asv_shared::messages::{Severity, Source};
use asv_shared::metrics::Metrics;
use serde::Serialize;

use super::inputs::{read_recorder_run, subject};
use super::stats::LogStats;

/// One daemon's `/asv/loop_stats` reports over the run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DaemonLoop {
    pub reports: u64,
    pub iterations: u64,
    /// Worst period and execution time of any window (µs).
    pub period_max_us: f64,
    pub exec_max_us: f64,
    /// Worst per-window p99 of the execution time (µs).
    pub exec_p99_max_us: f64,
    /// Totals at the last report.
    pub deadline_misses: u64,
    pub overruns: u64,
}

/// What `asv run --json` prints.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    /// The run's log: its first file, and how many follow.
    pub log: String,
    /// Every file summarised, in order.
    pub files: Vec<String>,
    /// Files of the run that end without a summary (cut back after a write failure): not
    /// summarised; `asv log recover` reads them.
    pub cut_back: Vec<String>,
    pub stats: LogStats,
    /// `asv sim` on the same config, for comparison.
    pub sim: Metrics,
    /// Live loop statistics per daemon ("plant", "controller").
    pub loops: Vec<(String, DaemonLoop)>,
    /// Warnings and errors the daemons published, as "source: text".
    pub warnings: Vec<String>,
}

fn loops(log: &Log) -> Vec<(String, DaemonLoop)> {
    let us = |ns: u64| ns as f64 / 1e3;
    [Source::Plant, Source::Controller]
        .into_iter()
        .filter_map(|src| {
            let reports: Vec<_> = log
                .loop_stats
                .iter()
                .filter(|s| s.source == src as u32)
                .collect();
            let last = reports.last()?;
            let l = DaemonLoop {
                reports: reports.len() as u64,
                iterations: reports.iter().map(|s| u64::from(s.iterations)).sum(),
                period_max_us: us(reports.iter().map(|s| s.period_max_ns).max().unwrap_or(0)),
                exec_max_us: us(reports.iter().map(|s| s.exec_max_ns).max().unwrap_or(0)),
                exec_p99_max_us: us(reports.iter().map(|s| s.exec_p99_ns).max().unwrap_or(0)),
                deadline_misses: last.deadline_misses,
                overruns: last.overruns,
            };
            Some((src.name().to_owned(), l))
        })
        .collect()
}

/// Summarises the recorder run whose first file is `first`: all its files, as one run (a
/// recorder that split its log wrote several). Files cut back after a write failure are
/// named, not read; an error if no file of the run is readable as it is.
pub fn summarise(first: &Path, cfg: &Config) -> Result<RunSummary, DaemonError> {
    let (run, cut_back) = read_recorder_run(first, &cfg.runtime.instance)?;
    let cut_back: Vec<String> = cut_back.iter().map(|p| p.display().to_string()).collect();
    let Some((log, files)) = run else {
        return Err(DaemonError::Usage(format!(
            "no log of the run is complete: {} end(s) without a summary (cut back after a write failure, or the recorder was killed); `asv log recover FILE OUT` makes a file readable",
            cut_back.join(", ")
        )));
    };
    let warnings = log
        .events
        .iter()
        .filter(|e| e.severity >= Severity::Warning as u32)
        .map(|e| {
            format!(
                "{}: {}",
                Source::from_u32(e.source).map_or("?", Source::name),
                e.text()
            )
        })
        .collect();
    let stats = LogStats::compute(&log);
    // Simulate what ran: a run stopped early, or run until stopped (duration 0), is compared
    // over the plant time it covered.
    let mut sim_cfg = cfg.clone();
    // (A run until stopped has no configured length: duration_s = 0 would simulate forever.)
    let covered_s = stats.duration_s + cfg.control_period_s();
    sim_cfg.duration_s = if cfg.until_stopped() {
        covered_s
    } else {
        covered_s.min(cfg.duration_s)
    };
    Ok(RunSummary {
        log: subject(&files),
        files: files.iter().map(|p| p.display().to_string()).collect(),
        cut_back,
        stats,
        sim: crate::sim::simulate(&sim_cfg).metrics,
        loops: loops(&log),
        warnings,
    })
}

/// Prints the summary of the log at `path`, as text or JSON on stdout.
pub fn print(path: &str, cfg: &Config, json: bool) -> Result<(), DaemonError> {
    let s = summarise(Path::new(path), cfg)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!("log: {}", s.log);
    for f in &s.cut_back {
        println!(
            "not summarised (cut back after a write failure; `asv log recover` reads it): {f}"
        );
    }
    print!("{}", s.stats.to_text());
    println!(
        "\nlive loop statistics        reports  iterations  period max µs  exec max µs  exec p99 max µs  misses  overruns"
    );
    for (name, l) in &s.loops {
        println!(
            "{name:<27} {:>8} {:>11} {:>14.1} {:>12.1} {:>16.1} {:>7} {:>9}",
            l.reports,
            l.iterations,
            l.period_max_us,
            l.exec_max_us,
            l.exec_p99_max_us,
            l.deadline_misses,
            l.overruns
        );
    }
    if !s.warnings.is_empty() {
        println!("\nwarnings and errors reported by the daemons:");
        for w in &s.warnings {
            println!("  {w}");
        }
    }
    if let Some(m) = &s.stats.tracking {
        println!();
        print!(
            "{}",
            crate::report::metrics_table(
                &format!("{} (this run vs asv sim)", cfg.name),
                &[("this run", *m), ("asv sim", s.sim)]
            )
        );
    }
    Ok(())
}
