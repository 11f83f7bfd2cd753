//! The fuzzers' seed corpus, `recorder/fuzz/corpus/<target>/`, is made from real logs written by
//! the recorder's writer: whole, cut off inside a chunk, with a damaged chunk, and each message
//! type's CDR payload. This test makes the seeds again and fails if the committed files differ
//! from them (the format changed); to rewrite them:
//!
//! ```sh
//! ASV_WRITE_FUZZ_CORPUS=1 cargo test --release -p asv-recorder --test fuzz_corpus
//! ```

mod common;

use std::path::Path;

use asv_recorder::format::{LogMessage, PoseStamped};
use common::*;

/// (target, file name, bytes) of every seed.
fn seeds() -> Vec<(&'static str, String, Vec<u8>)> {
    let dir = Scratch::new("corpus");
    let path = dir.path("run.mcap");
    // 15 ticks in chunks of 5, with an event and loop statistics; state 3 lost. (Most of
    // the bytes are the stored configuration and the schemas.)
    write_run(&path, 15, 5, &[3]);
    let run = std::fs::read(&path).expect("read");
    let summary = mcap::read::Summary::read(&run)
        .expect("summary")
        .expect("indexed");
    let c = &summary.chunk_indexes[2];
    let (start, end) = (
        c.chunk_start_offset as usize,
        (c.chunk_start_offset + c.chunk_length) as usize,
    );
    let cut = run[..start + (end - start) * 2 / 3].to_vec();
    let mut damaged = run.clone();
    damaged[end - 40] ^= 0xa5;
    let no_footer = run[..end].to_vec();

    let mut seeds = vec![
        ("read_log", "run.mcap".to_owned(), run.clone()),
        ("read_log", "cut-in-chunk.mcap".to_owned(), cut.clone()),
        ("recover", "cut-in-chunk.mcap".to_owned(), cut),
        ("recover", "damaged-chunk.mcap".to_owned(), damaged),
        ("recover", "no-footer.mcap".to_owned(), no_footer),
        ("recover", "run.mcap".to_owned(), run),
    ];
    let mut cdr = |name: &str, encode: &dyn Fn(&mut Vec<u8>)| {
        let mut b = Vec::new();
        encode(&mut b);
        seeds.push(("cdr", format!("{name}.cdr"), b));
    };
    cdr("state", &|b| state(7).encode(b));
    cdr("command", &|b| command(7).encode(b));
    cdr("reference", &|b| reference(7).encode(b));
    cdr("event", &|b| event(7).encode(b));
    cdr("loop_stats", &|b| loop_stats(7).encode(b));
    cdr("pose", &|b| PoseStamped::of_state(&state(7)).encode(b));
    seeds
}

#[test]
fn the_committed_seed_corpus_is_made_from_current_logs() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let write = std::env::var_os("ASV_WRITE_FUZZ_CORPUS").is_some();
    let seeds = seeds();
    for (target, name, bytes) in &seeds {
        assert!(
            bytes.len() <= 32 << 10,
            "{target}/{name}: {} bytes; seeds stay small",
            bytes.len()
        );
        let path = corpus.join(target).join(name);
        if write {
            std::fs::create_dir_all(corpus.join(target)).expect("corpus dir");
            std::fs::write(&path, bytes).expect("write seed");
        }
        let committed = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "{}: {e}; ASV_WRITE_FUZZ_CORPUS=1 writes the seeds",
                path.display()
            )
        });
        assert!(
            committed == *bytes,
            "{}: stale seed; ASV_WRITE_FUZZ_CORPUS=1 rewrites the seeds",
            path.display()
        );
    }
    // No committed seed that is not made here.
    for target in ["read_log", "recover", "cdr"] {
        for entry in std::fs::read_dir(corpus.join(target)).expect("corpus dir") {
            let name = entry.expect("entry").file_name();
            assert!(
                seeds
                    .iter()
                    .any(|(t, n, _)| *t == target && name.to_str() == Some(n)),
                "{target}/{name:?}: not a seed made by this test"
            );
        }
    }
}
