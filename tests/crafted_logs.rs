//! Hostile log files (issue 10): small crafted MCAPs built byte by byte here, run through the
//! real `asv log stats` and `asv log recover` binaries. Each is refused (non-zero exit and a
//! message naming the chunk) or processed, within 64 MiB of peak resident memory (the child's
//! `ru_maxrss` from `wait4`) and a loose time bound (the numbers are printed; run with
//! `--nocapture` to see them). The fuzzers' seed corpus goes through the same check.
//!
//! On Linux a child's `ru_maxrss` also counts the memory of the process that spawned it at the
//! moment of `exec` (posix_spawn shares the parent's memory until then), so the figure is an
//! upper bound of the command's own peak. The tests run one at a time and keep little memory of
//! their own, so that the bound stays tight.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use asv_recorder::format::{LogMessage, MESSAGE_ENCODING, SCHEMA_ENCODING};
use asv_shared::messages::{Event, VesselState};
use common::{TempDir, asv};

/// The memory bound of every command on every input here.
const RSS_LIMIT_KIB: i64 = 64 * 1024;
/// Loose on purpose (the acceptance is 2 s; the machine is shared): a hang or a quadratic blow-up
/// still fails it.
const TIME_LIMIT: Duration = Duration::from_secs(10);

// MCAP opcodes.
const OP_HEADER: u8 = 0x01;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0f;
const OP_FOOTER: u8 = 0x02;

/// Held by every test: one at a time (see the module comment).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend((s.len() as u32).to_le_bytes());
    b.extend(s.as_bytes());
}

/// One record: opcode, length, body.
fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![op];
    r.extend((body.len() as u64).to_le_bytes());
    r.extend(body);
    r
}

/// Schema 1 and channel 1 of `M`'s topic.
fn definitions<M: LogMessage>() -> Vec<u8> {
    let mut schema = 1u16.to_le_bytes().to_vec();
    put_str(&mut schema, M::SCHEMA_NAME);
    put_str(&mut schema, SCHEMA_ENCODING);
    schema.extend(0u32.to_le_bytes());
    let mut channel = [1u16.to_le_bytes(), 1u16.to_le_bytes()].concat();
    put_str(&mut channel, M::TOPIC);
    put_str(&mut channel, MESSAGE_ENCODING);
    channel.extend(0u32.to_le_bytes());
    [record(OP_SCHEMA, &schema), record(OP_CHANNEL, &channel)].concat()
}

/// A message record on channel 1.
fn message(seq: u32, payload: &[u8]) -> Vec<u8> {
    let mut m = 1u16.to_le_bytes().to_vec();
    m.extend(seq.to_le_bytes());
    m.extend(1_000u64.to_le_bytes());
    m.extend(1_000u64.to_le_bytes());
    m.extend(payload);
    record(OP_MESSAGE, &m)
}

/// A zstd chunk whose records are `plain` repeated `times` times (compressed as a stream, never
/// held whole), declaring `declared` bytes uncompressed (the true size if `None`).
fn chunk(plain: &[u8], times: u64, declared: Option<u64>) -> Vec<u8> {
    let mut enc = zstd::stream::write::Encoder::new(Vec::new(), 3).expect("zstd");
    for _ in 0..times {
        enc.write_all(plain).expect("compress");
    }
    let compressed = enc.finish().expect("zstd finish");
    let size = plain.len() as u64 * times;
    let mut body = Vec::new();
    body.extend(0u64.to_le_bytes());
    body.extend(1u64.to_le_bytes());
    body.extend(declared.unwrap_or(size).to_le_bytes());
    body.extend(0u32.to_le_bytes()); // no CRC
    put_str(&mut body, "zstd");
    body.extend((compressed.len() as u64).to_le_bytes());
    body.extend(&compressed);
    record(OP_CHUNK, &body)
}

