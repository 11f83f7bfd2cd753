//! The gateway as a real process, driven by an independent HTTP/1.1 client written here on a
//! plain TCP socket: every error code of the API, the token rules, the rate limit, metrics, and
//! the refusal to listen off loopback without a token. Loopback only; every loop bounded.

mod common;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Command, Stdio};
use std::time::Duration;

use asv::gateway_bench::FoxgloveClient;
use common::{Daemon, TempDir, asv, instance};
use serde_json::Value;

const TOKEN: &str = "test-token-0123456789";

/// The HTTP and WebSocket addresses of a gateway from its READY line.
fn addrs(g: &Daemon) -> (SocketAddr, SocketAddr) {
    asv::launcher::gateway_addresses(&g.ready).expect("READY names both addresses")
}

fn http_addr(g: &Daemon) -> SocketAddr {
    addrs(g).0
}

fn ws_addr(g: &Daemon) -> SocketAddr {
    addrs(g).1
}

fn start(name: &str, extra: &[&str], token: Option<&str>) -> Daemon {
    start_on(&instance(name), extra, token)
}

/// A gateway of instance `inst` on free loopback ports.
fn start_on(inst: &str, extra: &[&str], token: Option<&str>) -> Daemon {
    let mut args = vec![
        "--instance",
        inst,
        "--gateway-listen",
        "127.0.0.1:0",
        "--foxglove-listen",
        "127.0.0.1:0",
    ];
    args.extend_from_slice(extra);
    match token {
        Some(t) => Daemon::start_env("gateway", &args, &[("ASV_GATEWAY_TOKEN", t)]),
        None => Daemon::start_env("gateway", &args, &[]),
    }
}

/// One request; the status code and the body.
fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, String) {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    s.write_all(head.as_bytes()).expect("write head");
    // A server may answer (413) before reading all of a large body.
    let _ = s.write_all(body);
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let text = String::from_utf8_lossy(&raw).into_owned();
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line in {text:?}"));
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default();
    (code, body)
}

fn json_of(body: &str) -> Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("not JSON ({e}): {body:?}"))
}

fn post(addr: SocketAddr, path: &str, token: Option<&str>, body: &str) -> (u16, Value) {
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut headers = vec![("Content-Type", "application/json")];
    if let Some(a) = &auth {
        headers.push(("Authorization", a));
    }
    let (code, b) = request(addr, "POST", path, &headers, body.as_bytes());
    (code, json_of(&b))
}

