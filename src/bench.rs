//! `asv bench loop`: loop timing in one run, ours against baselines — the plant's timer alone
//! (plain sleep and sleep-then-spin), the full three-daemon loop, a raw iceoryx2 event
//! ping-pong between two processes (the IPC floor), and cyclictest when installed (the OS floor).

use std::path::Path;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::config::Config;
use asv_shared::daemon::notify_ready;
use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{ThrustCommand, VesselState, topic};
use asv_shared::timing::{
    apply_realtime, install_stop_handler, mono_ns, stop_requested, wait_until_ns,
};
use serde::Serialize;

use crate::launcher::{spawn_ready, terminate};
use crate::log::{LoopAnalysis, Percentiles, analyse};

/// `asv bench` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum BenchCommand {
    /// Loop jitter and latency against the IPC and OS floors, in one run
    Loop(LoopBenchArgs),
    /// What the network gateway costs the loop under a bounded loopback load
    Gateway(crate::gateway_bench::GatewayBenchArgs),
    /// What a bounded flood of invalid commands and states costs the loop
    Hostile(crate::hostile_bench::HostileBenchArgs),
    /// A long run with kill -9, SIGSTOP and full-disk faults: recovery, loss, memory
    Soak(crate::soak_bench::SoakBenchArgs),
    /// The echo side of the IPC ping-pong (started by `asv bench loop`)
    #[command(hide = true)]
    Pong {
        #[command(flatten)]
        config: ConfigArgs,
    },
}

#[derive(Debug, Clone, clap::Args)]
pub struct LoopBenchArgs {
    /// Scenario config: its runtime settings (priority, affinity, mlockall) apply to every phase
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Length of each phase (s)
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub phase: f64,
    /// Spin margin of the hybrid timer phase (µs; default a quarter period, at most 500)
    #[arg(long, value_name = "US")]
    pub spin_us: Option<u64>,
    /// Interleaved rounds of the full loop and cyclictest; the loop/cyclictest wake ratio is
    /// their median (one round on a shared host says little)
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=20), value_name = "N")]
    pub rounds: u32,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
    /// Exit 1 when the report lacks what was asked for: the OS floor (cyclictest) or the
    /// configured SCHED_FIFO priority
    #[arg(long)]
    pub strict: bool,
}

/// Wake latency of a timer loop and the CPU it used.
#[derive(Debug, Clone, Serialize)]
pub struct TimerResult {
    /// Every tick, the missed ones after a stall included (as the plant runs them).
    pub wake_jitter_us: Percentiles,
    /// The ticks that slept (deadline still ahead when the previous one ended), as cyclictest counts.
    pub wake_jitter_slept_us: Percentiles,
    /// CPU time of the loop thread as a fraction of wall time.
    pub cpu_fraction: f64,
}

/// The full loop's figures.
#[derive(Debug, Clone, Serialize)]
pub struct LoopResult {
    pub wake_jitter_us: Percentiles,
    pub wake_jitter_slept_us: Percentiles,
    pub state_to_command_us: Percentiles,
    pub deadline_misses: u64,
    pub ticks: usize,
    /// Plant CPU time as a fraction of wall time.
    pub plant_cpu_fraction: f64,
}

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid timespec out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The plant's timer alone: absolute deadlines every `period_ns` for `ticks`, optionally spinning
/// the last `spin_ns` before each.
pub fn timer_phase(period_ns: u64, ticks: u64, spin_ns: u64) -> TimerResult {
    let mut lat = Vec::with_capacity(ticks as usize);
    let mut slept = Vec::with_capacity(ticks as usize);
    let (cpu0, wall0) = (thread_cpu_ns(), mono_ns());
    let start = wall0 + period_ns;
    let mut end = wall0;
    for k in 0..ticks {
        let target = start + k * period_ns;
        wait_until_ns(target, spin_ns);
        let late = mono_ns().saturating_sub(target) as f64 / 1e3;
        lat.push(late);
        if target > end {
            slept.push(late);
        }
        end = mono_ns();
        if stop_requested() {
            break;
        }
    }
    let (cpu, wall) = (thread_cpu_ns() - cpu0, mono_ns() - wall0);
    TimerResult {
        wake_jitter_us: Percentiles::of(&mut lat),
        wake_jitter_slept_us: Percentiles::of(&mut slept),
        cpu_fraction: cpu as f64 / wall as f64,
    }
}

