//! The shipped systemd units (configs/systemd/) load cleanly in systemd's own checker and keep
//! their sandbox: `systemd-analyze verify` prints nothing, and `systemd-analyze security` rates
//! each service's exposure low (which it only does with the shared drop-in applied).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::TempDir;

const SYSTEMD_ANALYZE: &str = "/usr/bin/systemd-analyze";
const SERVICES: [&str; 5] = [
    "asv-recorder",
    "asv-controller",
    "asv-plant",
    "asv-gateway",
    "asv-bridge",
];
/// The highest exposure `systemd-analyze security` may give a unit (0 = locked down, 10 = none).
const MAX_EXPOSURE: f64 = 2.0;

fn units_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/systemd")
}

/// The units and their drop-ins copied to `dir`, `ExecStart` pointing at the built binaries
/// (verify checks that the executable exists).
fn install(dir: &Path) {
    let src = units_dir();
    for entry in std::fs::read_dir(&src).expect("configs/systemd").flatten() {
        let path = entry.path();
        let to = dir.join(entry.file_name());
        if path.is_dir() {
            std::fs::create_dir_all(&to).expect("drop-in dir");
            for f in std::fs::read_dir(&path).expect("drop-ins").flatten() {
                std::fs::copy(f.path(), to.join(f.file_name())).expect("copy drop-in");
            }
            continue;
        }
        let mut text = std::fs::read_to_string(&path).expect("unit");
        for name in SERVICES {
            // The gateway's and the bridge's binaries are other packages', built beside asv.
            let sibling = Path::new(env!("CARGO_BIN_EXE_asv")).with_file_name(name);
            let built = match name {
                "asv-recorder" => env!("CARGO_BIN_EXE_asv-recorder"),
                "asv-controller" => env!("CARGO_BIN_EXE_asv-controller"),
                "asv-gateway" | "asv-bridge" => sibling.to_str().expect("utf-8 path"),
                _ => env!("CARGO_BIN_EXE_asv-plant"),
            };
            text = text.replace(&format!("/usr/local/bin/{name} "), &format!("{built} "));
        }
        std::fs::write(to, text).expect("write unit");
    }
}

fn analyze(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(SYSTEMD_ANALYZE)
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{SYSTEMD_ANALYZE}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

#[test]
fn the_units_verify_without_a_single_warning() {
    let dir = TempDir::new("units-verify");
    install(dir.path());
    let mut args = vec!["verify", "--man=no"];
    let files: Vec<String> = SERVICES
        .iter()
        .map(|s| format!("./{s}.service"))
        .chain(["./asv.target".to_owned()])
        .collect();
    args.extend(files.iter().map(String::as_str));
    let (ok, text) = analyze(dir.path(), &args);
    assert!(ok, "systemd-analyze verify failed:\n{text}");
    assert!(
        text.trim().is_empty(),
        "systemd-analyze verify warns:\n{text}"
    );
}

#[test]
fn every_service_is_sandboxed_and_supervised() {
    let dir = TempDir::new("units-security");
    install(dir.path());
    for s in SERVICES {
        let text = security(dir.path(), s);
        let exposure = text
            .lines()
            .find_map(|l| {
                l.split_once("Overall exposure level for ")?
                    .1
                    .split_once(": ")
            })
            .and_then(|(_, rest)| rest.split_whitespace().next()?.parse::<f64>().ok())
            .unwrap_or_else(|| panic!("no exposure level for {s}:\n{text}"));
        assert!(
            exposure <= MAX_EXPOSURE,
            "{s}: exposure {exposure} > {MAX_EXPOSURE}:\n{text}"
        );
    }
    // Readiness and the watchdog come from the drop-in every asv-*.service gets.
    let dropin = std::fs::read_to_string(units_dir().join("asv-.service.d/10-hardening.conf"))
        .expect("drop-in");
    for line in [
        "Type=notify",
        "WatchdogSec=3",
        "User=asv",
        "NoNewPrivileges=yes",
    ] {
        assert!(dropin.lines().any(|l| l == line), "drop-in lacks {line}");
    }
    // The default heartbeat of `asv run` is the units' watchdog.
    let cfg = asv_shared::Config::paper();
    assert_eq!(cfg.runtime.heartbeat_timeout_s, 3.0);
}

/// `systemd-analyze security --offline=yes` of service `s` installed in `dir`.
fn security(dir: &Path, s: &str) -> String {
    analyze(dir, &["security", "--offline=yes", &format!("./{s}.service")]).1
}

/// The line of `systemd-analyze security` that rates `setting` (e.g. `PrivateNetwork=`).
fn rated<'a>(text: &'a str, setting: &str) -> &'a str {
    text.lines()
        .find(|l| l.split_whitespace().nth(1) == Some(setting))
        .unwrap_or_else(|| panic!("no {setting} line:\n{text}"))
}

/// systemd reads the shared drop-in after each unit, so a single-valued setting there overrides
/// the unit's own: the gateway's `PrivateNetwork=no` was once lost that way, leaving the
/// gateway and the bridge in a namespace of their own that nothing outside could reach. Read
/// back from systemd's own analyzer what each unit gets, drop-in applied.
#[test]
fn only_the_gateway_and_the_bridge_have_a_network_and_only_the_loop_a_pm_qos_device() {
    let dir = TempDir::new("units-effective");
    install(dir.path());
    for s in SERVICES {
        let text = security(dir.path(), s);
        let networked = matches!(s, "asv-gateway" | "asv-bridge");
        let net = rated(&text, "PrivateNetwork=");
        assert_eq!(
            net.contains("has access to the host's network"),
            networked,
            "{s}: {net}"
        );
        assert!(
            net.starts_with(if networked { '✗' } else { '✓' }),
            "{s}: {net}"
        );
        let devices = rated(&text, "DeviceAllow=");
        let real_time = matches!(s, "asv-controller" | "asv-plant");
        assert_eq!(
            devices.contains("/dev/cpu_dma_latency:rw"),
            real_time,
            "{s}: {devices}"
        );
    }
}

#[test]
fn on_a_journal_stream_each_line_carries_its_priority() {
    use std::os::unix::fs::MetadataExt;
    let dir = TempDir::new("units-journal");
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[runtime]\nwatchdog_s = -1.0\n").expect("config");
    let log = dir.path().join("stderr");
    let stderr = std::fs::File::create(&log).expect("stderr file");
    let meta = stderr.metadata().expect("stat");
    // What systemd sets for a service whose stderr is the journal: its device and inode.
    let status = Command::new(env!("CARGO_BIN_EXE_asv-plant"))
        .arg("--config")
        .arg(&cfg)
        .env("JOURNAL_STREAM", format!("{}:{}", meta.dev(), meta.ino()))
        .stderr(stderr)
        .status()
        .expect("asv-plant");
    assert_eq!(status.code(), Some(2));
    let text = std::fs::read_to_string(&log).expect("stderr");
    let line = text
        .lines()
        .find(|l| l.contains("runtime.watchdog_s"))
        .unwrap_or_else(|| panic!("no error line:\n{text}"));
    assert!(line.starts_with("<3>"), "not an error priority: {line}");
    assert!(
        !line.contains('\u{1b}'),
        "colour codes in the journal: {line}"
    );
    // Another stream (a terminal, a pipe): no prefix.
    let (_, _, plain) = common::run_asv(&["plant", "--config", cfg.to_str().expect("utf-8")]);
    assert!(!plain.contains("<3>"), "{plain}");
}
