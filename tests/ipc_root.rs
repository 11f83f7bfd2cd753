//! The installation's private iceoryx2 root (issue 12): every process makes it 0700 and refuses
//! one another user made first or can reach; another local user can neither enter it nor open
//! any of the stack's shared-memory segments, so it cannot read or send on the command topic.

mod common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use asv_shared::ipc::{IPC_ROOT_ENV, ipc_root};
use common::{Daemon, Probe, TempDir, instance};

/// The other local user of the tests.
const NOBODY: &str = "65534";

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// `asv plant` on `root`: it must refuse to start, naming the root and the reason.
fn plant_refuses(root: &Path, reason: &str) {
    let inst = instance("ipc-root");
    let out = Command::new(common::asv())
        .args(["plant", "--instance", &inst, "--duration", "1"])
        .env(IPC_ROOT_ENV, root)
        .output()
        .expect("run asv plant");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the plant started on {root:?}");
    assert!(
        stderr.contains(&root.display().to_string()) && stderr.contains(reason),
        "the error names neither {root:?} nor {reason:?}: {stderr}"
    );
}

#[test]
fn a_root_open_to_others_or_not_a_directory_is_refused() {
    let dir = TempDir::new("ipcroot");
    let open = dir.path().join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o755)).unwrap();
    plant_refuses(&open, "mode 0755");

    let file = dir.path().join("file");
    std::fs::write(&file, b"").unwrap();
    plant_refuses(&file, "not a directory");

    let private = dir.path().join("private");
    std::fs::create_dir(&private).unwrap();
    std::fs::set_permissions(&private, std::fs::Permissions::from_mode(0o700)).unwrap();
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&private, &link).unwrap();
    plant_refuses(&link, "not a directory");

    // A missing root is made, private.
    let made = dir.path().join("made");
    let inst = instance("ipc-made");
    let plant = Daemon::start_env(
        "plant",
        &["--instance", &inst, "--duration", "0"],
        &[(IPC_ROOT_ENV, made.to_str().unwrap())],
    );
    let meta = std::fs::metadata(&made).expect("the plant made its root");
    assert_eq!(meta.mode() & 0o777, 0o700, "mode of the root it made");
    assert!(plant.stop().success());
}

/// Runs `cmd args` as uid/gid 65534 with no supplementary groups; whether it succeeded, and
/// its stderr.
fn as_nobody(cmd: &str, args: &[&str]) -> (bool, String) {
    let out = Command::new("setpriv")
        .args(["--reuid", NOBODY, "--regid", NOBODY, "--clear-groups", "--"])
        .arg(cmd)
        .args(args)
        .output()
        .expect("run setpriv");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Tests that need root (scripts/test.sh runs them as root with `-- --ignored needs_root::`;
/// they fail, never skip, where they cannot do their job).
mod needs_root {
    use super::*;

    #[test]
    #[ignore = "needs root: acts as another user"]
    fn a_root_another_user_made_is_refused() {
        assert!(
            is_root(),
            "needs root to make a directory owned by another user"
        );
        let dir = TempDir::new("ipcroot-other");
        let theirs = dir.path().join("theirs");
        std::fs::create_dir(&theirs).unwrap();
        std::fs::set_permissions(&theirs, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::chown(&theirs, Some(65534), Some(65534)).unwrap();
        plant_refuses(&theirs, "owned by uid 65534");
    }

    #[test]
    #[ignore = "needs root: acts as another user"]
    fn another_user_can_neither_enter_the_root_nor_open_a_segment() {
        assert!(is_root(), "needs root to act as another user");
        assert!(
            Command::new("setpriv").arg("--version").output().is_ok(),
            "needs setpriv (util-linux) to act as another user"
        );
        let inst = instance("ipc-private");
        let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "0"]);
        let controller = Daemon::start("controller", &["--instance", &inst]);
        // The loop runs: the command topic has a publisher and a subscriber.
        let probe = Probe::new(&inst);
        let _ = probe.state_where(Duration::from_secs(10), |s| s.seq >= 10);

        let root = ipc_root();
        let (entered, why) = as_nobody("ls", &[root.to_str().unwrap()]);
        assert!(!entered, "another user listed {root:?}");
        assert!(why.contains("Permission denied"), "{why}");

        let prefix = format!("asv{}_", unsafe { libc::geteuid() });
        let segments: Vec<_> = std::fs::read_dir("/dev/shm")
            .expect("/dev/shm")
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(&prefix))
            })
            .collect();
        assert!(
            segments.len() >= 4,
            "the stack's segments in /dev/shm: {segments:?}"
        );
        let mut refused = 0;
        for seg in &segments {
            // Every one 0600, iceoryx2's global management segment too (it makes that one for
            // every user; ours is restricted once a node exists).
            if let Ok(meta) = std::fs::metadata(seg) {
                assert_eq!(meta.mode() & 0o777, 0o600, "mode of {seg:?}");
            }
            let (read, why) = as_nobody("head", &["-c", "1", seg.to_str().unwrap()]);
            assert!(!read, "another user read {seg:?}");
            // Other tests' segments come and go meanwhile.
            if !seg.exists() {
                continue;
            }
            assert!(why.contains("Permission denied"), "{seg:?}: {why}");
            refused += 1;
        }
        eprintln!("FIGURES {refused} segments of the stack refused to another user");
        assert!(refused >= 4, "only {refused} segments tried");
        assert!(controller.stop().success());
        assert!(plant.stop().success());
    }
}
