//! The `asv-plant` daemon: owns time. Real time: an absolute-deadline loop at the control rate
//! with physics substeps, commands taking effect at the first substep after their arrival, a
//! watchdog and a safe state. Lockstep: waits for the command answering each state.

use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::config::Config;
use asv_shared::daemon::notify_ready;
use asv_shared::ipc::{Events, Ipc, Pub, Sub, TopicSettings};
use asv_shared::messages::{
    EventCode, LoopStats, PlantMode, Severity, Source, ThrustCommand, VesselState, topic,
};
use asv_shared::model::Vec3;
use asv_shared::timing::{
    LoopWindow, apply_realtime, install_stop_handler, mono_ns, stop_requested, wait_until_ns,
    wall_ns,
};
use tracing::{info, warn};

use crate::{Health, Plant};

/// Options of `asv plant` / `asv-plant`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PlantArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Commands received but not yet in effect, oldest first (fixed capacity: no allocation).
struct Pending {
    cmds: [ThrustCommand; 16],
    len: usize,
}

impl Pending {
    fn push(&mut self, c: ThrustCommand) {
        if self.len == self.cmds.len() {
            self.cmds.copy_within(1.., 0);
            self.len -= 1;
        }
        self.cmds[self.len] = c;
        self.len += 1;
    }
    /// Removes and returns the newest command published at or before `t_ns`.
    fn take_due(&mut self, t_ns: u64) -> Option<ThrustCommand> {
        let due = self.cmds[..self.len]
            .iter()
            .take_while(|c| c.publish_ns <= t_ns)
            .count();
        if due == 0 {
            return None;
        }
        let newest = self.cmds[due - 1];
        self.cmds.copy_within(due..self.len, 0);
        self.len -= due;
        Some(newest)
    }
}

/// The plant daemon's IPC ports.
struct Ports {
    state: Pub<VesselState>,
    command: Sub<ThrustCommand>,
    events: Events,
    stats: Pub<LoopStats>,
}

fn finite(c: &ThrustCommand) -> bool {
    c.tau.iter().all(|x| x.is_finite())
}

/// Runs the plant for the configured duration or until SIGINT/SIGTERM.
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
    };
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
    notify_ready(&cfg.runtime.instance);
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
    outcome
}

fn publish_state(ports: &Ports, mut s: VesselState) -> Result<(), DaemonError> {
    s.publish_ns = mono_ns();
    s.publish_wall_ns = wall_ns();
    ports.state.send(s)?;
    Ok(())
}

fn run_lockstep(cfg: &Config, ports: &Ports) -> Result<(), DaemonError> {
    let mut plant = Plant::new(cfg);
    let mut tau_applied = Vec3::zeros();
    let mut cmd_seq = u64::MAX;
    let mut diverged_reported = false;
    for k in 0..cfg.control_steps() {
        let mut state = plant.state_message(k, tau_applied);
        state.cmd_seq = cmd_seq;
        let now = mono_ns();
        state.tick_target_ns = now;
        state.tick_wake_ns = now;
        publish_state(ports, state)?;
        // Wait for the answer; republish now and then so a controller that (re)joined late sees it.
        let mut last_publish = mono_ns();
        let cmd = loop {
            if stop_requested() {
                return Ok(());
            }
            let mut answer = None;
            while let Some(c) = ports.command.try_recv()? {
                if c.state_seq == k {
                    answer = Some(c);
                }
            }
            if let Some(c) = answer {
                break c;
            }
            ports.command.wait(Duration::from_millis(100))?;
            if mono_ns() - last_publish > 1_000_000_000 {
                warn!(seq = k, "no command yet; republishing the state");
                publish_state(ports, state)?;
                last_publish = mono_ns();
            }
        };
        match plant.set_thrust(Vec3::from(cmd.tau)) {
            Ok(applied) => {
                tau_applied = applied;
                cmd_seq = cmd.seq;
            }
            Err(e) => {
                ports
                    .events
                    .send(Severity::Error, EventCode::CommandRejected, &e.to_string())
            }
        }
        if plant.run_steps(cfg.substeps()) == Health::Diverged && !diverged_reported {
            diverged_reported = true;
            warn!(t = plant.t_s(), "plant state diverged");
            ports.events.send(
                Severity::Error,
                EventCode::Diverged,
                "state diverged; integration stopped",
            );
        }
    }
    Ok(())
}

