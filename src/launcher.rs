//! `asv run`: starts recorder, controller, plant, (unless `--no-gateway`) the network gateway
//! and (with `--shore` or `[shore]` endpoints) the shore bridge as child processes with one
//! config, supervises them, and on completion or Ctrl-C stops them in order — the gateway, plant,
//! controller and bridge first, the recorder last so nothing is lost. The gateway and the bridge
//! are never in the loop: when one cannot start or is given up, the run goes on without it (and
//! exits 1 at the end).
//!
//! Supervision uses the readiness path systemd uses: each child gets a `NOTIFY_SOCKET` of its
//! own (a datagram socket the launcher owns, in a private directory) and a `WATCHDOG_USEC` of
//! `runtime.heartbeat_timeout_s`. A child counts as started when it sends `READY=1`; one whose
//! `WATCHDOG=1` pings stop for longer than the timeout (hung, SIGSTOPped, deadlocked) is killed
//! with SIGKILL and restarted, like one that died. Every failure — a death, a failed or timed-out
//! start, a lost heartbeat — counts toward the restart budget (5 in 120 s, as the units). One
//! poll loop watches every daemon, so none goes unsupervised while another starts.

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::net::SocketAddr;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use asv_shared::DaemonError;
use asv_shared::cli::{ConfigArgs, LogFormat};
use asv_shared::config::ShoreConfig;
use asv_shared::daemon::{READY_ENV, process_name};
use asv_shared::notify::{NOTIFY_SOCKET_ENV, Notice, WATCHDOG_PID_ENV, WATCHDOG_USEC_ENV};
use asv_shared::timing::{install_stop_handler, stop_requested};
use tracing::{error, info, warn};

/// Options of `asv run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Directory for the MCAP log (overrides recorder.out_dir)
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Do not restart a daemon that died; stop everything and fail instead
    #[arg(long)]
    pub no_respawn: bool,
    /// Print the summary as JSON on stdout
    #[arg(long)]
    pub json: bool,
    /// Do not start the network gateway (HTTP API, metrics, Foxglove live view)
    #[arg(long)]
    pub no_gateway: bool,
    /// The gateway's HTTP address (overrides gateway.listen; port 0 picks a free port)
    #[arg(long, value_name = "ADDR")]
    pub gateway_listen: Option<String>,
    /// The gateway's Foxglove WebSocket address (overrides gateway.foxglove_listen)
    #[arg(long, value_name = "ADDR")]
    pub foxglove_listen: Option<String>,
    /// Start the shore bridge (asv-bridge) listening on this Zenoh endpoint, e.g.
    /// tcp/0.0.0.0:7447 (repeatable; replaces shore.listen)
    #[arg(long, value_name = "ENDPOINT")]
    pub shore: Vec<String>,
}

/// The daemons, in start order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Recorder,
    Controller,
    Plant,
    Gateway,
    Bridge,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Self::Recorder => "recorder",
            Self::Controller => "controller",
            Self::Plant => "plant",
            Self::Gateway => "gateway",
            Self::Bridge => "bridge",
        }
    }

    const START_ORDER: [Self; 5] = [
        Self::Recorder,
        Self::Controller,
        Self::Plant,
        Self::Gateway,
        Self::Bridge,
    ];

    /// Whether the run needs it: the gateway and the bridge are never in the loop, and a run
    /// goes on without them when they fail.
    fn essential(self) -> bool {
        !matches!(self, Self::Gateway | Self::Bridge)
    }

    /// The daemon's process name, also the name of its binary beside `asv`.
    fn process_name(self) -> &'static str {
        match self {
            Self::Recorder => process_name::RECORDER,
            Self::Controller => process_name::CONTROLLER,
            Self::Plant => process_name::PLANT,
            Self::Gateway => "asv-gateway",
            Self::Bridge => "asv-bridge",
        }
    }
}

/// Where a supervised daemon is in its life.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Not started yet: its first start waits until the daemons before it are ready.
    Queued,
    /// Started at `since`; no `READY=1` yet.
    Starting { since: Instant },
    /// Ready; its last sign of life (READY or WATCHDOG) came at `seen`.
    Running { seen: Instant },
    /// Dead or killed; started again at `at`.
    Waiting { at: Instant },
    /// Finished its run (the plant), or given up on.
    Ended,
}

