//! Splitting and retention: a real-time run with `recorder.max_file_s = 1` leaves one complete
//! file per second, each read by the official Python `mcap` reader, with every sequence number
//! continuing from one file to the next; `asv log stats` over the files is the union (and sees
//! a file left out as a gap); `recorder.keep_total_mb` deletes the oldest logs of the
//! instance only.

mod common;

use std::path::{Path, PathBuf};

use asv_recorder::read_log;
use asv_recorder::storage::{enforce_retention, is_log_of, log_file_path};
use common::{TempDir, instance, python_dump, run_asv, run_configured};

const MIB: u64 = 1024 * 1024;

/// The recorder's logs of `inst` in `dir`, by name.
fn logs_of(dir: &Path, inst: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("list")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| is_log_of(n, inst))
        })
        .collect();
    v.sort();
    v
}

/// Messages of `topic` the official Python readers decode from `log` (they need its summary).
fn python_count(log: &Path, topic: &str) -> usize {
    python_dump(log)
        .iter()
        .filter(|m| m["topic"] == topic)
        .count()
}

/// A file of `bytes` bytes named like a log of `inst` started at `wall_ns`.
fn fake_log(dir: &Path, inst: &str, wall_ns: u64, bytes: u64) -> PathBuf {
    let p = log_file_path(dir, wall_ns, inst);
    std::fs::write(&p, vec![0u8; bytes as usize]).expect("fake log");
    p
}

