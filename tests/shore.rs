//! The shore link over Zenoh with real processes on loopback: plant and controller daemons,
//! `asv bridge` on a free port (or all of them under `asv run --shore`), and two independent
//! shores — Zenoh's own Python client (`eclipse-zenoh`, decoding the state with
//! `mcap-ros2-support` and the schema text the vessel serves) and `asv shore`, whose recording
//! the official Python MCAP readers read. Every wait is bounded. Across network namespaces:
//! tests/netns_shore.rs.

mod common;

use std::collections::HashMap;
use std::net::TcpListener;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::netns::Proc;
use common::{Daemon, TempDir, instance, python_dump, run_asv, the_log_in};
use serde_json::Value;

const TOKEN: &str = "shore-token-0123456789";

/// A TCP port free on loopback a moment ago.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// One vessel: controller, plant (until stopped) and its bridge listening on `endpoint`.
struct Vessel {
    probe: common::Probe,
    bridge: Daemon,
    _plant: Daemon,
    _controller: Daemon,
}

fn vessel(inst: &str, name: &str, endpoint: &str, token: Option<&str>) -> Vessel {
    let controller = Daemon::start("controller", &["--instance", inst]);
    let plant = Daemon::start("plant", &["--instance", inst, "--duration", "0"]);
    let probe = common::Probe::new(inst);
    let env: Vec<(&str, &str)> = token
        .map(|t| ("ASV_GATEWAY_TOKEN", t))
        .into_iter()
        .collect();
    let bridge = Daemon::start_env(
        "bridge",
        &["--instance", inst, "--name", name, "--listen", endpoint],
        &env,
    );
    Vessel {
        probe,
        bridge,
        _plant: plant,
        _controller: controller,
    }
}

/// Runs tests/python/zenoh_client.py and parses its JSON output.
fn python(args: &[&str]) -> Value {
    common::python_json("zenoh_client.py", args)
}

fn the_reply(v: &Value) -> &Value {
    let replies = v["replies"].as_array().expect("replies");
    assert_eq!(replies.len(), 1, "{v}");
    &replies[0]
}

