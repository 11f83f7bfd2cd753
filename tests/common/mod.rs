//! Helpers for tests that start real processes: daemons with unique instance names, readiness
//! from their `READY` line, and an IPC probe that watches the topics.
#![allow(dead_code)]

pub mod figures;
pub mod netns;
pub mod runs;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use asv_shared::daemon::READY_ENV;
use asv_shared::ipc::{Ipc, Message, Sub, TopicSettings};
use asv_shared::messages::{Event, ThrustCommand, VesselState, topic};

pub fn asv() -> &'static str {
    env!("CARGO_BIN_EXE_asv")
}

/// An instance name no other test or run uses.
pub fn instance(name: &str) -> String {
    format!("t{}-{name}", std::process::id())
}

/// A fresh temporary directory (removed on drop).
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("asv-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("temp dir");
        Self(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A daemon started by a test; killed on drop if still running.
pub struct Daemon {
    pub child: Child,
    pub ready: String,
}

impl Daemon {
    /// Starts `asv <role> <args>` and waits (up to 30 s) for its READY line.
    pub fn start(role: &str, args: &[&str]) -> Self {
        Self::start_env(role, args, &[])
    }

    /// [`Daemon::start`] with extra environment variables.
    pub fn start_env(role: &str, args: &[&str], env: &[(&str, &str)]) -> Self {
        let mut child = Command::new(asv())
            .arg(role)
            .args(args)
            .envs(env.iter().copied())
            .env(READY_ENV, "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn daemon");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(d) = line.strip_prefix("READY") {
                    let _ = tx.send(d.trim().to_owned());
                }
            }
        });
        let stderr = child.stderr.take().expect("stderr");
        let role_name = role.to_owned();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("[{role_name}] {line}");
            }
        });
        let ready = rx
            .recv_timeout(Duration::from_secs(30))
            .unwrap_or_else(|_| panic!("{role} did not become ready"));
        Self { child, ready }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.pid(), sig) };
    }

    /// Sends SIGTERM and waits for the exit.
    pub fn stop(mut self) -> ExitStatus {
        self.signal(libc::SIGTERM);
        self.wait(Duration::from_secs(30))
    }

    /// Waits for the process to end by itself (panics after `timeout`).
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        wait_exit(&mut self.child, timeout)
    }

    /// kill -9, and reap.
    pub fn kill9(mut self) {
        self.signal(libc::SIGKILL);
        let _ = self.child.wait();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A test's own subscriber to an instance's topics (real-time mode: never blocks publishers).
pub struct Probe {
    _ipc: Ipc,
    pub states: Sub<VesselState>,
    pub commands: Sub<ThrustCommand>,
    pub events: Sub<Event>,
}

impl Probe {
    pub fn new(instance: &str) -> Self {
        let ipc = Ipc::open(instance, "probe", TopicSettings::real_time()).expect("probe ipc");
        Self {
            states: ipc.subscriber(topic::STATE, 4096).expect("states"),
            commands: ipc.subscriber(topic::COMMAND, 4096).expect("commands"),
            events: ipc.subscriber(topic::EVENTS, 1024).expect("events"),
            _ipc: ipc,
        }
    }

    /// Receives states until `pred` holds for one (returned), or panics after `timeout`.
    pub fn state_where(
        &self,
        timeout: Duration,
        mut pred: impl FnMut(&VesselState) -> bool,
    ) -> VesselState {
        wait_for(&self.states, timeout, &mut pred)
            .unwrap_or_else(|| panic!("no matching state within {timeout:?}"))
    }

    /// Receives events until `pred` holds for one (returned), or panics after `timeout`.
    pub fn event_where(&self, timeout: Duration, mut pred: impl FnMut(&Event) -> bool) -> Event {
        wait_for(&self.events, timeout, &mut pred)
            .unwrap_or_else(|| panic!("no matching event within {timeout:?}"))
    }

    /// Every command received so far.
    pub fn drain_commands(&self) -> Vec<ThrustCommand> {
        std::iter::from_fn(|| self.commands.try_recv().expect("recv")).collect()
    }
}

/// Waits for `child` to end by itself (panics after `timeout`).
pub fn wait_exit(child: &mut std::process::Child, timeout: Duration) -> ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "process did not exit within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Receives from `sub` until `pred` holds for a sample (returned), or `None` after `timeout`.
pub fn wait_for<T: Message>(
    sub: &Sub<T>,
    timeout: Duration,
    pred: &mut impl FnMut(&T) -> bool,
) -> Option<T> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        while let Some(x) = sub.try_recv().expect("recv") {
            if pred(&x) {
                return Some(x);
            }
        }
        sub.wait(Duration::from_millis(50)).expect("wait");
    }
    None
}

/// Runs one of the Python clients in tests/python with `args` and parses its JSON output
/// (panics with its stderr if it fails).
pub fn python_json(script: &str, args: &[&str]) -> serde_json::Value {
    let path = format!("{}/tests/python/{script}", env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("python3")
        .arg(&path)
        .args(args)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the script prints JSON")
}

/// Runs `asv <args>` to completion: (status, stdout, stderr).
pub fn run_asv(args: &[&str]) -> (ExitStatus, String, String) {
    let out = Command::new(asv())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run asv");
    (
        out.status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Every message the official Python `mcap` + `mcap-ros2-support` readers decoded from `log`
/// (`tests/python/dump_mcap.py`; it needs the summary), one JSON object each.
pub fn python_dump(log: &Path) -> Vec<serde_json::Value> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/dump_mcap.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(log)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "the Python mcap readers failed (are `mcap` and `mcap-ros2-support` installed? \
         .ci/run installs them): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

/// `asv run --no-gateway --config CFG --duration S --instance NAME --out DIR` in real time, to
/// completion: (status, stdout, stderr).
pub fn run_configured(
    cfg: &Path,
    duration_s: &str,
    instance: &str,
    out: &Path,
) -> (ExitStatus, String, String) {
    let path = |p: &Path| p.to_str().expect("utf-8 path").to_owned();
    let (cfg, out) = (path(cfg), path(out));
    run_asv(&[
        "run",
        "--no-gateway",
        "--config",
        &cfg,
        "--duration",
        duration_s,
        "--instance",
        instance,
        "--out",
        &out,
    ])
}

/// The one MCAP log in `dir` (panics unless there is exactly one).
pub fn the_log_in(dir: &Path) -> PathBuf {
    let logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("out dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(
        logs.len(),
        1,
        "expected one log in {}: {logs:?}",
        dir.display()
    );
    logs[0].clone()
}

/// Runs `asv run --lockstep --no-gateway --duration <duration_s> --instance <instance>
/// --out <dir> <extra>`, asserts it succeeded, and returns its one log. (Without the gateway:
/// parallel runs would contend for its default ports; tests/gateway.rs covers it.)
pub fn lockstep_log(dir: &Path, instance: &str, duration_s: &str, extra: &[&str]) -> PathBuf {
    let out = dir.to_str().expect("utf-8 path");
    let mut args = vec![
        "run",
        "--lockstep",
        "--no-gateway",
        "--duration",
        duration_s,
        "--instance",
        instance,
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    let (status, _, stderr) = run_asv(&args);
    assert!(status.success(), "asv run: {stderr}");
    the_log_in(dir)
}
