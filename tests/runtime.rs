//! The three daemons as real processes: supervision, crashes, restarts and bad input.

mod common;

use std::time::Duration;

use asv_shared::ipc::live_nodes;
use asv_shared::messages::{EventCode, PlantMode};
use common::{Daemon, Probe, TempDir, instance, run_asv};

const WATCHDOG_NS: u64 = 100_000_000; // runtime.watchdog_s of the paper config
const PERIOD_NS: u64 = 10_000_000; // 100 Hz

#[test]
fn bad_config_exits_2_names_the_key_and_starts_nothing() {
    let dir = TempDir::new("badcfg");
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[runtime]\nwatchdog_s = -1.0\n").expect("write");
    let inst = instance("badcfg");
    let cfg = path.to_str().expect("utf-8 path");
    for cmd in ["run", "plant", "controller", "recorder"] {
        let (status, _, stderr) = run_asv(&[cmd, "--config", cfg, "--instance", &inst]);
        assert_eq!(status.code(), Some(2), "asv {cmd}: {stderr}");
        assert!(
            stderr.contains("runtime.watchdog_s"),
            "asv {cmd} does not name the key: {stderr}"
        );
    }
    let (status, _, stderr) = run_asv(&["run", "--controller", "pid", "--instance", &inst]);
    assert_eq!(status.code(), Some(2));
    assert!(stderr.contains("pid"), "{stderr}");
    assert!(
        live_nodes(&inst).is_empty(),
        "left running: {:?}",
        live_nodes(&inst)
    );
}

#[test]
fn a_second_plant_for_the_same_instance_is_refused() {
    let inst = instance("twoplants");
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "60"]);
    let (status, _, stderr) = run_asv(&["plant", "--instance", &inst, "--duration", "1"]);
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("already running") && stderr.contains(&plant.pid().to_string()),
        "{stderr}"
    );
    assert!(plant.stop().success());
}

#[test]
fn controller_killed_plant_goes_safe_within_the_watchdog_and_recovers() {
    let inst = instance("killctl");
    let probe = Probe::new(&inst);
    let controller = Daemon::start("controller", &["--instance", &inst]);
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "60"]);
    let s = Duration::from_secs(10);
    probe.state_where(s, |st| {
        st.seq >= 100 && st.cmd_seq != u64::MAX && st.mode == PlantMode::Auto as u32
    });
    controller.kill9();
    let last_cmd = *probe
        .drain_commands()
        .last()
        .expect("commands before the kill");
    let safe = probe.state_where(s, |st| st.mode == PlantMode::Safe as u32);
    let delay = safe.tick_target_ns - last_cmd.publish_ns;
    assert!(
        (WATCHDOG_NS..=WATCHDOG_NS + 2 * PERIOD_NS).contains(&delay),
        "safe state {} ms after the last command",
        delay as f64 / 1e6
    );
    assert_eq!(safe.tau_applied, [0.0; 3], "safe state means zero thrust");
    probe.event_where(s, |e| e.code == EventCode::SafeStateEntered as u32);

    let controller = Daemon::start("controller", &["--instance", &inst]);
    let back = probe.state_where(s, |st| st.mode == PlantMode::Auto as u32);
    probe.event_where(s, |e| e.code == EventCode::SafeStateLeft as u32);
    let later = probe.state_where(s, |st| st.seq >= back.seq + 100);
    assert_eq!(later.mode, PlantMode::Auto as u32);
    assert!(later.cmd_seq != u64::MAX && later.tau_applied != [0.0; 3]);
    let misses = later.deadline_misses - back.deadline_misses;
    assert!(
        misses <= 20,
        "{misses} deadline misses in 100 ticks after the restart"
    );
    assert!(plant.stop().success());
    assert!(controller.stop().success());
}

#[test]
fn plant_killed_controller_reports_it_and_recovers() {
    let inst = instance("killplant");
    let probe = Probe::new(&inst);
    let controller = Daemon::start("controller", &["--instance", &inst]);
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "60"]);
    let s = Duration::from_secs(10);
    probe.state_where(s, |st| st.seq >= 50 && st.cmd_seq != u64::MAX);
    plant.kill9();
    probe.event_where(s, |e| e.code == EventCode::PlantSilent as u32);
    // Starting it again works although the dead process still held its IPC resources.
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "60"]);
    probe.event_where(s, |e| e.code == EventCode::PlantRestarted as u32);
    probe.event_where(s, |e| e.code == EventCode::PlantResumed as u32);
    let st = probe.state_where(s, |st| {
        st.seq >= 50 && st.seq < 1000 && st.cmd_seq != u64::MAX
    });
    assert_eq!(st.mode, PlantMode::Auto as u32);
    assert!(plant.stop().success());
    assert!(controller.stop().success());
}