/// What an exited child used.
#[derive(Debug, Clone, Copy, Default)]
pub struct ChildUsage {
    /// CPU time, user and system (s).
    pub cpu_s: f64,
    /// Voluntary context switches: how often it blocked (slept or waited for a message).
    pub blocked: u64,
}

/// Waits for `child` without blocking; on exit returns its exit status and usage.
fn try_reap(child: &Child) -> Option<(ExitStatus, ChildUsage)> {
    use std::os::unix::process::ExitStatusExt;
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: rusage is plain data; wait4 on our own child without blocking.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut ru) } != pid {
        return None;
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    Some((
        ExitStatus::from_raw(status),
        ChildUsage {
            cpu_s: secs(ru.ru_utime) + secs(ru.ru_stime),
            blocked: ru.ru_nvcsw as u64,
        },
    ))
}

/// The wake stamp of a state no plant published (`asv bench hostile`'s and the tests' own).
pub const FOREIGN_WAKE_NS: u64 = u64::MAX;
/// The controller id of a command no law published.
pub const FOREIGN_CONTROLLER_ID: u32 = u32::MAX;

/// The calling thread at SCHED_OTHER until dropped, then back to the policy it had.
struct OrdinaryScheduling(Option<(libc::c_int, libc::sched_param)>);

impl OrdinaryScheduling {
    fn enter() -> Self {
        // SAFETY: plain syscalls on the calling thread with a valid sched_param.
        unsafe {
            let policy = libc::sched_getscheduler(0);
            let mut param: libc::sched_param = std::mem::zeroed();
            if policy == libc::SCHED_OTHER || libc::sched_getparam(0, &mut param) != 0 {
                return Self(None);
            }
            let ordinary = libc::sched_param { sched_priority: 0 };
            if libc::sched_setscheduler(0, libc::SCHED_OTHER, &ordinary) != 0 {
                return Self(None);
            }
            Self(Some((policy, param)))
        }
    }
}

impl Drop for OrdinaryScheduling {
    fn drop(&mut self) {
        if let Some((policy, param)) = self.0 {
            // SAFETY: as in `enter`; restoring a policy this thread held is permitted.
            unsafe { libc::sched_setscheduler(0, policy, &param) };
        }
    }
}

