//! The logs read by the field's own tools: the official Python `mcap` reader with
//! `mcap-ros2-support` decodes every channel of a real run's log from the schemas stored in it
//! (no knowledge of our code), and what it decodes equals what our reader decodes, message by
//! message. `.ci/run` installs the two packages; this test fails if they are missing.

mod common;

use asv_recorder::reader::{Payload, Timed, scan};
use common::{TempDir, instance, python_dump};
use serde_json::Value;

/// The topics our reader decodes (the others it counts).
const KNOWN_TOPICS: [&str; 7] = [
    "/asv/state",
    "/asv/pose",
    "/asv/command",
    "/asv/reference",
    "/asv/events",
    "/asv/loop_stats",
    "/asv/operator",
];

/// A float the Python side sent as its bit pattern.
fn float_of(v: &Value) -> f64 {
    f64::from_bits(u64_of(v))
}

/// Floats as the Python side encodes them: IEEE-754 bit patterns, exact.
fn bits(xs: &[f64]) -> Value {
    xs.iter().map(|x| x.to_bits()).collect()
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64().expect("an unsigned integer")
}

/// The fields of our decoding that the Python one must reproduce exactly.
fn expected_fields(payload: &Payload) -> Vec<(&'static str, Value)> {
    use serde_json::json;
    match payload {
        Payload::State(s) => vec![
            ("seq", json!(s.seq)),
            ("t", bits(&[s.t])),
            ("eta", bits(&s.eta)),
            ("nu", bits(&s.nu)),
            ("tau_applied", bits(&s.tau_applied)),
            ("tau_disturbance", bits(&s.tau_disturbance)),
            ("cmd_seq", json!(s.cmd_seq)),
            ("mode", json!(s.mode)),
            ("tick_target_ns", json!(s.tick_target_ns)),
            ("publish_wall_ns", json!(s.publish_wall_ns)),
        ],
        Payload::Command(c) => vec![
            ("seq", json!(c.seq)),
            ("state_seq", json!(c.state_seq)),
            ("controller_id", json!(c.controller_id)),
            ("tau", bits(&c.tau)),
            ("tau_unsaturated", bits(&c.tau_unsaturated)),
            ("error", bits(&c.error)),
            ("sigma", bits(&c.sigma)),
            ("z", bits(&c.z)),
            ("compute_ns", json!(c.compute_ns)),
        ],
        Payload::Reference(r) => vec![
            ("seq", json!(r.seq)),
            ("t", bits(&[r.t])),
            ("eta_d", bits(&r.eta_d)),
            ("eta_d_dot", bits(&r.eta_d_dot)),
            ("eta_d_ddot", bits(&r.eta_d_ddot)),
        ],
        Payload::Event(e) => vec![
            ("seq", json!(e.seq)),
            ("source", json!(e.source)),
            ("code", json!(e.code)),
            ("text", json!(e.text())),
        ],
        Payload::LoopStats(l) => vec![
            ("seq", json!(l.seq)),
            ("iterations", json!(l.iterations)),
            ("period_mean_ns", json!(l.period_mean_ns)),
            ("deadline_misses", json!(l.deadline_misses)),
        ],
        Payload::Operator(a) => vec![
            ("seq", json!(a.seq)),
            ("source", json!(a.source)),
            ("accepted", json!(a.accepted)),
            ("request", json!(a.request())),
            ("t", bits(&[a.t])),
        ],
        Payload::Pose(p) => vec![
            ("x", bits(&p.position[..1])),
            ("y", bits(&p.position[1..2])),
            ("qz", bits(&p.orientation[2..3])),
            ("qw", bits(&p.orientation[3..])),
        ],
    }
}

/// A field of a Python-decoded message; the pose's nested ROS layout flattened.
fn python_field<'a>(msg: &'a Value, name: &str) -> &'a Value {
    match name {
        "x" | "y" => &msg["pose"]["position"][name],
        "qz" => &msg["pose"]["orientation"]["z"],
        "qw" => &msg["pose"]["orientation"]["w"],
        _ => &msg[name],
    }
}

