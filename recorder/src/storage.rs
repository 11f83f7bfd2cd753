//! The recorder's disk: the names of its files, free space, retention, and syncing chunks to
//! the device off the recording thread.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};

use crate::LogError;

const MIB: f64 = 1024.0 * 1024.0;

/// `<dir>/<UTC start, ms>_<instance>.mcap`, e.g. `logs/20240131T120000.250Z_asv.mcap`, with
/// `-1`, `-2`, ... appended if that exists. The stamp has a fixed width, so the files of one
/// recorder sort by name in the order they were started.
pub fn log_file_path(dir: &Path, start_wall_ns: u64, instance: &str) -> PathBuf {
    let ms = start_wall_ns / 1_000_000 % 1000;
    let stamp = utc_stamp(start_wall_ns / 1_000_000_000);
    let stem = format!("{}.{ms:03}Z_{instance}", stamp.trim_end_matches('Z'));
    let mut path = dir.join(format!("{stem}.mcap"));
    let mut k = 1;
    while path.exists() {
        path = dir.join(format!("{stem}-{k}.mcap"));
        k += 1;
    }
    path
}

/// `YYYYMMDDTHHMMSSZ` of Unix seconds (proleptic Gregorian calendar).
pub fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // Days to civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// Whether `name` is a file name [`log_file_path`] gives for `instance`: a 20-character UTC
/// stamp, `_<instance>`, an optional `-<k>`, `.mcap`.
pub fn is_log_of(name: &str, instance: &str) -> bool {
    let Some(stem) = name.strip_suffix(".mcap") else {
        return false;
    };
    let (stamp, rest) = stem.split_at_checked(20).unwrap_or(("", ""));
    let stamp_ok = stamp.len() == 20
        && stamp.bytes().enumerate().all(|(i, b)| match i {
            8 => b == b'T',
            15 => b == b'.',
            19 => b == b'Z',
            _ => b.is_ascii_digit(),
        });
    let Some(rest) = rest
        .strip_prefix('_')
        .and_then(|r| r.strip_prefix(instance))
    else {
        return false;
    };
    stamp_ok
        && (rest.is_empty()
            || rest
                .strip_prefix('-')
                .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit())))
}

/// Free space for an unprivileged writer on the filesystem holding `dir`, MiB.
pub fn free_mb(dir: &Path) -> Result<f64, LogError> {
    use std::os::unix::ffi::OsStrExt;
    let mut bytes = dir.as_os_str().as_bytes().to_vec();
    bytes.push(0);
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `bytes` is NUL-terminated and `st` is a valid out pointer.
    let rc = unsafe { libc::statvfs(bytes.as_ptr().cast(), st.as_mut_ptr()) };
    if rc != 0 {
        return Err(LogError::io(
            dir,
            "reading the free space",
            std::io::Error::last_os_error(),
        ));
    }
    // SAFETY: statvfs succeeded and filled `st`.
    let st = unsafe { st.assume_init() };
    Ok(st.f_bavail as f64 * st.f_frsize as f64 / MIB)
}

/// Checks that `dir` has at least `min_free_mb` free (no check when 0).
pub fn check_free(dir: &Path, min_free_mb: f64) -> Result<(), LogError> {
    if min_free_mb <= 0.0 {
        return Ok(());
    }
    let free = free_mb(dir)?;
    if free < min_free_mb {
        return Err(LogError::LowDisk {
            dir: dir.to_owned(),
            free_mb: free,
            min_free_mb,
        });
    }
    Ok(())
}

/// One file removed by [`enforce_retention`].
#[derive(Debug, Clone, PartialEq)]
pub struct Removed {
    pub path: PathBuf,
    pub bytes: u64,
}