/// Runs controller and plant (`exe` is the asv binary) in real time for `duration_s` on
/// instance `instance`, watching every state and command (not those marked foreign), and
/// analyses the loop; with the plant's usage.
pub fn loop_phase(
    exe: &Path,
    config: &ConfigArgs,
    instance: &str,
    duration_s: f64,
) -> Result<(LoopAnalysis, ChildUsage), DaemonError> {
    let cfg = config.load()?;
    let args = ConfigArgs {
        instance: Some(instance.to_owned()),
        ..config.clone()
    }
    .to_args();
    let with = |role: &str, extra: &[String]| {
        let mut c = Command::new(exe);
        c.arg(role).args(&args).args(extra);
        c
    };
    // The watcher polls at ordinary priority: at the plant's own SCHED_FIFO priority (the
    // timer phases' setting) a drain could hold a CPU when the plant's timer fires.
    let _ordinary = OrdinaryScheduling::enter();
    let probe = Ipc::open(instance, "bench-probe", TopicSettings::real_time())?;
    let state_sub = probe.subscriber::<VesselState>(topic::STATE, 4096)?;
    let command_sub = probe.subscriber::<ThrustCommand>(topic::COMMAND, 4096)?;
    let (mut controller, _) = spawn_ready(with("controller", &[]), "controller")?;
    let plant = spawn_ready(
        with("plant", &["--duration".into(), duration_s.to_string()]),
        "plant",
    );
    let (mut plant, _) = match plant {
        Ok(p) => p,
        Err(e) => {
            terminate(&mut controller, "controller", Duration::from_secs(5));
            return Err(e);
        }
    };
    // Room for every message up front: no reallocation while the loop runs.
    let expected = (duration_s * cfg.rates.control_hz * 1.1) as usize + 64;
    let (mut states, mut commands) = (
        Vec::with_capacity(expected.min(1 << 22)),
        Vec::with_capacity(expected.min(1 << 22)),
    );
    let allowed = Duration::from_secs_f64(duration_s + 30.0);
    let deadline = Instant::now() + allowed;
    let outcome = loop {
        // Collect while the plant runs: a publisher's queued samples go with it when it exits.
        while let Some(s) = state_sub.try_recv()? {
            states.push(s);
        }
        while let Some(c) = command_sub.try_recv()? {
            commands.push(c);
        }
        if let Some(done) = try_reap(&plant) {
            break Ok(done);
        }
        if Instant::now() > deadline || stop_requested() {
            terminate(&mut plant, "plant", Duration::from_secs(5));
            break Err(DaemonError::ChildTimedOut {
                name: "plant".into(),
                waited: allowed,
            });
        }
        // Poll rather than wake on every state: a watcher woken by the plant's notification
        // would compete with the controller for a CPU at the moment that matters.
        std::thread::sleep(Duration::from_millis(10));
    };
    while let Some(c) = command_sub.try_recv()? {
        commands.push(c);
    }
    terminate(&mut controller, "controller", Duration::from_secs(5));
    let (status, usage) = outcome?;
    if !status.success() {
        return Err(DaemonError::ChildFailed {
            name: "plant".into(),
            status,
        });
    }
    states.retain(|s| s.tick_wake_ns != FOREIGN_WAKE_NS);
    commands.retain(|c| c.controller_id != FOREIGN_CONTROLLER_ID);
    let period_ns = (1e9 / cfg.rates.control_hz).round() as u64;
    Ok((analyse(&states, &commands, period_ns), usage))
}

/// The echo side of the ping-pong, with the config's real-time settings: answers every ping
/// until stopped or idle for 10 s.
pub fn pong(config: &ConfigArgs) -> Result<(), DaemonError> {
    let cfg = config.load()?;
    install_stop_handler();
    for w in apply_realtime(&cfg.runtime) {
        tracing::warn!("{w}");
    }
    let instance = &cfg.runtime.instance;
    let ipc = Ipc::open(instance, "pong", TopicSettings::real_time())?;
    let ping = ipc.listener("/bench/ping")?;
    let pong = ipc.notifier("/bench/pong")?;
    notify_ready(instance);
    let mut idle = Instant::now();
    while !stop_requested() && idle.elapsed() < Duration::from_secs(10) {
        if ping.wait(Duration::from_millis(200))? {
            pong.notify()?;
            idle = Instant::now();
        }
    }
    Ok(())
}

/// Raw iceoryx2 event ping-pong with a `pong` process (same config, so the same priority), one
/// round every `period_ns`: one-way latency is half the round trip.
pub fn ipc_phase(
    exe: &Path,
    config: &ConfigArgs,
    instance: &str,
    period_ns: u64,
    rounds: u64,
) -> Result<Percentiles, DaemonError> {
    let ipc = Ipc::open(instance, "ping", TopicSettings::real_time())?;
    let ping = ipc.notifier("/bench/ping")?;
    let pong = ipc.listener("/bench/pong")?;
    let mut cmd = Command::new(exe);
    cmd.args(["bench", "pong"]).args(
        ConfigArgs {
            instance: Some(instance.to_owned()),
            ..config.clone()
        }
        .to_args(),
    );
    let (mut child, _) = spawn_ready(cmd, "pong")?;
    let mut one_way = Vec::with_capacity(rounds as usize);
    let start = mono_ns() + period_ns;
    for k in 0..rounds {
        wait_until_ns(start + k * period_ns, 0);
        if stop_requested() {
            break;
        }
        let t0 = mono_ns();
        ping.notify()?;
        if pong.wait(Duration::from_secs(1))? {
            one_way.push((mono_ns() - t0) as f64 / 2e3);
        }
    }
    terminate(&mut child, "pong", Duration::from_secs(5));
    Ok(Percentiles::of(&mut one_way))
}

