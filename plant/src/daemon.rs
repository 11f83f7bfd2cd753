//! The `asv-plant` daemon: owns time, and adapts the pure parts to IPC and the clock. Real time:
//! an absolute-deadline loop at the control rate, commands stamped on receipt and handed to the
//! [`Supervisor`] (freshness, watchdog, modes), physics substeps, the state published. Lockstep:
//! the [`LockstepPlant`] stepper, waiting for the command answering each state.

use std::cell::Cell;
use std::sync::Arc;
use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::config::Config;
use asv_shared::ipc::{Events, Ipc, Pub, Sub, TopicSettings};
use asv_shared::messages::{
    EventCode, LoopStats, PlantMode, Severity, Source, ThrustCommand, VesselState, topic,
};
use asv_shared::notify::Heartbeat;
use asv_shared::timing::{
    LoopWindow, ReportLimiter, apply_realtime, install_stop_handler, mono_ns, stop_requested,
    wait_until_ns, wall_ns,
};
use tracing::{info, warn};

use crate::Plant;
use crate::lockstep::LockstepPlant;
use crate::operator::{LoopLink, OperatorServer};
use crate::supervisor::{Cause, Supervisor, SupervisorSettings, Transition};

/// Options of `asv plant` / `asv-plant`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PlantArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The plant daemon's IPC ports.
struct Ports {
    state: Pub<VesselState>,
    command: Sub<ThrustCommand>,
    events: Events,
    stats: Pub<LoopStats>,
    /// Rejected commands are reported at most once a second, with a count.
    rejections: Cell<ReportLimiter>,
    /// The loop's side of the operator server.
    link: Arc<LoopLink>,
    /// Readiness and watchdog pings to the supervisor, beaten once a loop iteration.
    heartbeat: Heartbeat,
}

impl Ports {
    /// One rate-limited `CommandRejected` event.
    fn report_rejection(&self, now_ns: u64, why: &dyn std::fmt::Display) {
        self.link.fault(EventCode::CommandRejected, now_ns);
        let mut limiter = self.rejections.get();
        let (severity, code) = (Severity::Error, EventCode::CommandRejected);
        self.events
            .send_limited(&mut limiter, now_ns, severity, code, why);
        self.rejections.set(limiter);
    }
}

/// Runs the plant for the configured duration (0: until stopped) or until SIGINT/SIGTERM.
pub fn run(args: &PlantArgs) -> Result<(), DaemonError> {
    let cfg = args.config.load()?;
    install_stop_handler();
    let ipc = Ipc::open_exclusive(
        &cfg.runtime.instance,
        "plant",
        TopicSettings::for_runtime(&cfg.runtime),
    )?;
    let ports = Ports {
        state: ipc.publisher(topic::STATE)?,
        command: ipc.subscriber(topic::COMMAND, 64)?,
        events: Events::open(&ipc, Source::Plant)?,
        stats: ipc.publisher(topic::LOOP_STATS)?,
        rejections: Cell::new(ReportLimiter::new(1_000_000_000)),
        link: Arc::new(LoopLink::new(!cfg.runtime.lockstep)),
        heartbeat: Heartbeat::from_env("plant running", &cfg.runtime.instance)?,
    };
    let _operator = OperatorServer::start(&cfg, ports.link.clone(), mono_ns())?;
    for w in apply_realtime(&cfg.runtime) {
        warn!("{w}");
        ports
            .events
            .send(Severity::Warning, EventCode::RealtimeSetup, &w);
    }
    let mode = if cfg.runtime.lockstep {
        "lockstep"
    } else {
        "real time"
    };
    info!(instance = %cfg.runtime.instance, mode, rate_hz = cfg.rates.control_hz, duration_s = cfg.duration_s, "plant started");
    ports.events.send(
        Severity::Info,
        EventCode::Started,
        &format!("plant started ({mode})"),
    );
    let outcome = if cfg.runtime.lockstep {
        run_lockstep(&cfg, &ports)
    } else {
        run_realtime(&cfg, &ports)
    };
    let text = match &outcome {
        Ok(()) if stop_requested() => "plant stopped by signal",
        Ok(()) => "plant finished its run",
        Err(_) => "plant failed",
    };
    info!("{text}");
    ports.events.send(Severity::Info, EventCode::Stopped, text);
    if outcome.is_ok() {
        ports.heartbeat.stopping();
    }
    outcome
}

fn publish_state(ports: &Ports, mut s: VesselState) -> Result<(), DaemonError> {
    s.publish_ns = mono_ns();
    s.publish_wall_ns = wall_ns();
    ports.state.send(s)?;
    Ok(())
}