fn run_realtime(cfg: &Config, ports: &Ports) -> Result<(), DaemonError> {
    let mut plant = Plant::new(cfg);
    let period_ns = (1e9 / cfg.rates.control_hz).round() as u64;
    let substeps = u64::from(cfg.substeps());
    let sub_ns = period_ns / substeps;
    let watchdog_ns = cfg.watchdog_ns();
    let spin_ns = cfg.runtime.spin_margin_us * 1000;
    let stats_every = ((cfg.runtime.stats_interval_s * cfg.rates.control_hz).round() as u64).max(1);
    let mut window = LoopWindow::with_capacity(stats_every as usize + 16);
    let mut stats = LoopStats {
        source: Source::Plant as u32,
        ..LoopStats::default()
    };

    let mut pending = Pending {
        cmds: [ThrustCommand::default(); 16],
        len: 0,
    };
    let mut cmd_seq = u64::MAX;
    let mut last_fresh_ns: Option<u64> = None;
    let mut mode = PlantMode::Running;
    let mut misses: u64 = 0;
    let mut overruns: u64 = 0;
    let start_ns = mono_ns() + period_ns;
    let mut prev_target = start_ns;

    for k in 0..cfg.control_steps() {
        let target = start_ns + k * period_ns;
        wait_until_ns(target, spin_ns);
        if stop_requested() {
            break;
        }
        let wake = mono_ns();
        if k > 0 {
            // Commands that arrived over the step just ended, in publish order.
            let mut answered = false;
            while let Some(c) = ports.command.try_recv()? {
                if !finite(&c) {
                    ports.events.send(
                        Severity::Error,
                        EventCode::CommandRejected,
                        "non-finite thrust command rejected; holding the last good one",
                    );
                    continue;
                }
                answered |= c.state_seq == k - 1 && c.publish_ns <= target;
                pending.push(c);
            }
            if !answered {
                misses += 1;
            }
            // Integrate [prev_target, target]: a command takes effect at the first substep
            // starting at or after its publication.
            for j in 0..substeps {
                let substep_start = prev_target + j * sub_ns;
                if let Some(c) = pending.take_due(substep_start) {
                    last_fresh_ns = Some(c.publish_ns);
                    if mode == PlantMode::Safe {
                        mode = PlantMode::Running;
                        ports.events.send(
                            Severity::Info,
                            EventCode::SafeStateLeft,
                            "fresh commands again; leaving the safe state",
                        );
                    }
                    if mode == PlantMode::Running && plant.set_thrust(Vec3::from(c.tau)).is_ok() {
                        cmd_seq = c.seq;
                    }
                }
                let stale =
                    last_fresh_ns.is_none_or(|t| substep_start.saturating_sub(t) > watchdog_ns);
                let waited = substep_start.saturating_sub(start_ns) > watchdog_ns;
                if mode == PlantMode::Running && stale && waited {
                    mode = PlantMode::Safe;
                    let _ = plant.set_thrust(Vec3::zeros());
                    ports.events.send(
                        Severity::Warning,
                        EventCode::SafeStateEntered,
                        "no fresh command within the watchdog time; thrust zeroed",
                    );
                }
                if plant.step() == Health::Diverged && mode != PlantMode::Diverged {
                    mode = PlantMode::Diverged;
                    let _ = plant.set_thrust(Vec3::zeros());
                    ports.events.send(
                        Severity::Error,
                        EventCode::Diverged,
                        "state diverged; integration stopped",
                    );
                }
            }
        }
        let mut state = plant.state_message(k, plant.thrust());
        state.cmd_seq = cmd_seq;
        state.mode = mode as u32;
        state.deadline_misses = misses.min(u64::from(u32::MAX)) as u32;
        state.tick_target_ns = target;
        state.tick_wake_ns = wake;
        publish_state(ports, state)?;
        prev_target = target;

        let end = mono_ns();
        if end > target + period_ns {
            overruns += 1;
        }
        window.record(wake, wake.saturating_sub(target), end - wake);
        if (k + 1) % stats_every == 0 {
            window.report(&mut stats, end);
            stats.deadline_misses = misses;
            stats.overruns = overruns;
            ports.stats.send(stats)?;
        }
    }
    // The last, partial window: the totals of the run are in it.
    window.report(&mut stats, mono_ns());
    stats.deadline_misses = misses;
    stats.overruns = overruns;
    ports.stats.send(stats)?;
    Ok(())
}
