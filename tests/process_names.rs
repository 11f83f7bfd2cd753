//! The daemons started by `asv run` show under their own names (`ps -o comm`, `top`, the
//! journal), whether their binaries sit beside `asv` or only `asv` is installed.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use asv_shared::ipc::live_node_pid;
use common::{Probe, TempDir, instance};

/// Of process `pid`: its parent's pid, what `ps -o comm` shows, and the file name of its
/// argv[0].
fn names(pid: i64) -> Result<(i64, String, String), String> {
    let read = |what: &str| {
        std::fs::read(format!("/proc/{pid}/{what}")).map_err(|e| format!("/proc/{pid}/{what}: {e}"))
    };
    let stat = String::from_utf8_lossy(&read("stat")?).into_owned();
    // The parent pid is the second field after the parenthesised command.
    let ppid = stat
        .rfind(')')
        .and_then(|end| stat[end + 1..].split_whitespace().nth(1)?.parse().ok())
        .ok_or_else(|| format!("/proc/{pid}/stat: unexpected format {stat:?}"))?;
    let comm = String::from_utf8_lossy(&read("comm")?)
        .trim_end()
        .to_owned();
    let cmdline = read("cmdline")?;
    let argv0 = cmdline.split(|&b| b == 0).next().unwrap_or_default();
    let argv0 = Path::new(std::str::from_utf8(argv0).map_err(|e| e.to_string())?)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok((ppid, comm, argv0))
}

/// An `asv run` stopped on drop (SIGTERM, then a bounded wait for it to stop its daemons), also
/// when an assertion fails.
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        // SAFETY: kill(2) on the asv run this test started.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(60);
        while let Ok(None) = self.0.try_wait() {
            if Instant::now() > deadline {
                let _ = self.0.kill();
                let _ = self.0.wait();
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Starts `<asv> run` on a fresh instance, waits until the loop runs (a state answered by a
/// command, so all three daemons are up), and asserts each daemon's names.
fn assert_daemon_names(asv: &Path, name: &str, gateway: bool) {
    let dir = TempDir::new(name);
    let inst = instance(name);
    let probe = Probe::new(&inst);
    let run = Running(
        Command::new(asv)
            .args(["run", "--duration", "120", "--instance", &inst])
            .args(if gateway {
                [
                    "--gateway-listen",
                    "127.0.0.1:0",
                    "--foxglove-listen",
                    "127.0.0.1:0",
                ]
                .as_slice()
            } else {
                ["--no-gateway"].as_slice()
            })
            .arg("--out")
            .arg(dir.path())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("asv run"),
    );
    let run_pid = i64::from(run.0.id());
    probe.state_where(Duration::from_secs(30), |s| s.cmd_seq != u64::MAX);
    let mut roles = vec![
        ("plant", "asv-plant"),
        ("controller", "asv-controller"),
        ("recorder", "asv-recorder"),
    ];
    if gateway {
        roles.push(("gateway", "asv-gateway"));
        // The gateway starts after the plant is ready: wait for its node, bounded.
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while live_node_pid(&format!("{inst}-gateway")).is_none()
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(Duration::from_millis(20)); // polling a condition, bounded above
        }
    }
    // Read everything while the run is up, assert after stopping it (a failed assertion must not
    // leave daemons running).
    let seen: Vec<_> = roles
        .iter()
        .map(|&(role, _)| {
            let pid = live_node_pid(&format!("{inst}-{role}"))
                .ok_or_else(|| format!("no live {role} node"))?;
            names(pid)
        })
        .collect();
    drop(run);
    for ((role, expected), seen) in roles.into_iter().zip(seen) {
        let (ppid, comm, argv0) = seen.unwrap_or_else(|e| panic!("{role}: {e}"));
        assert_eq!(ppid, run_pid, "{role} is not a child of asv run");
        assert_eq!(comm, expected, "{role}: /proc/<pid>/comm");
        assert_eq!(argv0, expected, "{role}: argv[0]");
    }
}

#[test]
fn asv_run_starts_the_daemons_under_their_own_names() {
    // Cargo builds asv-plant, asv-controller and asv-recorder beside asv.
    // Cargo builds asv-gateway beside them too.
    assert_daemon_names(Path::new(common::asv()), "names", true);
}

#[test]
fn daemons_have_their_names_when_only_asv_is_installed() {
    let bin = TempDir::new("names-asv-only");
    let asv = bin.path().join("asv");
    std::fs::copy(common::asv(), &asv).expect("copy asv");
    // The gateway is its own binary (the network stack stays out of asv): not installed here.
    assert_daemon_names(&asv, "names-only", false);
}