/// cyclictest's scheduling arguments for our `priority` (0 = SCHED_OTHER). cyclictest's `-p`
/// switches any policy but FIFO and RR to FIFO, and a priority of 0 then defaults to FIFO 2, so
/// at 0 no `-p` is given: `-p0 --policy=other` works only in that order, and a FIFO cyclictest
/// beside a SCHED_OTHER plant would compare two different things.
fn cyclictest_policy_args(priority: i32) -> Vec<String> {
    if priority > 0 {
        vec![format!("-p{priority}"), "--policy=fifo".into()]
    } else {
        vec!["--policy=other".into()]
    }
}

/// cyclictest at the same interval and scheduling as the plant: latency percentiles (µs), or
/// why there are none (not installed, its own error, output it could not parse).
pub fn cyclictest_phase(period_ns: u64, loops: u64, priority: i32) -> Result<Percentiles, String> {
    let out = Command::new("cyclictest")
        .args(["-q", "-m"])
        .args(cyclictest_policy_args(priority))
        .args([
            format!("-i{}", period_ns / 1000),
            format!("-l{loops}"),
            "-h20000".into(),
        ])
        .output()
        .map_err(|e| format!("cyclictest cannot run ({e}; apt-get install rt-tests)"))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "cyclictest failed ({}): {}",
            out.status,
            stderr.trim().lines().last().unwrap_or("no message")
        ));
    }
    parse_cyclictest(&String::from_utf8_lossy(&out.stdout))
        .ok_or_else(|| "cyclictest printed no histogram this benchmark can read".into())
}

/// The scheduling this process obtained: "SCHED_FIFO N", or "SCHED_OTHER" (the daemons apply
/// the same configuration and get the same).
fn obtained_scheduling() -> String {
    // SAFETY: plain queries of the calling thread's policy with a valid out-pointer.
    unsafe {
        let mut param = libc::sched_param { sched_priority: 0 };
        if libc::sched_getscheduler(0) == libc::SCHED_FIFO
            && libc::sched_getparam(0, &mut param) == 0
        {
            format!("SCHED_FIFO {}", param.sched_priority)
        } else {
            "SCHED_OTHER".into()
        }
    }
}

/// Percentiles from cyclictest's histogram output (one thread; buckets of 1 µs). Overflows
/// count at the reported maximum.
pub fn parse_cyclictest(text: &str) -> Option<Percentiles> {
    let mut samples = Vec::new();
    let mut max = None;
    let mut overflows = 0u64;
    for line in text.lines() {
        if let Some(v) = line.strip_prefix("# Max Latencies:") {
            max = v
                .split_whitespace()
                .next()
                .and_then(|x| x.parse::<f64>().ok());
        } else if let Some(v) = line.strip_prefix("# Histogram Overflows:") {
            overflows = v
                .split_whitespace()
                .next()
                .and_then(|x| x.parse().ok())
                .unwrap_or(0);
        } else if !line.starts_with('#') {
            let mut it = line.split_whitespace();
            if let (Some(b), Some(c)) = (it.next(), it.next())
                && let (Ok(bucket), Ok(count)) = (b.parse::<f64>(), c.parse::<u64>())
            {
                samples.extend(std::iter::repeat_n(bucket, count as usize));
            }
        }
    }
    let max = max?;
    samples.extend(std::iter::repeat_n(max, overflows as usize));
    let mut p = Percentiles::of(&mut samples);
    p.max = p.max.max(max);
    Some(p)
}

