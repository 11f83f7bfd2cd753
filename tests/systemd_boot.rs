//! The shipped units under a real systemd: a Debian tree (scripts/systemd-root.sh) booted in
//! systemd-nspawn, the stack installed there exactly as docs/deployment.md says
//! (tests/systemd/run.sh), started with `systemctl start asv.target`, the controller hung with
//! SIGSTOP, then stopped. Checks readiness (Type=notify), the service user and capabilities,
//! SCHED_FIFO, systemd's watchdog restart, the journal's priorities, a clean stop and a finished
//! log.
//!
//! Needs root, systemd-nspawn and the tree: ignored by default; `.ci/run` builds the tree and
//! runs it (`ASV_SYSTEMD_ROOT=DIR cargo test --release --test systemd_boot -- --ignored`).

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::TempDir;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Boots `root` with the test directory bound at /asv-test until run.sh powers it off;
/// returns its facts.
fn boot(root: &Path, dir: &Path) -> HashMap<String, String> {
    let bin = Path::new(common::asv()).parent().expect("target dir");
    for b in [
        "asv",
        "asv-plant",
        "asv-controller",
        "asv-recorder",
        "asv-gateway",
    ] {
        assert!(bin.join(b).exists(), "{} not built", bin.join(b).display());
    }
    std::fs::create_dir_all(dir.join("out")).expect("out dir");
    std::fs::copy(repo().join("tests/systemd/run.sh"), dir.join("run.sh")).expect("run.sh");
    // The shipped vessel config, as docs/deployment.md installs it.
    std::fs::copy(
        repo().join("configs/realtime/vessel.toml"),
        dir.join("vessel.toml"),
    )
    .expect("vessel.toml");
    let mut child = Command::new("systemd-nspawn")
        .args([
            "--quiet",
            "--keep-unit",
            "--register=no",
            "--volatile=overlay",
        ])
        .arg(format!("--directory={}", root.display()))
        .arg(format!("--bind={}:/asv-test", dir.display()))
        .arg(format!("--bind-ro={}:/asv-test/bin", bin.display()))
        .arg(format!(
            "--bind-ro={}:/asv-test/configs",
            repo().join("configs").display()
        ))
        // nspawn's default set lacks CAP_IPC_LOCK (mlockall), which the units grant.
        .arg("--capability=CAP_IPC_LOCK")
        .args(["--console=pipe", "--boot"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("systemd-nspawn (apt-get install systemd-container)");
    // Bounded: the script's own waits total well under a minute.
    let deadline = Instant::now() + Duration::from_secs(240);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            // SIGTERM halts the container, a second one ends it at once; SIGKILL alone would
            // leave the container's processes behind.
            for _ in 0..2 {
                // SAFETY: a signal to our own child.
                unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
                std::thread::sleep(Duration::from_secs(2)); // grace before the next signal
            }
            let _ = child.kill();
            let log = std::fs::read_to_string(dir.join("out/run.log")).unwrap_or_default();
            panic!("the container did not power off within 240 s; run.sh said:\n{log}");
        }
        std::thread::sleep(Duration::from_millis(200)); // polling a child's exit
    };
    let output = child.wait_with_output().expect("output");
    let facts_text = std::fs::read_to_string(dir.join("out/facts")).unwrap_or_default();
    let journal = std::fs::read_to_string(dir.join("out/journal.txt")).unwrap_or_default();
    eprintln!(
        "nspawn {status}\n{}\n--- facts\n{facts_text}--- journal\n{journal}",
        String::from_utf8_lossy(&output.stderr)
    );
    facts_text
        .lines()
        .filter_map(|l| l.split_once(' '))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

#[test]
#[ignore = "needs root, systemd-nspawn and ASV_SYSTEMD_ROOT (scripts/systemd-root.sh DIR)"]
fn the_shipped_units_run_under_systemd() {
    let root = PathBuf::from(
        std::env::var_os("ASV_SYSTEMD_ROOT")
            .expect("ASV_SYSTEMD_ROOT: a tree from scripts/systemd-root.sh"),
    );
    assert!(
        root.join("lib/systemd/systemd").exists(),
        "{}: no systemd tree",
        root.display()
    );
    let dir = TempDir::new("systemd-boot");
    let f = boot(&root, dir.path());
    let fact = |k: &str| f.get(k).map_or("(missing)", String::as_str);
    assert_eq!(
        fact("root"),
        "yes",
        "run.sh ran as root (not under the units' drop-in)"
    );
    assert_eq!(fact("done"), "yes", "run.sh did not finish");

    let uid: u32 = fact("asv_uid").parse().expect("asv uid");
    assert_ne!(uid, 0, "systemd-sysusers made the asv user");
    for d in ["recorder", "controller", "plant", "gateway"] {
        assert_eq!(
            fact(&format!("{d}.active")),
            "active",
            "{d} after start (READY=1)"
        );
        assert_eq!(
            fact(&format!("{d}.uid")),
            uid.to_string(),
            "{d} runs as asv"
        );
        let caps = u64::from_str_radix(fact(&format!("{d}.cap_eff")), 16).expect("CapEff");
        // CAP_IPC_LOCK = 14, CAP_SYS_NICE = 23: the real-time daemons hold those two only.
        let expected = match d {
            "controller" | "plant" => (1 << 14) | (1 << 23),
            _ => 0,
        };
        assert_eq!(caps, expected, "{d}'s effective capabilities");
        assert_eq!(
            fact(&format!("{d}.after_stop")),
            "inactive",
            "{d} after stop"
        );
        assert_eq!(
            fact(&format!("{d}.result")),
            "success",
            "{d} stopped cleanly"
        );
    }
    // Only the gateway has the machine's network, and it serves there (the units once left it
    // in a namespace of its own: bound, READY never sent, unreachable).
    for d in ["recorder", "controller", "plant"] {
        assert_eq!(fact(&format!("{d}.host_net")), "no", "{d}: PrivateNetwork");
    }
    assert_eq!(fact("gateway.host_net"), "yes", "the gateway's network");
    assert_eq!(fact("gateway.healthz"), "200", "GET /healthz from the host");
    // SCHED_FIFO (policy 1) where configured, and nothing refused.
    assert_eq!(fact("plant.policy"), "1", "plant SCHED_FIFO");
    assert_eq!(fact("controller.policy"), "1", "controller SCHED_FIFO");
    assert_eq!(
        fact("journal.not_permitted"),
        "0",
        "a real-time setting was refused"
    );

    // WatchdogSec=3: the hung controller is killed and restarted (well within 30 s), and the
    // plant zeroed thrust meanwhile, at warning priority; systemd's timeout is at error.
    let restarted: u64 = fact("controller.restarted_after_ms")
        .parse()
        .unwrap_or_else(|_| panic!("the hung controller was not restarted"));
    assert!(
        restarted >= 2_000,
        "restarted after {restarted} ms: before WatchdogSec?"
    );
    assert_eq!(fact("controller.new_pid_differs"), "yes");
    assert_eq!(fact("controller.active_after"), "active");
    assert_ne!(
        fact("journal.err.controller_watchdog"),
        "0",
        "journalctl -p err shows the watchdog"
    );
    assert_ne!(
        fact("journal.warning.plant_thrust_zeroed"),
        "0",
        "journalctl -p warning shows the safe state"
    );
    assert_eq!(
        fact("journal.info.plant_started_priority"),
        "6",
        "an info line at priority 6"
    );

    let stop_ms: u64 = fact("stop_ms")
        .parse()
        .expect("every unit stopped within 60 s");
    eprintln!(
        "start {} ms, watchdog restart {restarted} ms, stop {stop_ms} ms",
        fact("start_ms")
    );
    // The log: in LogsDirectory, owned by asv, complete (its summary and index written).
    assert_eq!(fact("logs"), "1");
    assert_eq!(fact("logs_owner"), "asv");
    let mcap = std::fs::read_dir(dir.path().join("out"))
        .expect("out")
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("the log copied out");
    let log = asv_recorder::read_log(&mcap).expect("a complete, indexed log");
    assert!(log.states.len() > 100, "{} states", log.states.len());
}