#[test]
fn error_codes_without_a_plant() {
    let g = start("gw-errors", &[], Some(TOKEN));
    let a = http_addr(&g);

    // No plant: no status, commands cannot be delivered.
    let (code, body) = request(a, "GET", "/api/status", &[], b"");
    assert_eq!(code, 503, "{body}");
    assert!(json_of(&body)["error"].is_string());
    let (code, v) = post(a, "/api/mode", Some(TOKEN), r#"{"mode":"estop"}"#);
    assert_eq!(code, 503, "{v}");
    assert!(
        v["error"]
            .as_str()
            .is_some_and(|e| e.contains("no running plant")),
        "{v}"
    );

    // Token: missing, wrong (same length and not), right.
    assert_eq!(post(a, "/api/mode", None, r#"{"mode":"estop"}"#).0, 401);
    let wrong: String = TOKEN.chars().rev().collect();
    assert_eq!(
        post(a, "/api/mode", Some(&wrong), r#"{"mode":"estop"}"#).0,
        401
    );
    assert_eq!(
        post(a, "/api/mode", Some("x"), r#"{"mode":"estop"}"#).0,
        401
    );

    // Bodies.
    let big = format!(r#"{{"mode":"{}"}}"#, "e".repeat(17 << 10));
    let (code, v) = post(a, "/api/mode", Some(TOKEN), &big);
    assert_eq!(code, 413, "{v}");
    let (code, v) = post(a, "/api/mode", Some(TOKEN), r#"{"mode":"estop""#);
    assert_eq!(code, 400, "{v}");
    let (code, v) = post(a, "/api/mode", Some(TOKEN), r#"{"mode":"estop","speed":3}"#);
    assert_eq!((code, v["field"].as_str()), (400, Some("speed")), "{v}");
    let (code, v) = post(
        a,
        "/api/reference",
        Some(TOKEN),
        r#"{"reference":"station","x":1,"y":2}"#,
    );
    assert_eq!((code, v["field"].as_str()), (400, Some("psi")), "{v}");

    // Well-formed but refused by validation: 422 with the acknowledgement.
    for (path, body) in [
        ("/api/mode", r#"{"mode":"sideways"}"#),
        ("/api/law", r#"{"law":"pid"}"#),
        ("/api/gains", r#"{"gains":{"warp":9}}"#),
        (
            "/api/reference",
            r#"{"reference":"station","x":1e9,"y":0,"psi":0}"#,
        ),
    ] {
        let (code, v) = post(a, path, Some(TOKEN), body);
        assert_eq!(code, 422, "{path} {body}: {v}");
        assert_eq!(v["accepted"], false, "{v}");
        assert!(v["reason"].as_str().is_some_and(|r| !r.is_empty()), "{v}");
    }

    // Unknown routes and methods answer JSON too.
    let (code, body) = request(a, "GET", "/nope", &[], b"");
    assert_eq!(code, 404);
    assert!(json_of(&body)["error"].is_string());
    let (code, body) = request(a, "GET", "/api/mode", &[], b"");
    assert_eq!(code, 405);
    assert!(json_of(&body)["error"].is_string());
    let (code, body) = request(a, "GET", "/api/events?since=x", &[], b"");
    assert_eq!(
        (code, json_of(&body)["field"].as_str()),
        (400, Some("since"))
    );
    let (code, body) = request(a, "GET", "/api/events?since=0", &[], b"");
    assert_eq!(code, 200);
    assert!(json_of(&body)["events"].is_array());

    // Metrics: the families, no plant up, no live-view client.
    let (code, text) = request(a, "GET", "/metrics", &[], b"");
    assert_eq!(code, 200);
    for line in [
        "asv_daemon_up{daemon=\"plant\"} 0",
        "asv_gateway_clients 0",
        "asv_mode -1",
        "asv_deadline_misses_total 0",
        "asv_state_to_command_latency_seconds_count 0",
        "asv_wake_jitter_seconds_bucket{le=\"+Inf\"} 0",
        "asv_messages_lost_total{topic=\"/asv/state\"} 0",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "{line:?} missing in\n{text}"
        );
    }

    assert!(g.stop().success(), "clean stop on SIGTERM");
}

/// The nice value of every thread of process `pid` (field 19 of /proc/PID/task/TID/stat).
fn thread_nice_values(pid: i32) -> Vec<i64> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).expect("tasks");
    tasks
        .map(|t| {
            let stat = std::fs::read_to_string(t.expect("task").path().join("stat")).expect("stat");
            // Fields after the command name in parentheses start at field 3.
            let rest = &stat[stat.rfind(')').expect("comm") + 2..];
            rest.split(' ')
                .nth(19 - 3)
                .expect("nice")
                .parse()
                .expect("number")
        })
        .collect()
}

#[test]
fn every_gateway_thread_runs_at_the_configured_nice_value() {
    let g = start("gw-nice", &[], None);
    let nice = thread_nice_values(g.pid());
    assert!(nice.len() >= 2, "threads: {nice:?}");
    assert!(
        nice.iter().all(|&n| n == 10),
        "default gateway.nice 10: {nice:?}"
    );
}

#[test]
fn no_token_means_no_commands() {
    let g = start("gw-notoken", &[], None);
    let a = http_addr(&g);
    let (code, v) = post(a, "/api/mode", Some(TOKEN), r#"{"mode":"estop"}"#);
    assert_eq!(code, 403, "{v}");
    assert_eq!(request(a, "GET", "/metrics", &[], b"").0, 200);
    assert!(g.stop().success());
}

#[test]
fn refuses_non_loopback_without_a_token() {
    let out = Command::new(asv())
        .args([
            "gateway",
            "--instance",
            &instance("gw-open"),
            "--gateway-listen",
            "0.0.0.0:0",
            "--foxglove-listen",
            "127.0.0.1:0",
        ])
        .env_remove("ASV_GATEWAY_TOKEN")
        .stdin(Stdio::null())
        .output()
        .expect("run asv gateway");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("0.0.0.0") && err.contains("token"), "{err}");
}

#[test]
fn rate_limit_per_client() {
    let dir = TempDir::new("gw-rate");
    let cfg = dir.path().join("rate.toml");
    std::fs::write(
        &cfg,
        "[gateway]\nrate_limit_per_s = 0.1\nrate_limit_burst = 5\n",
    )
    .expect("write");
    let g = start("gw-rate", &["--config", cfg.to_str().expect("utf-8")], None);
    let a = http_addr(&g);
    let codes: Vec<u16> = (0..8)
        .map(|_| request(a, "GET", "/metrics", &[], b"").0)
        .collect();
    assert_eq!(codes, [200, 200, 200, 200, 200, 429, 429, 429]);
    let (code, body) = request(a, "GET", "/api/status", &[], b"");
    assert_eq!(code, 429);
    assert!(json_of(&body)["error"].is_string());
    assert!(g.stop().success());
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

#[test]
fn live_view_and_estop_against_a_running_plant() {
    use std::collections::HashMap;
    use std::time::Instant;

    let inst = instance("gw-live");
    let _controller = Daemon::start("controller", &["--instance", &inst]);
    let _plant = Daemon::start("plant", &["--instance", &inst, "--duration", "0"]);
    let probe = common::Probe::new(&inst);
    let g = start_on(&inst, &[], Some(TOKEN));
    let a = http_addr(&g);
    let ws = ws_addr(&g);

    // The live view: advertise, subscribe to /asv/state, decode by the schema's layout.
    let mut c = FoxgloveClient::connect(ws).expect("WebSocket upgrade");
    assert!(
        c.handshake
            .to_ascii_lowercase()
            .contains("sec-websocket-protocol: foxglove."),
        "{}",
        c.handshake
    );
    let schema_file = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/shared/asv_msgs/msg/VesselState.msg"
    ))
    .expect("VesselState.msg");
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut state_channel = None;
    while state_channel.is_none() && Instant::now() < deadline {
        let (op, p) = c.frame().expect("frame");
        if op != 1 {
            continue;
        }
        let v: Value = serde_json::from_slice(&p).expect("JSON control message");
        if v["op"] == "advertise" {
            for ch in v["channels"].as_array().into_iter().flatten() {
                if ch["topic"] == "/asv/state" {
                    assert_eq!(ch["encoding"], "cdr");
                    assert_eq!(ch["schemaEncoding"], "ros2msg");
                    assert_eq!(ch["schemaName"], "asv_msgs/msg/VesselState");
                    assert_eq!(ch["schema"].as_str(), Some(schema_file.as_str()));
                    state_channel = ch["id"].as_u64();
                }
            }
        }
    }
    let channel = state_channel.expect("/asv/state advertised");
    c.send_text(&format!(
        r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{channel}}}]}}"#
    ))
    .expect("subscribe");
    let window = Duration::from_secs(2);
    let mut received: Vec<(u64, [f64; 3])> = Vec::new();
    let mut first_at = None;
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline && first_at.is_none_or(|t: Instant| t.elapsed() < window) {
        let (op, p) = c.frame().expect("frame");
        if op != 2 || p.first() != Some(&1) {
            continue;
        }
        assert_eq!(u32::from_le_bytes(p[1..5].try_into().expect("4")), 7);
        let cdr = &p[13..];
        assert_eq!(&cdr[..4], &[0, 1, 0, 0], "CDR little-endian header");
        // After the header: stamp (8), seq (8), t (8), eta (3 × 8).
        let seq = u64::from_le_bytes(cdr[12..20].try_into().expect("8"));
        received.push((seq, [f64_at(cdr, 28), f64_at(cdr, 36), f64_at(cdr, 44)]));
        first_at.get_or_insert_with(Instant::now);
    }
    // Default max_rate_hz 20: about 40 in 2 s (decimated from the 100 Hz loop).
    assert!(
        (20..=45).contains(&received.len()),
        "{} messages in {window:?}",
        received.len()
    );
    assert!(
        received.windows(2).all(|w| w[1].0 > w[0].0 + 1),
        "decimated, in order"
    );
    // Content equals what a plain IPC subscriber saw for the same seq.
    let mut seen: HashMap<u64, [f64; 3]> = HashMap::new();
    while let Some(s) = probe.states.try_recv().expect("recv") {
        seen.insert(s.seq, s.eta);
    }
    let matched = received
        .iter()
        .filter(|(seq, eta)| seen.get(seq).is_some_and(|e| e == eta))
        .count();
    // Every one: the probe queues up to 4,096 states (40 s at 100 Hz), so none it saw is lost.
    assert_eq!(
        matched,
        received.len(),
        "of the live view's states, these match the bus"
    );

    // Status and metrics of a running system.
    let (code, body) = request(a, "GET", "/api/status", &[], b"");
    assert_eq!(code, 200, "{body}");
    assert!(json_of(&body)["uptime_s"].as_f64().is_some_and(|u| u > 0.0));
    let (_, text) = request(a, "GET", "/metrics", &[], b"");
    assert!(
        text.lines()
            .any(|l| l == "asv_daemon_up{daemon=\"plant\"} 1"),
        "{text}"
    );
    assert!(text.lines().any(|l| l == "asv_gateway_clients 1"), "{text}");

    // estop through the API: accepted, and the plant applies zero thrust.
    let (code, v) = post(a, "/api/mode", Some(TOKEN), r#"{"mode":"estop"}"#);
    assert_eq!(code, 200, "{v}");
    assert_eq!(v["accepted"], true, "{v}");
    assert_eq!(v["status"]["mode"], "estop", "{v}");
    let s = probe.state_where(Duration::from_secs(5), |s| s.mode == 3);
    let later = probe.state_where(Duration::from_secs(5), |x| x.seq > s.seq + 1);
    assert_eq!(later.tau_applied, [0.0; 3]);
    assert!(g.stop().success());
}

/// Runs one of the Python clients in tests/python and parses its JSON output.
fn python(script: &str, args: &[&str]) -> Value {
    common::python_json(script, args)
}

#[test]
fn eight_python_foxglove_clients_at_once_and_the_official_prometheus_parser() {
    use std::collections::HashMap;

    let inst = instance("gw-python");
    let _controller = Daemon::start("controller", &["--instance", &inst]);
    let _plant = Daemon::start("plant", &["--instance", &inst, "--duration", "0"]);
    let probe = common::Probe::new(&inst);
    let g = start_on(&inst, &[], None);

    // Eight independent clients (the `websockets` library) at once, each decoding /asv/state
    // with the advertised schema through the official mcap-ros2-support CDR decoder.
    let url = format!("ws://{}", ws_addr(&g));
    let out = python("foxglove_clients.py", &[&url, "/asv/state", "8", "2"]);
    let clients = out["clients"].as_array().expect("clients");
    assert_eq!(clients.len(), 8);
    let mut seen: HashMap<u64, Vec<u64>> = HashMap::new();
    while let Some(s) = probe.states.try_recv().expect("recv") {
        seen.insert(s.seq, s.eta.map(f64::to_bits).to_vec());
    }
    for c in clients {
        assert_eq!(c["schema"], "asv_msgs/msg/VesselState");
        let msgs = c["messages"].as_array().expect("messages");
        // Default max_rate_hz 20 per client: about 40 in 2 s, decimated from 100 Hz.
        assert!((20..=45).contains(&msgs.len()), "{} messages", msgs.len());
        let seqs: Vec<u64> = msgs
            .iter()
            .map(|m| m["seq"].as_u64().expect("seq"))
            .collect();
        assert!(
            seqs.windows(2).all(|w| w[1] > w[0] + 1),
            "decimated, in order"
        );
        let matched = msgs
            .iter()
            .filter(|m| {
                let eta: Vec<u64> = m["eta"]
                    .as_array()
                    .expect("eta")
                    .iter()
                    .filter_map(Value::as_u64)
                    .collect();
                m["seq"].as_u64().and_then(|q| seen.get(&q)) == Some(&eta)
            })
            .count();
        // Every one (the probe queues up to 4,096 states, more than the run's).
        assert_eq!(
            matched,
            msgs.len(),
            "of a client's states, these match the bus"
        );
    }

    // /metrics through the official Prometheus parser: every family the issue names, typed.
    let http = http_addr(&g);
    let m = python("prometheus_parse.py", &[&format!("http://{http}/metrics")]);
    assert!(
        m["content_type"]
            .as_str()
            .is_some_and(|t| t.starts_with("text/plain; version=0.0.4")),
        "{}",
        m["content_type"]
    );
    let families = &m["families"];
    // The parser names a counter's family without its `_total` suffix.
    for (family, kind) in [
        ("asv_deadline_misses", "counter"),
        ("asv_state_to_command_latency_seconds", "histogram"),
        ("asv_wake_jitter_seconds", "histogram"),
        ("asv_messages_lost", "counter"),
        ("asv_mode", "gauge"),
        ("asv_daemon_up", "gauge"),
        ("asv_gateway_clients", "gauge"),
    ] {
        assert_eq!(families[family]["type"], kind, "{family} in {families}");
    }
    let samples = |family: &str| {
        families[family]["samples"]
            .as_array()
            .expect("samples")
            .clone()
    };
    let up: Vec<_> = samples("asv_daemon_up")
        .into_iter()
        .filter(|s| s["labels"]["daemon"] == "plant")
        .collect();
    assert_eq!(up.len(), 1);
    assert_eq!(up[0]["value"], 1.0);
    assert!(
        samples("asv_messages_lost")
            .iter()
            .any(|s| s["labels"]["topic"] == "/asv/state"),
        "per-topic loss counters"
    );
    let latency_count = samples("asv_state_to_command_latency_seconds")
        .into_iter()
        .find(|s| s["name"] == "asv_state_to_command_latency_seconds_count")
        .expect("a histogram count");
    assert!(
        latency_count["value"].as_f64().is_some_and(|n| n > 0.0),
        "{latency_count}"
    );
    assert!(g.stop().success());
}

/// `GET /api/status` until it answers 200 (a new gateway has no status until the plant's next
/// one, at 10 Hz), at most 10 s.
fn status_once_up(addr: SocketAddr) -> Value {
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let (code, body) = request(addr, "GET", "/api/status", &[], b"");
        if code == 200 {
            return json_of(&body);
        }
        assert!(
            code == 503 && std::time::Instant::now() < deadline,
            "{code}: {body}"
        );
        std::thread::sleep(Duration::from_millis(50)); // polling a condition, bounded above
    }
}

#[test]
fn killing_the_gateway_leaves_the_loop_alone_and_a_restarted_one_serves_again() {
    let inst = instance("gw-kill");
    let _controller = Daemon::start("controller", &["--instance", &inst]);
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "0"]);
    let probe = common::Probe::new(&inst);
    let mut g = start_on(&inst, &[], None);
    let before = probe.state_where(Duration::from_secs(10), |s| s.cmd_seq != u64::MAX);
    assert_eq!(status_once_up(http_addr(&g))["mode"], "auto");

    g.signal(libc::SIGKILL);
    let status = g.wait(Duration::from_secs(10));
    assert!(!status.success());
    // Two seconds of loop after the kill: commands keep coming, running, the misses those of
    // the host (loose: 5 % of the ticks).
    let after = probe.state_where(Duration::from_secs(10), |s| s.seq >= before.seq + 200);
    assert_eq!(after.mode, asv_shared::messages::PlantMode::Auto as u32);
    assert!(
        after.cmd_seq >= before.cmd_seq + 150,
        "commands stopped: {after:?}"
    );
    assert!(
        after.deadline_misses - before.deadline_misses <= 10,
        "{} misses after the kill",
        after.deadline_misses - before.deadline_misses
    );

    // A new gateway on the same instance takes over the dead one's node and serves.
    let g2 = start_on(&inst, &[], None);
    assert_eq!(status_once_up(http_addr(&g2))["mode"], "auto");
    assert!(g2.stop().success());
    assert!(plant.stop().success());
}