#[derive(Debug, Serialize)]
struct Report {
    rate_hz: f64,
    phase_s: f64,
    sched_fifo_priority: i32,
    timer: TimerResult,
    timer_spin: TimerResult,
    spin_margin_us: u64,
    #[serde(rename = "loop")]
    loop_: LoopResult,
    ipc_floor: IpcFloor,
    cyclictest: Option<Cyclictest>,
    /// Why the last cyclictest run gave no result (absent when every one did).
    cyclictest_missing: Option<String>,
    /// The scheduling the benchmark obtained (the daemons get the same).
    scheduling: String,
    /// Every round's plant wake p99 (slept ticks) and cyclictest p99, µs; the first is the
    /// `loop` and `cyclictest` above.
    rounds: Vec<WakeRound>,
    ratios: Ratios,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct WakeRound {
    loop_wake_p99_us: f64,
    cyclictest_p99_us: Option<f64>,
    deadline_misses: u64,
}

impl WakeRound {
    fn of(loop_: &LoopAnalysis, cyclictest: Option<Percentiles>) -> Self {
        Self {
            loop_wake_p99_us: loop_.wake_jitter_slept_us.p99,
            cyclictest_p99_us: cyclictest.map(|c| c.p99),
            deadline_misses: loop_.deadline_misses,
        }
    }
}

#[derive(Debug, Serialize)]
struct IpcFloor {
    one_way_us: Percentiles,
}

#[derive(Debug, Serialize)]
struct Cyclictest {
    latency_us: Percentiles,
}

/// Wake-jitter ratios use the slept ticks on our side, which is how cyclictest counts.
#[derive(Debug, Serialize)]
struct Ratios {
    /// Plant wake jitter p99 in the full loop over cyclictest p99, first round (goal ≤ 1.2).
    loop_wake_p99_over_cyclictest_p99: Option<f64>,
    /// The same ratio, median over the rounds.
    median_loop_wake_p99_over_cyclictest_p99: Option<f64>,
    /// The timer alone, same ratio.
    timer_p99_over_cyclictest_p99: Option<f64>,
    /// Hybrid sleep-then-spin timer p99 over cyclictest p99 (goal < 1).
    spin_p99_over_cyclictest_p99: Option<f64>,
    /// State-to-command latency p50 over the raw event one-way p50 (goal ≤ 1.5).
    state_to_command_p50_over_ipc_one_way_p50: f64,
    /// Spin timer p99 over plain timer p99.
    spin_p99_over_timer_p99: f64,
}

/// Refuses a phase length outside 0–3600 s.
pub(crate) fn check_phase(phase_s: f64) -> Result<(), DaemonError> {
    if phase_s.is_finite() && phase_s > 0.0 && phase_s <= 3600.0 {
        Ok(())
    } else {
        Err(DaemonError::Usage(format!(
            "--phase must be 0–3600 s, not {phase_s}"
        )))
    }
}

/// Prints a benchmark's report as one JSON object or with `print`.
pub(crate) fn emit<R: Serialize>(report: &R, json: bool, print: fn(&R)) -> Result<(), DaemonError> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        print(report);
    }
    Ok(())
}

/// The median of `xs` (NaN if empty).
pub(crate) fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    match xs.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => xs[n / 2],
        n => 0.5 * (xs[n / 2 - 1] + xs[n / 2]),
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { f64::NAN }
}

