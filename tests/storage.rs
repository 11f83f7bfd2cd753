//! The recorder on a disk that fails it: a full tmpfs, and a file-size limit (RLIMIT_FSIZE).
//! The plant misses no more deadlines than the same run beside it on a disk with room (the
//! host's own misses), the recorder raises its events on `/asv/events`, is not
//! restarted, keeps what it wrote readable (at least through `asv log recover`) and leaves no
//! file without messages. The tmpfs test needs root (mount); it is skipped, saying so, where
//! the mount fails.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use asv_recorder::{LogError, read_log};
use asv_shared::messages::{Event, EventCode, Source};
use common::{Daemon, Probe, TempDir, asv, instance, run_asv, wait_exit};

/// A tmpfs of `size` mounted on `dir`, unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// Panics, saying why, where it cannot mount (the callers are `needs_root` tests).
    fn mount(dir: &Path, size: &str) -> Self {
        std::fs::create_dir_all(dir).expect("mount point");
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .expect("run mount");
        assert!(
            out.status.success(),
            "cannot mount a tmpfs on {}: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
        Self(dir.to_owned())
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A 2 MiB tmpfs on `dir/disk`, filled but for about `leave_kib` KiB.
fn small_disk(dir: &Path, leave_kib: usize) -> (Tmpfs, PathBuf) {
    let disk = dir.join("disk");
    let mount = Tmpfs::mount(&disk, "2m");
    let free = (asv_recorder::storage::free_mb(&disk).expect("free") * 1048576.0) as usize;
    let filler = vec![1u8; free.saturating_sub(leave_kib * 1024)];
    std::fs::write(disk.join("filler"), filler).expect("fill");
    (mount, disk)
}

/// Writes the configuration `toml` as `dir/name`; returns its path.
fn config(dir: &Path, name: &str, toml: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, toml).expect("config");
    path.to_str().expect("utf-8").to_owned()
}

/// Recorder, controller and plant (for `duration_s`) started one by one; `limit` runs on the
/// recorder's pid once it is up, before the others start.
struct Trio {
    recorder: Daemon,
    controller: Daemon,
    plant: Daemon,
}

impl Trio {
    fn start(cfg: &str, inst: &str, out: &Path, duration_s: &str, limit: impl FnOnce(i32)) -> Self {
        let out = out.to_str().expect("utf-8");
        let recorder = Daemon::start(
            "recorder",
            &["--config", cfg, "--instance", inst, "--out", out],
        );
        limit(recorder.pid());
        let controller = Daemon::start("controller", &["--config", cfg, "--instance", inst]);
        let plant = Daemon::start(
            "plant",
            &[
                "--config",
                cfg,
                "--instance",
                inst,
                "--duration",
                duration_s,
            ],
        );
        Self {
            recorder,
            controller,
            plant,
        }
    }

    /// Waits for the plant's run to end, then stops the others; each must end cleanly.
    fn finish(mut self) {
        assert!(self.plant.wait(Duration::from_secs(30)).success());
        assert!(self.controller.stop().success());
        assert!(self.recorder.stop().success(), "the recorder ends cleanly");
    }
}

fn is_recorder(e: &Event, code: EventCode) -> bool {
    e.source == Source::Recorder as u32 && e.code == code as u32
}

/// Every log in `dir`: each holds messages, read as it is or (cut back after a failed write)
/// through `asv log recover` into `scratch`. Returns the states of each, in name order.
fn check_logs(dir: &Path, scratch: &Path) -> Vec<Vec<u64>> {
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("list")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    logs.sort();
    assert!(!logs.is_empty(), "no log in {}", dir.display());
    let mut states = Vec::new();
    for (k, f) in logs.iter().enumerate() {
        let log = match read_log(f) {
            Ok(log) => log,
            Err(LogError::Truncated { .. }) => {
                let out = scratch.join(format!("recovered-{k}.mcap"));
                let (status, text, stderr) = run_asv(&[
                    "log",
                    "recover",
                    f.to_str().expect("utf-8"),
                    out.to_str().expect("utf-8"),
                    "--json",
                ]);
                assert!(status.success(), "{}: {stderr}", f.display());
                let report: serde_json::Value = serde_json::from_str(&text).expect("JSON");
                // Cut back to its last complete chunk: nothing damaged, nothing half-written.
                assert_eq!(report["damaged_chunks"], 0, "{text}");
                assert_eq!(report["unreadable_tail_bytes"], 0, "{text}");
                let (status, _, stderr) = run_asv(&["log", "stats", out.to_str().expect("utf-8")]);
                assert!(status.success(), "{stderr}");
                read_log(&out).expect("recovered")
            }
            Err(e) => panic!("{}: {e}", f.display()),
        };
        assert!(
            !log.states.is_empty(),
            "{} holds no state (an empty file left behind)",
            f.display()
        );
        states.push(log.states.iter().map(|s| s.seq).collect());
    }
    states
}

/// Each file's states are consecutive (a pause falls between files, never inside one).
fn assert_consecutive(files: &[Vec<u64>]) {
    for (k, seqs) in files.iter().enumerate() {
        assert!(
            seqs.windows(2).all(|w| w[1] == w[0] + 1),
            "file {k}: a gap inside a file"
        );
    }
}

/// `asv run` of 12 s with `cfg` into `out`, its output (summary and log) into `log`.
fn spawn_run(cfg: &str, inst: &str, out: &Path, log: &Path) -> std::process::Child {
    let log = std::fs::File::create(log).expect("log");
    Command::new(asv())
        .arg("run")
        .arg("--config")
        .arg(cfg)
        .args(["--no-gateway", "--duration", "12", "--instance", inst])
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .stdout(log.try_clone().expect("log"))
        .stderr(log)
        .spawn()
        .expect("asv run")
}

#[test]
fn a_file_size_limit_cuts_the_file_and_recording_continues_in_the_next() {
    let dir = TempDir::new("storage-fsize");
    let logs = dir.path().join("logs");
    let cfg = config(
        dir.path(),
        "fsize.toml",
        "[recorder]\nchunk_interval_s = 0.25\n",
    );
    let inst = instance("fsize");
    let probe = Probe::new(&inst);
    // Files of at most 100 kB from when the recorder is up (its IPC set up: only its log
    // grows).
    const LIMIT: u64 = 100_000;
    let trio = Trio::start(&cfg, &inst, &logs, "12", |pid| {
        let limit = libc::rlimit {
            rlim_cur: LIMIT,
            rlim_max: LIMIT,
        };
        // SAFETY: prlimit(2) on our own child with a valid struct.
        let rc = unsafe {
            libc::prlimit(
                pid,
                libc::RLIMIT_FSIZE,
                &raw const limit,
                std::ptr::null_mut(),
            )
        };
        assert_eq!(rc, 0, "prlimit: {}", std::io::Error::last_os_error());
    });
    let failed = probe.event_where(Duration::from_secs(30), |e| {
        is_recorder(e, EventCode::WriteFailed)
    });
    assert!(
        failed.text().contains("File too large"),
        "{}",
        failed.text()
    );
    let resumed = probe.event_where(Duration::from_secs(10), |e| {
        is_recorder(e, EventCode::WriteResumed)
    });
    assert!(
        resumed.text().contains("recording again"),
        "{}",
        resumed.text()
    );
    trio.finish();

    let files = check_logs(&logs, dir.path());
    assert!(files.len() >= 2, "{} file(s)", files.len());
    assert_consecutive(&files);
    for f in std::fs::read_dir(&logs)
        .expect("list")
        .filter_map(Result::ok)
    {
        let len = f.metadata().expect("metadata").len();
        assert!(len <= LIMIT, "{:?}: {len} bytes", f.path());
    }
}

/// Tests that need root (scripts/test.sh runs them as root with `-- --ignored needs_root::`;
/// they fail, never skip, where they cannot do their job).
mod needs_root {
    use super::*;

    #[test]
    #[ignore = "needs root: mounts a tmpfs"]
    fn a_full_disk_pauses_the_recorder_not_the_plant() {
        let dir = TempDir::new("storage-full");
        // Leave about 320 KiB: a few seconds of a 100 Hz run.
        let (_mount, disk) = small_disk(dir.path(), 320);
        let cfg = config(
            dir.path(),
            "full.toml",
            "[recorder]\nmin_free_mb = 0.0\nchunk_interval_s = 0.25\n",
        );
        // The same run beside it on a disk with room: the host's own deadline misses (a loaded
        // 2-core machine misses some), against which the full disk's are compared.
        let (inst, control_inst) = (instance("diskfull"), instance("diskroom"));
        let (probe, control_probe) = (Probe::new(&inst), Probe::new(&control_inst));
        let launcher_log = dir.path().join("launcher.log");
        let mut run = spawn_run(&cfg, &inst, &disk, &launcher_log);
        let mut control = spawn_run(
            &cfg,
            &control_inst,
            &dir.path().join("room"),
            &dir.path().join("control.log"),
        );

        let failed = probe.event_where(Duration::from_secs(30), |e| {
            is_recorder(e, EventCode::WriteFailed)
        });
        assert!(failed.text().contains("No space left"), "{}", failed.text());
        let full_at = probe
            .state_where(Duration::from_secs(5), |s| s.publish_ns >= failed.stamp_ns)
            .t;
        // To the end of the run, seconds past full: a plant held up by the recorder would miss
        // most of these ticks; one that is not misses about what the run beside it misses.
        let late = probe.state_where(Duration::from_secs(30), |s| s.t >= 11.0);
        let control_late = control_probe.state_where(Duration::from_secs(30), |s| s.t >= 11.0);
        let ticks_past_full = ((late.t - full_at) * 100.0) as u32;
        eprintln!(
            "deadline misses by t = 11 s: full disk {} (full at t = {full_at:.2} s, {ticks_past_full} \
             ticks past full), disk with room {}",
            late.deadline_misses, control_late.deadline_misses
        );
        assert!(
            late.deadline_misses <= control_late.deadline_misses + ticks_past_full / 4,
            "{} deadline misses on the full disk against {} beside it, {ticks_past_full} ticks past full",
            late.deadline_misses,
            control_late.deadline_misses
        );
        wait_exit(&mut control, Duration::from_secs(60));
        wait_exit(&mut run, Duration::from_secs(60));
        let text = std::fs::read_to_string(&launcher_log).expect("launcher log");
        assert!(
            !text.contains("restarting") && !text.contains("ended with"),
            "the recorder was restarted or failed:\n{text}"
        );
        // It kept draining while it could not write, and said so when it stopped.
        assert!(
            text.lines()
                .any(|l| l.contains("log finished") && !l.contains("not_recorded=0")),
            "{text}"
        );
        // Its summary names the file cut back and how to read it.
        assert!(text.contains("cut back after a write failure"), "{text}");
        let files = check_logs(&disk, dir.path());
        assert_consecutive(&files);
        assert_eq!(
            files[0].first(),
            Some(&0),
            "the first file starts at the first state"
        );
        let names: Vec<String> = std::fs::read_dir(&disk)
            .expect("list")
            .filter_map(Result::ok)
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        assert!(
            names.iter().all(|n| n == "filler" || n.ends_with(".mcap")),
            "{names:?}"
        );
    }

    #[test]
    #[ignore = "needs root: mounts a tmpfs"]
    fn below_the_floor_the_file_is_finished_and_a_start_is_refused() {
        let dir = TempDir::new("storage-floor");
        let (_mount, disk) = small_disk(dir.path(), 400);
        let cfg = config(
            dir.path(),
            "floor.toml",
            "[recorder]\nmin_free_mb = 0.25\nchunk_interval_s = 0.25\n",
        );
        let inst = instance("diskfloor");
        let probe = Probe::new(&inst);
        let trio = Trio::start(&cfg, &inst, &disk, "8", |_| {});
        let low = probe.event_where(Duration::from_secs(30), |e| {
            is_recorder(e, EventCode::LowDisk)
        });
        assert!(
            low.text().contains("MiB free < min_free_mb 0.25") && low.text().contains("finished"),
            "{}",
            low.text()
        );
        trio.finish();
        // One file, complete (summary and index): it was finished while there was room.
        let logs: Vec<PathBuf> = std::fs::read_dir(&disk)
            .expect("list")
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        assert_eq!(logs.len(), 1, "{logs:?}");
        let log = read_log(&logs[0]).expect("a complete log");
        assert!(!log.states.is_empty());

        // A recorder does not start on a disk below its floor, and says why.
        let out = disk.to_str().expect("utf-8");
        let (status, _, stderr) = run_asv(&[
            "recorder",
            "--config",
            &cfg,
            "--instance",
            &instance("floor2"),
            "--out",
            out,
        ]);
        assert_eq!(status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(out)
                && stderr.contains("MiB free, below recorder.min_free_mb = 0.25 MiB"),
            "{stderr}"
        );
    }
}
