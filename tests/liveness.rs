//! `asv run` supervises liveness, not just life: a daemon whose heartbeat stops (SIGSTOP here,
//! a deadlock on a vessel) is killed and restarted after `runtime.heartbeat_timeout_s`, while the
//! plant's own watchdog keeps thrust at zero in the meantime.

mod common;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime};

use asv_shared::messages::{PlantMode, VesselState};
use common::{Probe, TempDir, asv, instance, run_asv};

const HEARTBEAT_S: f64 = 1.0;
const WATCHDOG_NS: u64 = 100_000_000; // runtime.watchdog_s of the paper config
const PERIOD_NS: u64 = 10_000_000; // 100 Hz
/// The longest any awaited state may take.
const S: Duration = Duration::from_secs(20);

/// One `asv run` at a time: three of them on two cores would test the machine, not the launcher.
static SERIAL: Mutex<()> = Mutex::new(());

/// `asv run --duration 0` (until stopped) in `dir` with a short heartbeat timeout; stopped with
/// SIGTERM on drop.
struct Run {
    child: Child,
    dir: PathBuf,
}

impl Run {
    /// `asv run` with the test's heartbeat timeout, `extra` TOML and `env` set for the launcher
    /// and its daemons.
    fn start_env(dir: &Path, inst: &str, extra: &str, env: &[(&str, &str)]) -> Self {
        let cfg = dir.join("liveness.toml");
        std::fs::write(
            &cfg,
            format!("[runtime]\nheartbeat_timeout_s = {HEARTBEAT_S:?}\n{extra}"),
        )
        .expect("config");
        let stderr = std::fs::File::create(dir.join("launcher.log")).expect("launcher log");
        let stdout = std::fs::File::create(dir.join("summary.json")).expect("summary file");
        let child = Command::new(asv())
            .args(["run", "--json"])
            .arg("--config")
            .arg(&cfg)
            .args(["--duration", "0", "--instance", inst])
            .args([
                "--gateway-listen",
                "127.0.0.1:0",
                "--foxglove-listen",
                "127.0.0.1:0",
            ])
            .arg("--out")
            .arg(dir)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .expect("asv run");
        Self {
            child,
            dir: dir.to_owned(),
        }
    }

    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// What the launcher wrote on stderr so far.
    fn output(&self) -> String {
        std::fs::read_to_string(self.dir.join("launcher.log")).unwrap_or_default()
    }

