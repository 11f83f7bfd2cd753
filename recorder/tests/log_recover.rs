//! `recover`: a log cut off anywhere (as by `kill -9`) or with a damaged chunk becomes a valid,
//! indexed MCAP with at least every message of the complete chunks.

mod common;

use asv_recorder::{LogError, read_log, recover};
use common::*;

/// (end offset, messages, start offset) of each chunk of a complete log.
fn chunk_ends(bytes: &[u8]) -> Vec<(u64, u64, u64)> {
    let summary = mcap::read::Summary::read(bytes)
        .expect("summary")
        .expect("some");
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let n = summary.stream_chunk(bytes, c).expect("chunk").count() as u64;
            (
                c.chunk_start_offset + c.chunk_length,
                n,
                c.chunk_start_offset,
            )
        })
        .collect()
}

fn check_valid(out: &std::path::Path, kept: u64, with_config: bool) {
    let bytes = std::fs::read(out).expect("output");
    let summary = mcap::read::Summary::read(&bytes)
        .expect("valid summary")
        .expect("indexed");
    assert_eq!(summary.stats.as_ref().map(|s| s.message_count), Some(kept));
    let log = read_log(out).expect("recovered log reads");
    let total: u64 = log.topic_counts.values().sum();
    assert_eq!(total, kept);
    // The stored config survives (if the cut came after it).
    if with_config {
        assert_eq!(
            log.config_toml.as_deref(),
            Some(info().config_toml.as_str())
        );
    }
}

#[test]
fn truncated_logs_recover_every_complete_chunk() {
    let dir = Scratch::new("recover");
    let path = dir.path("run.mcap");
    write_run(&path, 2000, 100, &[]);
    let good = std::fs::read(&path).expect("read");
    let ends = chunk_ends(&good);
    assert!(ends.len() >= 20);
    let data_end = ends.last().map(|e| e.0).unwrap_or(0) as usize;
    // Cuts inside chunks, just after chunks, inside the summary, and the whole file.
    let mut cuts: Vec<usize> = (1..12).map(|i| data_end * i / 12 + 17 * i).collect();
    cuts.extend(ends.iter().take(5).map(|e| e.0 as usize));
    cuts.extend([data_end + 30, good.len() - 3, good.len()]);
    for (i, cut) in cuts.into_iter().enumerate() {
        let input = dir.path(&format!("cut{i}.mcap"));
        std::fs::write(&input, &good[..cut]).expect("write cut");
        let out = dir.path(&format!("cut{i}.recovered.mcap"));
        let r = recover(&input, &out).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        let complete: u64 = ends
            .iter()
            .filter(|(end, _, _)| *end as usize <= cut)
            .map(|(_, n, _)| n)
            .sum();
        assert!(
            r.kept >= complete,
            "cut at {cut}: kept {} < {complete} in complete chunks",
            r.kept
        );
        assert!(r.kept <= 2000 * 4 + 20 + 40);
        assert_eq!(r.damaged_chunks, 0);
        check_valid(&out, r.kept, cut as u64 >= ends[1].2);
        if cut >= data_end {
            assert_eq!(r.kept, 2000 * 4 + 20 + 40, "cut at {cut} after the data");
        }
        if cut == good.len() {
            assert!(r.input_complete && r.lost == 0);
        }
    }
}

#[test]
fn a_cut_inside_a_chunk_salvages_its_complete_messages() {
    let dir = Scratch::new("salvage");
    let path = dir.path("run.mcap");
    write_run(&path, 1000, 500, &[]);
    let good = std::fs::read(&path).expect("read");
    let ends = chunk_ends(&good);
    // 90 % into the second message chunk (a zstd block of it is complete there).
    let (end, _, start) = ends[2];
    let cut = (start + (end - start) * 9 / 10) as usize;
    let input = dir.path("cut.mcap");
    std::fs::write(&input, &good[..cut]).expect("write");
    let out = dir.path("out.mcap");
    let r = recover(&input, &out).expect("recover");
    let complete: u64 = ends
        .iter()
        .filter(|(end, _, _)| *end as usize <= cut)
        .map(|(_, n, _)| n)
        .sum();
    assert!(r.salvaged_from_partial_chunk > 100, "{r:?}");
    assert_eq!(r.kept, complete + r.salvaged_from_partial_chunk);
    assert!(r.unreadable_tail_bytes > 0);
    check_valid(&out, r.kept, true);
    // What is kept is exact: the states read back equal the ones written, in order.
    let log = read_log(&out).expect("read");
    for (k, s) in log.states.iter().enumerate() {
        assert_eq!(format!("{s:?}"), format!("{:?}", state(k as u64)));
    }
}

