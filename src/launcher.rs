//! `asv run`: starts recorder, controller and plant as child processes with one config,
//! supervises them (restarting a daemon that died, with back-off), and on completion or Ctrl-C
//! stops them in order — plant and controller first, the recorder last so nothing is lost.

use std::io::{BufRead, BufReader, IsTerminal};
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use asv_shared::DaemonError;
use asv_shared::cli::{ConfigArgs, LogFormat};
use asv_shared::daemon::{READY_ENV, process_name};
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
}

/// The three daemons, in start order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Recorder,
    Controller,
    Plant,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Self::Recorder => "recorder",
            Self::Controller => "controller",
            Self::Plant => "plant",
        }
    }

    /// The daemon's process name, also the name of its binary beside `asv`.
    fn process_name(self) -> &'static str {
        match self {
            Self::Recorder => process_name::RECORDER,
            Self::Controller => process_name::CONTROLLER,
            Self::Plant => process_name::PLANT,
        }
    }
}

struct Daemon {
    role: Role,
    child: Child,
    restarts: u32,
    /// Set when the daemon ended with a failure at any point of the run.
    failed: bool,
}

/// Restarts of one daemon before `asv run` gives up and stops the run.
const MAX_RESTARTS: u32 = 5;

/// How long a daemon may take to set up its IPC.
const READY_TIMEOUT: Duration = Duration::from_secs(20);

pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown status".into(),
    }
}

struct Launcher {
    exe: PathBuf,
    common: Vec<String>,
    out: Option<PathBuf>,
    log_format: LogFormat,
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
        cmd
    }

    /// Starts one daemon and waits for its `READY` line; returns it with the line's detail.
    fn spawn(&self, role: Role) -> Result<(Child, String), DaemonError> {
        let mut cmd = self.command(role);
        cmd.args(&self.common);
        if let (Role::Recorder, Some(out)) = (role, &self.out) {
            cmd.arg("--out").arg(out);
        }
        spawn_ready(cmd, role.name())
    }
}

/// Starts `cmd` in its own process group (so a Ctrl-C on the terminal reaches only its
/// supervisor) with [`READY_ENV`] set, and waits for its `READY` line. Returns the child and the
/// line's detail. Later stdout lines are passed through.
pub fn spawn_ready(mut cmd: Command, name: &str) -> Result<(Child, String), DaemonError> {
    use std::os::unix::process::CommandExt;
    cmd.process_group(0)
        .env(READY_ENV, "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped());
    // If the supervisor itself dies (kill -9), its children get SIGTERM and stop cleanly
    // instead of running on unsupervised.
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .map_err(|e| DaemonError::io(format!("starting {name}"), e))?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| DaemonError::ChildNoStdout { name: name.into() })?;
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        for line in lines.by_ref().map_while(Result::ok) {
            if let Some(detail) = line.strip_prefix("READY") {
                let _ = tx.send(detail.trim().to_owned());
                break;
            }
            println!("{line}");
        }
        for line in lines.map_while(Result::ok) {
            println!("{line}");
        }
    });
    let started = Instant::now();
    let deadline = started + READY_TIMEOUT;
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(detail) => return Ok((child, detail)),
            Err(mpsc::RecvTimeoutError::Timeout)
                if Instant::now() < deadline && !stop_requested() =>
            {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(DaemonError::ChildExitedEarly {
                        name: name.into(),
                        status,
                    });
                }
            }
            Err(_) => {
                let _ = child.kill();
                return Err(DaemonError::ChildNotReady {
                    name: name.into(),
                    waited: started.elapsed(),
                    status: child.wait().ok(),
                });
            }
        }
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