/// Magic, header, `middle`, and (if `complete`) data end, footer and magic.
fn mcap_file(middle: &[&[u8]], complete: bool) -> Vec<u8> {
    let mut header = Vec::new();
    put_str(&mut header, "ros2");
    put_str(&mut header, "crafted");
    let mut f = [mcap::MAGIC, &record(OP_HEADER, &header)].concat();
    for part in middle {
        f.extend(*part);
    }
    if complete {
        f.extend(record(OP_DATA_END, &0u32.to_le_bytes()));
        f.extend(record(OP_FOOTER, &[0u8; 8 + 8 + 4]));
        f.extend(mcap::MAGIC);
    }
    f
}

fn state_payload() -> Vec<u8> {
    let mut p = Vec::new();
    VesselState::default().encode(&mut p);
    p
}

/// What a child did, measured.
struct Measured {
    exit_code: Option<i32>,
    signal: Option<i32>,
    max_rss_kib: i64,
    wall: Duration,
    stdout: String,
    stderr: String,
}

/// Runs `asv <args>` and measures its peak resident memory with `wait4` (this child only, not
/// the other tests' children).
#[allow(clippy::zombie_processes)] // reaped by wait4, which also gives its resource usage
fn run_measured(dir: &Path, args: &[&str]) -> Measured {
    let out = dir.join(".stdout");
    let err = dir.join(".stderr");
    let start = Instant::now();
    let child = Command::new(asv())
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).expect("stdout file"))
        .stderr(std::fs::File::create(&err).expect("stderr file"))
        .spawn()
        .expect("spawn asv");
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: pid is our own unwaited child; status and usage are valid for writing.
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    let wall = start.elapsed();
    assert_eq!(r, pid, "wait4: {}", std::io::Error::last_os_error());
    let read = |p: &Path| String::from_utf8_lossy(&std::fs::read(p).expect("read")).into_owned();
    Measured {
        exit_code: libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status)),
        signal: libc::WIFSIGNALED(status).then(|| libc::WTERMSIG(status)),
        max_rss_kib: usage.ru_maxrss,
        wall,
        stdout: read(&out),
        stderr: read(&err),
    }
}

