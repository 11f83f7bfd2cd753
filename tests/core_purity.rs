//! The pure core stays pure: `asv-core`'s dependency closure, read from `Cargo.lock` (what
//! `cargo tree -p asv-core` shows, without running cargo), has no IPC, command line, async
//! runtime, logging set-up or log format, and no crate of ours.

use std::collections::{BTreeMap, BTreeSet};

/// `Cargo.lock`'s packages: name → the names of its dependencies.
fn lock_graph() -> BTreeMap<String, Vec<String>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.lock");
    let text = std::fs::read_to_string(path).expect("Cargo.lock");
    let mut graph = BTreeMap::new();
    for package in text.split("[[package]]").skip(1) {
        let name = package
            .lines()
            .find_map(|l| l.strip_prefix("name = \""))
            .and_then(|r| r.strip_suffix('"'))
            .expect("a package name");
        let deps = package
            .split_once("dependencies = [")
            .map(|(_, rest)| rest.split_once(']').map_or(rest, |(list, _)| list))
            .unwrap_or("")
            .split('"')
            .skip(1)
            .step_by(2)
            // "name version" when two versions are locked: the name.
            .map(|d| d.split(' ').next().unwrap_or(d).to_owned())
            .collect();
        graph.insert(name.to_owned(), deps);
    }
    graph
}

fn closure(graph: &BTreeMap<String, Vec<String>>, root: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![root.to_owned()];
    while let Some(p) = todo.pop() {
        if seen.insert(p.clone()) {
            todo.extend(graph.get(&p).into_iter().flatten().cloned());
        }
    }
    seen
}

#[test]
fn the_core_depends_on_no_io_stack_and_nothing_of_ours() {
    let graph = lock_graph();
    let core = closure(&graph, "asv-core");
    assert!(core.contains("nalgebra"), "the closure was read: {core:?}");
    for banned in [
        "iceoryx2",
        "clap",
        "tokio",
        "tracing-subscriber",
        "mcap",
        "libc",
        "asv-shared",
        "asv-plant",
    ] {
        assert!(!core.contains(banned), "asv-core depends on {banned}: {core:?}");
    }
    // And the rest of the stack does build on it.
    assert!(closure(&graph, "asv-shared").contains("asv-core"));
}
