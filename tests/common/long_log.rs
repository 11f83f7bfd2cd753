//! Long synthetic logs for the bounded-memory tests of the log tools (`tests/log_stats.rs` and
//! `tests/log_resim.rs` include this file beside `recorder/tests/common/mod.rs` as
//! `synthetic`), and the peak memory of an `asv` child reading them.
//!
//! A child's peak memory (`ru_maxrss`) starts from its parent's resident size when it is
//! spawned, so the log is written by another child — this test binary running its ignored
//! `write_long_log` test, which each including binary defines as
//! `fn write_long_log() { long_log::write_if_asked() }`.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::synthetic::{Scratch, write_run};

/// Where [`write_if_asked`] writes, and how many ticks: `PATH:TICKS`.
const LONG_LOG_ENV: &str = "ASV_TEST_LONG_LOG";

/// The state seqs a long log of `ticks` ticks lacks.
pub fn dropped_states(ticks: u64) -> [u64; 3] {
    [5, 6, ticks - 10]
}

/// The body of the ignored `write_long_log` test: writes the log [`LONG_LOG_ENV`] names, if
/// it names one (a chunk every 1000 ticks, the states of [`dropped_states`] left out).
pub fn write_if_asked() {
    let Some((path, ticks)) = std::env::var(LONG_LOG_ENV).ok().and_then(|v| {
        v.split_once(':')
            .map(|(p, t)| (p.to_owned(), t.parse::<u64>()))
    }) else {
        return;
    };
    let ticks = ticks.expect("ticks");
    write_run(Path::new(&path), ticks, 1000, &dropped_states(ticks));
}

/// Writes a synthetic log of `ticks` ticks as `long.mcap` in `dir`, in a child process.
pub fn write(dir: &Scratch, ticks: u64) -> PathBuf {
    let path = dir.path("long.mcap");
    let status = std::process::Command::new(std::env::current_exe().expect("test binary"))
        .args(["--ignored", "--exact", "write_long_log", "--quiet"])
        .env(LONG_LOG_ENV, format!("{}:{ticks}", path.display()))
        .stdout(std::process::Stdio::null())
        .status()
        .expect("spawn the writer");
    assert!(status.success(), "writing the long log failed");
    path
}

/// Runs `asv` with `args` as a child process, which must succeed: its stdout, its peak
/// resident memory (KiB, [`reap`]) and its wall time (s).
pub fn asv_child(args: &[&OsStr]) -> (String, u64, f64) {
    let (out, _, rss, secs) = asv_child_output(args);
    (out, rss, secs)
}

/// [`asv_child`] with the child's stderr too: (stdout, stderr, peak KiB, wall s).
pub fn asv_child_output(args: &[&OsStr]) -> (String, String, u64, f64) {
    use std::io::Read;
    let t = Instant::now();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_asv"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn asv");
    let mut err_pipe = child.stderr.take().expect("stderr");
    let err_reader = std::thread::spawn(move || {
        let mut err = String::new();
        err_pipe.read_to_string(&mut err).expect("read stderr");
        err
    });
    let mut out = String::new();
    child
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut out)
        .expect("read stdout");
    let err = err_reader.join().expect("stderr reader");
    let rss = reap(child, &format!("asv {args:?}: {err}"));
    (out, err, rss, t.elapsed().as_secs_f64())
}

/// Waits for `child`, which must exit with status 0 (else panics naming `what`); its peak
/// resident memory (KiB, `ru_maxrss` from `wait4`: at least this process's resident size when
/// it spawned the child, so an upper bound).
#[allow(clippy::zombie_processes)] // reaped by `wait4`, which gives its resource usage
pub fn reap(child: std::process::Child, what: &str) -> u64 {
    let pid = libc::pid_t::try_from(child.id()).expect("pid");
    let mut status = 0;
    // SAFETY: `rusage` is plain data the call fills in; `pid` is our child, not yet reaped.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let reaped = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(reaped, pid, "wait4: {}", std::io::Error::last_os_error());
    assert!(
        libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        "{what} failed"
    );
    u64::try_from(usage.ru_maxrss).unwrap_or(0)
}