struct Daemon {
    role: Role,
    socket: NotifySocket,
    child: Option<Child>,
    phase: Phase,
    /// Said `STOPPING=1`: ending by itself, no more pings expected.
    stopping: bool,
    /// Why the launcher killed it, reported when it is reaped.
    killed_for: Option<String>,
    /// Failures so far (deaths, failed starts, lost heartbeats), each one restart.
    restarts: u32,
    /// When the failures of the last [`RESTART_WINDOW`] happened: the budget and the back-off.
    recent: VecDeque<Instant>,
    /// Set when the daemon ended with a failure at any point of the run.
    failed: bool,
}

/// Restarts of one daemon within [`RESTART_WINDOW`] before `asv run` gives up and stops the run
/// (the units' `StartLimitBurst=5` in `StartLimitIntervalSec=120`): a run of days survives a
/// failure now and then, a daemon that keeps failing is given up.
const MAX_RESTARTS: usize = 5;
const RESTART_WINDOW: Duration = Duration::from_secs(120);

/// How long a daemon may take to set up its IPC and run its loop once.
const READY_TIMEOUT: Duration = Duration::from_secs(20);

/// How often the supervision loop looks at its children.
const POLL: Duration = Duration::from_millis(20);

pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown status".into(),
    }
}

/// A private directory (mode 0700) for the launcher's notification sockets, removed on drop:
/// no other local user can send a child's READY or WATCHDOG in its place.
struct SocketDir(PathBuf);

impl SocketDir {
    fn create() -> Result<Self, DaemonError> {
        use std::os::unix::fs::DirBuilderExt;
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("asv-run-{}-{n}", std::process::id()));
        // A leftover of an earlier process with this pid.
        let _ = std::fs::remove_dir_all(&path);
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&path)
            .map_err(|e| DaemonError::io(format!("creating {}", path.display()), e))?;
        Ok(Self(path))
    }
}

impl Drop for SocketDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The launcher's end of one child's `NOTIFY_SOCKET`: bound, non-blocking.
struct NotifySocket {
    socket: UnixDatagram,
    path: PathBuf,
}

impl NotifySocket {
    fn bind(path: PathBuf) -> Result<Self, DaemonError> {
        let what = || format!("binding the notification socket {}", path.display());
        let socket = UnixDatagram::bind(&path).map_err(|e| DaemonError::io(what(), e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| DaemonError::io(what(), e))?;
        Ok(Self { socket, path })
    }

    /// Every notification queued now.
    fn drain(&self) -> Vec<Notice> {
        let mut buf = [0u8; 4096];
        std::iter::from_fn(|| {
            let n = self.socket.recv(&mut buf).ok()?;
            Some(Notice::parse(&buf[..n]))
        })
        .collect()
    }
}

struct Launcher {
    exe: PathBuf,
    common: Vec<String>,
    out: Option<PathBuf>,
    log_format: LogFormat,
    heartbeat_timeout: Duration,
    /// The gateway's own options (listen addresses).
    gateway: Vec<String>,
    /// The bridge's own options (listen endpoints).
    bridge: Vec<String>,
}

impl Launcher {
    /// The command line of one daemon: its own binary (`asv-plant`, ...) when installed beside
    /// `asv`, so `ps` and `top` show its name; otherwise `asv <role>` under that name (argv[0],
    /// and the daemon names its process at start).
    fn command(&self, role: Role) -> Command {
        use std::os::unix::process::CommandExt;
        let own_binary = self.exe.with_file_name(role.process_name());
        let mut cmd = if own_binary.is_file() {
            Command::new(own_binary)
        } else {
            let mut cmd = Command::new(&self.exe);
            cmd.arg0(role.process_name()).arg(role.name());
            cmd
        };
        if self.log_format == LogFormat::Json {
            cmd.args(["--log-format", "json"]);
        }
        cmd.args(&self.common);
        if let (Role::Recorder, Some(out)) = (role, &self.out) {
            cmd.arg("--out").arg(out);
        }
        match role {
            Role::Gateway => cmd.args(&self.gateway),
            Role::Bridge => cmd.args(&self.bridge),
            _ => &mut cmd,
        };
        cmd
    }