#[test]
fn zenoh_python_client_decodes_the_state_and_only_the_token_commands() {
    let inst = instance("shore-py");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let v = vessel(&inst, "vessel1", &endpoint, Some(TOKEN));

    // Telemetry: 4 s of asv/** through Zenoh's own client, the state decoded by the official
    // CDR decoder with the schema text the vessel serves.
    let out = python(&["watch", &endpoint, "vessel1", "4"]);
    assert_eq!(out["schema_name"], "asv_msgs/msg/VesselState");
    assert_eq!(
        out["encodings"]["asv/vessel1/state"], "application/cdr;asv_msgs/msg/VesselState",
        "{out}"
    );
    assert_eq!(
        out["encodings"]["asv/vessel1/status"], "application/cdr;asv_msgs/msg/Status",
        "{out}"
    );
    let states = out["states"].as_array().expect("states");
    // shore.state_hz 10 for 4 s: at least 90 % of 40, and never above the rate (+1 at an edge).
    assert!((36..=41).contains(&states.len()), "{} states", states.len());
    let status = out["counts"]["asv/vessel1/status"].as_u64().unwrap_or(0);
    assert!(
        (6..=9).contains(&status),
        "{status} statuses at 2 Hz in 4 s"
    );
    let seqs: Vec<u64> = states
        .iter()
        .map(|s| s["seq"].as_u64().expect("seq"))
        .collect();
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    // Decimated from 100 Hz to 10 Hz: about ten plant ticks apart.
    let gaps: Vec<u64> = seqs.windows(2).map(|w| w[1] - w[0]).collect();
    let mean = gaps.iter().sum::<u64>() as f64 / gaps.len() as f64;
    assert!((9.0..=11.0).contains(&mean), "{gaps:?}");
    // The decoded content is the plant's: the same pose as the probe saw for that seq.
    let mut seen: HashMap<u64, [f64; 3]> = HashMap::new();
    while let Some(s) = v.probe.states.try_recv().expect("recv") {
        seen.insert(s.seq, s.eta);
    }
    let mut compared = 0;
    for s in states {
        assert_eq!(s["mode"], 0, "running: {s}");
        if let Some(eta) = seen.get(&s["seq"].as_u64().expect("seq")) {
            for (a, b) in eta.iter().zip(s["eta"].as_array().expect("eta")) {
                assert!((a - b.as_f64().expect("f64")).abs() <= 1e-12 * a.abs().max(1.0));
            }
            compared += 1;
        }
    }
    assert!(
        compared >= 10,
        "only {compared} states compared with the probe"
    );

    // No token, a wrong token: refused, and nothing changes.
    let estop = r#"{"mode":"estop"}"#;
    for args in [
        vec!["request", &endpoint, "vessel1", estop],
        vec!["request", &endpoint, "vessel1", estop, "wrong-token"],
    ] {
        let ack = python(&args);
        let ack = the_reply(&ack);
        assert_eq!(ack["accepted"], false, "{ack}");
        assert!(
            ack["reason"]
                .as_str()
                .is_some_and(|r| r.contains("unauthenticated")),
            "{ack}"
        );
        assert_eq!(ack["status"], Value::Null, "never reached the plant: {ack}");
    }
    let after = v.probe.state_where(Duration::from_secs(5), |_| true);
    let later = v
        .probe
        .state_where(Duration::from_secs(5), |s| s.seq > after.seq + 20);
    assert_eq!(later.mode, 0, "still running after refused requests");

    // A malformed body with the token: refused by the bridge, naming the problem.
    let bad = python(&[
        "request",
        &endpoint,
        "vessel1",
        r#"{"mode":"estop","x":1}"#,
        TOKEN,
    ]);
    assert_eq!(the_reply(&bad)["accepted"], false, "{bad}");

    // With the token: accepted, and the plant applies zero thrust.
    let ok = python(&["request", &endpoint, "vessel1", estop, TOKEN]);
    let ack = the_reply(&ok);
    assert_eq!(ack["accepted"], true, "{ack}");
    assert_eq!(ack["status"]["mode"], "estop", "{ack}");
    let s = v.probe.state_where(Duration::from_secs(5), |s| s.mode == 3);
    let later = v
        .probe
        .state_where(Duration::from_secs(5), |x| x.seq > s.seq + 1);
    assert_eq!(later.tau_applied, [0.0; 3]);
    assert!(v.bridge.stop().success(), "a clean stop on SIGTERM");
}

#[test]
fn two_vessels_on_one_shore_and_a_request_reaches_only_its_target() {
    let (ea, eb) = (
        format!("tcp/127.0.0.1:{}", free_port()),
        format!("tcp/127.0.0.1:{}", free_port()),
    );
    let a = vessel(&instance("shore-a"), "alpha", &ea, Some(TOKEN));
    let b = vessel(&instance("shore-b"), "bravo", &eb, Some(TOKEN));
    let link = ["--connect", ea.as_str(), "--connect", eb.as_str()];

    let mut watch = vec!["shore", "watch", "--once", "--json", "--window", "3"];
    watch.extend(link);
    let (st, out, err) = run_asv(&watch);
    assert!(st.success(), "{err}");
    let table: Value = serde_json::from_str(out.trim()).expect("one JSON table");
    let rows = table["vessels"].as_array().expect("vessels");
    let names: Vec<&str> = rows.iter().filter_map(|r| r["vessel"].as_str()).collect();
    assert_eq!(names, ["alpha", "bravo"], "{table}");
    for r in rows {
        assert_eq!(r["mode"], "auto", "{r}");
        assert_eq!(r["law"], "mp-stsmc", "{r}");
        assert!(
            r["heartbeat_age_s"].as_f64().is_some_and(|a| a < 1.0),
            "{r}"
        );
        // The first state may arrive a little into the window; 90 % of 10 Hz over 3 s.
        assert!(r["link_quality"].as_f64().is_some_and(|q| q >= 0.9), "{r}");
        assert!(
            r["position"].as_array().is_some_and(|p| p.len() == 3),
            "{r}"
        );
    }

    // estop for bravo only, the token from a 0600 file.
    let dir = TempDir::new("shore-token");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, TOKEN).expect("write token");
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&token_file, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let tf = token_file.to_str().expect("utf-8");
    let mut ctl = vec!["shore", "ctl", "--token-file", tf];
    ctl.extend(link);
    ctl.extend(["bravo", "estop"]);
    let (st, out, err) = run_asv(&ctl);
    assert!(st.success(), "{err}");
    let ack: Value = serde_json::from_str(out.trim()).expect("ack JSON");
    assert_eq!(ack["accepted"], true, "{ack}");
    b.probe.state_where(Duration::from_secs(5), |s| s.mode == 3);
    let sa = a.probe.state_where(Duration::from_secs(5), |_| true);
    let sa = a
        .probe
        .state_where(Duration::from_secs(5), |s| s.seq > sa.seq + 50);
    assert_eq!(sa.mode, 0, "alpha is untouched");

    // Without the token: refused (exit 1), and alpha stays running.
    let mut ctl = vec!["shore", "ctl", "--timeout", "5"];
    ctl.extend(link);
    ctl.extend(["alpha", "estop"]);
    let (st, out, _) = run_asv(&ctl);
    assert_eq!(st.code(), Some(1), "{out}");
    let ack: Value = serde_json::from_str(out.trim()).expect("ack JSON");
    assert_eq!(ack["accepted"], false, "{ack}");
    let sa = a
        .probe
        .state_where(Duration::from_secs(5), |s| s.seq > sa.seq + 20);
    assert_eq!(sa.mode, 0);
}