fn run_lockstep(cfg: &Config, ports: &Ports) -> Result<(), DaemonError> {
    let mut plant = LockstepPlant::new(cfg);
    let mut seen_request = 0;
    while !plant.finished() {
        if !play_script_lockstep(ports, &mut plant, &mut seen_request)? {
            return Ok(());
        }
        let mut state = plant.state();
        let mode = PlantMode::from_u32(state.mode).unwrap_or(PlantMode::Auto);
        ports.link.publish_tick(mode, 0);
        let now = mono_ns();
        state.tick_target_ns = now;
        state.tick_wake_ns = now;
        publish_state(ports, state)?;
        let Some(cmd) = wait_for_answer(ports, &state)? else {
            return Ok(());
        };
        let step = plant.answer(&cmd);
        if let Some(e) = step.rejected {
            ports.report_rejection(mono_ns(), &e);
        }
        if step.newly_diverged {
            warn!(seq = state.seq, "plant state diverged");
            ports.link.fault(EventCode::Diverged, mono_ns());
            ports.link.publish_tick(PlantMode::Diverged, 0);
            ports.events.send(
                Severity::Error,
                EventCode::Diverged,
                "state diverged; integration stopped",
            );
        }
    }
    Ok(())
}

/// Publishes the tick's plant time and, when a scripted request is due, waits until the operator
/// server has played it (settings published before the state; a mode handed to `plant`), as
/// `asv sim` plays the script at the same tick. `false` when a stop was requested.
fn play_script_lockstep(
    ports: &Ports,
    plant: &mut LockstepPlant,
    seen_request: &mut u64,
) -> Result<bool, DaemonError> {
    let t_s = plant.t_s();
    ports.link.publish_time(t_s, mono_ns());
    let deadline = mono_ns() + SCRIPT_TIMEOUT_NS;
    while ports.link.script_pending(t_s) {
        if let Some(r) = ports.link.poll(seen_request) {
            plant.set_mode(r.mode);
            let mode = PlantMode::from_u32(plant.state().mode).unwrap_or(PlantMode::Auto);
            ports.link.publish_tick(mode, 0);
            ports.link.took(r.number);
        }
        if stop_requested() {
            return Ok(false);
        }
        if mono_ns() > deadline {
            return Err(DaemonError::Io {
                what: format!("playing the [[operator]] script at t = {t_s} s"),
                source: std::io::Error::other("the operator server did not play it"),
            });
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    Ok(true)
}

/// How long a lockstep tick waits for the operator server to play a due scripted request.
const SCRIPT_TIMEOUT_NS: u64 = 5_000_000_000;

/// Waits for the command answering `state`, republishing the state now and then so that a
/// controller that (re)joined late sees it. `None` when a stop was requested.
fn wait_for_answer(
    ports: &Ports,
    state: &VesselState,
) -> Result<Option<ThrustCommand>, DaemonError> {
    let mut last_publish = mono_ns();
    loop {
        if stop_requested() {
            return Ok(None);
        }
        ports.heartbeat.beat(mono_ns());
        let mut answer = None;
        while let Some(c) = ports.command.try_recv()? {
            if c.state_seq == state.seq {
                answer = Some(c);
            }
        }
        if answer.is_some() {
            return Ok(answer);
        }
        ports.command.wait(Duration::from_millis(100))?;
        if mono_ns() - last_publish > 1_000_000_000 {
            warn!(seq = state.seq, "no command yet; republishing the state");
            publish_state(ports, *state)?;
            last_publish = mono_ns();
        }
    }
}

/// Publishes the event for a supervisor's mode transition (formatted in place: no allocation).
fn report(ports: &Ports, t: Transition) {
    let (severity, code, text) = match t.cause {
        Cause::WatchdogExpired => (
            Severity::Warning,
            EventCode::SafeStateEntered,
            "no fresh command within the watchdog time; thrust zeroed",
        ),
        Cause::FreshCommand => (
            Severity::Info,
            EventCode::SafeStateLeft,
            "fresh commands again; leaving the safe state",
        ),
        Cause::Diverged => (
            Severity::Error,
            EventCode::Diverged,
            "state diverged; integration stopped",
        ),
        Cause::Operator => (Severity::Warning, EventCode::OperatorMode, "operator"),
    };
    if matches!(t.cause, Cause::WatchdogExpired | Cause::Diverged) {
        ports.link.fault(code, t.at_ns);
    }
    let (from, to) = (t.from.name(), t.to.name());
    ports
        .events
        .send_fmt(severity, code, format_args!("{text} ({from} -> {to})"));
    // Rare (a transition), so also to stderr: the journal then has the safe state at warning
    // and divergence at error priority.
    match severity {
        Severity::Error => tracing::error!(from, to, "{text}"),
        Severity::Warning => warn!(from, to, "{text}"),
        _ => info!(from, to, "{text}"),
    }
}

/// Receives every queued command, stamping it `recv_ns`; refused ones become events.
fn receive_commands(
    ports: &Ports,
    supervisor: &mut Supervisor,
    recv_ns: u64,
) -> Result<(), DaemonError> {
    while let Some(c) = ports.command.try_recv()? {
        match supervisor.receive(&c, recv_ns) {
            Ok(()) => ports.link.command_received(c.controller_id, recv_ns),
            Err(e) => ports.report_rejection(recv_ns, &e),
        }
    }
    Ok(())
}

/// Receives commands as they arrive until `until_ns` (or a stop), each stamped on arrival,
/// or until state `awaiting` is answered: the rest of the period is left to the timer, so a
/// flood of commands (refused ones, or another process's) costs one drain at the tick rather
/// than a wake-up each. Commands after the answer are stamped at the tick's wake.
fn receive_until(
    ports: &Ports,
    supervisor: &mut Supervisor,
    until_ns: u64,
    awaiting: Option<u64>,
) -> Result<(), DaemonError> {
    loop {
        let now = mono_ns();
        receive_commands(ports, supervisor, now)?;
        let answered = awaiting.is_some_and(|seq| supervisor.answered(seq));
        if answered || now >= until_ns || stop_requested() {
            return Ok(());
        }
        ports.command.wait_until_ns(until_ns)?;
    }
}

fn run_realtime(cfg: &Config, ports: &Ports) -> Result<(), DaemonError> {
    let mut plant = Plant::new(cfg);
    let settings = SupervisorSettings::from_config(cfg);
    let period_ns = settings.period_ns;
    let spin_ns = cfg.runtime.spin_margin_us * 1000;
    let stats_every = ((cfg.runtime.stats_interval_s * cfg.rates.control_hz).round() as u64).max(1);
    let mut window = LoopWindow::with_capacity(stats_every as usize + 16);
    let mut stats = LoopStats {
        source: Source::Plant as u32,
        ..LoopStats::default()
    };
    let mut overruns: u64 = 0;
    let start_ns = mono_ns() + period_ns;
    let mut supervisor = Supervisor::new(settings, start_ns);
    let mut seen_request = 0;
    // The operator request in the supervisor whose mode has not taken effect yet: the server
    // answers only once the status shows it.
    let mut untaken: Option<u64> = None;
    // duration_s = 0: until stopped.
    let steps = match cfg.control_steps() {
        0 => u64::MAX,
        n => n,
    };

    for k in 0..steps {
        let target = start_ns + k * period_ns;
        // Commands are stamped on receipt, so the plant receives them as they arrive during the
        // period: it waits on the command notification with the tick as its deadline
        // (`Sub::wait_until_ns`: `ppoll` on the listener's descriptor, a high-resolution
        // timeout), receiving and stamping each on arrival — two wake-ups a period, the answer
        // and the tick. With a spin margin it stops waiting that much earlier and spins the
        // rest. Commands found at the tick's wake are stamped with the wake time: they take
        // effect from the next period on, and one that answered the previous state counts as a
        // deadline miss (the plant cannot tell that it arrived before the deadline). Once the
        // previous state is answered it stops waking on commands until the tick.
        let awaiting = k.checked_sub(1);
        receive_until(
            ports,
            &mut supervisor,
            target.saturating_sub(spin_ns),
            awaiting,
        )?;
        wait_until_ns(target, spin_ns);
        if stop_requested() {
            break;
        }
        let wake = mono_ns();
        receive_commands(ports, &mut supervisor, wake)?;
        if let Some(r) = ports.link.poll(&mut seen_request) {
            supervisor.request_mode(r.mode, r.recv_ns);
            untaken = Some(r.number);
        }
        supervisor.tick(k, target, &mut plant, |t| report(ports, t));
        ports
            .link
            .publish_tick(supervisor.mode(), supervisor.deadline_misses());
        ports.link.publish_time(plant.t_s(), target);
        if !supervisor.mode_request_pending()
            && let Some(number) = untaken.take()
        {
            ports.link.took(number);
        }
        plant.sample_sensors(k);
        let mut state = plant.state_message(k, plant.thrust());
        supervisor.annotate(&mut state);
        state.tick_target_ns = target;
        state.tick_wake_ns = wake;
        publish_state(ports, state)?;

        let end = mono_ns();
        ports.heartbeat.beat(end);
        if end > target + period_ns {
            overruns += 1;
        }
        window.record(wake, wake.saturating_sub(target), end - wake);
        if (k + 1) % stats_every == 0 {
            send_stats(ports, &mut window, &mut stats, &supervisor, overruns, end)?;
        }
    }
    // The last, partial window: the totals of the run are in it.
    send_stats(
        ports,
        &mut window,
        &mut stats,
        &supervisor,
        overruns,
        mono_ns(),
    )
}

fn send_stats(
    ports: &Ports,
    window: &mut LoopWindow,
    stats: &mut LoopStats,
    supervisor: &Supervisor,
    overruns: u64,
    stamp_ns: u64,
) -> Result<(), DaemonError> {
    window.report(stats, stamp_ns);
    stats.deadline_misses = supervisor.deadline_misses();
    stats.overruns = overruns;
    ports.stats.send(*stats)?;
    Ok(())
}