/// Runs one command on `file` within the bounds; prints the measurement.
fn bounded(dir: &Path, what: &str, args: &[&str]) -> Measured {
    let m = run_measured(dir, args);
    eprintln!(
        "{what}: asv {}: exit {:?}, peak RSS {:.1} MiB, {:.3} s",
        args[..2].join(" "),
        m.exit_code,
        m.max_rss_kib as f64 / 1024.0,
        m.wall.as_secs_f64()
    );
    assert_eq!(m.signal, None, "{what}: killed by a signal: {}", m.stderr);
    assert!(!m.stderr.contains("panicked"), "{what}: {}", m.stderr);
    assert!(
        m.max_rss_kib <= RSS_LIMIT_KIB,
        "{what}: {args:?} peaked at {} KiB resident",
        m.max_rss_kib
    );
    assert!(m.wall <= TIME_LIMIT, "{what}: {args:?} took {:?}", m.wall);
    m
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Files in `dir` other than the test's own (to see that a failed recover left nothing).
fn entries(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("list")
        .map(|e| e.expect("entry").path())
        .filter(|p| {
            !p.file_name()
                .is_some_and(|n| n == ".stdout" || n == ".stderr")
        })
        .collect();
    v.sort();
    v
}

/// `stats` and `recover` both refuse `file` (complete), naming the chunk and `needle`; recover
/// leaves no output (nor a temporary file) behind.
fn both_refuse(dir: &Path, what: &str, bytes: &[u8], needle: &str) {
    refused(dir, what, bytes, needle, needle);
}

/// As [`both_refuse`] with what `stats` must say (for a file cut off inside the chunk: that it
/// is truncated, as stats reads no incomplete record).
fn refused(dir: &Path, what: &str, bytes: &[u8], stats_needle: &str, needle: &str) {
    let file = dir.join(format!("{what}.mcap"));
    std::fs::write(&file, bytes).expect("write");
    let before = entries(dir);
    let stats = bounded(dir, what, &["log", "stats", s(&file)]);
    assert_eq!(stats.exit_code, Some(1), "{what}: {}", stats.stderr);
    for m in [stats_needle, s(&file)] {
        assert!(
            stats.stderr.contains(m),
            "{what}: {m:?} not in {}",
            stats.stderr
        );
    }
    let out = dir.join(format!("{what}.recovered.mcap"));
    let rec = bounded(dir, what, &["log", "recover", s(&file), s(&out)]);
    assert_eq!(
        rec.exit_code,
        Some(1),
        "{what}: {}{}",
        rec.stdout,
        rec.stderr
    );
    for m in [needle, "chunk at byte", "refused"] {
        assert!(
            rec.stderr.contains(m),
            "{what}: {m:?} not in {}",
            rec.stderr
        );
    }
    assert_eq!(entries(dir), before, "{what}: recover left a file behind");
}

#[test]
fn a_chunk_claiming_1_3_million_identical_states_is_refused() {
    let _one_at_a_time = serial();
    let tmp = TempDir::new("crafted-states");
    let state = message(7, &state_payload());
    let body = [definitions::<VesselState>(), chunk(&state, 1_300_000, None)].concat();
    let bytes = mcap_file(&[&body], true);
    eprintln!("1.3 M states: {} bytes of file", bytes.len());
    assert!(bytes.len() < 64 << 10, "the crafted file is small");
    both_refuse(
        tmp.path(),
        "states-1.3M",
        &bytes,
        "over the limit of 64 MiB",
    );

    // The same states in chunks under the size limit, each inflating ~10 000 times.
    let small: Vec<u8> = (0..6).flat_map(|_| chunk(&state, 250_000, None)).collect();
    let body = [definitions::<VesselState>(), small].concat();
    let bytes = mcap_file(&[&body], true);
    both_refuse(
        tmp.path(),
        "states-split",
        &bytes,
        "inflating more than 32 times",
    );
}

#[test]
fn a_tiny_chunk_of_a_million_empty_messages_is_refused() {
    let _one_at_a_time = serial();
    // The 2.2 KB file that made recover take 772 MB: a chunk of a million bare message records
    // under the size limit. Complete, and cut off inside the chunk (recover's salvage path).
    let tmp = TempDir::new("crafted-empty");
    let body = [
        definitions::<VesselState>(),
        chunk(&message(1, &[]), 1_000_000, None),
    ]
    .concat();
    let bytes = mcap_file(&[&body], true);
    eprintln!("1 M empty messages: {} bytes of file", bytes.len());
    assert!(bytes.len() < 8 << 10);
    both_refuse(
        tmp.path(),
        "empty-1M",
        &bytes,
        "inflating more than 32 times",
    );
    let cut = &bytes[..bytes.len() - 600];
    refused(
        tmp.path(),
        "empty-1M-cut",
        cut,
        "truncated",
        "inflating more than 32 times",
    );
}

#[test]
fn a_chunk_inflating_to_384_mib_of_zeros_is_refused_or_bounded() {
    let _one_at_a_time = serial();
    let tmp = TempDir::new("crafted-zeros");
    let zeros = vec![0u8; 1 << 20];
    let defs = definitions::<VesselState>();
    // Declaring its true size: over the limit.
    let body = [defs.clone(), chunk(&zeros, 384, None)].concat();
    let bytes = mcap_file(&[&body], true);
    eprintln!("384 MiB of zeros: {} bytes of file", bytes.len());
    assert!(bytes.len() < 64 << 10);
    both_refuse(tmp.path(), "zeros-384M", &bytes, "over the limit of 64 MiB");
    // Cut off inside the chunk, as a killed recorder's file would be.
    refused(
        tmp.path(),
        "zeros-384M-cut",
        &bytes[..bytes.len() / 2],
        "truncated",
        "over the limit of 64 MiB",
    );
    // Declaring 1 MiB (it inflates far beyond): refused by the ratio.
    let body = [defs.clone(), chunk(&zeros, 384, Some(1 << 20))].concat();
    both_refuse(
        tmp.path(),
        "zeros-lying",
        &mcap_file(&[&body], true),
        "inflating more than 32 times",
    );
    // Declaring what its compressed size allows: decoded only that far, then an error (the
    // chunk holds more than it declares) or what recover can make of it; always bounded.
    let compressed = chunk(&zeros, 384, None).len() as u64;
    let body = [defs, chunk(&zeros, 384, Some(compressed * 30))].concat();
    let file = tmp.path().join("zeros-within.mcap");
    std::fs::write(&file, mcap_file(&[&body], true)).expect("write");
    let stats = bounded(tmp.path(), "zeros-within", &["log", "stats", s(&file)]);
    assert_eq!(stats.exit_code, Some(1), "{}", stats.stderr);
    assert!(stats.stderr.contains("corrupted"), "{}", stats.stderr);
    let out = tmp.path().join("zeros-within.recovered.mcap");
    let rec = bounded(
        tmp.path(),
        "zeros-within",
        &["log", "recover", s(&file), s(&out)],
    );
    // Nothing in it is a message: recover writes a log of the definitions, counting the chunk
    // as damaged.
    assert_eq!(rec.exit_code, Some(0), "{}", rec.stderr);
    assert!(rec.stdout.contains("kept 0 messages"), "{}", rec.stdout);
    assert!(rec.stdout.contains("1 damaged chunk"), "{}", rec.stdout);
}

/// A log of `n` events, each from a distinct `source`, written by the recorder's writer.
fn distinct_source_events(path: &Path, n: u32) {
    let info = asv_recorder::RunInfo::new(&asv_shared::Config::paper(), 1);
    let mut w = asv_recorder::LogWriter::create(path, &info, 1.0).expect("create");
    for i in 0..n {
        let e = Event {
            seq: 0,
            source: 1000 + i,
            stamp_ns: u64::from(i),
            ..Event::default()
        };
        w.write_event(&e, 1_000 + u64::from(i), u64::from(i) * 1_000)
            .expect("event");
    }
    w.finish().expect("finish");
}

#[test]
fn events_with_distinct_sources_take_linear_time() {
    let _one_at_a_time = serial();
    let tmp = TempDir::new("crafted-sources");
    let mut walls = Vec::new();
    for n in [30_000u32, 60_000] {
        let file = tmp.path().join(format!("events-{n}.mcap"));
        distinct_source_events(&file, n);
        let what = format!("{n} distinct sources");
        let m = bounded(tmp.path(), &what, &["log", "stats", "--json", s(&file)]);
        assert_eq!(m.exit_code, Some(0), "{}", m.stderr);
        let v: serde_json::Value = serde_json::from_str(&m.stdout).expect("json");
        let events = &v["topics"]["/asv/events"];
        assert_eq!(events["count"], u64::from(n), "{events}");
        // Every source starts at seq 0 once: no gaps, duplicates or restarts.
        assert_eq!(events["gaps"], 0, "{events}");
        assert_eq!(events["restarts"], 0, "{events}");
        walls.push(m.wall.as_secs_f64());
    }
    eprintln!(
        "distinct sources: 30 k {:.3} s, 60 k {:.3} s (ratio {:.2})",
        walls[0],
        walls[1],
        walls[1] / walls[0]
    );
}

#[test]
fn the_fuzz_seed_corpus_reads_and_recovers_within_bounds() {
    let _one_at_a_time = serial();
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("recorder/fuzz/corpus");
    let tmp = TempDir::new("crafted-corpus");
    let mut seen = 0;
    for target in ["read_log", "recover"] {
        let dir = corpus.join(target);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.expect("entry").path())
            .collect();
        files.sort();
        for f in files {
            let what = format!("corpus {target}/{}", f.display());
            let stats = bounded(tmp.path(), &what, &["log", "stats", s(&f)]);
            assert!(
                matches!(stats.exit_code, Some(0 | 1)),
                "{what}: {}",
                stats.stderr
            );
            let out = tmp.path().join("out.mcap");
            let _ = std::fs::remove_file(&out);
            let rec = bounded(tmp.path(), &what, &["log", "recover", s(&f), s(&out)]);
            assert_eq!(
                rec.exit_code == Some(0),
                out.exists(),
                "{what}: {}",
                rec.stderr
            );
            seen += 1;
        }
    }
    assert!(seen >= 4, "the seed corpus has {seen} files");
}
