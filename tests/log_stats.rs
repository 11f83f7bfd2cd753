//! `LogStats`: counts, gaps, timing percentiles, latency and tracking metrics of a synthetic
//! log whose true values are known.

#[path = "common/long_log.rs"]
mod long_log;
#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use std::time::Instant;

use asv::log::LogStats;
use asv_recorder::format::POSE_TOPIC;
use asv_recorder::{LogWriter, read_log};
use asv_shared::messages::topic;
use asv_shared::metrics::{Metrics, RunOutcome, TrackingSample};
use synthetic::*;

/// The statistics of the log at `path`, read message by message from the file and from the
/// log read whole: the same, to the bit.
fn both(path: &std::path::Path) -> LogStats {
    let streamed = LogStats::of_files(&[path.to_owned()]).expect("stats of the file");
    let whole = LogStats::compute(&read_log(path).expect("read"));
    assert_eq!(
        serde_json::to_string(&streamed).expect("json"),
        serde_json::to_string(&whole).expect("json")
    );
    streamed
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-9)
}

#[test]
fn stats_of_a_known_log() {
    let dir = Scratch::new("stats");
    let path = dir.path("run.mcap");
    let dropped = [10, 11, 500];
    write_run(&path, 1000, 100, &dropped);
    let s = both(&path);

    let st = &s.topics[topic::STATE];
    assert_eq!(
        (st.count, st.gaps, st.missing, st.duplicates, st.restarts),
        (997, 2, 3, 0, 0)
    );
    assert_eq!(
        (s.topics[POSE_TOPIC].count, s.topics[POSE_TOPIC].gaps),
        (997, 2)
    );
    assert_eq!(
        (
            s.topics[topic::COMMAND].count,
            s.topics[topic::COMMAND].gaps
        ),
        (1000, 0)
    );
    assert_eq!(s.topics[topic::EVENTS].count, 10);
    assert_eq!(
        (
            s.topics[topic::LOOP_STATS].count,
            s.topics[topic::LOOP_STATS].gaps
        ),
        (20, 0)
    );

    // Period: consecutive states only; wake offsets 20 + (k mod 7) µs make it 10.001 ms six
    // times in seven and 9.994 ms once.
    let p = s.period_us.expect("period");
    assert_eq!(p.count, 999 - 3 - 2);
    assert!(close(p.p50, 10_001.0, 1e-3), "{p:?}");
    assert!(close(p.max, 10_001.0, 1e-3) && p.max >= p.p999);
    assert!(close(p.mean, 10_000.0, 1e-3), "{p:?}");
    let j = s.wake_jitter_us.expect("jitter");
    assert_eq!(j.count, 997);
    assert!(
        close(j.max, 26.0, 1e-3) && close(j.mean, 23.0, 2e-2),
        "{j:?}"
    );
    let l = s.state_to_command_us.expect("latency");
    assert_eq!(l.count, 997);
    assert!(
        close(l.p50, 300.0, 1e-3) && close(l.max, 300.0, 1e-3),
        "{l:?}"
    );
    let c = s.compute_us.expect("compute");
    assert_eq!(c.count, 1000);
    assert!(close(c.p99, 50.0, 1e-3));
    assert_eq!(s.deadline_misses, 9);
    assert!(
        s.notes.iter().any(|n| n.contains("3 commands")),
        "{:?}",
        s.notes
    );

    // Tracking: the SPEC metrics of the matched samples, with Ts from the stored config.
    assert_eq!(s.ts_s, Some(0.01));
    let samples: Vec<TrackingSample> = (0..1000)
        .filter(|k| !dropped.contains(k))
        .map(|k| TrackingSample {
            t_s: state(k).t,
            eta: state(k).eta,
            eta_d: reference(k).eta_d,
            tau: command(k).tau,
        })
        .collect();
    assert_eq!(s.tracking_samples, 997);
    assert_eq!(
        s.tracking,
        Some(Metrics::compute(&samples, 0.01, RunOutcome::Completed))
    );
    assert_eq!(s.controller.as_deref(), Some("mp-stsmc"));

    // The JSON shape `asv log stats --json` prints.
    let v = serde_json::to_value(&s).expect("json");
    assert_eq!(v["topics"]["/asv/state"]["count"], 997);
    assert_eq!(v["topics"]["/asv/state"]["gaps"], 2);
    for key in [
        "period_us",
        "wake_jitter_us",
        "state_to_command_us",
        "compute_us",
    ] {
        for q in ["p50", "p90", "p99", "p999", "max", "mean"] {
            assert!(v[key][q].is_number(), "{key}.{q}");
        }
    }
    assert_eq!(v["deadline_misses"], 9);
    for key in [
        "stable",
        "rms_error",
        "overshoot_x",
        "settling_time",
        "effort",
        "peak_thrust",
    ] {
        assert!(!v["tracking"][key].is_null(), "tracking.{key}");
    }
    // The log covers 10 s: no steady window (t >= 20 s), so no steady metric, and `—` in text.
    for key in [
        "rms_error_steady",
        "max_error_steady",
        "tv_rate_steady",
        "chatter_rms_steady",
    ] {
        assert!(v["tracking"][key].is_null(), "tracking.{key}");
    }
    assert!(
        s.to_text()
            .lines()
            .any(|l| l.starts_with("tv_rate_steady") && l.contains('—'))
    );
}