    /// The pid of the launcher's child named `name`, waiting up to `timeout` for one other than
    /// `not` to exist.
    fn daemon(&self, name: &str, not: Option<i32>, timeout: Duration) -> i32 {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(pid) = children(self.pid())
                .into_iter()
                .find(|(pid, comm)| comm == name && Some(*pid) != not)
                .map(|(pid, _)| pid)
            {
                return pid;
            }
            assert!(
                Instant::now() < deadline,
                "no new {name} within {timeout:?}; launcher said:\n{}",
                self.output()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// [`Run::stop`], and the run's closing summary (`asv run --json`).
    fn stop_with_summary(self) -> serde_json::Value {
        let path = self.dir.join("summary.json");
        self.stop();
        let text = std::fs::read_to_string(path).expect("summary");
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("summary JSON: {e}: {text}"))
    }

    /// SIGTERM, and the launcher's exit within 60 s.
    fn stop(mut self) {
        signal(self.pid(), libc::SIGTERM);
        let deadline = Instant::now() + Duration::from_secs(60);
        while self.child.try_wait().expect("try_wait").is_none() {
            assert!(Instant::now() < deadline, "asv run did not stop");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            signal(self.pid(), libc::SIGTERM);
            let deadline = Instant::now() + Duration::from_secs(30);
            while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process this test started (or its supervisor started).
    unsafe { libc::kill(pid, sig) };
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// (pid, comm) of every child of `parent`, from /proc/<pid>/stat.
fn children(parent: i32) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // "pid (comm) state ppid ...": comm may hold spaces, so split at the last ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let comm = &stat[open + 1..close];
        let ppid = stat[close + 1..].split_whitespace().nth(1);
        if ppid.and_then(|p| p.parse::<i32>().ok()) == Some(parent) {
            out.push((pid, comm.to_owned()));
        }
    }
    out
}

/// One test's stack: the serial lock, its directory, a probe on its instance, its `asv run`.
fn stack(name: &str) -> (MutexGuard<'static, ()>, TempDir, Probe, Run) {
    stack_with(name, "")
}

/// [`stack`] with `extra` TOML in the run's config.
fn stack_with(name: &str, extra: &str) -> (MutexGuard<'static, ()>, TempDir, Probe, Run) {
    stack_env(name, extra, &[])
}

/// [`stack_with`] with `env` set for the launcher and its daemons.
fn stack_env(
    name: &str,
    extra: &str,
    env: &[(&str, &str)],
) -> (MutexGuard<'static, ()>, TempDir, Probe, Run) {
    let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new(&format!("live-{name}"));
    let inst = instance(&format!("live{name}"));
    let probe = Probe::new(&inst);
    let run = Run::start_env(dir.path(), &inst, extra, env);
    (serial, dir, probe, run)
}

/// The logs in `dir`, in name (= start) order.
fn logs_in(dir: &Path) -> Vec<PathBuf> {
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("out dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    logs.sort();
    logs
}

/// The loop is closed: the plant applies commands.
fn running(s: &VesselState) -> bool {
    s.mode == PlantMode::Auto as u32 && s.cmd_seq != u64::MAX && s.tau_applied != [0.0; 3]
}

/// SIGSTOPs the launcher's `name`: its pid and when.
fn stop(run: &Run, name: &str) -> (i32, Instant) {
    let pid = run.daemon(name, None, Duration::from_secs(10));
    signal(pid, libc::SIGSTOP);
    (pid, Instant::now())
}

/// Waits until the launcher has killed the stopped `old` and started another `name`: its pid,
/// and the time from the stop.
fn replaced(run: &Run, name: &str, stopped: (i32, Instant)) -> (i32, Duration) {
    // Not before its heartbeat could have gone stale: pings come every timeout / 4.
    replaced_after(run, name, stopped, 0.75 * HEARTBEAT_S)
}

/// [`replaced`], not sooner than `at_least_s` after `stopped`.
fn replaced_after(
    run: &Run,
    name: &str,
    (old, stopped): (i32, Instant),
    at_least_s: f64,
) -> (i32, Duration) {
    let new = run.daemon(name, Some(old), Duration::from_secs(15));
    let took = stopped.elapsed();
    // Killed (SIGKILL works on a stopped process) and reaped by the launcher.
    let deadline = Instant::now() + Duration::from_secs(5);
    while alive(old) {
        assert!(Instant::now() < deadline, "{name} {old} still exists");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        took.as_secs_f64() >= at_least_s,
        "{name} replaced {took:?} after the stop"
    );
    (new, took)
}

#[test]
fn a_stopped_controller_is_killed_and_restarted_and_thrust_is_zero_meanwhile() {
    let (_serial, _dir, probe, run) = stack("ctl");
    probe.state_where(S, |st| st.seq >= 50 && running(st));

    let stopped = stop(&run, "asv-controller");
    // The plant goes safe within its watchdog of the last command ...
    let safe = probe.state_where(S, |st| st.mode == PlantMode::Safe as u32);
    let last_cmd = *probe
        .drain_commands()
        .last()
        .expect("commands before the stop");
    let delay = safe.tick_target_ns - last_cmd.publish_ns;
    assert!(
        (WATCHDOG_NS..=WATCHDOG_NS + 2 * PERIOD_NS).contains(&delay),
        "safe state {} ms after the last command",
        delay as f64 / 1e6
    );
    // ... the launcher replaces the controller ...
    let (new, took) = replaced(&run, "asv-controller", stopped);
    // ... and thrust stays zero until the new one answers.
    let mut safe_ticks = 0u64;
    let back = probe.state_where(S, |st| {
        if st.mode == PlantMode::Safe as u32 {
            assert_eq!(st.tau_applied, [0.0; 3], "thrust in the safe state");
            safe_ticks += 1;
        }
        running(st)
    });
    // The plant ran on through the outage: about a timeout's worth of safe ticks.
    let outage_ticks = (took.as_secs_f64() * 1e9 / PERIOD_NS as f64) as u64;
    assert!(
        safe_ticks + 1 >= outage_ticks / 2,
        "{safe_ticks} safe ticks in a {took:?} outage"
    );
    // The loop resumes, answered by the new controller.
    let later = probe.state_where(S, |st| st.seq >= back.seq + 100);
    assert!(running(&later), "{later:?}");
    assert!(alive(new));
    let out = run.output();
    assert!(
        out.contains("no heartbeat for") && out.contains("restarted"),
        "{out}"
    );
    run.stop();
}

#[test]
fn a_stopped_recorder_is_killed_and_restarted_into_a_new_log_while_the_loop_runs_on() {
    // Split every second, so the stopped recorder has finished files before the one it dies in.
    let (_serial, dir, probe, run) = stack_with("rec", "[recorder]\nmax_file_s = 1.0\n");
    let before = probe.state_where(S, |st| st.seq >= 50 && running(st));
    let deadline = Instant::now() + S;
    while logs_in(dir.path()).len() < 2 {
        assert!(
            Instant::now() < deadline,
            "the recorder never split its log"
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    let stopped = stop(&run, "asv-recorder");
    replaced(&run, "asv-recorder", stopped);
    let restarted = SystemTime::now();
    // The recorder is off the control path: every tick of its outage applied commands.
    let after = probe.state_where(S, |st| {
        assert!(running(st), "tick {} not closed-loop: {st:?}", st.seq);
        st.seq >= before.seq + 300
    });
    assert!(after.seq > before.seq);
    let summary = run.stop_with_summary();
    // The new recorder wrote logs of its own, finished on the stop and readable.
    let logs = logs_in(dir.path());
    let newest = logs
        .last()
        .expect("logs")
        .to_str()
        .expect("utf-8 path")
        .to_owned();
    let (status, stdout, stderr) = run_asv(&["log", "stats", "--json", &newest]);
    assert!(status.success(), "{stderr}");
    let stats: serde_json::Value = serde_json::from_str(&stdout).expect("stats JSON");
    let states = stats["topics"]["/asv/state"]["count"]
        .as_u64()
        .expect("count");
    assert!(states >= 1, "no state in the last log {newest}");
    let written_after = |p: &PathBuf| {
        std::fs::metadata(p)
            .and_then(|m| m.modified())
            .is_ok_and(|t| t > restarted)
    };
    assert!(
        logs.iter().any(written_after),
        "no log after the restart: {logs:?}"
    );
    // The run's summary covers the files of both recorder runs — the stopped one's finished
    // files and the restarted one's (a run of its own) — and names the file the stopped one
    // died in, which ends without its summary, for `asv log recover`.
    let listed = |key: &str| -> Vec<String> {
        summary[key]
            .as_array()
            .unwrap_or_else(|| panic!("no {key} in {summary}"))
            .iter()
            .map(|v| v.as_str().expect("path").to_owned())
            .collect()
    };
    let (files, cut_back) = (listed("files"), listed("cut_back"));
    assert_eq!(cut_back.len(), 1, "{summary}");
    let mut all: Vec<String> = files.iter().chain(&cut_back).cloned().collect();
    all.sort();
    let on_disk: Vec<String> = logs
        .iter()
        .map(|p| p.to_str().unwrap().to_owned())
        .collect();
    assert_eq!(all, on_disk, "{summary}");
    assert!(
        files.contains(&newest) && files[0] == on_disk[0],
        "{summary}"
    );
}

#[test]
fn a_stopped_plant_is_killed_and_restarted_and_the_loop_closes_again() {
    let (_serial, _dir, probe, run) = stack("plant");
    let before = probe.state_where(S, |st| st.seq >= 200 && running(st));

    let stopped = stop(&run, "asv-plant");
    replaced(&run, "asv-plant", stopped);
    // A new plant: its sequence starts again, and the controller answers it.
    let again = probe.state_where(S, |st| st.seq < before.seq && st.seq >= 50 && running(st));
    assert!(running(&again));
    run.stop();
}

#[test]
fn a_stopped_gateway_is_killed_and_restarted_while_the_loop_runs_on() {
    let (_serial, _dir, probe, run) = stack("gw");
    let before = probe.state_where(S, |st| st.seq >= 50 && running(st));

    let stopped = stop(&run, "asv-gateway");
    replaced(&run, "asv-gateway", stopped);
    // The gateway is never in the loop: every tick of its outage applied commands.
    let after = probe.state_where(S, |st| {
        assert!(running(st), "tick {} not closed-loop: {st:?}", st.seq);
        st.seq >= before.seq + 300
    });
    assert!(after.seq > before.seq);
    // The new gateway announced its addresses again.
    let out = run.output();
    assert!(
        out.matches("Foxglove live view at ws://").count() >= 2,
        "{out}"
    );
    run.stop();
}

/// The gateway's two addresses, from the launcher's announcement of them (waiting up to `S`).
fn gateway_addresses(run: &Run) -> (SocketAddr, SocketAddr) {
    let deadline = Instant::now() + S;
    loop {
        let out = run.output();
        if let Some(line) = out
            .lines()
            .find(|l| l.contains("HTTP API and metrics at http://"))
        {
            let after = |key: &str| -> SocketAddr {
                let rest = &line[line.find(key).expect("key") + key.len()..];
                let end = rest.find([',', ' ']).unwrap_or(rest.len());
                rest[..end]
                    .parse()
                    .unwrap_or_else(|e| panic!("{line}: {e}"))
            };
            return (after("http://"), after("ws://"));
        }
        assert!(Instant::now() < deadline, "no gateway addresses: {out}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Whether the server at `addr` answers `request` with `expect` within 300 ms.
fn answers(addr: SocketAddr, request: &str, expect: &str) -> bool {
    use std::io::{Read, Write};
    let wait = Duration::from_millis(300);
    let Ok(mut s) = std::net::TcpStream::connect_timeout(&addr, wait) else {
        return false;
    };
    s.set_read_timeout(Some(wait)).expect("timeout");
    if s.write_all(request.as_bytes()).is_err() {
        return false;
    }
    let mut got = vec![0u8; expect.len()];
    s.read_exact(&mut got).is_ok() && got == expect.as_bytes()
}

fn http_answers(addr: SocketAddr) -> bool {
    answers(
        addr,
        "GET /healthz HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n",
        "HTTP/1.1 200",
    )
}

fn ws_answers(addr: SocketAddr) -> bool {
    answers(
        addr,
        "GET / HTTP/1.1\r\nHost: t\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n",
        "HTTP/1.1 101",
    )
}

/// One of the gateway's servers stops answering while the rest of it (and the other server)
/// runs: the gateway's watchdog pings stop, and the launcher kills and restarts it within the
/// heartbeat timeout plus the first restart delay (200 ms), while the loop runs on.
fn a_gateway_with_one_hung_server_is_restarted(fault: &str) {
    let (_serial, _dir, probe, run) = stack_env(
        &format!("gw{fault}"),
        "",
        &[("ASV_GATEWAY_FAULT", &format!("{fault}@3"))],
    );
    let before = probe.state_where(S, |st| st.seq >= 50 && running(st));
    let (http, ws) = gateway_addresses(&run);
    let old = run.daemon("asv-gateway", None, Duration::from_secs(10));
    assert!(
        http_answers(http) && ws_answers(ws),
        "the gateway serves before its fault"
    );
    // The fault is due 3 s after the gateway started serving: watch for it.
    let (hung, up): (fn(SocketAddr) -> bool, fn(SocketAddr) -> bool) = match fault {
        "http" => (http_answers, ws_answers),
        _ => (ws_answers, http_answers),
    };
    let (hung_addr, up_addr) = if fault == "http" {
        (http, ws)
    } else {
        (ws, http)
    };
    let deadline = Instant::now() + S;
    while hung(hung_addr) {
        assert!(
            Instant::now() < deadline,
            "the {fault} server never stopped answering"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let fault_at = Instant::now();
    assert!(alive(old), "the gateway itself still runs");
    assert!(
        up(up_addr),
        "the other server still answers while {fault} is hung"
    );
    // The test sees the fault up to its own probe's 300 ms after it began.
    let (_new, took) = replaced_after(
        &run,
        "asv-gateway",
        (old, fault_at),
        0.75 * HEARTBEAT_S - 0.3,
    );
    eprintln!(
        "FIGURES {fault} hung: gateway replaced {:.2} s after its server stopped answering",
        took.as_secs_f64()
    );
    // Its last ping came at most one ping interval (timeout / 4) before the fault; the
    // launcher polls every few ms; the first restart waits 200 ms. A second of slack for a
    // loaded host, far below a watchdog that never fires.
    assert!(
        took.as_secs_f64() <= HEARTBEAT_S + 0.2 + 1.0,
        "replaced {took:?} after the {fault} server hung"
    );
    // Never in the loop: every tick through the outage was closed, and none missed.
    let after = probe.state_where(S, |st| {
        assert!(running(st), "tick {} not closed-loop: {st:?}", st.seq);
        st.seq >= before.seq + 300
    });
    assert_eq!(
        after.deadline_misses, before.deadline_misses,
        "deadline misses through the gateway's restart"
    );
    let out = run.output();
    assert!(
        out.contains("injected fault") && out.contains("no watchdog ping"),
        "{out}"
    );
    run.stop();
}

#[test]
fn a_gateway_whose_http_server_hangs_is_restarted_while_the_loop_runs_on() {
    a_gateway_with_one_hung_server_is_restarted("http");
}

#[test]
fn a_gateway_whose_websocket_server_stops_is_restarted_while_the_loop_runs_on() {
    a_gateway_with_one_hung_server_is_restarted("ws");
}