    /// Starts `d` (without waiting for it): `Starting` on success.
    fn start(&self, d: &mut Daemon) -> Result<(), DaemonError> {
        // What an earlier process sent, or a late datagram of the one just reaped.
        d.socket.drain();
        let child = start_notifying(
            self.command(d.role),
            d.role.name(),
            &d.socket.path,
            Some(self.heartbeat_timeout),
        )?;
        d.child = Some(child);
        d.phase = Phase::Starting {
            since: Instant::now(),
        };
        d.stopping = false;
        Ok(())
    }
}

/// Starts `cmd` in its own process group (so a Ctrl-C on the terminal reaches only its
/// supervisor) with `NOTIFY_SOCKET` set to `socket` and, with `watchdog`, `WATCHDOG_USEC`.
pub fn start_notifying(
    mut cmd: Command,
    name: &str,
    socket: &Path,
    watchdog: Option<Duration>,
) -> Result<Child, DaemonError> {
    use std::os::unix::process::CommandExt;
    cmd.process_group(0)
        .env(NOTIFY_SOCKET_ENV, socket)
        .env_remove(READY_ENV)
        .env_remove(WATCHDOG_PID_ENV)
        .stdin(Stdio::null());
    match watchdog {
        Some(t) => cmd.env(WATCHDOG_USEC_ENV, t.as_micros().to_string()),
        None => cmd.env_remove(WATCHDOG_USEC_ENV),
    };
    // If the supervisor itself dies (kill -9), its children get SIGTERM and stop cleanly
    // instead of running on unsupervised.
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    cmd.spawn()
        .map_err(|e| DaemonError::io(format!("starting {name}"), e))
}

/// Starts `cmd` (see [`start_notifying`], no watchdog) and waits for its `READY=1`. Returns the
/// child and the detail it sent with it.
pub fn spawn_ready(cmd: Command, name: &str) -> Result<(Child, String), DaemonError> {
    let dir = SocketDir::create()?;
    let socket = NotifySocket::bind(dir.0.join("notify"))?;
    let mut child = start_notifying(cmd, name, &socket.path, None)?;
    let started = Instant::now();
    loop {
        if let Some(n) = socket.drain().into_iter().find(|n| n.ready) {
            return Ok((child, n.detail.unwrap_or_default()));
        }
        if let Ok(Some(status)) = child.try_wait() {
            return Err(DaemonError::ChildExitedEarly {
                name: name.into(),
                status,
            });
        }
        if started.elapsed() > READY_TIMEOUT || stop_requested() {
            let _ = child.kill();
            return Err(DaemonError::ChildNotReady {
                name: name.into(),
                waited: started.elapsed(),
                status: child.wait().ok(),
            });
        }
        std::thread::sleep(POLL);
    }
}

/// Sends SIGTERM to `child` and waits up to `grace` for the exit, then SIGKILL.
pub fn terminate(child: &mut Child, name: &str, grace: Duration) -> Option<ExitStatus> {
    if let Ok(Some(s)) = child.try_wait() {
        return Some(s);
    }
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    warn!(daemon = name, "did not stop within {:?}; killing it", grace);
    let _ = child.kill();
    child.wait().ok()
}

/// What the supervision loop decided about the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Going,
    /// The plant finished its run.
    Finished,
    /// A daemon failed beyond its budget (or with `--no-respawn`).
    GaveUp,
}

/// The supervision state of `asv run`.
struct Supervision<'a> {
    launcher: &'a Launcher,
    no_respawn: bool,
    daemons: Vec<Daemon>,
    /// Every log of the run: a restarted recorder starts a new file.
    logs: Vec<String>,
}

