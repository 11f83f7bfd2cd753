//! The recorder and `asv log` as real processes: a lockstep run's log holds exactly what the
//! sequence numbers imply and reproduces `asv sim`; a `kill -9`'d recorder's log recovers with
//! at most about a second missing; bad inputs to every `asv log` command fail cleanly.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use asv_recorder::{LogError, read_log};
use asv_shared::messages::{EventCode, Source};
use common::{Daemon, Probe, TempDir, instance, run_asv, the_log_in};

#[test]
fn lockstep_run_log_has_every_message_and_reproduces_sim() {
    let dir = TempDir::new("log-lockstep");
    let inst = instance("loglock");
    let path = common::lockstep_log(dir.path(), &inst, "3", &[]);
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_owned();
    assert!(
        name.ends_with(&format!("_{inst}.mcap")) && name.len() > 17,
        "{name}"
    );

    let log = read_log(&path).expect("the log reads");
    // Counts are what the publishers' sequence numbers imply: 300 ticks, each answered.
    let n = log.states.len();
    assert_eq!(n, 300);
    assert!(
        log.states
            .iter()
            .enumerate()
            .all(|(k, s)| s.seq == k as u64),
        "states in order, no gap"
    );
    assert_eq!(log.commands.len(), n);
    assert!(
        log.commands
            .iter()
            .enumerate()
            .all(|(k, c)| c.seq == k as u64 && c.state_seq == k as u64)
    );
    assert_eq!(log.references.len(), n);
    assert_eq!(log.topic_counts["/asv/pose"], n as u64);
    let recorder = |code: EventCode| {
        log.events
            .iter()
            .any(|e| e.source == Source::Recorder as u32 && e.code == code as u32)
    };
    assert!(recorder(EventCode::Started) && recorder(EventCode::Stopped));
    assert!(!recorder(EventCode::MessageLoss));
    let cfg = asv_shared::Config::from_toml(log.config_toml.as_deref().unwrap_or_default(), "log")
        .expect("stored config");
    assert!(cfg.runtime.lockstep && cfg.runtime.instance == inst && cfg.duration_s == 3.0);

    // `asv log stats --json`: no gaps, and the tracking metrics of `asv sim` exactly.
    let file = path.to_str().expect("utf-8");
    let (status, stats, stderr) = run_asv(&["log", "stats", file, "--json"]);
    assert!(status.success(), "{stderr}");
    let stats: serde_json::Value = serde_json::from_str(&stats).expect("stats JSON");
    for topic in ["/asv/state", "/asv/command", "/asv/reference", "/asv/pose"] {
        assert_eq!(stats["topics"][topic]["count"], 300, "{topic}");
        assert_eq!(stats["topics"][topic]["gaps"], 0, "{topic}");
    }
    let (status, sim, stderr) = run_asv(&["sim", "--duration", "3", "--json"]);
    assert!(status.success(), "{stderr}");
    let sim: serde_json::Value = serde_json::from_str(&sim).expect("sim JSON");
    assert_eq!(
        stats["tracking"], sim["controllers"]["mp-stsmc"],
        "log metrics differ from asv sim"
    );
    let (status, text, _) = run_asv(&["log", "stats", file]);
    assert!(status.success() && text.contains("/asv/state") && text.contains("p99"));

    // `asv log resim`: the recorded law and config reproduce every command bit for bit ...
    let (status, text, stderr) = run_asv(&["log", "resim", file]);
    assert!(status.success(), "{text} {stderr}");
    assert!(text.contains("bit for bit"), "{text}");
    // ... another law reports what it would have commanded ...
    let (status, report, stderr) =
        run_asv(&["log", "resim", file, "--controller", "stsmc", "--json"]);
    assert!(status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&report).expect("resim JSON");
    assert_eq!(report["controller"], "stsmc");
    assert_eq!(report["recorded_controller"], "mp-stsmc");
    assert!(report["max_abs_tau_difference"][0].as_f64().unwrap_or(0.0) > 0.0);
    assert!(report["metrics_difference"]["effort"].is_array());
    // ... and a log whose command 123 was altered fails, naming it.
    let mut tampered = log.clone();
    tampered.commands[123].tau[1] += 1e-9;
    let altered = dir.path().join("altered.mcap");
    let mut w = asv_recorder::LogWriter::create(
        &altered,
        &asv_recorder::RunInfo {
            config_toml: log.config_toml.clone().unwrap_or_default(),
            ..Default::default()
        },
        1.0,
    )
    .expect("create");
    for ((s, c), r) in tampered
        .states
        .iter()
        .zip(&tampered.commands)
        .zip(&tampered.references)
    {
        w.write_state(s, s.publish_wall_ns, s.publish_ns)
            .expect("state");
        w.write_command(c, c.publish_wall_ns, c.publish_ns)
            .expect("command");
        w.write_reference(r, r.publish_wall_ns, r.publish_ns)
            .expect("reference");
    }
    w.finish().expect("finish");
    let (status, _, stderr) = run_asv(&["log", "resim", altered.to_str().expect("utf-8")]);
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("command 123") && stderr.contains("tau[1]"),
        "{stderr}"
    );
}

