//! Writing and reading logs: field-exact round trips, the stored run info, and the errors for
//! inputs that are not valid logs.

mod common;

use asv_recorder::format::{LogMessage, POSE_TOPIC};
use asv_recorder::{LogError, read_log, read_log_bytes};
use asv_shared::messages::topic;
use common::*;

/// Field-exact comparison that also holds for NaN and -0.0 (Debug prints f64 round-trip exact).
fn same<T: std::fmt::Debug>(a: &[T], b: &[T]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
    }
}

#[test]
fn every_message_type_round_trips_field_exact() {
    let dir = Scratch::new("roundtrip");
    let path = dir.path("run.mcap");
    let written = write_run(&path, 1000, 137, &[]);
    let log = read_log(&path).expect("read");
    same(&log.states, &(0..1000).map(state).collect::<Vec<_>>());
    same(&log.commands, &(0..1000).map(command).collect::<Vec<_>>());
    same(
        &log.references,
        &(0..1000).map(reference).collect::<Vec<_>>(),
    );
    same(&log.events, &(0..10).map(event).collect::<Vec<_>>());
    same(
        &log.loop_stats,
        &(0..20).map(loop_stats).collect::<Vec<_>>(),
    );
    assert_eq!(log.events[3].text(), "event 3 — ünïcode");
    assert!(log.states[5].nu[1].is_nan() && log.states[5].tau_disturbance[2].is_sign_negative());

    let info = info();
    assert_eq!(log.config_toml.as_deref(), Some(info.config_toml.as_str()));
    assert_eq!(log.version.as_deref(), Some(env!("CARGO_PKG_VERSION")));
    let run = log.info.as_ref().expect("run info");
    assert_eq!((run.instance.as_str(), run.start_wall_ns), ("asv", T0_WALL));
    let cfg = asv_shared::Config::from_toml(log.config_toml.as_deref().unwrap_or_default(), "log")
        .expect("config parses");
    assert_eq!(cfg, asv_shared::Config::paper());

    let counts = &log.topic_counts;
    assert_eq!(counts[topic::STATE], 1000);
    assert_eq!(counts[POSE_TOPIC], 1000);
    assert_eq!(counts[topic::COMMAND], 1000);
    assert_eq!(counts[topic::EVENTS], 10);
    assert_eq!(counts[topic::LOOP_STATS], 20);
    assert_eq!(written, 1000 * 4 + 10 + 20);
}

#[test]
fn the_file_is_a_standard_indexed_mcap() {
    let dir = Scratch::new("standard");
    let path = dir.path("run.mcap");
    write_run(&path, 500, 100, &[]);
    let bytes = std::fs::read(&path).expect("read");
    let summary = mcap::read::Summary::read(&bytes)
        .expect("summary")
        .expect("has a summary");
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, 500 * 4 + 5 + 10);
    assert_eq!(stats.metadata_count, 1);
    assert_eq!(stats.attachment_count, 1);
    assert!(
        summary.chunk_indexes.len() >= 5,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
    let mut by_topic = std::collections::BTreeMap::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("schema");
        assert_eq!(
            (schema.encoding.as_str(), ch.message_encoding.as_str()),
            ("ros2msg", "cdr")
        );
        by_topic.insert(ch.topic.clone(), schema.name.clone());
    }
    assert_eq!(by_topic[topic::STATE], "asv_msgs/msg/VesselState");
    assert_eq!(by_topic[topic::COMMAND], "asv_msgs/msg/ThrustCommand");
    assert_eq!(by_topic[topic::REFERENCE], "asv_msgs/msg/Reference");
    assert_eq!(by_topic[topic::EVENTS], "asv_msgs/msg/Event");
    assert_eq!(by_topic[topic::LOOP_STATS], "asv_msgs/msg/LoopStats");
    assert_eq!(by_topic[POSE_TOPIC], "geometry_msgs/msg/PoseStamped");
    // The message times and sequence: log_time = receive, publish_time = the sender's stamp.
    let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .collect::<Result<_, _>>()
        .expect("messages");
    let s7 = msgs
        .iter()
        .find(|m| m.channel.topic == topic::STATE && m.sequence == 7)
        .expect("state 7");
    assert_eq!(s7.publish_time, state(7).publish_wall_ns);
    assert_eq!(s7.log_time, T0_WALL + 7 * PERIOD_NS + 100_000);
    let c7 = msgs
        .iter()
        .find(|m| m.channel.topic == topic::COMMAND && m.sequence == 7)
        .expect("command 7");
    assert_eq!(c7.publish_time, command(7).publish_wall_ns);
    let mut buf = Vec::new();
    state(7).encode(&mut buf);
    assert_eq!(s7.data.as_ref(), buf.as_slice());
}

