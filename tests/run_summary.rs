//! The `asv run` summary (`asv::log::summary::summarise`) of a run whose recorder split its log
//! over several files and was restarted: the files of each recorder run in part order, the same
//! statistics as the whole log read at once, the live loop figures and the warnings (capped),
//! in memory that does not grow with the run.

#[path = "common/long_log.rs"]
mod long_log;
#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use std::path::{Path, PathBuf};

use asv::log::LogStats;
use asv::log::summary::{RunSummary, WARNINGS_MAX, summarise};
use asv_recorder::storage::log_file_path;
use asv_recorder::{Log, LogWriter, read_log};
use asv_shared::config::Config;
use synthetic::*;

/// What the ignored `child` test does: `write:DIR:TICKS:PARTS` or `summarise:FIRST:OUT`.
const CHILD_ENV: &str = "ASV_TEST_RUN_SUMMARY";

/// Writes `ticks` synthetic ticks ([`write_ticks`]: states, commands, references, a
/// warning every 100 ticks, loop statistics every 50) as one recorder run started at
/// `start_wall_ns`, split into `parts` files named as the recorder names them; returns them.
fn write_parts(dir: &Path, start_wall_ns: u64, ticks: u64, parts: u64) -> Vec<PathBuf> {
    let per_part = ticks.div_ceil(parts);
    let mut files = Vec::new();
    for p in 0..parts {
        let file_start = start_wall_ns + p * per_part * PERIOD_NS;
        let path = log_file_path(dir, file_start, "asv");
        let mut run = info();
        run.start_wall_ns = start_wall_ns;
        run.part = u32::try_from(p).expect("part");
        let mut w = LogWriter::create(&path, &run, 1.0).expect("create");
        write_ticks(
            &mut w,
            p * per_part..((p + 1) * per_part).min(ticks),
            1000,
            &[],
        );
        w.finish().expect("finish");
        files.push(path);
    }
    files
}

/// The configuration the summaries compare with (the synthetic run's: the paper scenario).
fn config() -> Config {
    Config::paper()
}

/// The files `files` read whole and joined (the way the summary read them before).
fn joined(files: &[PathBuf]) -> Log {
    let mut all = Log::default();
    for f in files {
        let log = read_log(f).expect("read");
        all.states.extend(log.states);
        all.commands.extend(log.commands);
        all.references.extend(log.references);
        all.events.extend(log.events);
        all.loop_stats.extend(log.loop_stats);
        all.operator.extend(log.operator);
        all.config_toml = all.config_toml.or(log.config_toml);
        all.version = all.version.or(log.version);
        all.info = all.info.or(log.info);
        for (topic, n) in log.topic_counts {
            *all.topic_counts.entry(topic).or_default() += n;
        }
    }
    all
}

fn check_loops(s: &RunSummary, loop_reports: u64) {
    // Loop statistics alternate plant, controller (synthetic::loop_stats).
    let names: Vec<&str> = s.loops.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["plant", "controller"]);
    for (k, (_, l)) in s.loops.iter().enumerate() {
        assert_eq!(
            l.reports,
            loop_reports / 2 + (k == 0) as u64 * (loop_reports % 2)
        );
        assert_eq!(l.iterations, 100 * l.reports);
        assert_eq!(
            (l.period_max_us, l.exec_max_us, l.exec_p99_max_us),
            (0.003, 0.007, 0.008)
        );
        assert_eq!((l.deadline_misses, l.overruns), (12, 13));
    }
}

