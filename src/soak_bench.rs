//! `asv bench soak`: days on a vessel computer in minutes. One `asv run` (plant, controller,
//! recorder, until stopped) runs for `--minutes` while this process injects faults at a
//! seeded random order, one every `--fault-every` seconds: kill -9 and SIGSTOP of each daemon
//! (a stopped one must be found by its lost heartbeat and restarted) and, where a tmpfs can be
//! mounted (root), a full disk under the recorder. It samples every daemon's private memory
//! each second, and at the end reads every log file of the run (recovering the ones a killed
//! recorder left) and looks for messages lost outside the fault windows.
//!
//! Pass criteria (exit 1 otherwise, after the report): every fault detected and recovered
//! within its bound; no state and no command lost outside a fault window; the private resident
//! memory of every process that outlived the warm-up grew by at most 1 MiB after it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use asv_plant::sensors::Rng;
use asv_recorder::reader::{Payload, scan};
use asv_recorder::recover::recover_bytes;
use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::ipc::{Ipc, Sub, TopicSettings, live_node_pid};
use asv_shared::messages::{Event, EventCode, PlantMode, Source, VesselState, topic};
use asv_shared::timing::{install_stop_handler, mono_ns, stop_requested};
use serde::Serialize;

use crate::bench::emit;
use crate::launcher::terminate;