#[test]
fn a_plant_restart_splits_the_run() {
    let dir = Scratch::new("restart");
    let path = dir.path("run.mcap");
    let mut w = LogWriter::create(&path, &info(), 1.0).expect("create");
    for (k, seq) in (0..300).chain(0..200).enumerate() {
        let now = T0_MONO + k as u64 * PERIOD_NS;
        w.write_state(&state(seq), now, now).expect("state");
        w.write_command(&command(seq), now, now).expect("command");
        w.write_reference(&reference(seq), now, now)
            .expect("reference");
    }
    w.finish().expect("finish");
    let s = both(&path);
    assert_eq!(s.topics[topic::STATE].restarts, 1);
    assert_eq!(s.topics[topic::STATE].gaps, 0);
    assert_eq!(s.tracking_samples, 200);
    assert_eq!(s.state_to_command_us.map(|p| p.count), Some(500));
}

#[test]
fn an_empty_log_has_no_timing() {
    let dir = Scratch::new("emptylog");
    let path = dir.path("run.mcap");
    LogWriter::create(&path, &info(), 1.0)
        .expect("create")
        .finish()
        .expect("finish");
    let s = both(&path);
    assert!(s.period_us.is_none() && s.tracking.is_none());
    assert_eq!(s.topics[topic::STATE].count, 0);
    let v = serde_json::to_value(&s).expect("json");
    assert!(v["period_us"].is_null());
}

/// One hour at 100 Hz, as a lockstep run would record it: `asv log stats` must take ≤ 2 s
/// (release build). Run with `cargo test --release --test log_stats -- --ignored --nocapture`.
#[test]
#[ignore = "benchmark: writes a one-hour log (~1.4 M messages)"]
fn one_hour_log_stats_within_two_seconds() {
    let dir = Scratch::new("hour");
    let path = dir.path("hour.mcap");
    let t = Instant::now();
    write_run(&path, 360_000, 100, &[]);
    let write_s = t.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    // As `asv log stats` reads it: message by message.
    let t = Instant::now();
    let s = LogStats::of_files(std::slice::from_ref(&path)).expect("stats");
    let total_s = t.elapsed().as_secs_f64();
    println!(
        "one hour at 100 Hz: {} MB ({:.0} bytes/tick), write {write_s:.2} s, read+stats {total_s:.2} s",
        bytes / 1_000_000,
        bytes as f64 / 360_000.0
    );
    assert_eq!(s.topics[topic::STATE].count, 360_000);
    assert!(total_s <= 2.0, "stats took {total_s:.2} s");
}