impl Supervision<'_> {
    /// One look at every daemon: notifications, exits, heartbeats, due starts.
    fn poll(&mut self, now: Instant) -> Verdict {
        let mut verdict = Verdict::Going;
        for i in 0..self.daemons.len() {
            let v = self.poll_one(i, now);
            if v != Verdict::Going {
                verdict = v;
            }
        }
        verdict
    }

    fn poll_one(&mut self, i: usize, now: Instant) -> Verdict {
        let timeout = self.launcher.heartbeat_timeout;
        // A daemon starts once the essential daemons before it run (the gateway and the bridge
        // do not wait for each other).
        let ready_before = Role::START_ORDER
            .iter()
            .take_while(|r| **r != self.daemons[i].role)
            .filter(|r| r.essential())
            .all(|r| {
                self.daemons
                    .iter()
                    .any(|d| d.role == *r && matches!(d.phase, Phase::Running { .. }))
            });
        let d = &mut self.daemons[i];
        for n in d.socket.drain() {
            d.stopping |= n.stopping;
            match d.phase {
                Phase::Starting { since } if n.ready => {
                    info!(
                        daemon = d.role.name(),
                        pid = d.child.as_ref().map(Child::id),
                        "ready after {:.2} s",
                        since.elapsed().as_secs_f64()
                    );
                    match d.role {
                        Role::Recorder => self.logs.push(n.detail.unwrap_or_default()),
                        Role::Gateway => announce_gateway(n.detail.as_deref().unwrap_or_default()),
                        Role::Bridge => {
                            info!("shore bridge: {}", n.detail.as_deref().unwrap_or_default())
                        }
                        _ => {}
                    }
                    d.phase = Phase::Running { seen: now };
                }
                Phase::Running { .. } if n.ready || n.watchdog => {
                    d.phase = Phase::Running { seen: now };
                }
                _ => {}
            }
        }
        if let Some(child) = &mut d.child {
            if let Ok(Some(status)) = child.try_wait() {
                d.child = None;
                if d.role == Role::Plant && status.success() && d.killed_for.is_none() {
                    d.phase = Phase::Ended;
                    return Verdict::Finished;
                }
                let why = d
                    .killed_for
                    .take()
                    .unwrap_or_else(|| format!("died ({})", describe(status)));
                // Exit code 2 is a bad configuration or usage: a restart cannot help.
                let hopeless = status.code() == Some(2);
                return self.failed(i, &why, hopeless, now);
            }
            if d.killed_for.is_some() {
                return Verdict::Going;
            }
            let silent_for = match d.phase {
                Phase::Starting { since } if now - since > READY_TIMEOUT => {
                    Some(("not ready within", now - since))
                }
                Phase::Running { seen } if !d.stopping && now - seen > timeout => {
                    Some(("no heartbeat for", now - seen))
                }
                _ => None,
            };
            if let Some((what, silent)) = silent_for {
                // SIGKILL (it may be stopped or deadlocked); reaped, and reported, by a later poll.
                let _ = child.kill();
                d.killed_for = Some(format!(
                    "{what} {:.1} s; killed pid {}",
                    silent.as_secs_f64(),
                    child.id()
                ));
            }
            return Verdict::Going;
        }
        let due = match d.phase {
            Phase::Queued => ready_before,
            Phase::Waiting { at } => now >= at,
            _ => false,
        };
        if due {
            let restarting = d.phase != Phase::Queued;
            match self.launcher.start(d) {
                Ok(()) if restarting => {
                    let pid = d.child.as_ref().map(Child::id);
                    info!(
                        daemon = d.role.name(),
                        pid,
                        restarts = d.restarts,
                        "restarted"
                    );
                }
                Ok(()) => {}
                Err(e) => return self.failed(i, &format!("start failed: {e}"), false, now),
            }
        }
        Verdict::Going
    }

    /// Daemon `i` failed for `why`: schedules its restart with back-off, or gives up.
    fn failed(&mut self, i: usize, why: &str, hopeless: bool, now: Instant) -> Verdict {
        let d = &mut self.daemons[i];
        let name = d.role.name();
        error!(daemon = name, "{why}");
        d.failed = true;
        // The loop needs neither the gateway nor the bridge: giving up on one leaves the run
        // going.
        let give_up = if d.role.essential() {
            Verdict::GaveUp
        } else {
            Verdict::Going
        };
        if self.no_respawn || hopeless {
            if !d.role.essential() {
                error!("running without the {name}");
            }
            d.phase = Phase::Ended;
            return give_up;
        }
        while d
            .recent
            .front()
            .is_some_and(|t| now.duration_since(*t) >= RESTART_WINDOW)
        {
            d.recent.pop_front();
        }
        if d.recent.len() >= MAX_RESTARTS {
            error!(
                daemon = name,
                "failed {} times in {} s; giving up",
                d.recent.len() + 1,
                RESTART_WINDOW.as_secs()
            );
            d.phase = Phase::Ended;
            return give_up;
        }
        // Doubling with each recent failure; back to the shortest after a quiet window.
        let backoff = Duration::from_millis(200 * 2u64.pow(d.recent.len().min(5) as u32));
        d.recent.push_back(now);
        d.restarts += 1;
        warn!(daemon = name, "restarting in {:?}", backoff);
        d.phase = Phase::Waiting { at: now + backoff };
        Verdict::Going
    }

    /// Every daemon runs (a gateway or bridge given up on aside).
    fn all_running(&self) -> bool {
        self.daemons.iter().all(|d| match d.phase {
            Phase::Running { .. } => true,
            Phase::Ended => !d.role.essential(),
            _ => false,
        })
    }
}