#[test]
fn kill9_recorder_then_recover_loses_at_most_about_a_second() {
    let dir = TempDir::new("log-kill9");
    let inst = instance("logkill");
    let out = dir.path().to_str().expect("utf-8");
    let probe = Probe::new(&inst);
    let recorder = Daemon::start("recorder", &["--instance", &inst, "--out", out]);
    let controller = Daemon::start("controller", &["--instance", &inst]);
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "60"]);
    probe.state_where(Duration::from_secs(20), |s| s.seq >= 250);
    recorder.kill9();
    let at_kill = probe.state_where(Duration::from_secs(5), |_| true).seq;
    assert!(plant.stop().success());
    assert!(controller.stop().success());

    let path = the_log_in(dir.path());
    assert!(
        matches!(read_log(&path), Err(LogError::Truncated { .. })),
        "a killed recorder's log has no footer"
    );
    let fixed = dir.path().join("fixed.mcap.out");
    let (status, stdout, stderr) = run_asv(&[
        "log",
        "recover",
        path.to_str().expect("utf-8"),
        fixed.to_str().expect("utf-8"),
    ]);
    assert!(status.success(), "{stderr}");
    assert!(
        stdout.contains("kept") && stdout.contains("could not be recovered"),
        "{stdout}"
    );
    let log = read_log(&fixed).expect("recovered log is valid");
    let last = log.states.last().expect("states recovered").seq;
    assert!(
        log.states
            .iter()
            .enumerate()
            .all(|(k, s)| s.seq == k as u64),
        "recovered states contiguous from 0"
    );
    eprintln!(
        "kill -9: state {at_kill} published at the kill, {last} recovered ({} ticks lost)",
        at_kill - last
    );
    // Chunks close every second: at most ~1 s (100 ticks) plus scheduling slack is lost.
    assert!(
        at_kill - last <= 130,
        "lost {} ticks (state {last} recovered, {at_kill} published at the kill)",
        at_kill - last
    );
    assert!(log.config_toml.is_some());
}

/// Writes the bad inputs: (name, path).
fn bad_inputs(dir: &Path) -> Vec<(&'static str, PathBuf)> {
    let good = dir.join("good.mcap");
    let _ = std::fs::remove_file(&good);
    let mut w = asv_recorder::LogWriter::create(
        &good,
        &asv_recorder::RunInfo::new(&asv_shared::Config::paper(), 1),
        1.0,
    )
    .expect("create");
    for k in 0..500u64 {
        let s = asv_shared::messages::VesselState {
            seq: k,
            t: k as f64 * 0.01,
            ..Default::default()
        };
        w.write_state(&s, k, k * 10_000_000).expect("write");
        if k % 100 == 99 {
            w.close_chunk().expect("chunk");
        }
    }
    w.finish().expect("finish");
    let bytes = std::fs::read(&good).expect("read");
    let mut corrupted = bytes.clone();
    let mid = bytes.len() / 2;
    for b in &mut corrupted[mid..mid + 16] {
        *b ^= 0x5a;
    }
    let files: [(&str, Vec<u8>); 4] = [
        ("empty", Vec::new()),
        (
            "not-mcap",
            b"# a TOML file, not a log\nname = \"x\"\n".to_vec(),
        ),
        ("truncated", bytes[..mid].to_vec()),
        ("corrupted", corrupted),
    ];
    files
        .into_iter()
        .map(|(name, data)| {
            let p = dir.join(format!("{name}.mcap"));
            std::fs::write(&p, data).expect("write");
            (name, p)
        })
        .collect()
}

