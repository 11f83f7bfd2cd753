//! docs/architecture.md, "the page to read first", stays current: it names every crate of the
//! workspace, every binary, and every topic the code defines.

use std::path::Path;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn read(path: &str) -> String {
    std::fs::read_to_string(Path::new(ROOT).join(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The value of the first `name = "…"` line of a Cargo.toml (its package's name).
fn package_name(manifest: &str) -> String {
    manifest
        .lines()
        .find_map(|l| l.trim().strip_prefix("name = \""))
        .and_then(|rest| rest.strip_suffix('"'))
        .unwrap_or_else(|| panic!("no package name in {manifest}"))
        .to_owned()
}

/// The workspace's member directories, from the root Cargo.toml's `members = [...]`.
fn members() -> Vec<String> {
    let root = read("Cargo.toml");
    let line = root
        .lines()
        .find(|l| l.trim_start().starts_with("members"))
        .expect("a members line");
    line.split('"').skip(1).step_by(2).map(str::to_owned).collect()
}

/// The binaries of a package in `dir`: `src/main.rs` (named after the package) and each
/// `src/bin/*.rs`.
fn binaries(dir: &Path, package: &str) -> Vec<String> {
    let mut out = Vec::new();
    if dir.join("src/main.rs").exists() {
        out.push(package.to_owned());
    }
    if let Ok(entries) = std::fs::read_dir(dir.join("src/bin")) {
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "rs") {
                out.push(p.file_stem().expect("stem").to_string_lossy().into_owned());
            }
        }
    }
    out
}

/// A section of the document: from its `## title` line to the next `## `.
fn section<'a>(doc: &'a str, title: &str) -> &'a str {
    let start = doc
        .find(&format!("\n## {title}\n"))
        .unwrap_or_else(|| panic!("no section {title:?}"));
    let rest = &doc[start + 1..];
    let end = rest[3..].find("\n## ").map_or(rest.len(), |i| i + 3);
    &rest[..end]
}

#[test]
fn every_crate_and_binary_is_named() {
    let doc = read("docs/architecture.md");
    let crates = section(&doc, "Crates");
    let processes = section(&doc, "Processes");
    let mut dirs: Vec<String> = members();
    dirs.push(".".into());
    let mut named = 0;
    for dir in dirs {
        let manifest = read(&format!("{dir}/Cargo.toml"));
        let package = if dir == "." {
            // The root manifest starts with the workspace; its package comes after.
            package_name(&manifest[manifest.find("[package]").expect("[package]")..])
        } else {
            package_name(&manifest)
        };
        assert!(
            crates.contains(&format!("| `{package}` |")),
            "docs/architecture.md's crate table has no row for {package} ({dir})"
        );
        for bin in binaries(&Path::new(ROOT).join(&dir), &package) {
            assert!(
                processes.contains(&format!("`{bin}`")),
                "docs/architecture.md's processes section does not name the binary {bin}"
            );
            named += 1;
        }
    }
    assert!(named >= 7, "only {named} binaries found");
}

#[test]
fn every_topic_is_in_the_topic_table() {
    let doc = read("docs/architecture.md");
    let table = section(&doc, "Topics");
    let source = read("shared/src/messages.rs");
    let module = &source[source.find("pub mod topic {").expect("the topic module")..];
    let module = &module[..module.find("\n}\n").expect("its end")];
    let names: Vec<&str> = module
        .lines()
        .filter(|l| l.trim_start().starts_with("pub const"))
        .filter_map(|l| l.split('"').nth(1))
        .collect();
    assert!(names.len() >= 9, "{names:?}");
    for name in names {
        assert!(
            table.contains(&format!("| `{name}`")),
            "docs/architecture.md's topic table has no row for {name}"
        );
    }
}