/// The two addresses of a gateway's READY detail (`http://ADDR ws://ADDR`).
pub fn gateway_addresses(detail: &str) -> Option<(SocketAddr, SocketAddr)> {
    let find = |scheme: &str| {
        detail
            .split_whitespace()
            .find_map(|w| w.strip_prefix(scheme))
            .and_then(|a| a.parse().ok())
    };
    Some((find("http://")?, find("ws://")?))
}

/// Logs the gateway's two URLs from its READY detail.
fn announce_gateway(detail: &str) {
    match gateway_addresses(detail) {
        Some((http, ws)) => {
            info!("gateway: HTTP API and metrics at http://{http}, Foxglove live view at ws://{ws}")
        }
        None => warn!("the gateway's READY detail names no addresses: {detail:?}"),
    }
}

/// Whether `asv run` starts the shore bridge: `--shore` endpoints (checked here, so a typo
/// stops the run before it starts rather than the bridge after), or `[shore]` listen or connect
/// endpoints in the config.
fn shore_wanted(cfg: &ShoreConfig, shore: &[String]) -> Result<bool, DaemonError> {
    if !shore.is_empty() {
        let given = ShoreConfig {
            listen: shore.to_vec(),
            ..cfg.clone()
        };
        given
            .validate()
            .map_err(|e| DaemonError::Usage(format!("--shore: {e}")))?;
    }
    Ok(!shore.is_empty() || !cfg.listen.is_empty() || !cfg.connect.is_empty())
}