#[test]
fn bad_inputs_to_every_log_command_fail_cleanly() {
    let dir = TempDir::new("log-bad");
    for (name, path) in bad_inputs(dir.path()) {
        let file = path.to_str().expect("utf-8");
        for args in [
            vec!["log", "stats", file],
            vec!["log", "stats", file, "--json"],
        ] {
            let (status, stdout, stderr) = run_asv(&args);
            assert_eq!(
                status.code(),
                Some(1),
                "{args:?} on {name}: {stdout} {stderr}"
            );
            assert!(
                stderr.contains(file),
                "{args:?} on {name}: the error does not name the file: {stderr}"
            );
            assert!(!stderr.contains("panicked"), "{stderr}");
        }
        let out = dir.path().join(format!("{name}.recovered"));
        let (status, stdout, stderr) =
            run_asv(&["log", "recover", file, out.to_str().expect("utf-8")]);
        assert!(!stderr.contains("panicked"), "{stderr}");
        match name {
            // Nothing to recover from: an error, and no output left behind.
            "empty" | "not-mcap" => {
                assert_eq!(status.code(), Some(1), "recover {name}: {stdout}");
                assert!(stderr.contains(file), "{stderr}");
                assert!(!out.exists());
            }
            // What recover is for: a valid file with what could be kept, and a report.
            _ => {
                assert!(status.success(), "recover {name}: {stderr}");
                assert!(stdout.contains("kept"), "{stdout}");
                read_log(&out).expect("the recovered file is valid");
            }
        }
    }
    for (name, path) in bad_inputs(dir.path()) {
        let inst = instance("logbadreplay");
        let (status, stdout, stderr) = run_asv(&[
            "log",
            "replay",
            path.to_str().expect("utf-8"),
            "--instance",
            &inst,
        ]);
        assert_eq!(status.code(), Some(1), "replay {name}: {stdout} {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        let (status, stdout, stderr) = run_asv(&["log", "resim", path.to_str().expect("utf-8")]);
        assert_eq!(status.code(), Some(1), "resim {name}: {stdout} {stderr}");
        assert!(
            !stderr.contains("panicked") && stderr.contains(path.to_str().expect("utf-8")),
            "{stderr}"
        );
    }
    let (status, _, stderr) = run_asv(&["log", "stats", "/nonexistent/run.mcap"]);
    assert_eq!(status.code(), Some(1));
    assert!(stderr.contains("/nonexistent/run.mcap"), "{stderr}");
}

/// Starts recorder, controller and plant for `duration` s with `extra` arguments; returns them.
fn start_three(inst: &str, out: &str, duration: &str, extra: &[&str]) -> (Daemon, Daemon, Daemon) {
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        base.iter().chain(extra).copied().collect()
    }
    let recorder = Daemon::start(
        "recorder",
        &with(&["--instance", inst, "--out", out], extra),
    );
    let controller = Daemon::start("controller", &with(&["--instance", inst], extra));
    let plant = Daemon::start(
        "plant",
        &with(&["--instance", inst, "--duration", duration], extra),
    );
    (recorder, controller, plant)
}