#[test]
fn official_python_readers_decode_every_message_as_we_do() {
    let dir = TempDir::new("python-readers");
    let log = common::lockstep_log(dir.path(), &instance("pyread"), "2", &[]);

    let theirs = python_dump(&log);
    let mut ours: Vec<Timed> = Vec::new();
    let file = std::fs::File::open(&log).expect("open the log");
    scan(file, &log, |m| {
        ours.push(m);
        Ok(())
    })
    .expect("our reader reads the log");

    // Every message of a known topic decoded by both, in the same (file) order; the Python
    // side also decoded the channels we only count.
    let known: Vec<&Value> = theirs
        .iter()
        .filter(|m| {
            let topic = m["topic"].as_str().unwrap_or_default();
            KNOWN_TOPICS.contains(&topic)
        })
        .collect();
    assert_eq!(known.len(), ours.len(), "same messages decoded");
    assert!(ours.len() > 4 * 200, "a 2 s run at 100 Hz: {}", ours.len());
    for (k, (py, rs)) in known.iter().zip(&ours).enumerate() {
        assert_eq!(py["encoding"], "cdr", "message {k}");
        assert_eq!(u64_of(&py["log_time"]), rs.log_time_ns, "message {k}");
        assert_eq!(
            u64_of(&py["publish_time"]),
            rs.publish_time_ns,
            "message {k}"
        );
        assert_eq!(
            u64_of(&py["sequence"]),
            u64::from(rs.sequence),
            "message {k}"
        );
        for (name, want) in expected_fields(&rs.payload) {
            let got = python_field(&py["msg"], name);
            // Scalars are compared as one-element arrays.
            let got = match (got, &want) {
                (Value::Number(_), Value::Array(w)) if w.len() == 1 => {
                    Value::Array(vec![got.clone()])
                }
                _ => got.clone(),
            };
            assert_eq!(got, want, "message {k} ({}) field {name}", py["topic"]);
        }
    }

    // The pose's quaternion, decoded independently, is the state's heading.
    let states = theirs.iter().filter(|m| m["topic"] == "/asv/state");
    let poses = theirs.iter().filter(|m| m["topic"] == "/asv/pose");
    for (s, p) in states.zip(poses) {
        let psi = float_of(&s["msg"]["eta"][2]);
        let q = &p["msg"]["pose"]["orientation"];
        let yaw = 2.0 * float_of(&q["z"]).atan2(float_of(&q["w"]));
        let wrapped = (psi - yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(wrapped.abs() < 1e-9, "pose yaw {yaw} vs state psi {psi}");
    }
}

/// The disturbance estimate `asv log stats` reports equals the one computed from the log by the
/// official readers and the paper's M alone, and it tracks the plant's ground truth.
#[test]
fn the_disturbance_estimate_in_log_stats_matches_an_independent_computation() {
    let dir = TempDir::new("python-disturbance");
    let log = common::lockstep_log(dir.path(), &instance("pydist"), "25", &[]);
    let log_arg = log.to_str().expect("utf-8");
    let theirs = common::python_json("disturbance_estimate.py", &[log_arg]);
    let (status, stdout, stderr) = common::run_asv(&["log", "stats", "--json", log_arg]);
    assert!(status.success(), "{stderr}");
    let stats: Value = serde_json::from_str(&stdout).expect("stats JSON");
    let ours = &stats["disturbance"];
    assert_eq!(ours["samples"], theirs["samples"], "{ours}");
    let samples = theirs["samples"].as_u64().unwrap_or(0);
    assert!(
        samples >= 450,
        "t >= 20 s of a 25 s run at 100 Hz: {samples}"
    );
    for key in ["rms_error", "rms_truth"] {
        for i in 0..3 {
            let (a, b) = (
                ours[key][i].as_f64().expect("ours"),
                theirs[key][i].as_f64().expect("theirs"),
            );
            assert!((a - b).abs() <= 1e-9 * b.abs(), "{key}[{i}]: {a} vs {b}");
        }
    }
    for i in 0..3 {
        let (e, t) = (
            theirs["rms_error"][i].as_f64().unwrap_or(f64::NAN),
            theirs["rms_truth"][i].as_f64().unwrap_or(f64::NAN),
        );
        assert!(
            e < 0.2 * t,
            "axis {i}: the estimate misses by {e} against a disturbance of {t}"
        );
    }
}
