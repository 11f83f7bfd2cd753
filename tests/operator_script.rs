//! Scripted `[[operator]]` requests in the daemons: the lockstep daemons play them at the plant
//! times `asv sim` does (same payloads, same metrics), and a real-time plant plays them through
//! the operator server, audited with source "script", at plant time ≥ each entry's `at_s`.
//! `asv log stats` lists the audited requests; `asv sim --duration 0` is refused.

mod common;

use asv_shared::config::LawKind;
use asv_shared::messages::{MODE_ESTOP, OperatorAuditMsg, PlantMode, ThrustCommand, VesselState};
use asv_shared::operator::RequestSource;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{TempDir, instance, run_asv};

/// The law switch of configs/law-switch.toml (mp-stsmc → stsmc at 20 s), cut to 22 s.
const LAW_SWITCH: &str = "configs/law-switch.toml";
const LAW_SWITCH_S: &str = "22";

fn unstamped_state(s: &VesselState) -> VesselState {
    VesselState {
        tick_target_ns: 0,
        tick_wake_ns: 0,
        publish_ns: 0,
        publish_wall_ns: 0,
        ..*s
    }
}

fn unstamped_command(c: &ThrustCommand) -> ThrustCommand {
    ThrustCommand {
        recv_ns: 0,
        publish_ns: 0,
        compute_ns: 0,
        publish_wall_ns: 0,
        ..*c
    }
}

#[test]
fn lockstep_daemons_play_the_law_switch_exactly_as_asv_sim() {
    let dir = TempDir::new("script-lockstep");
    let inst = instance("scriptlock");
    let path = common::lockstep_log(dir.path(), &inst, LAW_SWITCH_S, &["--config", LAW_SWITCH]);
    let log = asv_recorder::read_log(&path).expect("log");

    let mut cfg = asv_shared::Config::load(Some(std::path::Path::new(LAW_SWITCH))).expect("cfg");
    cfg.duration_s = 22.0;
    let sim = asv::sim::messages(&cfg);
    assert_eq!(log.states.len(), 2200);
    let states: Vec<_> = log.states.iter().map(unstamped_state).collect();
    let commands: Vec<_> = log.commands.iter().map(unstamped_command).collect();
    assert_eq!(states, sim.states, "states differ from asv sim");
    assert_eq!(commands, sim.commands, "commands differ from asv sim");
    // The switch itself: stsmc from the state at t = 20 s on, with the scripted settings.
    let first = commands
        .iter()
        .position(|c| c.controller_id == LawKind::Stsmc.id())
        .expect("the law switched");
    assert_eq!(commands[first].t, 20.0);
    assert_eq!(commands[first].settings_seq, 1);
    assert!(commands[..first].iter().all(|c| c.settings_seq == 0));

    // Metrics of the log equal asv sim's.
    let file = path.to_str().expect("utf-8");
    let (status, stats, stderr) = run_asv(&["log", "stats", file, "--json"]);
    assert!(status.success(), "{stderr}");
    let stats: serde_json::Value = serde_json::from_str(&stats).expect("stats JSON");
    let (status, sim_json, stderr) = run_asv(&[
        "sim",
        "--config",
        LAW_SWITCH,
        "--duration",
        LAW_SWITCH_S,
        "--json",
    ]);
    assert!(status.success(), "{stderr}");
    let sim_json: serde_json::Value = serde_json::from_str(&sim_json).expect("sim JSON");
    assert!(stats["tracking"].is_object(), "{stats}");
    assert_eq!(stats["tracking"], sim_json["controllers"]["mp-stsmc"]);

    // The audit trail: one scripted request, accepted, decided at plant time 20 s.
    let audits: Vec<&OperatorAuditMsg> = log.operator.iter().collect();
    assert_eq!(audits.len(), 1, "{audits:?}");
    let a = audits[0];
    assert_eq!(
        (a.source, a.accepted, a.request(), a.settings_seq, a.t),
        (RequestSource::Script as u32, 1, "law stsmc", 1, 20.0)
    );

    // `asv log stats` lists it, as text and JSON; the settings are recorded too.
    assert_eq!(stats["topics"]["/asv/operator"]["count"], 1);
    assert_eq!(stats["topics"]["/asv/settings"]["count"], 2, "{stats}");
    let requests = stats["requests"].as_array().expect("requests");
    assert_eq!(requests.len(), 1, "{stats}");
    let r = &requests[0];
    assert_eq!(
        (
            &r["t_s"],
            &r["source"],
            &r["request"],
            &r["accepted"],
            &r["reason"]
        ),
        (
            &serde_json::json!(20.0),
            &serde_json::json!("script"),
            &serde_json::json!("law stsmc"),
            &serde_json::json!(true),
            &serde_json::json!("")
        )
    );
    let (status, text, stderr) = run_asv(&["log", "stats", file]);
    assert!(status.success(), "{stderr}");
    assert!(
        text.contains("operator request at t = 20.000 s (script): law stsmc: accepted"),
        "{text}"
    );
}