/// Runs `asv bench loop`.
pub fn run_loop(args: &LoopBenchArgs) -> Result<(), DaemonError> {
    let cfg: Config = args.config.load()?;
    check_phase(args.phase)?;
    install_stop_handler();
    for w in apply_realtime(&cfg.runtime) {
        tracing::warn!("{w}");
    }
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("locating the asv executable", e))?;
    let period_ns = (1e9 / cfg.rates.control_hz).round() as u64;
    let ticks = (args.phase * cfg.rates.control_hz).round() as u64;
    let spin_us = args.spin_us.unwrap_or((period_ns / 4000).min(500));
    if spin_us * 1000 >= period_ns {
        return Err(DaemonError::Usage(format!(
            "--spin-us {spin_us} must be shorter than the period"
        )));
    }
    let instance = format!("bench-{}", std::process::id());
    tracing::info!(
        "timer alone, plain sleep: {} ticks at {} Hz",
        ticks,
        cfg.rates.control_hz
    );
    let timer = timer_phase(period_ns, ticks, 0);
    tracing::info!("timer alone, sleep then spin {spin_us} µs");
    let timer_spin = timer_phase(period_ns, ticks, spin_us * 1000);
    tracing::info!("full loop: controller and plant, {} s", args.phase);
    let (a, usage) = loop_phase(&exe, &args.config, &instance, args.phase)?;
    tracing::info!("IPC floor: event ping-pong");
    let ipc = ipc_phase(&exe, &args.config, &instance, period_ns, ticks)?;
    tracing::info!("OS floor: cyclictest");
    let mut cyclictest_missing = None;
    let mut cyclictest =
        || match cyclictest_phase(period_ns, ticks, cfg.runtime.sched_fifo_priority) {
            Ok(p) => Some(p),
            Err(why) => {
                tracing::warn!("no OS floor: {why}");
                cyclictest_missing = Some(why);
                None
            }
        };
    let cyclic = cyclictest();
    let mut rounds = vec![WakeRound::of(&a, cyclic)];
    for round in 2..=args.rounds {
        tracing::info!("round {round}: full loop, then cyclictest");
        let (a, _) = loop_phase(&exe, &args.config, &instance, args.phase)?;
        let c = cyclictest();
        rounds.push(WakeRound::of(&a, c));
    }
    let over_cyclic = |p: &Percentiles| cyclic.map(|c| ratio(p.p99, c.p99));
    let round_ratios: Option<Vec<f64>> = rounds
        .iter()
        .map(|r| r.cyclictest_p99_us.map(|c| ratio(r.loop_wake_p99_us, c)))
        .collect();
    let loop_ = LoopResult {
        wake_jitter_us: a.wake_jitter_us,
        wake_jitter_slept_us: a.wake_jitter_slept_us,
        state_to_command_us: a.state_to_command_us,
        deadline_misses: a.deadline_misses,
        ticks: a.ticks,
        plant_cpu_fraction: usage.cpu_s / args.phase,
    };
    let report = Report {
        rate_hz: cfg.rates.control_hz,
        phase_s: args.phase,
        sched_fifo_priority: cfg.runtime.sched_fifo_priority,
        ratios: Ratios {
            loop_wake_p99_over_cyclictest_p99: over_cyclic(&loop_.wake_jitter_slept_us),
            median_loop_wake_p99_over_cyclictest_p99: round_ratios.map(median),
            timer_p99_over_cyclictest_p99: over_cyclic(&timer.wake_jitter_slept_us),
            spin_p99_over_cyclictest_p99: over_cyclic(&timer_spin.wake_jitter_slept_us),
            state_to_command_p50_over_ipc_one_way_p50: ratio(
                loop_.state_to_command_us.p50,
                ipc.p50,
            ),
            spin_p99_over_timer_p99: ratio(
                timer_spin.wake_jitter_slept_us.p99,
                timer.wake_jitter_slept_us.p99,
            ),
        },
        timer,
        timer_spin,
        spin_margin_us: spin_us,
        loop_,
        ipc_floor: IpcFloor { one_way_us: ipc },
        cyclictest: cyclic.map(|latency_us| Cyclictest { latency_us }),
        cyclictest_missing,
        scheduling: obtained_scheduling(),
        rounds,
    };
    emit(&report, args.json, print_report)?;
    // What the report could not measure as asked, as an error with --strict.
    let mut missing = Vec::new();
    if let Some(why) = &report.cyclictest_missing {
        missing.push(format!("no OS floor: {why}"));
    }
    let asked = cfg.runtime.sched_fifo_priority;
    if asked > 0 && report.scheduling != format!("SCHED_FIFO {asked}") {
        missing.push(format!(
            "SCHED_FIFO {asked} was asked for and {} obtained",
            report.scheduling
        ));
    }
    if args.strict && !missing.is_empty() {
        return Err(DaemonError::Incomplete(format!(
            "--strict: {}",
            missing.join("; ")
        )));
    }
    Ok(())
}