#[test]
fn a_split_and_restarted_run_is_summarised_as_read_whole() {
    let dir = Scratch::new("summary");
    // A recorder run of 3 files, a later one (the recorder restarted) of 2, and a file cut
    // back (no footer) between them; files before the first are not the run's.
    let before = write_parts(dir.0.as_path(), T0_WALL - 1_000_000_000_000, 300, 1);
    let first = write_parts(dir.0.as_path(), T0_WALL, 3000, 3);
    let cut = log_file_path(dir.0.as_path(), T0_WALL + 40_000_000_000, "asv");
    let bytes = std::fs::read(&first[1]).expect("read");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let second = write_parts(dir.0.as_path(), T0_WALL + 50_000_000_000, 1200, 2);
    assert!(before[0] < first[0]);

    let s = summarise(&first[0], &config()).expect("summary");
    let run: Vec<PathBuf> = first.iter().chain(&second).cloned().collect();
    let names: Vec<String> = run.iter().map(|p| p.display().to_string()).collect();
    assert_eq!(s.files, names);
    assert_eq!(s.cut_back, [cut.display().to_string()]);
    // The statistics, as over the files read whole and joined.
    let whole = joined(&run);
    assert_eq!(
        serde_json::to_string(&s.stats).expect("json"),
        serde_json::to_string(&LogStats::compute(&whole)).expect("json")
    );
    // The second recorder run starts the synthetic seqs again: a plant restart.
    assert!(
        s.stats
            .notes
            .iter()
            .any(|n| n.contains("restarted 1 times"))
    );
    check_loops(&s, whole.loop_stats.len() as u64);
    let warnings: Vec<String> = whole
        .events
        .iter()
        .map(|e| format!("plant: {}", e.text()))
        .collect();
    assert_eq!(warnings.len(), 30 + 12);
    assert_eq!(s.warnings, warnings);
    assert_eq!(s.warnings_more, 0);
    // The comparison simulation without its trajectory: the same metrics.
    let mut cfg = config();
    cfg.duration_s = 5.0;
    assert_eq!(
        asv::sim::simulate_metrics(&cfg),
        asv::sim::simulate(&cfg).metrics
    );

    // Nothing finished: an error naming the file cut back.
    let lone = Scratch::new("summary-cut");
    let only = log_file_path(lone.0.as_path(), T0_WALL, "asv");
    std::fs::write(&only, &bytes[..bytes.len() / 2]).expect("write");
    let e = summarise(&only, &config()).expect_err("nothing complete");
    assert!(
        e.to_string().contains("no log of the run is complete"),
        "{e}"
    );
}

/// Not a test: the child of [`a_long_run_is_summarised_in_bounded_memory`].
#[test]
#[ignore = "helper: does what ASV_TEST_RUN_SUMMARY says"]
fn child() {
    let Ok(what) = std::env::var(CHILD_ENV) else {
        return;
    };
    let parts: Vec<&str> = what.split(':').collect();
    match parts[..] {
        ["write", dir, ticks, n] => {
            let ticks = ticks.parse().expect("ticks");
            write_parts(Path::new(dir), T0_WALL, ticks, n.parse().expect("parts"));
        }
        ["summarise", first, out] => {
            let s = summarise(Path::new(first), &config()).expect("summary");
            std::fs::write(out, serde_json::to_string(&s).expect("json")).expect("write");
        }
        _ => panic!("{CHILD_ENV}={what}"),
    }
}

/// Runs this test binary's `child` with `what`: its peak resident memory (KiB, `ru_maxrss`
/// from `wait4`).
fn run_child(what: &str) -> u64 {
    let child = std::process::Command::new(std::env::current_exe().expect("test binary"))
        .args(["--ignored", "--exact", "child", "--quiet"])
        .env(CHILD_ENV, what)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    long_log::reap(child, &format!("child {what}"))
}

/// 10^6 ticks in 4 files (about 240 MB; the summary read them whole, about 3 times that):
/// summarised within 64 MiB resident, measured in a child process; the warnings (10^4) are
/// capped and counted.
#[test]
fn a_long_run_is_summarised_in_bounded_memory() {
    let ticks = 1_000_000u64;
    let dir = Scratch::new("summary-long");
    let d = dir.0.display().to_string();
    run_child(&format!("write:{d}:{ticks}:4"));
    let first = log_file_path(dir.0.as_path(), T0_WALL, "asv");
    let out = dir.path("summary.json");
    let rss_kib = run_child(&format!("summarise:{}:{}", first.display(), out.display()));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("read")).expect("json");
    println!("10^6 ticks in 4 files: summary {rss_kib} KiB peak");
    assert_eq!(v["files"].as_array().map(Vec::len), Some(4));
    assert_eq!(
        v["stats"]["topics"]["/asv/state"]["count"].as_u64(),
        Some(ticks)
    );
    assert_eq!(v["stats"]["tracking_samples"].as_u64(), Some(ticks));
    let warnings = v["warnings"].as_array().map_or(0, Vec::len);
    assert_eq!(warnings, WARNINGS_MAX);
    assert_eq!(
        v["warnings_more"].as_u64(),
        Some(ticks / 100 - WARNINGS_MAX as u64)
    );
    assert_eq!(v["loops"][0][1]["reports"].as_u64(), Some(ticks / 100));
    assert!(
        rss_kib <= 64 * 1024,
        "the summary of 10^6 ticks peaked at {rss_kib} KiB"
    );
}