#[test]
fn bad_endpoints_names_and_shore_config_are_refused_with_exit_code_2() {
    let inst = instance("shore-bad");
    for (args, needle) in [
        (
            vec!["bridge", "--instance", &inst, "--listen", "127.0.0.1:7447"],
            "--listen",
        ),
        (
            vec!["bridge", "--instance", &inst, "--connect", "quic/1.2.3.4:1"],
            "--connect",
        ),
        (vec!["bridge", "--instance", &inst, "--name", "a/b"], "a/b"),
        (
            vec!["shore", "ctl", "--connect", "tcp/127.0.0.1:1", "v", "fly"],
            "fly",
        ),
        // Checked before anything starts.
        (
            vec!["run", "--instance", &inst, "--shore", "127.0.0.1:7447"],
            "--shore",
        ),
    ] {
        let (st, _, err) = run_asv(&args);
        assert_eq!(st.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let dir = TempDir::new("shore-config");
    for (toml, key) in [
        ("[shore]\nstate_hz = 0.0\n", "shore.state_hz"),
        ("[shore]\nevent_queue = 0\n", "shore.event_queue"),
        ("[shore]\nlisten = [\"http://x\"]\n", "shore.listen"),
        ("[shore]\ninstance = \"a b\"\n", "shore.instance"),
    ] {
        let path = dir.path().join("c.toml");
        std::fs::write(&path, toml).expect("write config");
        let p = path.to_str().expect("utf-8");
        let (st, _, err) = run_asv(&["bridge", "--instance", &inst, "--config", p]);
        assert_eq!(st.code(), Some(2), "{toml}: {err}");
        assert!(err.contains(key), "{toml}: {err}");
    }
}

/// `asv run --duration 0 --no-gateway --json --instance INST --out OUT` plus `extra`.
fn asv_run(inst: &str, out: &Path, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(common::asv());
    cmd.args([
        "run",
        "--duration",
        "0",
        "--no-gateway",
        "--json",
        "--instance",
        inst,
    ])
    .arg("--out")
    .arg(out)
    .args(extra);
    Proc::spawn("asv run", cmd)
}

/// SIGTERM to a run: it ends with success, and its recorder's MCAP is finished (the official
/// Python readers need its summary section) and holds the run's states.
fn stop_cleanly(run: Proc, out: &Path) {
    let summary = run.stop_run();
    let log = the_log_in(out);
    assert_eq!(
        summary["files"],
        serde_json::json!([log.to_str().expect("utf-8")]),
        "{summary}"
    );
    let dump = python_dump(&log);
    let states = dump.iter().filter(|m| m["topic"] == "/asv/state").count();
    assert!(states > 100, "{states} states in the run's log");
}

/// The states the Python Zenoh client decoded in `seconds` from `vessel`.
fn states_seen(endpoint: &str, vessel: &str, seconds: f64) -> Vec<Value> {
    let out = python(&["watch", endpoint, vessel, &seconds.to_string()]);
    out["states"].as_array().expect("states").clone()
}

#[test]
fn asv_run_shore_starts_the_bridge_and_a_sigterm_ends_the_whole_run_cleanly() {
    let inst = instance("shore-run");
    let out = TempDir::new("shore-run");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let run = asv_run(&inst, out.path(), &["--shore", &endpoint]);
    // The bridge names the vessel by runtime.instance; 10 Hz for 3 s.
    let states = states_seen(&endpoint, &inst, 3.0);
    assert!((27..=31).contains(&states.len()), "{} states", states.len());
    assert!(states.iter().all(|s| s["mode"] == 0), "running");
    stop_cleanly(run, out.path());
}

#[test]
fn shore_endpoints_in_the_config_start_the_bridge_under_asv_run() {
    let inst = instance("shore-cfg");
    let out = TempDir::new("shore-cfg");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = out.path().join("shore.toml");
    let toml =
        format!("[shore]\nlisten = [\"{endpoint}\"]\ninstance = \"cfgvessel\"\nstate_hz = 5.0\n");
    std::fs::write(&cfg, toml).expect("write config");
    let logs = out.path().join("logs");
    let run = asv_run(&inst, &logs, &["--config", cfg.to_str().expect("utf-8")]);
    // shore.state_hz 5 for 2 s, under the name shore.instance.
    let states = states_seen(&endpoint, "cfgvessel", 2.0);
    assert!((9..=11).contains(&states.len()), "{} states", states.len());
    stop_cleanly(run, &logs);
}

#[test]
fn shore_watch_records_an_mcap_the_python_readers_decode() {
    let inst = instance("shore-rec");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let v = vessel(&inst, "recorded", &endpoint, None);
    let dir = TempDir::new("shore-rec");
    let rec = dir.path().to_str().expect("utf-8");
    let (st, _, err) = run_asv(&[
        "shore",
        "watch",
        "--connect",
        &endpoint,
        "--once",
        "--window",
        "3",
        "--record",
        rec,
    ]);
    assert!(st.success(), "{err}");
    let log = the_log_in(dir.path());
    let name = log.file_name().and_then(|n| n.to_str()).expect("name");
    assert!(name.starts_with("recorded-"), "{name}");
    let dump = python_dump(&log);
    let states: Vec<&Value> = dump.iter().filter(|m| m["topic"] == "/asv/state").collect();
    // 10 Hz over a 3 s window that the first state may enter a little late.
    assert!((20..=31).contains(&states.len()), "{} states", states.len());
    let mut last_seq = None;
    for s in &states {
        assert_eq!(s["schema"], "asv_msgs/msg/VesselState", "{s}");
        let seq = s["msg"]["seq"].as_u64().expect("seq");
        assert!(last_seq < Some(seq), "seq {seq} after {last_seq:?}");
        last_seq = Some(seq);
        // Logged at its arrival on shore, after the plant published it (one host clock).
        let arrived = s["log_time"].as_u64().expect("log_time");
        let published = s["msg"]["publish_wall_ns"]
            .as_u64()
            .expect("publish_wall_ns");
        assert!(arrived >= published, "{s}");
        assert!(arrived - published < 1_000_000_000, "{s}");
    }
    // Every state is one the plant published: the probe saw the same seq with the same pose.
    let mut seen: HashMap<u64, [f64; 3]> = HashMap::new();
    while let Some(s) = v.probe.states.try_recv().expect("recv") {
        seen.insert(s.seq, s.eta);
    }
    let same = states
        .iter()
        .filter(|s| {
            let eta = s["msg"]["eta"].as_array().expect("eta");
            seen.get(&s["msg"]["seq"].as_u64().expect("seq"))
                .is_some_and(|e| {
                    e.iter()
                        .zip(eta)
                        .all(|(a, b)| b.as_u64() == Some(a.to_bits()))
                })
        })
        .count();
    assert!(same >= 10, "only {same} states matched the probe's");
}