fn print_report(r: &Report) {
    let row = |name: &str, p: &Percentiles| {
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {:.1} |",
            p.p50, p.p99, p.p999, p.max
        );
    };
    println!(
        "loop benchmark at {} Hz, {} s per phase, SCHED_FIFO priority {} asked for, {} obtained\n",
        r.rate_hz, r.phase_s, r.sched_fifo_priority, r.scheduling
    );
    println!("| µs | p50 | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|");
    row("timer wake jitter (sleep)", &r.timer.wake_jitter_slept_us);
    row(
        &format!("timer wake jitter (spin {} µs)", r.spin_margin_us),
        &r.timer_spin.wake_jitter_slept_us,
    );
    row("loop: plant wake jitter", &r.loop_.wake_jitter_slept_us);
    row(
        "loop: plant wake, caught-up ticks too",
        &r.loop_.wake_jitter_us,
    );
    row("loop: state to command", &r.loop_.state_to_command_us);
    row("IPC floor: event one-way", &r.ipc_floor.one_way_us);
    match &r.cyclictest {
        Some(c) => row("OS floor: cyclictest", &c.latency_us),
        None => println!(
            "| OS floor: cyclictest | none: {} | | | |",
            r.cyclictest_missing.as_deref().unwrap_or("no result")
        ),
    }
    println!(
        "\ndeadline misses {} of {} ticks; CPU: timer {:.1} %, spin timer {:.1} %, plant in the loop {:.1} %",
        r.loop_.deadline_misses,
        r.loop_.ticks,
        100.0 * r.timer.cpu_fraction,
        100.0 * r.timer_spin.cpu_fraction,
        100.0 * r.loop_.plant_cpu_fraction
    );
    let opt = |x: Option<f64>| x.map_or("n/a".into(), |v| format!("{v:.2}"));
    if r.rounds.len() > 1 {
        println!(
            "\n| round | loop wake p99 (µs) | cyclictest p99 (µs) | ratio | misses |\n|---|---:|---:|---:|---:|"
        );
        for (k, w) in r.rounds.iter().enumerate() {
            let c = w.cyclictest_p99_us;
            println!(
                "| {} | {:.1} | {} | {} | {} |",
                k + 1,
                w.loop_wake_p99_us,
                c.map_or("n/a".into(), |c| format!("{c:.1}")),
                opt(c.map(|c| ratio(w.loop_wake_p99_us, c))),
                w.deadline_misses
            );
        }
    }
    println!(
        "ratios: loop wake p99 / cyclictest p99 = {} (median of {} rounds {}; goal ≤ 1.1)",
        opt(r.ratios.loop_wake_p99_over_cyclictest_p99),
        r.rounds.len(),
        opt(r.ratios.median_loop_wake_p99_over_cyclictest_p99)
    );
    println!(
        "        timer p99 / cyclictest p99 = {}",
        opt(r.ratios.timer_p99_over_cyclictest_p99)
    );
    println!(
        "        spin timer p99 / cyclictest p99 = {} (goal < 1)",
        opt(r.ratios.spin_p99_over_cyclictest_p99)
    );
    println!(
        "        state-to-command p50 / IPC one-way p50 = {:.2} (goal ≤ 1.5)",
        r.ratios.state_to_command_p50_over_ipc_one_way_p50
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_histogram_is_parsed() {
        let text = "# Histogram\n000010 000002\n000012 000097\n000050 000000\n# Total: 000000100\n# Min Latencies: 00010\n# Max Latencies: 00250\n# Histogram Overflows: 00001\n";
        let p = parse_cyclictest(text).expect("parsed");
        assert_eq!((p.p50, p.p99, p.max), (12.0, 12.0, 250.0));
        assert!(parse_cyclictest("garbage").is_none());
    }

    /// For each of `pid`'s threads: its scheduling policy (field 41 of /proc/PID/task/TID/stat)
    /// and how often it has blocked (`voluntary_ctxt_switches`).
    fn threads(pid: u32) -> Vec<(u32, u64)> {
        let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
            return Vec::new();
        };
        tasks
            .filter_map(|t| {
                let dir = t.ok()?.path();
                let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
                // The fields after the parenthesised name, which may itself hold spaces.
                let policy = stat[stat.rfind(')')? + 2..]
                    .split(' ')
                    .nth(38)?
                    .parse()
                    .ok()?;
                let status = std::fs::read_to_string(dir.join("status")).ok()?;
                let blocked = status
                    .lines()
                    .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))?
                    .trim()
                    .parse()
                    .ok()?;
                Some((policy, blocked))
            })
            .collect()
    }

    /// Tests that need root (scripts/test.sh runs them as root with `-- --ignored needs_root::`).
    mod needs_root {
        use super::*;

        /// cyclictest runs its timer thread with the plant's policy: SCHED_OTHER at priority 0
        /// (its `-p` would make that FIFO 2), SCHED_FIFO otherwise. Needs cyclictest (`.ci/run`
        /// installs rt-tests) and, for FIFO, CAP_SYS_NICE: a `needs_root` test.
        #[test]
        #[ignore = "needs root: cyclictest (rt-tests) at SCHED_FIFO"]
        fn cyclictest_runs_with_the_plants_policy() {
            assert!(
                Command::new("cyclictest").arg("--help").output().is_ok(),
                "cyclictest not installed (apt-get install rt-tests)"
            );
            // Whether FIFO is permitted: try it on this thread, then restore the policy it had.
            // SAFETY: plain syscalls on the calling thread with valid sched_param pointers.
            let may_fifo = unsafe {
                let param = libc::sched_param { sched_priority: 1 };
                let before = libc::sched_getscheduler(0);
                let mut old = libc::sched_param { sched_priority: 0 };
                libc::sched_getparam(0, &mut old);
                let ok = libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0;
                libc::sched_setscheduler(0, before, &old);
                ok
            };
            assert!(may_fifo, "SCHED_FIFO is not permitted here");
            for (priority, want) in [(0, libc::SCHED_OTHER), (80, libc::SCHED_FIFO)] {
                let mut child = Command::new("cyclictest")
                    .args(["-q", "-i10000", "-l500"])
                    .args(cyclictest_policy_args(priority))
                    .stdout(std::process::Stdio::null())
                    .stderr(std::process::Stdio::null())
                    .spawn()
                    .expect("cyclictest starts");
                // The timer thread sets its policy before its first sleep: wait (bounded) until
                // both threads have slept a few times.
                let started = |t: &[(u32, u64)]| t.len() >= 2 && t.iter().all(|&(_, n)| n >= 3);
                let deadline = Instant::now() + Duration::from_secs(5);
                let mut seen = threads(child.id());
                while !started(&seen) && Instant::now() < deadline {
                    std::thread::yield_now();
                    seen = threads(child.id());
                }
                let _ = child.kill();
                let _ = child.wait();
                assert!(
                    started(&seen),
                    "cyclictest's timer thread never ran: {seen:?}"
                );
                let policies: Vec<u32> = seen.iter().map(|&(p, _)| p).collect();
                let timer = policies
                    .iter()
                    .filter(|&&p| p != libc::SCHED_OTHER as u32)
                    .count();
                match want {
                    libc::SCHED_OTHER => assert_eq!(timer, 0, "priority 0: {policies:?}"),
                    _ => assert_eq!(timer, 1, "priority {priority}: {policies:?}"),
                }
            }
        }
    }
}