#[test]
fn a_damaged_chunk_is_skipped_and_counted() {
    let dir = Scratch::new("damaged");
    let path = dir.path("run.mcap");
    write_run(&path, 1000, 100, &[]);
    let mut bytes = std::fs::read(&path).expect("read");
    let ends = chunk_ends(&bytes);
    let summary = mcap::read::Summary::read(&bytes)
        .expect("summary")
        .expect("some");
    let c = &summary.chunk_indexes[4];
    let at = (c.chunk_start_offset + c.chunk_length - 40) as usize;
    bytes[at] ^= 0xa5;
    let input = dir.path("damaged.mcap");
    std::fs::write(&input, &bytes).expect("write");
    assert!(matches!(read_log(&input), Err(LogError::Corrupt { .. })));
    let out = dir.path("out.mcap");
    let r = recover(&input, &out).expect("recover");
    let total: u64 = ends.iter().map(|e| e.1).sum();
    assert_eq!(r.damaged_chunks, 1);
    assert_eq!(r.lost, ends[4].1);
    assert_eq!(r.kept, total - ends[4].1);
    check_valid(&out, r.kept, true);
}

#[test]
fn bad_inputs_to_recover_are_errors() {
    let dir = Scratch::new("recover-bad");
    let empty = dir.path("empty.mcap");
    std::fs::write(&empty, b"").expect("write");
    assert!(matches!(
        recover(&empty, &dir.path("o1.mcap")),
        Err(LogError::Empty { .. })
    ));
    let text = dir.path("text.mcap");
    std::fs::write(&text, b"definitely not an mcap file").expect("write");
    assert!(matches!(
        recover(&text, &dir.path("o2.mcap")),
        Err(LogError::NotMcap { .. })
    ));
    assert!(!dir.path("o2.mcap").exists());
    let magic_only = dir.path("magic.mcap");
    std::fs::write(&magic_only, mcap::MAGIC).expect("write");
    assert!(matches!(
        recover(&magic_only, &dir.path("o3.mcap")),
        Err(LogError::Truncated { .. })
    ));
    assert!(!dir.path("o3.mcap").exists());
    assert!(matches!(
        recover(&dir.path("none.mcap"), &dir.path("o4.mcap")),
        Err(LogError::Io { .. })
    ));
    // The output is never overwritten.
    let path = dir.path("run.mcap");
    write_run(&path, 10, 5, &[]);
    assert!(matches!(recover(&path, &text), Err(LogError::Invalid(_))));
    // Garbage after a valid start: no panic, whatever can be kept is kept.
    let mut garbage = std::fs::read(&path).expect("read");
    garbage.truncate(garbage.len() / 2);
    garbage.extend((0..5000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 11) as u8));
    let g = dir.path("garbage.mcap");
    std::fs::write(&g, &garbage).expect("write");
    let _ = recover(&g, &dir.path("o5.mcap"));
    // Every cut and byte flip of a small log: an error or a valid output, never a panic.
    let good = std::fs::read(&path).expect("read");
    for at in (0..good.len()).step_by(good.len() / 150) {
        let mut b = good.clone();
        b[at] ^= 0xff;
        let input = dir.path("flip.mcap");
        std::fs::write(&input, &b).expect("write");
        let out = dir.path("flip.out.mcap");
        let _ = std::fs::remove_file(&out);
        if let Ok(r) = recover(&input, &out) {
            check_kept(&out, r.kept);
        }
    }
}

fn check_kept(out: &std::path::Path, kept: u64) {
    let bytes = std::fs::read(out).expect("output");
    let summary = mcap::read::Summary::read(&bytes)
        .expect("valid")
        .expect("indexed");
    assert_eq!(summary.stats.map(|s| s.message_count), Some(kept));
}

#[test]
fn what_a_killed_recover_left_is_removed_by_the_next_and_a_running_ones_is_not() {
    let dir = Scratch::new("recover-stale");
    let input = dir.path("run.mcap");
    write_run(&input, 100, 50, &[]);
    // A process that has ended: its pid names no running process (reaped, so not reused while
    // this test runs unless the pid space wraps in between).
    let mut child = std::process::Command::new("true").spawn().expect("true");
    let dead = child.id();
    child.wait().expect("wait");
    let stale = dir.path(&format!(".out.mcap.{dead}.partial"));
    std::fs::write(&stale, b"half a log").expect("write");
    // pid 1 always runs.
    let live = dir.path(".out.mcap.1.partial");
    std::fs::write(&live, b"another recover, still writing").expect("write");
    let other = dir.path(&format!(".other.mcap.{dead}.partial"));
    std::fs::write(&other, b"another output's").expect("write");

    let r = recover(&input, &dir.path("out.mcap")).expect("recover");
    check_kept(&dir.path("out.mcap"), r.kept);
    assert!(!stale.exists(), "the killed recover's partial file stays");
    assert!(
        live.exists(),
        "a running recover's partial file was removed"
    );
    assert!(other.exists(), "another output's partial file was removed");
}