fn expect_err(bytes: &[u8], what: &str) -> LogError {
    match read_log_bytes(bytes, what) {
        Ok(_) => panic!("{what}: read_log accepted it"),
        Err(e) => {
            assert!(
                e.to_string().contains(what),
                "{what}: error does not name the input: {e}"
            );
            e
        }
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = Scratch::new("bad");
    let path = dir.path("run.mcap");
    write_run(&path, 300, 50, &[]);
    let good = std::fs::read(&path).expect("read");

    assert!(matches!(
        expect_err(b"", "empty.mcap"),
        LogError::Empty { .. }
    ));
    assert!(matches!(
        expect_err(b"hello, this is not an mcap file", "text.mcap"),
        LogError::NotMcap { .. }
    ));
    assert!(matches!(
        expect_err(&good[..5], "prefix.mcap"),
        LogError::Truncated { .. }
    ));
    assert!(matches!(
        expect_err(&good[..good.len() / 2], "half.mcap"),
        LogError::Truncated { .. }
    ));
    assert!(matches!(
        expect_err(&good[..good.len() - 1], "lastbyte.mcap"),
        LogError::Truncated { .. } | LogError::Corrupt { .. }
    ));
    let mut garbage = good[..8].to_vec();
    garbage.extend((0..4000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
    let e = expect_err(&garbage, "garbage.mcap");
    assert!(
        matches!(e, LogError::Corrupt { .. } | LogError::Truncated { .. }),
        "{e}"
    );

    // A flipped byte inside a compressed chunk fails its CRC (or its decompression).
    let summary = mcap::read::Summary::read(&good)
        .expect("summary")
        .expect("some");
    let chunk = &summary.chunk_indexes[2];
    let mut flipped = good.clone();
    let at = (chunk.chunk_start_offset + chunk.chunk_length - 20) as usize;
    flipped[at] ^= 0x55;
    assert!(matches!(
        expect_err(&flipped, "flipped.mcap"),
        LogError::Corrupt { .. }
    ));

    // A missing file is an I/O error naming it.
    let missing = dir.path("missing.mcap");
    assert!(matches!(read_log(&missing), Err(LogError::Io { .. })));
}

#[test]
fn every_truncation_and_byte_flip_is_an_error() {
    let dir = Scratch::new("nopanic");
    let path = dir.path("run.mcap");
    write_run(&path, 200, 40, &[]);
    let good = std::fs::read(&path).expect("read");
    let step = (good.len() / 300).max(1);
    for n in (0..good.len()).step_by(step) {
        let r = read_log_bytes(&good[..n], "cut");
        assert!(r.is_err(), "a cut at {n} of {} was accepted", good.len());
    }
    for at in (0..good.len()).step_by(step) {
        for mask in [0x01u8, 0x80, 0xff] {
            let mut b = good.clone();
            b[at] ^= mask;
            // Chunk, data-section and summary CRCs leave no byte unchecked.
            assert!(
                read_log_bytes(&b, "flip").is_err(),
                "byte {at} ^ {mask:#x} went unnoticed"
            );
        }
    }
}

/// The largest uncompressed/compressed ratio of the chunks of the log at `path`.
fn max_inflation(path: &std::path::Path) -> f64 {
    let bytes = std::fs::read(path).expect("read");
    let summary = mcap::read::Summary::read(&bytes)
        .expect("summary")
        .expect("indexed");
    summary
        .chunk_indexes
        .iter()
        .map(|c| c.uncompressed_size as f64 / c.compressed_size as f64)
        .fold(0.0, f64::max)
}

#[test]
fn the_recorders_chunks_stay_far_inside_the_reading_limits() {
    use asv_recorder::LogWriter;
    use asv_recorder::reader::{CHUNK_LIMIT, INFLATION_LIMIT, check_chunk_sizes};
    use asv_shared::messages::VesselState;
    let dir = Scratch::new("inflation");
    // A moving vessel, and the most compressible run the recorder writes: a vessel at rest
    // (every field constant but the counters and stamps), 100 Hz, 1 MiB chunks.
    let moving = dir.path("moving.mcap");
    write_run(&moving, 3000, 1000, &[]);
    let quiet = dir.path("quiet.mcap");
    let mut w = LogWriter::create(&quiet, &info(), 30.0).expect("create");
    for k in 0..30_000u64 {
        let s = VesselState {
            seq: k,
            t: k as f64 * 0.01,
            cmd_seq: k.saturating_sub(1),
            tick_target_ns: T0_MONO + k * PERIOD_NS,
            tick_wake_ns: T0_MONO + k * PERIOD_NS + 20_000,
            publish_ns: T0_MONO + k * PERIOD_NS + 30_000,
            publish_wall_ns: T0_WALL + k * PERIOD_NS,
            ..VesselState::default()
        };
        w.write_state(&s, T0_WALL + k * PERIOD_NS, T0_MONO + k * PERIOD_NS)
            .expect("state");
    }
    w.finish().expect("finish");
    let (m, q) = (max_inflation(&moving), max_inflation(&quiet));
    eprintln!("largest chunk inflation: moving {m:.2}x, at rest {q:.2}x");
    // docs/log-format.md: a moving vessel's chunks inflate 4.8 times, the run at rest (the
    // most compressible the recorder writes) 8.5 times: deterministic, asserted to that digit
    // (half a unit) ± 1 %.
    assert!((m - 4.8).abs() <= 0.05 + 0.048, "moving: {m}");
    assert!((q - 8.5).abs() <= 0.05 + 0.085, "at rest: {q}");
    assert!(q < INFLATION_LIMIT as f64 / 2.0, "{q}");
    // Both logs read (no chunk refused), and the limits are where the docs say.
    read_log(&moving).expect("moving");
    read_log(&quiet).expect("quiet");
    assert_eq!(check_chunk_sizes(CHUNK_LIMIT, CHUNK_LIMIT), Ok(()));
    assert!(check_chunk_sizes(CHUNK_LIMIT + 1, CHUNK_LIMIT + 1).is_err());
    assert_eq!(check_chunk_sizes(32 * 1000 + 4096, 1000), Ok(()));
    assert!(check_chunk_sizes(32 * 1000 + 4097, 1000).is_err());
}

/// Found by the `read_log` fuzz target: an attachment record shorter than its header plus CRC,
/// on which mcap 0.26's record parser panics (slice 48..46). Neither reader panics.
const SHORT_ATTACHMENT: [u8; 74] = [
    0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a, 0x09, 0x32, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x04, 0x25, 0x00, 0x6f, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x10, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x06, 0x18, 0x11, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x25, 0x74, 0x87, 0x47,
];

#[test]
fn an_attachment_shorter_than_its_header_is_an_error_not_a_panic() {
    let e = expect_err(&SHORT_ATTACHMENT, "short-attachment.mcap");
    assert!(e.to_string().contains("ttachment"), "{e}");
    // recover drops the bad record; what it writes is a valid log.
    if let Ok((_, out)) = asv_recorder::recover_bytes(&SHORT_ATTACHMENT, "short-attachment.mcap") {
        read_log_bytes(&out, "recovered.mcap").expect("recover's output reads");
    }
}