#[derive(Debug, Clone, clap::Args)]
pub struct SoakBenchArgs {
    /// Scenario config of the run (its rate, e.g. `--rate 1000`, and real-time settings)
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Length of the soak (min, 1–1440)
    #[arg(long, default_value_t = 10.0, value_name = "MIN")]
    pub minutes: f64,
    /// One fault this often (s, 5–600)
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub fault_every: f64,
    /// Seed of the fault order
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory to keep the run's logs in (default: none kept; the run writes them to a tmpfs,
    /// or without root to a scratch directory, removed at the end)
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run without the full-disk fault (it needs a tmpfs mount, i.e. root); without this flag
    /// a soak that cannot mount one fails before it starts
    #[arg(long)]
    pub no_disk_faults: bool,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

/// Daemons the faults hit.
const ROLES: [&str; 3] = ["plant", "controller", "recorder"];
/// Nothing is injected this long after the start (memory is measured from here on).
const WARM_UP: Duration = Duration::from_secs(30);
/// Nor in this last stretch: the run must be whole again before it stops.
const QUIET_TAIL: Duration = Duration::from_secs(15);
/// The heartbeat timeout of the run: a stopped daemon is killed and restarted after it.
const HEARTBEAT_S: f64 = 1.0;
/// Longest a fault may take to be recovered from.
const RECOVERY_BOUND: Duration = Duration::from_secs(15);
/// How long the disk stays full once the recorder has noticed.
const DISK_FULL_HOLD: Duration = Duration::from_secs(3);
/// Most resident-memory growth after the warm-up (KiB).
const RSS_GROWTH_KIB: u64 = 1024;
/// Size of the recorder's tmpfs (MiB): room for the whole soak at 1 kHz.
const DISK_MB: u64 = 2048;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
enum FaultKind {
    Kill,
    Stop,
    DiskFull,
}

#[derive(Debug, Clone, Serialize)]
struct FaultRecord {
    at_s: f64,
    kind: FaultKind,
    daemon: &'static str,
    /// From the fault to the first sign it was noticed: a new pid, or the recorder's
    /// low-disk/write-failure event (ms).
    detected_ms: Option<f64>,
    /// From the fault to the loop closed again (ms).
    recovered_ms: Option<f64>,
    /// The window (monotonic ns) inside which messages may be lost.
    #[serde(skip)]
    window: (u64, u64),
}

#[derive(Debug, Clone, Serialize)]
struct MemoryRecord {
    daemon: String,
    pid: i64,
    lived_s: f64,
    /// The stretch the growth is measured over (s).
    measured_s: f64,
    rss_after_warm_up_kib: u64,
    rss_max_kib: u64,
    growth_kib: u64,
}

#[derive(Debug, Clone, Serialize)]
struct SoakReport {
    minutes: f64,
    control_hz: f64,
    seed: u64,
    disk_faults: bool,
    faults: Vec<FaultRecord>,
    #[serde(flatten)]
    logs: LogCounts,
    memory: Vec<MemoryRecord>,
    failures: Vec<String>,
}

/// What the run's logs hold.
#[derive(Debug, Clone, Serialize)]
struct LogCounts {
    states: u64,
    commands: u64,
    files: usize,
    recovered_files: usize,
    /// State numbers missing from the logs inside fault windows (expected) and outside them
    /// (lost); command numbers missing outside them.
    states_lost_in_faults: u64,
    states_lost_outside_faults: u64,
    commands_lost_outside_faults: u64,
}

/// Every fault kind once per cycle, each cycle in a seeded random order.
fn fault_order(seed: u64, count: usize, disk: bool) -> Vec<(FaultKind, &'static str)> {
    let mut kinds: Vec<(FaultKind, &'static str)> = ROLES
        .iter()
        .flat_map(|r| [(FaultKind::Kill, *r), (FaultKind::Stop, *r)])
        .collect();
    if disk {
        kinds.push((FaultKind::DiskFull, "recorder"));
    }
    let mut rng = Rng::new(seed);
    let mut order = Vec::with_capacity(count);
    while order.len() < count {
        let mut cycle = kinds.clone();
        for i in (1..cycle.len()).rev() {
            cycle.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
        }
        order.extend(cycle);
    }
    order.truncate(count);
    order
}

/// A tmpfs mounted on a directory, unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// The mount, or mount's own words on why not.
    fn mount(dir: &Path) -> Result<Self, String> {
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={DISK_MB}m"), "tmpfs"])
            .arg(dir)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("running mount: {e}"))?;
        if out.status.success() {
            Ok(Self(dir.to_owned()))
        } else {
            Err(String::from_utf8_lossy(&out.stderr).trim().to_owned())
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Private resident memory of `pid` (KiB, `RssAnon`: heap and stacks), if it runs. Shared
/// memory and mapped files are left out: an iceoryx2 segment's pages count once first touched,
/// so a subscriber's resident size grows for minutes as the publisher cycles through its
/// samples, with nothing allocated (a 1 kHz soak saw up to 1 MiB of VmRSS that way).
fn rss_kib(pid: i64) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("RssAnon:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// What the soak watches while it runs: the daemons' pids and memory, states and events.
struct Watch {
    instance: String,
    states: Sub<VesselState>,
    events: Sub<Event>,
    latest: Option<VesselState>,
    seen_events: Vec<Event>,
    /// (daemon, pid) → samples of (monotonic ns, RSS KiB).
    memory: BTreeMap<(String, i64), Vec<(u64, u64)>>,
    launcher_pid: i64,
    last_sample: Instant,
}

impl Watch {
    fn pid(&self, role: &str) -> Option<i64> {
        live_node_pid(&format!("{}-{role}", self.instance))
    }

    /// Drains the topics and, once a second, samples memory.
    fn poll(&mut self) -> Result<(), DaemonError> {
        while let Some(s) = self.states.try_recv()? {
            self.latest = Some(s);
        }
        while let Some(e) = self.events.try_recv()? {
            self.seen_events.push(e);
        }
        if self.last_sample.elapsed() >= Duration::from_secs(1) {
            self.last_sample = Instant::now();
            let mut pids: Vec<(String, i64)> = ROLES
                .iter()
                .filter_map(|r| self.pid(r).map(|p| ((*r).to_owned(), p)))
                .collect();
            pids.push(("asv run".into(), self.launcher_pid));
            for (name, pid) in pids {
                if let Some(kib) = rss_kib(pid) {
                    self.memory
                        .entry((name, pid))
                        .or_default()
                        .push((mono_ns(), kib));
                }
            }
        }
        Ok(())
    }

    /// Polls until `done` holds (its time) or `timeout` passes.
    fn until(
        &mut self,
        timeout: Duration,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<Option<Instant>, DaemonError> {
        let start = Instant::now();
        loop {
            self.poll()?;
            if done(self) {
                return Ok(Some(Instant::now()));
            }
            if start.elapsed() > timeout || stop_requested() {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The loop is closed: a state published after `after_ns` by a plant in its running mode
    /// (commands taken), from the live plant.
    fn loop_closed(&self, after_ns: u64) -> bool {
        self.latest
            .is_some_and(|s| s.publish_ns > after_ns && s.mode == PlantMode::Auto as u32)
            && ROLES.iter().all(|r| self.pid(r).is_some())
    }

    fn event_since(&self, from: usize, codes: &[EventCode]) -> bool {
        self.seen_events[from..].iter().any(|e| {
            e.source == Source::Recorder as u32 && codes.iter().any(|c| *c as u32 == e.code)
        })
    }
}

fn signal(pid: i64, sig: i32) {
    // SAFETY: kill(2) with a pid we read from the daemon's node record.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

/// Fills `disk` so the recorder has no room: a file of all but the free space it keeps.
fn fill(disk: &Path) -> Result<PathBuf, DaemonError> {
    let filler = disk.join("filler");
    let free = asv_recorder::storage::free_mb(disk).map_err(|e| DaemonError::Log(Box::new(e)))?;
    let bytes = (free * 1_048_576.0) as u64;
    let file =
        std::fs::File::create(&filler).map_err(|e| DaemonError::io("making the filler", e))?;
    // Written, not just sized: a sparse file would leave the tmpfs its room.
    let block = vec![0xA5u8; 1 << 20];
    let mut w = std::io::BufWriter::new(file);
    let mut left = bytes;
    while left > 0 {
        let n = left.min(block.len() as u64) as usize;
        if std::io::Write::write_all(&mut w, &block[..n]).is_err() {
            break; // full: that is the point
        }
        left -= n as u64;
    }
    let _ = std::io::Write::flush(&mut w);
    Ok(filler)
}

pub fn run(args: &SoakBenchArgs) -> Result<(), DaemonError> {
    if !(args.minutes.is_finite() && (1.0..=1440.0).contains(&args.minutes)) {
        return Err(DaemonError::Usage(format!(
            "--minutes must be 1–1440, not {}",
            args.minutes
        )));
    }
    if !(args.fault_every.is_finite() && (5.0..=600.0).contains(&args.fault_every)) {
        return Err(DaemonError::Usage(format!(
            "--fault-every must be 5–600 s, not {}",
            args.fault_every
        )));
    }
    let mut cfg = args.config.load()?;
    install_stop_handler();
    let instance = format!("soak{}", std::process::id());
    let scratch = args.out.is_none();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("asv-soak-{}", std::process::id())));
    std::fs::create_dir_all(&out)
        .map_err(|e| DaemonError::io(format!("creating {}", out.display()), e))?;
    let disk = out.join("disk");
    std::fs::create_dir_all(&disk).map_err(|e| DaemonError::io("creating the log directory", e))?;
    let tmpfs = if args.no_disk_faults {
        None
    } else {
        match Tmpfs::mount(&disk) {
            Ok(t) => Some(t),
            Err(why) => {
                if scratch {
                    let _ = std::fs::remove_dir_all(&out);
                }
                return Err(DaemonError::Usage(format!(
                    "the full-disk fault needs a tmpfs on {} and mount said: {why} (run as \
                     root, or pass --no-disk-faults to soak without it)",
                    disk.display()
                )));
            }
        }
    };

    cfg.duration_s = 0.0;
    cfg.runtime.instance = instance.clone();
    cfg.runtime.heartbeat_timeout_s = HEARTBEAT_S;
    cfg.recorder.out_dir = disk.display().to_string();
    cfg.validate()?;
    let cfg_path = out.join("soak.toml");
    std::fs::write(&cfg_path, cfg.to_toml())
        .map_err(|e| DaemonError::io("writing the soak config", e))?;
    let period_ns = (1e9 / cfg.rates.control_hz).round() as u64;

    let exe = std::env::current_exe().map_err(|e| DaemonError::io("finding the asv binary", e))?;
    let mut child: Child = Command::new(&exe)
        .args(["run", "--no-gateway", "--config"])
        .arg(&cfg_path)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .map_err(|e| DaemonError::io("starting asv run", e))?;
    let probe = Ipc::open(&instance, "soak-probe", TopicSettings::real_time())?;
    let mut watch = Watch {
        instance: instance.clone(),
        states: probe.subscriber::<VesselState>(topic::STATE, 4096)?,
        events: probe.subscriber::<Event>(topic::EVENTS, 1024)?,
        latest: None,
        seen_events: Vec::new(),
        memory: BTreeMap::new(),
        launcher_pid: i64::from(child.id()),
        last_sample: Instant::now(),
    };
    let result = soak(
        args,
        &mut watch,
        tmpfs.as_ref().map(|_| disk.as_path()),
        period_ns,
    );
    let _ = terminate(&mut child, "asv run", Duration::from_secs(30));
    let faults = match result {
        Ok(f) => f,
        Err(e) => {
            drop(tmpfs);
            return Err(e);
        }
    };
    let logs = analyse_logs(&disk, &faults)?;
    if !scratch && tmpfs.is_some() {
        keep_logs(&disk, &out)?;
    }
    drop(tmpfs);
    if scratch {
        let _ = std::fs::remove_dir_all(&out);
    }
    let mut report = SoakReport {
        minutes: args.minutes,
        control_hz: cfg.rates.control_hz,
        seed: args.seed,
        disk_faults: faults.iter().any(|f| f.kind == FaultKind::DiskFull),
        memory: memory_records(&watch, &faults),
        faults,
        logs,
        failures: Vec::new(),
    };
    for f in &report.faults {
        if f.detected_ms.is_none() {
            report.failures.push(format!(
                "{:?} of the {} at {:.0} s: not detected within {RECOVERY_BOUND:?}",
                f.kind, f.daemon, f.at_s
            ));
        } else if f.recovered_ms.is_none() {
            report.failures.push(format!(
                "{:?} of the {} at {:.0} s: not recovered within {RECOVERY_BOUND:?}",
                f.kind, f.daemon, f.at_s
            ));
        }
    }
    for m in &report.memory {
        if m.growth_kib > RSS_GROWTH_KIB {
            report.failures.push(format!(
                "{} (pid {}): private resident memory grew {} KiB after the warm-up",
                m.daemon, m.pid, m.growth_kib
            ));
        }
    }
    if report.logs.states_lost_outside_faults > 0 || report.logs.commands_lost_outside_faults > 0 {
        report.failures.push(format!(
            "lost outside the fault windows: {} states, {} commands",
            report.logs.states_lost_outside_faults, report.logs.commands_lost_outside_faults
        ));
    }
    emit(&report, args.json, print)?;
    if report.failures.is_empty() {
        Ok(())
    } else {
        Err(DaemonError::Log(report.failures.join("; ").into()))
    }
}

/// Copies the run's logs from the tmpfs (`disk`) to `out`, which outlives it.
fn keep_logs(disk: &Path, out: &Path) -> Result<(), DaemonError> {
    let entries =
        std::fs::read_dir(disk).map_err(|e| DaemonError::io("listing the run's logs", e))?;
    for path in entries.filter_map(Result::ok).map(|e| e.path()) {
        if path.extension().is_some_and(|x| x == "mcap")
            && let Some(name) = path.file_name()
        {
            std::fs::copy(&path, out.join(name))
                .map_err(|e| DaemonError::io(format!("keeping {}", path.display()), e))?;
        }
    }
    Ok(())
}

/// Runs the fault schedule; returns what happened to each fault.
fn soak(
    args: &SoakBenchArgs,
    watch: &mut Watch,
    disk: Option<&Path>,
    period_ns: u64,
) -> Result<Vec<FaultRecord>, DaemonError> {
    let start = Instant::now();
    let t0 = mono_ns();
    if watch
        .until(Duration::from_secs(30), |w| w.loop_closed(t0))?
        .is_none()
    {
        return Err(DaemonError::Log(
            "the run did not close its loop within 30 s of starting".into(),
        ));
    }
    let total = Duration::from_secs_f64(args.minutes * 60.0);
    let every = Duration::from_secs_f64(args.fault_every);
    let count = ((total - WARM_UP - QUIET_TAIL).as_secs_f64() / args.fault_every).floor() as usize;
    let chunk_ns = 1_000_000_000; // recorder.chunk_interval_s at most 1 s: what a kill may cost
    let mut faults = Vec::new();
    for (i, (kind, daemon)) in fault_order(args.seed, count, disk.is_some())
        .into_iter()
        .enumerate()
    {
        let due = WARM_UP + every * i as u32;
        watch.until(due.saturating_sub(start.elapsed()), |_| false)?;
        if stop_requested() {
            break;
        }
        let at = Instant::now();
        let at_ns = mono_ns();
        let old = watch.pid(daemon);
        let (detected, recovered) = match kind {
            FaultKind::Kill | FaultKind::Stop => {
                let Some(pid) = old else {
                    faults.push(record(
                        start,
                        at,
                        kind,
                        daemon,
                        None,
                        None,
                        (at_ns, mono_ns()),
                    ));
                    continue;
                };
                signal(
                    pid,
                    if kind == FaultKind::Kill {
                        libc::SIGKILL
                    } else {
                        libc::SIGSTOP
                    },
                );
                let detected =
                    watch.until(RECOVERY_BOUND, |w| w.pid(daemon).is_some_and(|p| p != pid))?;
                let recovered = match detected {
                    Some(_) => {
                        let after = mono_ns();
                        watch.until(RECOVERY_BOUND, |w| w.loop_closed(after))?
                    }
                    None => None,
                };
                (detected, recovered)
            }
            FaultKind::DiskFull => {
                let disk = disk.expect("disk faults only with a disk");
                let from = watch.seen_events.len();
                let filler = fill(disk)?;
                let detected = watch.until(RECOVERY_BOUND, |w| {
                    w.event_since(from, &[EventCode::LowDisk, EventCode::WriteFailed])
                })?;
                watch.until(DISK_FULL_HOLD, |_| false)?;
                let _ = std::fs::remove_file(&filler);
                let recovered = watch.until(RECOVERY_BOUND, |w| {
                    w.event_since(from, &[EventCode::WriteResumed])
                })?;
                (detected, recovered)
            }
        };
        // Messages may be lost from one chunk before the fault (a killed recorder's unwritten
        // chunk) to a little after the recovery (the restarted daemon's subscriptions).
        let window = (
            at_ns.saturating_sub(chunk_ns + 2 * period_ns),
            mono_ns() + 2_000_000_000,
        );
        faults.push(record(start, at, kind, daemon, detected, recovered, window));
    }
    watch.until(total.saturating_sub(start.elapsed()), |_| false)?;
    Ok(faults)
}

fn record(
    start: Instant,
    at: Instant,
    kind: FaultKind,
    daemon: &'static str,
    detected: Option<Instant>,
    recovered: Option<Instant>,
    window: (u64, u64),
) -> FaultRecord {
    let ms = |t: Option<Instant>| t.map(|t| (t - at).as_secs_f64() * 1e3);
    FaultRecord {
        at_s: (at - start).as_secs_f64(),
        kind,
        daemon,
        detected_ms: ms(detected),
        recovered_ms: ms(recovered),
        window,
    }
}

/// Reads every log of the run (recovering those a killed recorder left unfinished) and counts
/// the messages missing from it: gaps in the plant's state numbers and in the controller's
/// command numbers (each counts from its process's start), inside and outside the fault windows.
fn analyse_logs(dir: &Path, faults: &[FaultRecord]) -> Result<LogCounts, DaemonError> {
    // (monotonic time, sequence number) of every state (its tick) and command (its receipt).
    let (mut states, mut commands) = (Vec::new(), Vec::new());
    let (mut files, mut recovered_files) = (0, 0);
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DaemonError::io(format!("listing {}", dir.display()), e))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    paths.sort();
    for path in &paths {
        let bytes = std::fs::read(path)
            .map_err(|e| DaemonError::io(format!("reading {}", path.display()), e))?;
        let collect = |bytes: &[u8]| {
            let (mut s, mut c) = (Vec::new(), Vec::new());
            scan(bytes, path, |m| {
                match m.payload {
                    Payload::State(x) => s.push((x.tick_target_ns, x.seq)),
                    Payload::Command(x) => c.push((x.recv_ns, x.seq)),
                    _ => {}
                }
                Ok(())
            })
            .map(|_| (s, c))
        };
        let (s, c) = match collect(&bytes) {
            Ok(found) => found,
            Err(_) => {
                let name = path.display().to_string();
                let (_, fixed) =
                    recover_bytes(&bytes, &name).map_err(|e| DaemonError::Log(Box::new(e)))?;
                recovered_files += 1;
                collect(&fixed).map_err(|e| DaemonError::Log(Box::new(e)))?
            }
        };
        files += 1;
        states.extend(s);
        commands.extend(c);
    }
    let in_fault = |a: u64, b: u64| faults.iter().any(|f| a < f.window.1 && b > f.window.0);
    let (states_in, states_out) = gaps(&mut states, &in_fault);
    let (_, commands_out) = gaps(&mut commands, &in_fault);
    Ok(LogCounts {
        states: states.len() as u64,
        commands: commands.len() as u64,
        files,
        recovered_files,
        states_lost_in_faults: states_in,
        states_lost_outside_faults: states_out,
        commands_lost_outside_faults: commands_out,
    })
}

/// Sorts `(time, seq)` by time (dropping duplicates, which overlapping files may hold) and
/// counts the numbers skipped between neighbours: (inside a fault window, outside). A number
/// that goes down is a restarted publisher, not a loss.
fn gaps(msgs: &mut Vec<(u64, u64)>, in_fault: &impl Fn(u64, u64) -> bool) -> (u64, u64) {
    msgs.sort_unstable();
    msgs.dedup();
    let (mut inside, mut outside) = (0, 0);
    for w in msgs.windows(2) {
        let ((t0, s0), (t1, s1)) = (w[0], w[1]);
        if s1 > s0 + 1 {
            if in_fault(t0, t1) {
                inside += s1 - s0 - 1;
            } else {
                outside += s1 - s0 - 1;
            }
        }
    }
    (inside, outside)
}

/// Memory growth of each process that lived past its warm-up: the largest sample after it
/// over the first one. A recorder that lived through a full disk is measured from the end of
/// that fault's window (it then holds a new file's buffers), so what is left is a leak.
fn memory_records(watch: &Watch, faults: &[FaultRecord]) -> Vec<MemoryRecord> {
    let warm_up_ns = WARM_UP.as_nanos() as u64;
    let mut out = Vec::new();
    for ((daemon, pid), samples) in &watch.memory {
        let (Some(&(first, _)), Some(&(last, _))) = (samples.first(), samples.last()) else {
            continue;
        };
        let from = faults
            .iter()
            .filter(|f| {
                f.kind == FaultKind::DiskFull
                    && f.daemon == daemon.as_str()
                    && (first..last).contains(&f.window.0)
            })
            .map(|f| f.window.1)
            .fold(first + warm_up_ns, u64::max);
        let after: Vec<u64> = samples
            .iter()
            .filter(|(t, _)| *t >= from)
            .map(|(_, k)| *k)
            .collect();
        let Some(&base) = after.first() else { continue };
        let max = after.iter().copied().max().unwrap_or(base);
        out.push(MemoryRecord {
            daemon: daemon.clone(),
            pid: *pid,
            lived_s: (last - first) as f64 / 1e9,
            measured_s: (last - from) as f64 / 1e9,
            rss_after_warm_up_kib: base,
            rss_max_kib: max,
            growth_kib: max - base,
        });
    }
    out
}

fn print(r: &SoakReport) {
    println!(
        "soak: {:.0} min at {} Hz, seed {}, {} faults{}",
        r.minutes,
        r.control_hz,
        r.seed,
        r.faults.len(),
        if r.disk_faults {
            ""
        } else {
            " (no full-disk faults: no tmpfs)"
        }
    );
    println!(
        "{:>8}  {:<9}  {:<10}  {:>11}  {:>12}",
        "at (s)", "fault", "daemon", "detected ms", "recovered ms"
    );
    let ms = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.0}"));
    for f in &r.faults {
        println!(
            "{:>8.1}  {:<9}  {:<10}  {:>11}  {:>12}",
            f.at_s,
            format!("{:?}", f.kind).to_lowercase(),
            f.daemon,
            ms(f.detected_ms),
            ms(f.recovered_ms)
        );
    }
    println!("\nby fault: count, detected and recovered (ms, median / max)");
    let mut kinds: Vec<(FaultKind, &str)> = r.faults.iter().map(|f| (f.kind, f.daemon)).collect();
    kinds.sort_by_key(|(k, d)| (format!("{k:?}"), *d));
    kinds.dedup();
    for (kind, daemon) in kinds {
        let of: Vec<&FaultRecord> = r
            .faults
            .iter()
            .filter(|f| f.kind == kind && f.daemon == daemon)
            .collect();
        let stat = |get: fn(&FaultRecord) -> Option<f64>| {
            let xs: Vec<f64> = of.iter().filter_map(|f| get(f)).collect();
            let max = xs.iter().copied().fold(f64::NAN, f64::max);
            format!("{:.0} / {:.0}", crate::bench::median(xs), max)
        };
        println!(
            "  {:<9} {:<10} {:>3}  detected {:>12}  recovered {:>12}",
            format!("{kind:?}").to_lowercase(),
            daemon,
            of.len(),
            stat(|f| f.detected_ms),
            stat(|f| f.recovered_ms)
        );
    }
    println!(
        "logs: {} files ({} recovered), {} states, {} commands; states missing in fault \
         windows {}, outside {}; commands missing outside {}",
        r.logs.files,
        r.logs.recovered_files,
        r.logs.states,
        r.logs.commands,
        r.logs.states_lost_in_faults,
        r.logs.states_lost_outside_faults,
        r.logs.commands_lost_outside_faults
    );
    println!(
        "{:<12} {:>8} {:>8} {:>10} {:>14} {:>10} {:>10}",
        "memory", "pid", "lived s", "measured s", "after warm-up", "max KiB", "growth"
    );
    for m in &r.memory {
        println!(
            "{:<12} {:>8} {:>8.0} {:>10.0} {:>14} {:>10} {:>10}",
            m.daemon,
            m.pid,
            m.lived_s,
            m.measured_s,
            m.rss_after_warm_up_kib,
            m.rss_max_kib,
            m.growth_kib
        );
    }
    if r.failures.is_empty() {
        println!("pass");
    } else {
        for f in &r.failures {
            println!("FAIL: {f}");
        }
    }
}
