//! What a power loss can cost: the recorder's file holds every closed chunk as soon as the
//! chunk is closed (the writer hands it to the kernel whole, and the daemon fdatasyncs it), so
//! a file cut at any point — at every chunk boundary, and inside every chunk — gives back, through
//! `asv log recover`, every message of the chunks before the cut, in order, and nothing else.

mod common;

use std::path::Path;

use asv_recorder::{LogWriter, RunInfo, read_log};
use asv_shared::messages::{ReferenceMsg, ThrustCommand, VesselState};
use common::{TempDir, instance, run_asv, run_configured};

/// Messages per tick: state, pose, command, reference.
const PER_TICK: u64 = 4;

/// Writes `ticks` ticks, closing a chunk every `chunk_every`; returns after each close the
/// file length and the messages written so far.
fn write_chunked(path: &Path, ticks: u64, chunk_every: u64) -> Vec<(u64, u64)> {
    let info = RunInfo {
        instance: "durable".into(),
        start_wall_ns: 1_000,
        ..Default::default()
    };
    let mut w = LogWriter::create(path, &info, 1.0).expect("create");
    let mut boundaries = vec![(w.complete_len(), 0)];
    for k in 0..ticks {
        let t_ns = 1_000_000 + k * 10_000_000;
        let s = VesselState {
            seq: k,
            t: k as f64 * 0.01,
            eta: [k as f64, -(k as f64), 0.001 * k as f64],
            publish_ns: t_ns,
            publish_wall_ns: t_ns,
            ..Default::default()
        };
        let c = ThrustCommand {
            seq: k,
            state_seq: k,
            tau: [0.5 * k as f64, 0.0, 1.0],
            publish_ns: t_ns + 1,
            publish_wall_ns: t_ns + 1,
            ..Default::default()
        };
        let r = ReferenceMsg {
            seq: k,
            ..Default::default()
        };
        w.write_state(&s, t_ns, t_ns).expect("state");
        w.write_command(&c, t_ns + 1, t_ns).expect("command");
        w.write_reference(&r, t_ns + 2, t_ns).expect("reference");
        if (k + 1) % chunk_every == 0 {
            w.close_chunk().expect("chunk");
            // The chunk is in the file the moment it is closed: nothing of it waits in a buffer.
            let len = std::fs::metadata(path).expect("metadata").len();
            assert_eq!(len, w.complete_len(), "chunk {k} not all in the file");
            boundaries.push((len, (k + 1) * PER_TICK));
        }
    }
    w.finish().expect("finish");
    boundaries
}

/// `asv log recover CUT OUT --json`: the messages kept, and the recovered states.
fn recover(dir: &Path, bytes: &[u8], name: &str) -> (u64, Vec<VesselState>) {
    let cut = dir.join(format!("{name}.mcap"));
    let out = dir.join(format!("{name}-recovered.mcap"));
    std::fs::write(&cut, bytes).expect("cut");
    let (status, text, stderr) = run_asv(&[
        "log",
        "recover",
        cut.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(status.success(), "{name}: {stderr}");
    let report: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let kept = report["kept"].as_u64().expect("kept");
    let states = read_log(&out).expect("recovered log reads").states;
    (kept, states)
}

#[test]
fn a_file_cut_anywhere_recovers_every_message_before_the_cut() {
    let dir = TempDir::new("durability");
    let path = dir.path().join("run.mcap");
    let boundaries = write_chunked(&path, 240, 20);
    assert_eq!(boundaries.len(), 13, "the header and 12 chunks");
    let full = std::fs::read(&path).expect("read");
    let original = read_log(&path).expect("reads").states;

    for (i, w) in boundaries.windows(2).enumerate() {
        let ((start, before), (end, upto)) = (w[0], w[1]);
        // At the chunk boundary: exactly the messages of the chunks before.
        let (kept, states) = recover(dir.path(), &full[..end as usize], &format!("at-{i}"));
        assert_eq!(kept, upto, "cut after chunk {i}");
        assert_eq!(
            states[..],
            original[..(upto / PER_TICK) as usize],
            "chunk {i}"
        );
        // Inside the next chunk (half of it written): at least everything before it, and
        // only messages that were written, in order.
        let mid = (start + end) / 2;
        let (kept, states) = recover(dir.path(), &full[..mid as usize], &format!("in-{i}"));
        assert!(
            (before..upto).contains(&kept),
            "cut inside chunk {i}: kept {kept}, chunks before hold {before}"
        );
        assert!(states.len() as u64 >= before / PER_TICK);
        assert_eq!(states[..], original[..states.len()], "inside chunk {i}");
    }
}

#[test]
fn the_recorder_syncs_each_chunk_off_its_loop() {
    let dir = TempDir::new("durability-sync");
    let cfg = dir.path().join("sync.toml");
    std::fs::write(&cfg, "[recorder]\nchunk_interval_s = 0.1\n").expect("config");
    let inst = instance("dursync");
    let (status, _, stderr) = run_configured(&cfg, "2", &inst, dir.path());
    assert!(status.success(), "{stderr}");
    // The recorder reports its syncs when it stops: about one per chunk (0.1 s) of a 2 s run.
    let stderr = strip_ansi(&stderr);
    let line = stderr
        .lines()
        .find(|l| l.contains("fdatasync after each chunk"))
        .unwrap_or_else(|| panic!("no sync report in {stderr}"));
    let field = |name: &str| -> u64 {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(&format!("{name}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{name} in {line}"))
    };
    assert!(field("syncs") + field("coalesced") >= 15, "{line}");
    assert!(field("syncs") >= 10, "{line}");
    assert_eq!(field("failures"), 0, "{line}");
}

/// `text` without its terminal colour sequences (`ESC [ ... m`).
fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
