//! `replay`: a log's messages come back over iceoryx2 unchanged, in order, on the recorded
//! schedule scaled by the rate.

#[path = "common/long_log.rs"]
mod long_log;
#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use std::ffi::OsStr;
use std::time::{Duration, Instant};

use asv::log::replay::{ReplayOptions, replay, schedule};
use asv_recorder::LogError;
use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{VesselState, topic};
use synthetic::*;

#[test]
fn states_come_back_in_order_on_the_scaled_schedule() {
    let dir = Scratch::new("replay");
    let path = dir.path("run.mcap");
    write_run(&path, 200, 50, &[]);
    let instance = format!("rp{}", std::process::id());
    let ipc = Ipc::open(&instance, "probe", TopicSettings::real_time()).expect("ipc");
    let states = ipc
        .subscriber::<VesselState>(topic::STATE, 1024)
        .expect("sub");
    let opts = ReplayOptions {
        rate: 10.0,
        topics: vec![topic::STATE.into()],
        instance: Some(instance.clone()),
        ..Default::default()
    };
    let (p, o) = (path.clone(), opts.clone());
    let player = std::thread::spawn(move || replay(&p, &o));
    let mut got = Vec::new();
    let mut first_at = None;
    let mut last_at = Instant::now();
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.len() < 200 && Instant::now() < deadline {
        while let Some(s) = states.try_recv().expect("recv") {
            let now = Instant::now();
            first_at.get_or_insert(now);
            last_at = now;
            got.push(s);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let report = player.join().expect("thread").expect("replay");
    assert_eq!(report.published, 200);
    assert_eq!(got.len(), 200);
    for (k, s) in got.iter().enumerate() {
        assert_eq!(format!("{s:?}"), format!("{:?}", state(k as u64)));
    }
    // 199 intervals of 10 ms at rate 10: 0.199 s (scheduling slack on a shared machine).
    let span = last_at
        .duration_since(first_at.unwrap_or(last_at))
        .as_secs_f64();
    assert!((0.18..0.5).contains(&span), "replay took {span:.3} s");
}

#[test]
fn schedule_orders_by_publish_time_and_checks_options() {
    let dir = Scratch::new("schedule");
    let path = dir.path("run.mcap");
    write_run(&path, 100, 50, &[]);
    let sched = schedule(&path, &ReplayOptions::default()).expect("schedule");
    let (msgs, instance) = (sched.messages, sched.recorded_instance);
    assert_eq!(instance.as_deref(), Some("asv"));
    assert_eq!(msgs.len(), 300 + 1 + 2);
    assert!(msgs.windows(2).all(|w| w[0].0 <= w[1].0));
    assert_eq!(msgs[0].0, 0);
    assert_eq!(sched.reordered_late, 0);
    let window = schedule(
        &path,
        &ReplayOptions {
            from_s: Some(0.5),
            to_s: Some(0.7),
            topics: vec![topic::STATE.into()],
            ..Default::default()
        },
    )
    .expect("window")
    .messages;
    assert!((19..=21).contains(&window.len()), "{}", window.len());
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            schedule(
                &path,
                &ReplayOptions {
                    rate: bad,
                    ..Default::default()
                }
            ),
            Err(LogError::Invalid(_))
        ));
    }
    let pose = ReplayOptions {
        topics: vec!["/asv/pose".into()],
        ..Default::default()
    };
    assert!(matches!(schedule(&path, &pose), Err(LogError::Invalid(m)) if m.contains("derived")));
    let empty = dir.path("empty.mcap");
    std::fs::write(&empty, b"").expect("write");
    assert!(matches!(
        schedule(&empty, &ReplayOptions::default()),
        Err(LogError::Empty { .. })
    ));
}

#[test]
fn replay_refuses_an_instance_with_a_live_plant_unless_forced() {
    let dir = Scratch::new("replay-live");
    let path = dir.path("run.mcap");
    write_run(&path, 20, 10, &[]);
    let instance = format!("rplive{}", std::process::id());
    // This process holds the instance's plant node: a live plant.
    let _plant = Ipc::open(&instance, "plant", TopicSettings::real_time()).expect("ipc");
    let opts = ReplayOptions {
        rate: 100.0,
        instance: Some(instance.clone()),
        ..Default::default()
    };
    match replay(&path, &opts) {
        Err(LogError::Invalid(msg)) => {
            let pid = std::process::id().to_string();
            assert!(
                msg.contains("live plant") && msg.contains(&pid) && msg.contains("--force"),
                "{msg}"
            );
        }
        other => panic!("replay into a live plant's instance: {other:?}"),
    }
    // Topics the plant does not publish are no interference; --force overrides.
    let events_only = ReplayOptions {
        topics: vec![topic::EVENTS.into()],
        ..opts.clone()
    };
    assert!(replay(&path, &events_only).is_ok());
    let forced = ReplayOptions {
        force: true,
        ..opts
    };
    assert_eq!(replay(&path, &forced).expect("forced replay").passes, 1);
}