/// Runs `asv run`. `log_format` is forwarded to the daemons.
pub fn run(args: &RunArgs, log_format: LogFormat) -> Result<ExitCode, DaemonError> {
    let cfg = args.config.load()?;
    install_stop_handler();
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("locating the asv executable", e))?;
    // The daemons load the same config with the same overrides.
    let common = args.config.to_args();
    let lockstep = cfg.runtime.lockstep;
    let launcher = Launcher {
        exe,
        common,
        out: args.out.clone(),
        log_format,
    };
    let started = Instant::now();
    let mut daemons: Vec<Daemon> = Vec::new();
    // Every log of the run: a restarted recorder starts a new file.
    let mut logs: Vec<String> = Vec::new();
    for role in [Role::Recorder, Role::Controller, Role::Plant] {
        match launcher.spawn(role) {
            Ok((child, detail)) => {
                if role == Role::Recorder {
                    logs.push(detail);
                }
                daemons.push(Daemon {
                    role,
                    child,
                    restarts: 0,
                    failed: false,
                });
            }
            Err(e) => {
                for d in daemons.iter_mut().rev() {
                    terminate(&mut d.child, d.role.name(), Duration::from_secs(5));
                }
                return Err(e);
            }
        }
    }
    let length = if cfg.until_stopped() {
        "until stopped".to_owned()
    } else {
        format!("{} s", cfg.duration_s)
    };
    info!(instance = %cfg.runtime.instance, log = %logs.join(", "), lockstep, "running scenario '{}' ({length})", cfg.name);

    let progress = std::io::stderr().is_terminal();
    let mut last_progress = Instant::now();
    let mut finished = false;
    let mut respawn_at: Vec<(Role, Instant)> = Vec::new();
    let mut failure = false;
    while !finished && !stop_requested() {
        for d in daemons.iter_mut() {
            let Ok(Some(status)) = d.child.try_wait() else {
                continue;
            };
            if d.role == Role::Plant && status.success() {
                finished = true;
                continue;
            }
            if respawn_at.iter().any(|(r, _)| *r == d.role) {
                continue;
            }
            error!(daemon = d.role.name(), "died ({})", describe(status));
            d.failed = true;
            if args.no_respawn {
                failure = true;
            } else if d.restarts >= MAX_RESTARTS {
                error!(
                    daemon = d.role.name(),
                    "died {} times; giving up",
                    d.restarts + 1
                );
                failure = true;
            } else {
                let backoff = Duration::from_millis(200 * 2u64.pow(d.restarts.min(5)));
                warn!(daemon = d.role.name(), "restarting in {:?}", backoff);
                respawn_at.push((d.role, Instant::now() + backoff));
            }
        }
        if failure {
            break;
        }
        let now = Instant::now();
        let due: Vec<Role> = respawn_at
            .iter()
            .filter(|(_, t)| *t <= now)
            .map(|(r, _)| *r)
            .collect();
        respawn_at.retain(|(_, t)| *t > now);
        for role in due {
            match launcher.spawn(role) {
                Ok((child, detail)) => {
                    if role == Role::Recorder {
                        logs.push(detail);
                    }
                    if let Some(d) = daemons.iter_mut().find(|d| d.role == role) {
                        d.child = child;
                        d.restarts += 1;
                        info!(daemon = role.name(), restarts = d.restarts, "restarted");
                    }
                }
                Err(e) => {
                    error!(daemon = role.name(), "restart failed: {e}");
                    respawn_at.push((role, Instant::now() + Duration::from_secs(5)));
                }
            }
        }
        if progress && last_progress.elapsed() >= Duration::from_secs(1) {
            last_progress = Instant::now();
            eprint!(
                "\r  {:.0} s elapsed ({length} scenario{})   ",
                started.elapsed().as_secs_f64(),
                if lockstep { ", lockstep" } else { "" }
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if progress {
        eprintln!();
    }
    if stop_requested() {
        info!("stop requested; stopping the daemons in order");
    }
    // Plant and controller first, then the recorder, so that it sees every message.
    for role in [Role::Plant, Role::Controller, Role::Recorder] {
        if let Some(d) = daemons.iter_mut().find(|d| d.role == role) {
            let grace = Duration::from_secs(if role == Role::Recorder { 30 } else { 5 });
            match terminate(&mut d.child, role.name(), grace) {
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
    let mut unreadable = false;
    for log in &logs {
        if let Err(e) = crate::log::summary::print(log, &cfg, args.json) {
            error!("{e}; if the recorder was killed, `asv log recover` repairs the file");
            unreadable = true;
        }
    }
    Ok(if any_failed || failure || unreadable {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