#[test]
fn split_run_is_complete_and_continuous_and_old_logs_go_over_budget() {
    let dir = TempDir::new("rotation");
    let out = dir.path().join("logs");
    std::fs::create_dir_all(&out).expect("out dir");
    let inst = instance("rotate");
    // Old logs of this instance: 1100 KiB together, over the budget of 1 MiB, so the oldest
    // goes when the recorder starts (the run's own files add about 300 KiB). Another instance's and a foreign file are never touched.
    let day_ns = 86_400 * 1_000_000_000;
    let t_old = 1_700_000_000 * 1_000_000_000u64;
    let oldest = fake_log(&out, &inst, t_old, 900 * 1024);
    let older = fake_log(&out, &inst, t_old + day_ns, 100 * 1024);
    let old = fake_log(&out, &inst, t_old + 2 * day_ns, 100 * 1024);
    let other = fake_log(&out, "someone-else", t_old - day_ns, 2 * MIB);
    let foreign = out.join("notes.mcap");
    std::fs::write(&foreign, vec![0u8; MIB as usize]).expect("foreign");

    let cfg = dir.path().join("rotate.toml");
    std::fs::write(
        &cfg,
        "[recorder]\nmax_file_s = 1.0\nchunk_interval_s = 0.2\nkeep_total_mb = 1.0\n",
    )
    .expect("config");
    let (status, summary, stderr) = run_configured(&cfg, "6", &inst, &out);
    assert!(status.success(), "asv run: {stderr}");

    assert!(!oldest.exists(), "the oldest log is over the budget");
    assert!(
        older.exists() && old.exists(),
        "within the budget they stay"
    );
    assert!(
        other.exists() && foreign.exists(),
        "other names are not touched"
    );
    let files: Vec<PathBuf> = logs_of(&out, &inst)
        .into_iter()
        .filter(|p| p != &older && p != &old)
        .collect();
    // One file per second of a 6 s run plus start and stop: 6 to 9.
    assert!(
        (6..=9).contains(&files.len()),
        "{} files: {files:?}",
        files.len()
    );

    // The run's summary is over all its files (not the older logs of the instance).
    let first = files[0].file_name().expect("name").to_string_lossy();
    let subject = format!("log: {first} (+{} files)", files.len() - 1);
    assert!(summary.contains(&subject), "{subject:?} in:\n{summary}");

    // Every file complete (the Python reader needs the summary), in name order = part order,
    // each spanning about a second, and the sequence numbers continue across them.
    let mut next_state = 0u64;
    let mut next_command = 0u64;
    let mut total_states = 0usize;
    let mut start = None;
    for (k, f) in files.iter().enumerate() {
        let log = read_log(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let info = log.info.clone().expect("run info");
        assert_eq!(info.part as usize, k, "{}", f.display());
        assert_eq!(*start.get_or_insert(info.start_wall_ns), info.start_wall_ns);
        assert!(
            !log.events.is_empty() || !log.states.is_empty(),
            "{f:?} holds messages"
        );
        for s in &log.states {
            assert_eq!(
                s.seq,
                next_state,
                "state seq across files ({})",
                f.display()
            );
            next_state += 1;
        }
        for c in &log.commands {
            assert_eq!(c.seq, next_command, "command seq across files");
            next_command += 1;
        }
        total_states += log.states.len();
        assert_eq!(
            python_count(f, "/asv/state"),
            log.states.len(),
            "{}",
            f.display()
        );
        if k + 1 < files.len() && k > 0 {
            let span_s = log.states.last().map_or(0.0, |l| l.t) - log.states[0].t;
            assert!((0.8..=1.1).contains(&span_s), "{}: {span_s} s", f.display());
        }
    }
    assert!(total_states >= 590, "{total_states} states of a 6 s run");

    // `asv log stats DIR`: the union, no gap; a file left out is a gap of its states.
    let files_of_run: Vec<&str> = files.iter().map(|p| p.to_str().expect("utf-8")).collect();
    let run_dir = dir.path().join("run");
    std::fs::create_dir_all(&run_dir).expect("run dir");
    for f in &files {
        std::fs::copy(f, run_dir.join(f.file_name().expect("name"))).expect("copy");
    }
    let (status, text, stderr) =
        run_asv(&["log", "stats", run_dir.to_str().expect("utf-8"), "--json"]);
    assert!(status.success(), "{stderr}");
    let stats: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(stats["topics"]["/asv/state"]["count"], total_states);
    assert_eq!(stats["topics"]["/asv/state"]["gaps"], 0);
    assert_eq!(stats["topics"]["/asv/command"]["gaps"], 0);
    assert_eq!(stats["topics"]["/asv/reference"]["missing"], 0);
    let left_out = read_log(&files[2]).expect("read").states.len();
    let mut without = files_of_run.clone();
    without.remove(2);
    let mut args = vec!["log", "stats", "--json"];
    args.extend(&without);
    let (status, text, stderr) = run_asv(&args);
    assert!(status.success(), "{stderr}");
    let stats: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(stats["topics"]["/asv/state"]["gaps"], 1);
    assert_eq!(stats["topics"]["/asv/state"]["missing"], left_out);
    // Files given out of order are put in the recorder's order.
    let mut reversed = files_of_run.clone();
    reversed.reverse();
    let mut args = vec!["log", "stats", "--json"];
    args.extend(&reversed);
    let (status, text, _) = run_asv(&args);
    assert!(status.success());
    let stats: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(stats["topics"]["/asv/state"]["gaps"], 0);
    // A log of another run is refused, naming both files.
    let other_run = other_run(dir.path());
    let (status, _, stderr) = run_asv(&[
        "log",
        "stats",
        files_of_run[0],
        other_run.to_str().expect("utf-8"),
    ]);
    assert_eq!(status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("not logs of one recorder run"), "{stderr}");
    // The figures of the whole run.
    let plots = dir.path().join("plots");
    let (status, _, stderr) = run_asv(&[
        "log",
        "plot",
        run_dir.to_str().expect("utf-8"),
        "-o",
        plots.to_str().expect("utf-8"),
    ]);
    assert!(status.success(), "{stderr}");
    assert!(std::fs::read_dir(&plots).expect("plots").count() >= 4);
}

/// A small log of another instance.
fn other_run(dir: &Path) -> PathBuf {
    let path = dir.join("other-run.mcap");
    let info = asv_recorder::RunInfo {
        instance: "other".into(),
        start_wall_ns: 1,
        ..Default::default()
    };
    let mut w = asv_recorder::LogWriter::create(&path, &info, 1.0).expect("create");
    w.write_state(&Default::default(), 1, 1).expect("state");
    w.finish().expect("finish");
    path
}

#[test]
fn retention_deletes_the_oldest_of_the_instance_never_the_current() {
    let dir = TempDir::new("retention");
    let d = dir.path();
    let t0 = 1_750_000_000 * 1_000_000_000u64;
    let files: Vec<PathBuf> = (0..5)
        .map(|k| fake_log(d, "asv", t0 + k * 3_600_000_000_000, MIB))
        .collect();
    let other = fake_log(d, "asv2", t0 - 1, 3 * MIB);
    let stray = d.join("a.mcap");
    std::fs::write(&stray, vec![0u8; MIB as usize]).expect("stray");

    // Off: nothing happens.
    assert!(
        enforce_retention(d, "asv", 0.0, None)
            .expect("off")
            .is_empty()
    );
    // 5 MiB against 3.5: the two oldest go.
    let removed = enforce_retention(d, "asv", 3.5, Some(&files[4])).expect("retention");
    let gone: Vec<&PathBuf> = removed.iter().map(|r| &r.path).collect();
    assert_eq!(gone, [&files[0], &files[1]]);
    assert!(removed.iter().all(|r| r.bytes == MIB));
    // The current file is never deleted, even when it alone is over the budget; the others go.
    let removed = enforce_retention(d, "asv", 1.0, Some(&files[2])).expect("retention");
    let gone: Vec<&PathBuf> = removed.iter().map(|r| &r.path).collect();
    assert_eq!(gone, [&files[3], &files[4]]);
    assert!(files[2].exists() && other.exists() && stray.exists());
    // Within the budget: nothing.
    assert!(
        enforce_retention(d, "asv", 1.0, None)
            .expect("retention")
            .is_empty()
    );
}