/// Not a test: the writer of the long logs ([`long_log`]).
#[test]
#[ignore = "helper: writes the log ASV_TEST_LONG_LOG names"]
fn write_long_log() {
    long_log::write_if_asked();
}

/// `asv log replay` of 10^6 synthetic ticks (3 M messages; its states and commands, 2 M, at
/// the fastest rate onto a throwaway instance) publishes them all, in stamp order, within
/// 64 MiB resident: it reads the file as it publishes (it held every message, 2 GB for all
/// topics, before). (The synthetic events and loop statistics carry stamps unlike a
/// recorder's — every event stamped at the start — so they would be reordered late.)
#[test]
fn a_long_log_replays_in_bounded_memory() {
    let ticks = 1_000_000u64;
    let dir = Scratch::new("replay-long");
    let path = long_log::write(&dir, ticks);
    let instance = format!("rplong{}", std::process::id());
    let args = [
        "--log-format",
        "json",
        "log",
        "replay",
        path.to_str().expect("utf-8"),
        "--rate",
        "1000000",
        "--topics",
        "/asv/state,/asv/command",
        "--instance",
        &instance,
    ]
    .map(OsStr::new);
    // The replay reports on stderr.
    let (_, out, rss_kib, secs) = long_log::asv_child_output(&args);
    println!("10^6 ticks: asv log replay {rss_kib} KiB peak, {secs:.2} s");
    // States (3 left out) and commands.
    let expected = (ticks - 3) + ticks;
    let finished: serde_json::Value = out
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["fields"]["message"] == "replay finished")
        .expect("a 'replay finished' line");
    assert_eq!(finished["fields"]["published"].as_u64(), Some(expected));
    assert_eq!(finished["fields"]["reordered_late"].as_u64(), Some(0));
    assert_eq!(finished["fields"]["interrupted"].as_bool(), Some(false));
    assert!(
        rss_kib <= 64 * 1024,
        "asv log replay of 10^6 ticks peaked at {rss_kib} KiB"
    );
}

/// `--loop` starts the log again at its end; SIGINT stops the replay at the next message, with
/// a clean exit and the interruption reported (it reads the file while publishing: the stop
/// ends the read).
#[test]
fn a_looped_replay_stops_on_sigint() {
    let dir = Scratch::new("replay-loop");
    let path = dir.path("run.mcap");
    write_run(&path, 100, 50, &[]);
    let instance = format!("rploop{}", std::process::id());
    let ipc = Ipc::open(&instance, "probe", TopicSettings::real_time()).expect("ipc");
    let states = ipc
        .subscriber::<VesselState>(topic::STATE, 1024)
        .expect("sub");
    // 100 states 10 ms apart: a pass of about 0.1 s at rate 10.
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_asv"))
        .args(["--log-format", "json", "log", "replay"])
        .arg(&path)
        .args(["--loop", "--rate", "10", "--topics", topic::STATE])
        .args(["--instance", &instance])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    // Until the second pass has begun: a state 0 after state 99.
    let mut last = None;
    let mut passes = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while passes < 2 && Instant::now() < deadline {
        while let Some(s) = states.try_recv().expect("recv") {
            if last == Some(99) && s.seq == 0 {
                passes = 2;
            }
            last = Some(s.seq);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    assert_eq!(passes, 2, "the replay did not loop (last state {last:?})");
    let pid = libc::pid_t::try_from(child.id()).expect("pid");
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let finished: serde_json::Value = err
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["fields"]["message"] == "replay finished")
        .expect("a 'replay finished' line");
    assert_eq!(finished["fields"]["interrupted"].as_bool(), Some(true));
    assert!(
        finished["fields"]["passes"].as_u64() >= Some(2),
        "{finished}"
    );
    assert!(!err.contains("ERROR"), "{err}");
}
