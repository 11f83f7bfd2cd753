//! Two network namespaces joined by a veth pair, for tests of the shore link across a real,
//! impairable network (tbf for bandwidth, link down for partitions), and [`Proc`], a child
//! process a test runs in one of them (or in its own namespace) with its output collected and
//! every wait bounded. Everything is removed on drop: the processes left in either namespace
//! are killed, then the namespaces (and with them the veth pair) are deleted.
//!
//! Needs root. [`Netns::create`] returns `None`, printing why, when the test cannot have
//! namespaces (not root, or `ip netns add` fails), so such a machine skips rather than fails;
//! a failure after the first namespace exists is a real failure and panics.

use std::io::{BufRead, BufReader};
use std::os::fd::AsRawFd;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// One end of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The vessel's end.
    A,
    /// The shore's end.
    B,
}

/// Two namespaces `a`, `b` and a veth pair between them. The addresses are the same in every
/// pair: each pair lives in namespaces of its own, so they never meet.
#[derive(Debug)]
pub struct Netns {
    names: [String; 2],
    veths: [String; 2],
}

/// The address of each end (a /24).
pub const ADDR: [&str; 2] = ["10.77.0.1", "10.77.0.2"];

/// Runs `program args`; its stderr as the error when it fails.
fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{program}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Netns {
    /// A fresh pair for `test`, up and addressed. Panics, saying why, where this machine cannot
    /// make namespaces: the tests that call it are `needs_root` tests, run only when asked for.
    pub fn create(test: &str) -> Self {
        // SAFETY: geteuid has no preconditions.
        assert!(
            unsafe { libc::geteuid() } == 0,
            "{test}: network namespaces need root"
        );
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let tag = format!(
            "{}x{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let names = [format!("asv{tag}a"), format!("asv{tag}b")];
        if let Err(e) = run("ip", &["netns", "add", &names[0]]) {
            panic!("{test}: cannot create a network namespace: {e}");
        }
        // From here on, Drop removes what exists.
        let ns = Self {
            names,
            // At most 15 characters (IFNAMSIZ).
            veths: [format!("va{tag}"), format!("vb{tag}")],
        };
        ns.setup()
            .unwrap_or_else(|e| panic!("setting up {ns:?}: {e}"));
        ns
    }

    fn setup(&self) -> Result<(), String> {
        let [a, b] = self.names.each_ref().map(String::as_str);
        let [va, vb] = self.veths.each_ref().map(String::as_str);
        run("ip", &["netns", "add", b])?;
        let veth = [
            "link", "add", va, "netns", a, "type", "veth", "peer", "name", vb,
        ];
        run("ip", &[&veth[..], &["netns", b]].concat())?;
        for ((ns, dev), addr) in self.names.iter().zip(&self.veths).zip(ADDR) {
            let (ns, dev) = (ns.as_str(), dev.as_str());
            let cidr = format!("{addr}/24");
            run("ip", &["-n", ns, "addr", "add", &cidr, "dev", dev])?;
            run("ip", &["-n", ns, "link", "set", dev, "up"])?;
            run("ip", &["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(())
    }

    fn index(side: Side) -> usize {
        match side {
            Side::A => 0,
            Side::B => 1,
        }
    }

    /// The namespace of `side`.
    pub fn name(&self, side: Side) -> &str {
        &self.names[Self::index(side)]
    }

    /// `program` to be run inside the namespace of `side` (`ip netns exec` execs it, so the
    /// child's pid is the program's).
    pub fn command(&self, side: Side, program: &str) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", self.name(side), program]);
        cmd
    }

    /// Limits what `side` sends into the link to `kbit` kbit/s (a token bucket: `tbf`).
    pub fn limit_rate(&self, side: Side, kbit: u32) {
        let i = Self::index(side);
        let rate = format!("{kbit}kbit");
        let (ns, dev) = (self.names[i].as_str(), self.veths[i].as_str());
        let args = [
            "-n", ns, "qdisc", "replace", "dev", dev, "root", "tbf", "rate", &rate, "burst", "4kb",
            "latency", "200ms",
        ];
        run("tc", &args).unwrap_or_else(|e| panic!("{e}"));
    }

    /// Sets the veth of `side` down (a partition: nothing passes either way) or up.
    pub fn set_link(&self, side: Side, up: bool) {
        let i = Self::index(side);
        let state = if up { "up" } else { "down" };
        let (ns, dev) = (self.names[i].as_str(), self.veths[i].as_str());
        run("ip", &["-n", ns, "link", "set", dev, state]).unwrap_or_else(|e| panic!("{e}"));
    }

    /// Runs `f` on a thread of its own inside the namespace of `side`: the sockets it creates
    /// belong to that namespace for their whole life.
    pub fn spawn_in<T: Send + 'static>(
        &self,
        side: Side,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> std::thread::JoinHandle<T> {
        let path = format!("/run/netns/{}", self.name(side));
        std::thread::spawn(move || {
            let file = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            // SAFETY: setns on an open namespace file; it changes this thread only.
            let rc = unsafe { libc::setns(file.as_raw_fd(), libc::CLONE_NEWNET) };
            assert_eq!(rc, 0, "setns {path}: {}", std::io::Error::last_os_error());
            f()
        })
    }

    /// The pids still running in namespace `ns`.
    fn pids(ns: &str) -> Vec<i32> {
        Command::new("ip")
            .args(["netns", "pids", ns])
            .output()
            .map(|o| {
                String::from_utf8_lossy(&o.stdout)
                    .split_whitespace()
                    .filter_map(|p| p.parse().ok())
                    .collect()
            })
            .unwrap_or_default()
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        for ns in &self.names {
            // Whatever a test left running in there (a daemon's children included).
            for _ in 0..50 {
                let pids = Self::pids(ns);
                if pids.is_empty() {
                    break;
                }
                for pid in pids {
                    // SAFETY: kill(2) on a process of the test's own namespace.
                    unsafe { libc::kill(pid, libc::SIGKILL) };
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = run("ip", &["netns", "del", ns]);
        }
    }
}

/// A child process of a test: its stdout lines come through a channel as they are written,
/// its stderr is forwarded with a `[name]` prefix. Stopped (SIGTERM, then SIGKILL after 10 s)
/// on drop if still running.
pub struct Proc {
    name: String,
    child: Child,
    lines: mpsc::Receiver<String>,
    /// Every stdout line received so far.
    pub stdout: Vec<String>,
}

impl Proc {
    /// Starts `cmd` (stdin null, stdout and stderr piped).
    pub fn spawn(name: &str, mut cmd: Command) -> Self {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let (tx, lines) = mpsc::channel();
        let stdout = child.stdout.take().expect("stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stderr = child.stderr.take().expect("stderr");
        let prefix = name.to_owned();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("[{prefix}] {line}");
            }
        });
        Self {
            name: name.to_owned(),
            child,
            lines,
            stdout: Vec::new(),
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.pid(), sig) };
    }

    /// Reads stdout until a line satisfies `pred` (returned), or `None` after `timeout` or at
    /// the end of the output.
    pub fn line_where(
        &mut self,
        timeout: Duration,
        mut pred: impl FnMut(&str) -> bool,
    ) -> Option<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            let line = self.lines.recv_timeout(left).ok()?;
            self.stdout.push(line.clone());
            if pred(&line) {
                return Some(line);
            }
        }
    }

    /// Waits up to `timeout` for the exit (panics beyond it); the status and the whole stdout.
    pub fn finish(mut self, timeout: Duration) -> (ExitStatus, String) {
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                break s;
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit within {timeout:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        // The rest of the output: the pipe closes once the process and its children are gone.
        let rest = deadline
            .saturating_duration_since(Instant::now())
            .max(Duration::from_secs(2));
        let _ = self.line_where(rest, |_| false);
        (status, self.stdout.join("\n"))
    }

    /// SIGTERM to an `asv run --json`: it must end with success; the first JSON summary it
    /// printed (one per log).
    pub fn stop_run(self) -> serde_json::Value {
        let (status, stdout) = self.stop(Duration::from_secs(60));
        assert!(status.success(), "asv run: {status:?}\n{stdout}");
        serde_json::Deserializer::from_str(&stdout)
            .into_iter::<serde_json::Value>()
            .next()
            .and_then(Result::ok)
            .unwrap_or_else(|| panic!("no JSON summary: {stdout}"))
    }

    /// SIGTERM, then [`Proc::finish`].
    pub fn stop(self, timeout: Duration) -> (ExitStatus, String) {
        self.signal(libc::SIGTERM);
        self.finish(timeout)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.signal(libc::SIGTERM);
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