/// Runs `asv run`. `log_format` is forwarded to the daemons.
pub fn run(args: &RunArgs, log_format: LogFormat) -> Result<ExitCode, DaemonError> {
    let cfg = args.config.load()?;
    install_stop_handler();
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("locating the asv executable", e))?;
    // The daemons load the same config with the same overrides.
    let common = args.config.to_args();
    let lockstep = cfg.runtime.lockstep;
    let mut gateway = Vec::new();
    if let Some(a) = &args.gateway_listen {
        gateway.extend(["--gateway-listen".to_owned(), a.clone()]);
    }
    if let Some(a) = &args.foxglove_listen {
        gateway.extend(["--foxglove-listen".to_owned(), a.clone()]);
    }
    let with_bridge = shore_wanted(&cfg.shore, &args.shore)?;
    let bridge = args
        .shore
        .iter()
        .flat_map(|e| ["--listen".to_owned(), e.clone()])
        .collect();
    let launcher = Launcher {
        exe,
        common,
        out: args.out.clone(),
        log_format,
        heartbeat_timeout: Duration::from_secs_f64(cfg.heartbeat_timeout_s()),
        gateway,
        bridge,
    };
    if with_bridge {
        // Asked for explicitly (unlike the gateway, on by default): a missing binary is an
        // installation error, said before anything starts.
        let binary = launcher.exe.with_file_name(Role::Bridge.process_name());
        if !binary.is_file() {
            return Err(DaemonError::Usage(format!(
                "{} is not installed beside asv, so the shore link (--shore, shore.listen, \
                 shore.connect) cannot start; `cargo build --release --workspace` builds it",
                binary.display()
            )));
        }
    }
    let with_gateway = !args.no_gateway && {
        // The gateway is its own binary (the network stack stays out of asv); `cargo run`
        // builds only asv.
        let binary = launcher.exe.with_file_name(Role::Gateway.process_name());
        let built = binary.is_file();
        if !built {
            warn!(
                "{} is not installed beside asv: running without the network gateway \
                 (`cargo build --release --workspace` builds it; --no-gateway silences this)",
                binary.display()
            );
        }
        built
    };
    let dir = SocketDir::create()?;
    let mut daemons = Vec::new();
    for role in Role::START_ORDER {
        if (role == Role::Gateway && !with_gateway) || (role == Role::Bridge && !with_bridge) {
            continue;
        }
        daemons.push(Daemon {
            role,
            socket: NotifySocket::bind(dir.0.join(role.name()))?,
            child: None,
            phase: Phase::Queued,
            stopping: false,
            killed_for: None,
            restarts: 0,
            recent: VecDeque::new(),
            failed: false,
        });
    }
    let mut sup = Supervision {
        launcher: &launcher,
        no_respawn: args.no_respawn,
        daemons,
        logs: Vec::new(),
    };
    let length = if cfg.until_stopped() {
        "until stopped".to_owned()
    } else {
        format!("{} s", cfg.duration_s)
    };
    let started = Instant::now();
    let progress = std::io::stderr().is_terminal();
    let mut last_progress = Instant::now();
    let mut announced = false;
    let mut verdict = Verdict::Going;
    while verdict == Verdict::Going && !stop_requested() {
        verdict = sup.poll(Instant::now());
        if !announced && sup.all_running() {
            announced = true;
            info!(instance = %cfg.runtime.instance, log = %sup.logs.join(", "), lockstep, "running scenario '{}' ({length})", cfg.name);
        }
        if progress && last_progress.elapsed() >= Duration::from_secs(1) {
            last_progress = Instant::now();
            eprint!(
                "\r  {:.0} s elapsed ({length} scenario{})   ",
                started.elapsed().as_secs_f64(),
                if lockstep { ", lockstep" } else { "" }
            );
        }
        std::thread::sleep(POLL);
    }
    let failure = verdict == Verdict::GaveUp;
    let Supervision {
        mut daemons, logs, ..
    } = sup;
    if progress {
        eprintln!();
    }
    if stop_requested() {
        info!("stop requested; stopping the daemons in order");
    }
    // The gateway, plant and controller first, then the bridge (so that a shore sees the last
    // events it can), then the recorder, so that it sees every message.
    for role in [
        Role::Gateway,
        Role::Plant,
        Role::Controller,
        Role::Bridge,
        Role::Recorder,
    ] {
        if let Some(d) = daemons.iter_mut().find(|d| d.role == role)
            && let Some(child) = &mut d.child
        {
            let grace = Duration::from_secs(if role == Role::Recorder { 30 } else { 5 });
            match terminate(child, role.name(), grace) {
                Some(s) if s.success() => {}
                Some(s) => {
                    error!(daemon = role.name(), "ended with {}", describe(s));
                    d.failed = true;
                }
                None => d.failed = true,
            }
        }
    }
    let any_failed = daemons.iter().any(|d| d.failed);
    info!(
        wall_s = started.elapsed().as_secs_f64(),
        "all daemons stopped"
    );
    // One summary from the first log announced: it covers the later files of the instance too,
    // a restarted recorder's among them.
    let mut unreadable = false;
    if let Some(first) = logs.first()
        && let Err(e) = crate::log::summary::print(first, &cfg, args.json)
    {
        error!("the run's log cannot be summarised: {e}");
        unreadable = true;
    }
    Ok(if any_failed || failure || unreadable {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bridge_starts_only_when_a_shore_endpoint_is_given() {
        let none = ShoreConfig::default();
        assert!(
            !shore_wanted(&none, &[]).expect("valid"),
            "the default: no bridge"
        );
        let listen = ShoreConfig {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..ShoreConfig::default()
        };
        assert!(shore_wanted(&listen, &[]).expect("valid"));
        let connect = ShoreConfig {
            connect: vec!["udp/10.0.0.1:7447".into()],
            ..ShoreConfig::default()
        };
        assert!(shore_wanted(&connect, &[]).expect("valid"));
        assert!(shore_wanted(&none, &["tcp/127.0.0.1:7447".into()]).expect("valid"));
        let bad = shore_wanted(&none, &["127.0.0.1:7447".into()]);
        assert!(
            matches!(&bad, Err(DaemonError::Usage(m)) if m.contains("--shore") && m.contains("127.0.0.1:7447")),
            "{bad:?}"
        );
    }
}