fn json_f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

#[test]
fn asv_run_in_real_time_agrees_with_sim() {
    let dir = TempDir::new("run-rt");
    let inst = instance("runrt");
    let out = dir.path().to_str().expect("utf-8");
    let (status, stdout, stderr) = run_asv(&[
        "run",
        "--duration",
        "6",
        "--instance",
        &inst,
        "--gateway-listen",
        "127.0.0.1:0",
        "--foxglove-listen",
        "127.0.0.1:0",
        "--out",
        out,
        "--json",
    ]);
    assert!(status.success(), "asv run failed: {stderr}");
    let s: serde_json::Value = serde_json::from_str(&stdout).expect("summary JSON");
    assert_eq!(
        s["stats"]["topics"]["/asv/state"]["count"], 600,
        "{}",
        s["stats"]["topics"]
    );
    let (run, sim) = (
        json_f64s(&s["stats"]["tracking"]["rms_error"]),
        json_f64s(&s["sim"]["rms_error"]),
    );
    // Real time adds state-to-command latency and, on this VM, host stalls that hold a command
    // or trip the watchdog. Measured over 40 s (docs/realtime.md): RMS errors within 1.5 % on a
    // quiet run, 6.3 % on one with four watchdog trips. A law that lost its commands would be off
    // by far more (zero thrust leaves e_x at 0.5 m).
    for i in 0..3 {
        assert!(
            (run[i] - sim[i]).abs() <= 0.15 * sim[i],
            "axis {i}: run {} vs sim {}",
            run[i],
            sim[i]
        );
    }
    assert!(
        live_nodes(&inst).is_empty(),
        "left running: {:?}",
        live_nodes(&inst)
    );
}

#[test]
fn asv_run_restarts_a_daemon_that_died_and_reports_it() {
    let dir = TempDir::new("run-respawn");
    let inst = instance("respawn");
    let probe = Probe::new(&inst);
    let mut run = std::process::Command::new(common::asv())
        .args([
            "run",
            "--duration",
            "8",
            "--instance",
            &inst,
            "--gateway-listen",
            "127.0.0.1:0",
            "--foxglove-listen",
            "127.0.0.1:0",
            "--out",
            dir.path().to_str().expect("utf-8"),
        ])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("asv run");
    let s = Duration::from_secs(15);
    probe.state_where(s, |st| st.seq >= 100 && st.cmd_seq != u64::MAX);
    let pid =
        asv_shared::ipc::live_node_pid(&format!("{inst}-controller")).expect("controller pid");
    // SAFETY: kill(2) on the controller that asv run started.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    probe.state_where(s, |st| st.mode == PlantMode::Safe as u32);
    // Restarted with back-off: commands flow again and the plant leaves the safe state.
    probe.event_where(s, |e| e.code == EventCode::SafeStateLeft as u32);
    let status = run.wait().expect("wait");
    let mut stderr = String::new();
    std::io::Read::read_to_string(run.stderr.as_mut().expect("stderr"), &mut stderr).expect("read");
    assert_eq!(
        status.code(),
        Some(1),
        "a daemon died, so the run fails: {stderr}"
    );
    assert!(
        stderr.contains("died") && stderr.contains("restarted"),
        "{stderr}"
    );
    drop(probe);
    assert!(
        live_nodes(&inst).is_empty(),
        "left running: {:?}",
        live_nodes(&inst)
    );
}

#[test]
fn lockstep_run_publishes_exactly_the_payloads_of_asv_sim() {
    let dir = TempDir::new("lockstep-payloads");
    let inst = instance("lockpay");
    let path = common::lockstep_log(dir.path(), &inst, "2", &["--controller", "stsmc"]);
    let log = asv_recorder::read_log(&path).expect("log");
    let mut cfg = asv_shared::Config::paper();
    cfg.duration_s = 2.0;
    cfg.controller.law = asv_shared::LawKind::Stsmc;
    let sim = asv::sim::messages(&cfg);
    // Everything but the clock stamps, which no two runs share.
    let unstamped_states: Vec<_> = log
        .states
        .iter()
        .map(|s| asv_shared::messages::VesselState {
            tick_target_ns: 0,
            tick_wake_ns: 0,
            publish_ns: 0,
            publish_wall_ns: 0,
            ..*s
        })
        .collect();
    let unstamped_commands: Vec<_> = log
        .commands
        .iter()
        .map(|c| asv_shared::messages::ThrustCommand {
            recv_ns: 0,
            publish_ns: 0,
            compute_ns: 0,
            publish_wall_ns: 0,
            ..*c
        })
        .collect();
    assert_eq!(unstamped_states.len(), 200);
    assert_eq!(unstamped_states, sim.states);
    assert_eq!(unstamped_commands, sim.commands);
}
