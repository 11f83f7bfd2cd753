//! The logs named on an `asv log stats` / `plot` command line: one file, several files of one
//! run (a recorder that split its log), or a directory standing for the `.mcap` files in it.
//! The files are put in the order the recorder wrote them and read as one run, so that every
//! statistic is over their union and a sequence gap between two files counts like any other;
//! `asv run`'s summary reads one launch's files into one [`Log`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use asv_recorder::reader::read_run_info;
use asv_recorder::storage::is_log_of;
use asv_recorder::{Log, LogError, RunInfo, read_log};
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

/// The files of one recorder run read as one log, and the files in the order read.
pub type Run = (Log, Vec<PathBuf>);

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

/// Which recorder run wrote `log`: its instance and start.
fn run_of(log: &Log) -> Option<(String, u64)> {
    log.info
        .as_ref()
        .map(|i| (i.instance.clone(), i.start_wall_ns))
}

/// The logs `logs` of one recorder run (checked) as one log, in the order of their parts.
fn join_run(mut logs: Vec<(PathBuf, Log)>) -> Result<Run, DaemonError> {
    if let Some((first_path, first)) = logs.first() {
        let run = run_of(first);
        if let Some((other_path, _)) = logs.iter().find(|(_, l)| run_of(l) != run) {
            return Err(not_one_run(first_path, other_path));
        }
    }
    logs.sort_by_key(|(_, l)| l.info.as_ref().map_or(0, |i| i.part));
    let order: Vec<PathBuf> = logs.iter().map(|(p, _)| p.clone()).collect();
    let mut parts = logs.into_iter().map(|(_, l)| l);
    let Some(mut run) = parts.next() else {
        return Err(DaemonError::Usage("no log given".to_owned()));
    };
    for next in parts {
        append(&mut run, next);
    }
    Ok((run, order))
}

/// Appends the messages of `next` to `run`; the run info of the first file stays.
fn append(run: &mut Log, next: Log) {
    // Every field named, so that a field added to `Log` must be decided here.
    let Log {
        states,
        commands,
        references,
        events,
        loop_stats,
        operator,
        config_toml,
        version,
        info,
        topic_counts,
    } = next;
    run.states.extend(states);
    run.commands.extend(commands);
    run.references.extend(references);
    run.events.extend(events);
    run.loop_stats.extend(loop_stats);
    run.operator.extend(operator);
    run.config_toml = run.config_toml.take().or(config_toml);
    run.version = run.version.take().or(version);
    run.info = run.info.take().or(info);
    for (topic, n) in topic_counts {
        *run.topic_counts.entry(topic).or_default() += n;
    }
}

/// The logs one launch's recorder wrote into the directory of `first`, its first file: `first`
/// and the later files of `instance` there, read as one log — every recorder run among them
/// (a recorder restarted mid-run starts a run of its own) in the order they started, each
/// run's files in part order. A file that ends without its summary — a killed recorder's, or
/// one cut back to its last complete chunk after a write failure — is not read here; it is
/// returned in the second list (`asv log recover` makes it readable). `None`: no file could be
/// read that way.
pub fn read_recorder_run(
    first: &Path,
    instance: &str,
) -> Result<(Option<Run>, Vec<PathBuf>), DaemonError> {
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
    let mut runs: BTreeMap<u64, Vec<(PathBuf, Log)>> = BTreeMap::new();
    let mut cut_back = Vec::new();
    for f in candidates {
        match read_log(&f) {
            Ok(log) => {
                let start = run_of(&log).map_or(0, |(_, start)| start);
                runs.entry(start).or_default().push((f, log));
            }
            Err(LogError::Truncated { .. }) => cut_back.push(f),
            Err(e) => return Err(e.into()),
        }
    }
    let mut joined: Option<Run> = None;
    for logs in runs.into_values() {
        let (log, files) = join_run(logs)?;
        match &mut joined {
            None => joined = Some((log, files)),
            Some((all, all_files)) => {
                append(all, log);
                all_files.extend(files);
            }
        }
    }
    Ok((joined, cut_back))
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