#[test]
fn a_recorder_stopped_for_two_seconds_catches_up_without_loss() {
    let dir = TempDir::new("log-sigstop");
    let inst = instance("logstop");
    let out = dir.path().to_str().expect("utf-8");
    let probe = Probe::new(&inst);
    let (recorder, controller, mut plant) = start_three(&inst, out, "5", &[]);
    let before = probe.state_where(Duration::from_secs(20), |s| s.seq >= 100);
    recorder.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(2));
    recorder.signal(libc::SIGCONT);
    let after = probe.state_where(Duration::from_secs(5), |_| true);
    assert!(plant.wait(Duration::from_secs(30)).success());
    assert!(controller.stop().success());
    assert!(recorder.stop().success(), "recorder exits 0 on SIGTERM");

    let log = read_log(&the_log_in(dir.path())).expect("log");
    assert_eq!(
        log.states.len(),
        500,
        "every state of the 5 s run, the stopped 2 s included"
    );
    assert!(
        log.states
            .iter()
            .enumerate()
            .all(|(k, s)| s.seq == k as u64)
    );
    let answered = log.commands.len();
    assert_eq!(log.references.len(), answered);
    // The plant kept its schedule meanwhile. A recorder that blocked its publishers would stop
    // the loop and cost a miss on nearly every one of the ~200 ticks; the bound leaves room for
    // the host's occasional stalls of this VM (tens of ms, a few ticks each).
    let misses = |seq: u64| log.states[seq as usize].deadline_misses;
    let window = misses(after.seq) - misses(before.seq);
    eprintln!("deadline misses while the recorder was stopped: {window}");
    assert!(
        window < 50,
        "{window} deadline misses while the recorder was stopped"
    );
}

/// The recorder keeps up with a 10 kHz loop (≈ 40 000 messages/s with the poses), no loss.
/// Heavy for a shared 2-core machine: `cargo test --release --test log_recorder -- --ignored`.
#[test]
#[ignore = "10 kHz real-time run, 5 s"]
fn the_recorder_keeps_up_with_10_khz() {
    let dir = TempDir::new("log-10k");
    let cfg = dir.path().join("10k.toml");
    std::fs::write(&cfg, "[rates]\nphysics_hz = 10000.0\ncontrol_hz = 10000.0\n[runtime]\nwatchdog_s = 0.01\nsilence_timeout_s = 0.01\n").expect("cfg");
    let inst = instance("log10k");
    let out = dir.path().to_str().expect("utf-8");
    let cfg = cfg.to_str().expect("utf-8");
    let (recorder, controller, mut plant) = start_three(&inst, out, "5", &["--config", cfg]);
    assert!(plant.wait(Duration::from_secs(60)).success());
    assert!(controller.stop().success());
    assert!(recorder.stop().success());
    let path = the_log_in(dir.path());
    let log = read_log(&path).expect("log");
    assert_eq!(log.states.len(), 50_000);
    let (status, stats, _) = run_asv(&["log", "stats", path.to_str().expect("utf-8"), "--json"]);
    assert!(status.success());
    let stats: serde_json::Value = serde_json::from_str(&stats).expect("json");
    for topic in ["/asv/state", "/asv/command", "/asv/reference"] {
        assert_eq!(stats["topics"][topic]["gaps"], 0, "{topic}");
    }
    assert!(
        !log.events
            .iter()
            .any(|e| e.code == EventCode::MessageLoss as u32)
    );
}

#[test]
fn a_replayed_log_records_to_the_same_payloads() {
    let dir = TempDir::new("log-replay");
    let first = dir.path().join("first");
    let second = dir.path().join("second");
    std::fs::create_dir_all(&first).expect("dir");
    std::fs::create_dir_all(&second).expect("dir");
    let inst = instance("logrp1");
    let original = common::lockstep_log(&first, &inst, "2", &[]);

    // Replay at 4x onto another instance while a recorder records it.
    let inst2 = instance("logrp2");
    let recorder = Daemon::start(
        "recorder",
        &[
            "--instance",
            &inst2,
            "--out",
            second.to_str().expect("utf-8"),
        ],
    );
    let started = std::time::Instant::now();
    let (status, _, stderr) = run_asv(&[
        "log",
        "replay",
        original.to_str().expect("utf-8"),
        "--rate",
        "4",
        "--instance",
        &inst2,
    ]);
    assert!(status.success(), "{stderr}");
    let took = started.elapsed().as_secs_f64();
    assert!(recorder.stop().success());

    let a = read_log(&original).expect("original");
    let b = read_log(&the_log_in(&second)).expect("replayed");
    assert_eq!(a.states, b.states);
    assert_eq!(a.commands, b.commands);
    assert_eq!(a.references, b.references);
    // A lockstep log's stamps span its (fast) wall-clock run; at rate 4 the replay is faster.
    let span_s = (a.states[299.min(a.states.len() - 1)].publish_wall_ns
        - a.states[0].publish_wall_ns) as f64
        * 1e-9;
    assert!(
        took >= span_s / 4.0,
        "replay took {took:.3} s for a {span_s:.3} s log at rate 4"
    );
}