/// A real-time run with a script of a law switch, an estop and an auto.
const REALTIME_SCRIPT: &str = r#"
name = "script-realtime"
duration_s = 0.0    # until stopped: the test stops it once it saw the route flown

[[operator]]
at_s = 0.3
request = "law stsmc"

[[operator]]
at_s = 0.6
request = "mode estop"

[[operator]]
at_s = 0.9
request = "mode auto"

[[operator]]
at_s = 1.2
request = "reference waypoints configs/routes/square.toml"
"#;

#[test]
fn a_realtime_plant_plays_the_script_through_the_operator_server() {
    let dir = TempDir::new("script-realtime");
    let inst = instance("scriptrt");
    let cfg_path = dir.path().join("script.toml");
    std::fs::write(&cfg_path, REALTIME_SCRIPT).expect("config");
    let out = dir.path().join("logs");
    std::fs::create_dir_all(&out).expect("out dir");
    let run = Command::new(common::asv())
        .args([
            "run",
            "--no-gateway",
            "--config",
            cfg_path.to_str().expect("utf-8"),
        ])
        .args(["--instance", &inst, "--out", out.to_str().expect("utf-8")])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("asv run");
    // While it runs, a client's request the plant refuses (a negative gain).
    let deadline = Instant::now() + Duration::from_secs(20);
    let refused = loop {
        let (status, _, stderr) = run_asv(&["ctl", "--instance", &inst, "gains", "k1=-1"]);
        if !stderr.contains("no running system") || Instant::now() > deadline {
            break (status.code(), stderr);
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if refused.0 != Some(1) {
        let ended = run.wait_with_output().expect("asv run ends");
        panic!(
            "{}; asv run: {}",
            refused.1,
            String::from_utf8_lossy(&ended.stderr)
        );
    }
    assert!(refused.1.contains("refused: gain "), "{}", refused.1);
    // Once the route is flown, the status reports its progress.
    let route = loop {
        let (status, stdout, stderr) = run_asv(&["ctl", "--instance", &inst, "--json", "status"]);
        let answer: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_default();
        let route = answer["status"]["reference"]["route"].clone();
        if route.is_object() {
            break answer["status"]["reference"].clone();
        }
        assert!(
            status.success() && Instant::now() < deadline,
            "no route progress in the status: {stdout} {stderr}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(route["kind"], "route", "{route}");
    assert_eq!(route["tracked"], "route", "{route}");
    assert_eq!(route["route"]["legs"], 4, "{route}");
    assert_eq!(route["route"]["leg"], 0, "{route}");
    assert_eq!(route["route"]["done"], false, "{route}");
    let fraction = route["route"]["leg_fraction"].as_f64().unwrap_or(-1.0);
    assert!((0.0..=1.0).contains(&fraction), "{route}");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(run.id() as i32, libc::SIGTERM) };
    let ended = run.wait_with_output().expect("asv run ends");
    assert!(
        ended.status.success(),
        "asv run: {}",
        String::from_utf8_lossy(&ended.stderr)
    );
    let path = common::the_log_in(&out);
    let log = asv_recorder::read_log(&path).expect("log");

    // Audited as the script's, in order, each decided at plant time ≥ its at_s.
    let script: Vec<_> = log
        .operator
        .iter()
        .filter(|a| a.source == RequestSource::Script as u32)
        .collect();
    let expected = [
        (0.3, "law stsmc"),
        (0.6, "mode estop"),
        (0.9, "mode auto"),
        (1.2, "reference waypoints (4 points, arrival radius 0.25 m)"),
    ];
    assert_eq!(script.len(), 4, "{:?}", log.operator);
    for (k, (a, (at_s, text))) in script.iter().zip(expected).enumerate() {
        assert_eq!((a.request_id, a.request(), a.accepted), (k as u64, text, 1));
        assert!(a.t >= at_s - 1e-9, "{text} decided at t = {}", a.t);
    }
    assert_eq!(script[0].settings_seq, 1);
    assert_eq!(script[1].mode, MODE_ESTOP);
    assert_eq!(script[2].mode, PlantMode::Auto as u32);

    // Their effects, from the messages: the law from plant time ≥ 0.3 s, zero thrust in estop
    // from plant time ≥ 0.6 s, running again from ≥ 0.9 s.
    let switched = log
        .commands
        .iter()
        .find(|c| c.settings_seq == 1)
        .expect("settings adopted");
    assert!(switched.t >= 0.3 - 1e-9, "adopted at {}", switched.t);
    assert_eq!(switched.controller_id, LawKind::Stsmc.id());
    let estop: Vec<_> = log.states.iter().filter(|s| s.mode == MODE_ESTOP).collect();
    assert!(!estop.is_empty(), "no state in estop");
    assert!(estop[0].t >= 0.6 - 1e-9, "estop at {}", estop[0].t);
    // After the first estop state's period every estop state shows zero applied thrust.
    assert!(
        estop[1..].iter().all(|s| s.tau_applied == [0.0; 3]),
        "thrust in estop"
    );
    let resumed = log
        .states
        .iter()
        .find(|s| s.t > estop[0].t && s.mode == PlantMode::Auto as u32)
        .expect("auto resumed");
    assert!(resumed.t >= 0.9 - 1e-9, "auto at {}", resumed.t);
    eprintln!(
        "scripted at 0.3/0.6/0.9 s: decided at {:.3}/{:.3}/{:.3} s; adopted at {:.3} s, \
         estop state at {:.3} s, running again at {:.3} s",
        script[0].t, script[1].t, script[2].t, switched.t, estop[0].t, resumed.t
    );

    // `asv log stats` lists every request with its source and outcome, the refusal's reason.
    let file = path.to_str().expect("utf-8");
    let (status, stats, stderr) = run_asv(&["log", "stats", file, "--json"]);
    assert!(status.success(), "{stderr}");
    let stats: serde_json::Value = serde_json::from_str(&stats).expect("stats JSON");
    let listed: Vec<(String, String, bool)> = stats["requests"]
        .as_array()
        .expect("requests")
        .iter()
        .map(|r| {
            let text = |k: &str| r[k].as_str().unwrap_or_default().to_owned();
            (text("source"), text("request"), r["accepted"] == true)
        })
        .collect();
    let refusal = stats["requests"]
        .as_array()
        .and_then(|rs| rs.iter().find(|r| r["accepted"] == false))
        .expect("the refused request is listed");
    assert_eq!(refusal["source"], "client");
    assert_eq!(refusal["request"], "gains k1=-1");
    let reason = refusal["reason"].as_str().unwrap_or_default();
    assert!(reason.starts_with("gain "), "{reason}");
    let scripted: Vec<_> = listed.iter().filter(|r| r.0 == "script").collect();
    assert_eq!(scripted.len(), 4, "{listed:?}");
    assert!(
        scripted
            .iter()
            .zip(expected)
            .all(|(r, (_, text))| r.1 == text && r.2)
    );
    let (status, text, stderr) = run_asv(&["log", "stats", file]);
    assert!(status.success(), "{stderr}");
    assert!(text.contains("(script): mode estop: accepted"), "{text}");
    assert!(
        text.contains(&format!("(client): gains k1=-1: refused: {reason}")),
        "{text}"
    );
}

#[test]
fn asv_sim_refuses_to_run_until_stopped() {
    let started = Instant::now();
    let (status, stdout, stderr) = run_asv(&["sim", "--duration", "0"]);
    assert_eq!(status.code(), Some(2), "{stdout} {stderr}");
    assert!(
        stderr.contains("duration 0") && stderr.contains("until stopped"),
        "{stderr}"
    );
    assert!(stdout.is_empty(), "{stdout}");
    // Refused before simulating anything.
    assert!(started.elapsed() < Duration::from_secs(10));
    let cfg = dir_config("duration_s = 0\n");
    let (status, _, stderr) = run_asv(&["sim", "--config", cfg.1.to_str().expect("utf-8")]);
    assert_eq!(status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("until stopped"), "{stderr}");
}

/// A config file of `text` in a fresh directory (kept alive by the returned guard).
fn dir_config(text: &str) -> (TempDir, std::path::PathBuf) {
    let dir = TempDir::new("sim-duration-0");
    let path = dir.path().join("forever.toml");
    std::fs::write(&path, text).expect("config");
    (dir, path)
}
