//! The summary `asv run` prints at the end, from the run's own log: SPEC §5 metrics beside
//! `asv sim` on the same config, timing and deadline misses, each daemon's live loop statistics,
//! and the warnings and errors the daemons reported.

use std::path::Path;

use asv_recorder::reader::Payload;
use asv_shared::DaemonError;
use asv_shared::config::Config;
use asv_shared::messages::{Severity, Source};
use asv_shared::metrics::Metrics;
use serde::Serialize;

use super::inputs::{recorder_run, subject};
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

/// Warnings kept in the summary; the rest are counted (`warnings_more` in JSON, "... N more"
/// in the text), as the lists of [`LogStats`] are.
pub const WARNINGS_MAX: usize = super::stats::LIST_MAX;

fn is_zero(n: &u64) -> bool {
    *n == 0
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
    /// Warnings and errors the daemons published, as "source: text" (the first
    /// [`WARNINGS_MAX`]).
    pub warnings: Vec<String>,
    /// Warnings beyond the first [`WARNINGS_MAX`] (omitted when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub warnings_more: u64,
}

/// One daemon's loop statistics, folded report by report.
#[derive(Default)]
struct LoopFold {
    reports: u64,
    iterations: u64,
    period_max_ns: u64,
    exec_max_ns: u64,
    exec_p99_max_ns: u64,
    last: Option<(u64, u64)>,
}

/// What the summary makes of the messages besides the statistics, in one pass.
#[derive(Default)]
struct Fold {
    /// Plant, controller.
    loops: [LoopFold; 2],
    warnings: Vec<String>,
    warnings_more: u64,
}

const LOOP_SOURCES: [Source; 2] = [Source::Plant, Source::Controller];

impl Fold {
    fn add(&mut self, m: &Payload) {
        match m {
            Payload::LoopStats(s) => {
                if let Some(i) = LOOP_SOURCES.iter().position(|&src| s.source == src as u32) {
                    let l = &mut self.loops[i];
                    l.reports += 1;
                    l.iterations += u64::from(s.iterations);
                    l.period_max_ns = l.period_max_ns.max(s.period_max_ns);
                    l.exec_max_ns = l.exec_max_ns.max(s.exec_max_ns);
                    l.exec_p99_max_ns = l.exec_p99_max_ns.max(s.exec_p99_ns);
                    l.last = Some((s.deadline_misses, s.overruns));
                }
            }
            Payload::Event(e) if e.severity >= Severity::Warning as u32 => {
                if self.warnings.len() < WARNINGS_MAX {
                    self.warnings.push(format!(
                        "{}: {}",
                        Source::from_u32(e.source).map_or("?", Source::name),
                        e.text()
                    ));
                } else {
                    self.warnings_more += 1;
                }
            }
            _ => {}
        }
    }

    fn loops(&self) -> Vec<(String, DaemonLoop)> {
        let us = |ns: u64| ns as f64 / 1e3;
        LOOP_SOURCES
            .iter()
            .zip(&self.loops)
            .filter_map(|(src, l)| {
                let (deadline_misses, overruns) = l.last?;
                let d = DaemonLoop {
                    reports: l.reports,
                    iterations: l.iterations,
                    period_max_us: us(l.period_max_ns),
                    exec_max_us: us(l.exec_max_ns),
                    exec_p99_max_us: us(l.exec_p99_max_ns),
                    deadline_misses,
                    overruns,
                };
                Some((src.name().to_owned(), d))
            })
            .collect()
    }
}

/// Summarises the recorder run whose first file is `first`: all its files, as one run (a
/// recorder that split its log wrote several), read message by message (memory does not grow
/// with the run: [`LogStats::of_files`], the loop figures folded as they come, the warnings
/// capped). Files cut back after a write failure are named, not read; an error if no file of
/// the run is readable as it is.
pub fn summarise(first: &Path, cfg: &Config) -> Result<RunSummary, DaemonError> {
    let (files, cut_back) = recorder_run(first, &cfg.runtime.instance)?;
    let cut_back: Vec<String> = cut_back.iter().map(|p| p.display().to_string()).collect();
    if files.is_empty() {
        return Err(DaemonError::Usage(format!(
            "no log of the run is complete: {} end(s) without a summary (cut back after a write failure, or the recorder was killed); `asv log recover FILE OUT` makes a file readable",
            cut_back.join(", ")
        )));
    }
    let mut fold = Fold::default();
    let stats = LogStats::of_files_also(&files, &mut |m| fold.add(m))?;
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
        sim: crate::sim::simulate_metrics(&sim_cfg),
        loops: fold.loops(),
        warnings: fold.warnings,
        warnings_more: fold.warnings_more,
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
        if s.warnings_more > 0 {
            println!("  ... {} more", s.warnings_more);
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