/// The replay's streamed schedule (reordered through a bounded buffer while the file is read)
/// is the one sorting the whole log by stamp gives, equal stamps in file order.
#[test]
fn a_real_logs_streamed_schedule_is_its_sorted_order() {
    use asv::log::replay::{ReplayOptions, schedule};
    use asv_recorder::reader::scan_file;
    let dir = TempDir::new("log-schedule");
    let inst = instance("logsched");
    let path = common::lockstep_log(dir.path(), &inst, "2", &[]);
    let sched = schedule(&path, &ReplayOptions::default()).expect("schedule");
    let mut whole = Vec::new();
    scan_file(&path, |m| {
        if !matches!(
            m.payload,
            asv_recorder::reader::Payload::Pose(_) | asv_recorder::reader::Payload::Operator(_)
        ) {
            whole.push(m);
        }
        Ok(())
    })
    .expect("scan");
    // How often the file's (receive) order goes back in stamp: the reordering has work to do.
    let inversions = whole
        .windows(2)
        .filter(|w| w[1].publish_time_ns < w[0].publish_time_ns)
        .count();
    whole.sort_by_key(|m| m.publish_time_ns);
    let first = whole[0].publish_time_ns;
    let sorted: Vec<_> = whole
        .into_iter()
        .map(|m| (m.publish_time_ns - first, m))
        .collect();
    assert!(sorted.len() > 600, "{} messages", sorted.len());
    assert_eq!(sched.reordered_late, 0);
    assert!(
        sched.messages == sorted,
        "{inversions} inversions in the file"
    );
    println!(
        "{} messages, {inversions} stamp inversions in file order",
        sorted.len()
    );
}

#[test]
fn sighup_stops_each_daemon_cleanly_and_the_log_is_complete_and_indexed() {
    let dir = TempDir::new("log-sighup");
    let inst = instance("loghup");
    let out = dir.path().to_str().expect("utf-8");
    let probe = Probe::new(&inst);
    let (mut recorder, mut controller, mut plant) = start_three(&inst, out, "60", &[]);
    probe.state_where(Duration::from_secs(20), |s| {
        s.seq >= 50 && s.cmd_seq != u64::MAX
    });
    // Plant and controller first, as `asv run` stops them, then the recorder.
    for (name, daemon) in [
        ("plant", &mut plant),
        ("controller", &mut controller),
        ("recorder", &mut recorder),
    ] {
        daemon.signal(libc::SIGHUP);
        let status = daemon.wait(Duration::from_secs(20));
        assert!(status.success(), "{name} on SIGHUP: {status:?}");
    }
    let path = the_log_in(dir.path());
    let bytes = std::fs::read(&path).expect("read log");
    // Finalised: a summary with its chunk indexes, and the footer's magic at the end.
    let summary = mcap::Summary::read(&bytes)
        .expect("summary readable")
        .expect("the log has a summary");
    assert!(!summary.chunk_indexes.is_empty(), "no chunk index");
    assert!(bytes.ends_with(b"\x89MCAP0\r\n"), "no closing magic");
    let log = read_log(&path).expect("log");
    assert!(log.states.len() >= 50, "{} states", log.states.len());
    assert!(!log.commands.is_empty());
}
