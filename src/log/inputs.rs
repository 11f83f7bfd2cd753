//! The logs named on an `asv log stats` / `plot` command line: one file, several files of one
//! run (a recorder that split its log), or a directory standing for the `.mcap` files in it.
//! The files are put in the order the recorder wrote them and read as one run, so that every
//! statistic is over their union and a sequence gap between two files counts like any other;
//! [`recorder_run`] finds the files of one launch for `asv run`'s summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use asv_recorder::reader::{check_finished, read_run_info};
use asv_recorder::storage::is_log_of;
use asv_recorder::{LogError, RunInfo};
use asv_shared::DaemonError;

/// The files `paths` stand for: a file as it is, a directory as its `*.mcap` files (not
/// hidden, sorted by name: the recorder's names sort by start).
pub fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>, DaemonError> {
    let mut files = Vec::new();
    for p in paths {
        if !p.is_dir() {
            files.push(p.clone());
            continue;
        }
        let entries = std::fs::read_dir(p)
            .map_err(|e| DaemonError::io(format!("listing {}", p.display()), e))?;
        let mut found: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|f| {
                let name = f
                    .file_name()
                    .map(|n| n.to_string_lossy())
                    .unwrap_or_default();
                f.is_file() && name.ends_with(".mcap") && !name.starts_with('.')
            })
            .collect();
        if found.is_empty() {
            return Err(DaemonError::Usage(format!(
                "{}: a directory with no .mcap file",
                p.display()
            )));
        }
        found.sort();
        files.append(&mut found);
    }
    Ok(files)
}

/// The files `paths` stand for, checked to be of one recorder run (the same instance and start
/// in their run info) and put in the order of their part number (the order given where it is
/// equal); only their run info is read (the log tools then read them message by message).
pub fn run_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, DaemonError> {
    let files = expand(paths)?;
    let mut infos = Vec::with_capacity(files.len());
    for f in files {
        let info = read_run_info(&f)?;
        infos.push((f, info));
    }
    let run = |i: &Option<RunInfo>| i.as_ref().map(|i| (i.instance.clone(), i.start_wall_ns));
    if let Some((first_path, first)) = infos.first()
        && let Some((other_path, _)) = infos.iter().find(|(_, i)| run(i) != run(first))
    {
        return Err(not_one_run(first_path, other_path));
    }
    if infos.is_empty() {
        return Err(DaemonError::Usage("no log given".to_owned()));
    }
    infos.sort_by_key(|(_, i)| i.as_ref().map_or(0, |i| i.part));
    Ok(infos.into_iter().map(|(f, _)| f).collect())
}

fn not_one_run(first: &Path, other: &Path) -> DaemonError {
    DaemonError::Usage(format!(
        "{} and {} are not logs of one recorder run (instance or start differ); pass the files of one run",
        first.display(),
        other.display()
    ))
}

/// Which recorder run wrote a file: its instance and start.
fn run_of(info: &Option<RunInfo>) -> Option<(String, u64)> {
    info.as_ref().map(|i| (i.instance.clone(), i.start_wall_ns))
}

/// The files one launch's recorder wrote into the directory of `first`, its first file, in the
/// order they are read as one log: `first` and the later files of `instance` there — every
/// recorder run among them (a recorder restarted mid-run starts a run of its own) in the order
/// they started, each run's files in part order. A file that ends without its summary — a
/// killed recorder's, or one cut back to its last complete chunk after a write failure — is
/// left out and returned in the second list (`asv log recover` makes it readable). Only each
/// file's two ends ([`check_finished`]) and its run info are read; the first list is empty if
/// no file was finished.
pub fn recorder_run(
    first: &Path,
    instance: &str,
) -> Result<(Vec<PathBuf>, Vec<PathBuf>), DaemonError> {
    let first_name = first.file_name().unwrap_or_default().to_owned();
    let dir = first.parent().unwrap_or(Path::new("."));
    let entries = std::fs::read_dir(dir)
        .map_err(|e| DaemonError::io(format!("listing {}", dir.display()), e))?;
    let mut candidates: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name();
            name >= first_name && is_log_of(&name.to_string_lossy(), instance)
        })
        .map(|e| e.path())
        .collect();
    candidates.sort();
    // Recorder runs by their start, each with its files.
    let mut runs: BTreeMap<u64, Vec<(PathBuf, Option<RunInfo>)>> = BTreeMap::new();
    let mut cut_back = Vec::new();
    for f in candidates {
        match check_finished(&f).and_then(|()| read_run_info(&f)) {
            Ok(info) => {
                let start = run_of(&info).map_or(0, |(_, start)| start);
                runs.entry(start).or_default().push((f, info));
            }
            Err(LogError::Truncated { .. }) => cut_back.push(f),
            Err(e) => return Err(e.into()),
        }
    }
    let mut files = Vec::new();
    for mut run in runs.into_values() {
        if let Some((first_path, first)) = run.first() {
            let this = run_of(first);
            if let Some((other_path, _)) = run.iter().find(|(_, i)| run_of(i) != this) {
                return Err(not_one_run(first_path, other_path));
            }
        }
        run.sort_by_key(|(_, i)| i.as_ref().map_or(0, |i| i.part));
        files.extend(run.into_iter().map(|(f, _)| f));
    }
    Ok((files, cut_back))
}

/// How a set of files is named in output: the one file, or the first and how many follow.
pub fn subject(files: &[PathBuf]) -> String {
    let name = |p: &Path| {
        p.file_name().map_or_else(
            || p.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )
    };
    match files {
        [] => String::new(),
        [one] => name(one),
        [first, rest @ ..] => format!("{} (+{} files)", name(first), rest.len()),
    }
}