#[test]
fn references_are_expected_per_command_not_per_state() {
    let dir = Scratch::new("refs");
    let path = dir.path("run.mcap");
    let mut w = LogWriter::create(&path, &info(), 1.0).expect("create");
    for k in 0..100u64 {
        let now = T0_MONO + k * PERIOD_NS;
        w.write_state(&state(k), now, now).expect("state");
        // The controller skipped states 20 and 21 (no command, no reference: no loss); the
        // references of states 50 and 70..=72 were lost.
        if k == 20 || k == 21 {
            continue;
        }
        let mut c = command(k);
        c.seq = k - if k > 21 { 2 } else { 0 };
        w.write_command(&c, now, now).expect("command");
        if k != 50 && !(70..=72).contains(&k) {
            w.write_reference(&reference(k), now, now)
                .expect("reference");
        }
    }
    w.finish().expect("finish");
    let s = both(&path);
    let r = &s.topics[topic::REFERENCE];
    assert_eq!((r.count, r.gaps, r.missing), (94, 2, 4));
    assert_eq!(
        (
            s.topics[topic::COMMAND].count,
            s.topics[topic::COMMAND].gaps
        ),
        (98, 0)
    );
}

/// Not a test: the writer of the long logs ([`long_log`]).
#[test]
#[ignore = "helper: writes the log ASV_TEST_LONG_LOG names"]
fn write_long_log() {
    long_log::write_if_asked();
}

/// Writes `ticks` synthetic ticks and checks `asv log stats` on them: right counts, at most
/// 64 MiB resident. Returns the log's size, the peak memory (KiB) and the time.
fn long_log_within_64_mib(ticks: u64) -> (u64, u64, f64) {
    let dir = Scratch::new("long");
    let path = long_log::write(&dir, ticks);
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let (out, rss_kib, secs) = long_log::asv_child(&[
        "log".as_ref(),
        "stats".as_ref(),
        "--json".as_ref(),
        path.as_ref(),
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).expect("stats JSON");
    let topic = |t: &str, k: &str| v["topics"][t][k].as_u64();
    assert_eq!(topic(topic::STATE, "count"), Some(ticks - 3));
    assert_eq!(topic(topic::STATE, "gaps"), Some(2));
    assert_eq!(topic(topic::STATE, "missing"), Some(3));
    assert_eq!(topic(topic::COMMAND, "count"), Some(ticks));
    assert_eq!(topic(topic::REFERENCE, "count"), Some(ticks));
    assert_eq!(topic(topic::REFERENCE, "missing"), Some(0));
    assert_eq!(v["tracking_samples"].as_u64(), Some(ticks - 3));
    assert_eq!(v["state_to_command_us"]["count"].as_u64(), Some(ticks - 3));
    assert_eq!(v["period_us"]["count"].as_u64(), Some(ticks - 1 - 3 - 2));
    assert_eq!(v["deadline_misses"].as_u64(), Some((ticks - 1) / 100));
    // Settings change every 100 commands: the list is capped, the rest counted.
    let changes = v["settings_changes"].as_array().map_or(0, Vec::len) as u64;
    assert_eq!(changes, asv::log::stats::LIST_MAX as u64);
    assert_eq!(
        v["settings_changes_more"].as_u64(),
        Some((ticks - 1) / 100 - changes)
    );
    assert!(
        v["disturbance"]["samples"].as_u64().is_some_and(|n| n > 0),
        "{}",
        v["disturbance"]
    );
    assert!(
        rss_kib <= 64 * 1024,
        "asv log stats of {} MB peaked at {rss_kib} KiB",
        bytes / 1_000_000
    );
    (bytes, rss_kib, secs)
}

/// A log of 10^6 ticks (3 M messages; the old reader held ~30 × its size) in bounded memory.
#[test]
fn a_long_log_is_read_in_bounded_memory() {
    let (bytes, rss_kib, secs) = long_log_within_64_mib(1_000_000);
    println!(
        "10^6 ticks: {} MB, asv log stats {rss_kib} KiB peak, {secs:.2} s",
        bytes / 1_000_000
    );
}

/// The same at 10^7 ticks (about 1.5 GB on disk, a day at 100 Hz in one file). Run with
/// `cargo test --release --test log_stats -- --ignored --nocapture ten_million`.
#[test]
#[ignore = "benchmark: writes a 10^7-tick log"]
fn ten_million_ticks_in_bounded_memory() {
    let (bytes, rss_kib, secs) = long_log_within_64_mib(10_000_000);
    println!(
        "10^7 ticks: {} MB, asv log stats {rss_kib} KiB peak, {secs:.2} s",
        bytes / 1_000_000
    );
}