/// Deletes the oldest logs of `instance` in `dir` (by name: their start) while all of them
/// together, `current` included, are over `keep_total_mb`; never `current`. Files of other
/// names are neither counted nor touched.
pub fn enforce_retention(
    dir: &Path,
    instance: &str,
    keep_total_mb: f64,
    current: Option<&Path>,
) -> Result<Vec<Removed>, LogError> {
    if keep_total_mb <= 0.0 {
        return Ok(Vec::new());
    }
    let entries =
        std::fs::read_dir(dir).map_err(|e| LogError::io(dir, "listing the log directory", e))?;
    let mut logs: Vec<(String, PathBuf, u64)> = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Ok(meta) = entry.metadata() else { continue };
        if meta.is_file() && is_log_of(&name, instance) {
            logs.push((name, entry.path(), meta.len()));
        }
    }
    logs.sort();
    let budget = (keep_total_mb * MIB) as u64;
    let mut total: u64 = logs.iter().map(|l| l.2).sum();
    let mut removed = Vec::new();
    for (_, path, bytes) in logs {
        if total <= budget {
            break;
        }
        if current.is_some_and(|c| c == path) {
            continue;
        }
        std::fs::remove_file(&path).map_err(|e| LogError::io(&path, "removing an old log", e))?;
        total -= bytes;
        removed.push(Removed { path, bytes });
    }
    Ok(removed)
}

/// What the sync thread measured.
#[derive(Debug, Default)]
pub struct SyncStats {
    /// fdatasync calls completed.
    pub syncs: AtomicU64,
    /// Their total and longest duration, ns.
    pub total_ns: AtomicU64,
    pub max_ns: AtomicU64,
    /// Calls that failed.
    pub failures: AtomicU64,
    /// Requests dropped because one was still waiting (its sync covers them).
    pub coalesced: AtomicU64,
}

/// A thread that `fdatasync`s the log after each chunk, so that the recording loop never
/// waits for the device. A request while one is queued is merged into it.
pub struct Syncer {
    tx: Option<SyncSender<Arc<File>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    pub stats: Arc<SyncStats>,
}

impl Syncer {
    /// Starts the thread (`asv-rec-sync`).
    pub fn start() -> Result<Self, LogError> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Arc<File>>(1);
        let stats = Arc::new(SyncStats::default());
        let thread_stats = Arc::clone(&stats);
        let thread = std::thread::Builder::new()
            .name("asv-rec-sync".to_owned())
            .spawn(move || sync_thread(&rx, &thread_stats))
            .map_err(|e| LogError::io(Path::new("asv-rec-sync"), "starting the sync thread", e))?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            stats,
        })
    }

    /// Asks for `file` to be synced; never blocks.
    pub fn request(&self, file: Arc<File>) {
        if let Some(tx) = &self.tx
            && let Err(TrySendError::Full(_)) = tx.try_send(file)
        {
            self.stats.coalesced.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Drop for Syncer {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn sync_thread(rx: &Receiver<Arc<File>>, stats: &SyncStats) {
    while let Ok(file) = rx.recv() {
        let t0 = std::time::Instant::now();
        let ok = file.sync_data().is_ok();
        let ns = t0.elapsed().as_nanos() as u64;
        if ok {
            stats.syncs.fetch_add(1, Ordering::Relaxed);
            stats.total_ns.fetch_add(ns, Ordering::Relaxed);
            stats.max_ns.fetch_max(ns, Ordering::Relaxed);
        } else {
            stats.failures.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_706_702_400 + 3_723), "20240131T130203Z");
    }

    #[test]
    fn names_sort_by_start_and_are_recognised() {
        let dir = std::env::temp_dir();
        let t = (1_706_702_400 + 3_723) * 1_000_000_000;
        let a = log_file_path(&dir, t + 5_000_000, "asv");
        let b = log_file_path(&dir, t + 250_000_000, "asv");
        let c = log_file_path(&dir, t + 1_000_000_000, "asv");
        let names: Vec<String> = [&a, &b, &c]
            .iter()
            .map(|p| {
                p.file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        assert_eq!(names[0], "20240131T130203.005Z_asv.mcap");
        assert_eq!(names[1], "20240131T130203.250Z_asv.mcap");
        assert_eq!(names[2], "20240131T130204.000Z_asv.mcap");
        for n in &names {
            assert!(is_log_of(n, "asv"), "{n}");
            assert!(!is_log_of(n, "as"), "{n}");
            assert!(!is_log_of(n, "asv2"), "{n}");
        }
        assert!(is_log_of("20240131T130203.005Z_asv-12.mcap", "asv"));
        for other in [
            "20240131T130203.005Z_asv-.mcap",
            "20240131T130203.005Z_asv.mcap.partial",
            "recovered.mcap",
            "20240131T130203Z_asv.mcap",
            "2024013xT130203.005Z_asv.mcap",
            "20240131T130203.005Z_asv_x.mcap",
        ] {
            assert!(!is_log_of(other, "asv"), "{other}");
        }
    }
}
