//! The `asv-controller` daemon: event-driven. Blocks on the state notification, computes the
//! configured law, publishes the command (then the reference). Reports plant silence and, when
//! the plant restarts (its sequence goes back), resets the super-twisting integrator.

use asv_shared::operator::SettingsWire;
use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::ipc::{Events, Ipc, IpcError, Sub, TopicSettings};
use asv_shared::messages::{
    Event, EventCode, LoopStats, ReferenceMsg, SettingsMsg, Severity, Source, ThrustCommand,
    VesselState, topic,
};
use asv_shared::notify::Heartbeat;
use asv_shared::operator::Settings;
use asv_shared::timing::{
    LoopWindow, ReportLimiter, apply_realtime, install_stop_handler, mono_ns, stop_requested,
    wall_ns,
};
use tracing::{info, warn};

use crate::{Controller, Envelope, Refusal};

/// Refused states are reported at most this often, with a count.
const REFUSAL_REPORT_INTERVAL_NS: u64 = 1_000_000_000;
/// QP fallbacks are reported at most this often, with a count.
const FALLBACK_REPORT_INTERVAL_NS: u64 = 1_000_000_000;

/// Options of `asv controller` / `asv-controller`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ControllerArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Runs the controller until SIGINT/SIGTERM.
pub fn run(args: &ControllerArgs) -> Result<(), DaemonError> {
    let cfg = args.config.load()?;
    install_stop_handler();
    let ipc = Ipc::open_exclusive(
        &cfg.runtime.instance,
        "controller",
        TopicSettings::for_runtime(&cfg.runtime),
    )?;
    let states = ipc.subscriber::<VesselState>(topic::STATE, 64)?;
    let commands = ipc.publisher::<ThrustCommand>(topic::COMMAND)?;
    let references = ipc.publisher::<ReferenceMsg>(topic::REFERENCE)?;
    let events = Events::open(&ipc, Source::Controller)?;
    let stats_pub = ipc.publisher::<LoopStats>(topic::LOOP_STATS)?;
    // The plant's current settings (history 1: the newest arrives at once after a restart).
    let settings_sub = ipc.subscriber::<SettingsMsg>(topic::SETTINGS, 4)?;
    // The plant announces a stop (its run finished, or a signal): a plant that stopped is not
    // a plant gone silent.
    let event_sub = ipc.subscriber::<Event>(topic::EVENTS, 16)?;
    for w in apply_realtime(&cfg.runtime) {
        warn!("{w}");
        events.send(Severity::Warning, EventCode::RealtimeSetup, &w);
    }
    let mut controller = Controller::real_time(&cfg);
    info!(instance = %cfg.runtime.instance, law = %controller.law(), "controller started");
    events.send(
        Severity::Info,
        EventCode::Started,
        &format!("controller started ({})", controller.law()),
    );
    let heartbeat = Heartbeat::from_env(
        &format!("controller running ({})", controller.law()),
        &cfg.runtime.instance,
    )?;

    let silence = Duration::from_secs_f64(cfg.silence_timeout_s());
    // Waits are cut to the watchdog's ping interval, so a silent plant does not look like a
    // hung controller (the silence check compares clock readings, not wake-ups).
    let wait = heartbeat
        .ping_interval_ns()
        .map_or(silence, |ns| silence.min(Duration::from_nanos(ns)));
    let stats_ns = (cfg.runtime.stats_interval_s * 1e9) as u64;
    let mut window = LoopWindow::with_capacity(
        (cfg.runtime.stats_interval_s * cfg.rates.control_hz * 4.0) as usize + 64,
    );
    let mut stats = LoopStats {
        source: Source::Controller as u32,
        ..LoopStats::default()
    };
    let mut next_stats_ns = mono_ns() + stats_ns;
    // The last state answered: (seq, tick_target_ns). A state with the same pair is a repeat
    // (a lockstep plant republishes while it waits); a lower seq, or the same seq with another
    // deadline, is a plant that restarted.
    let mut last: Option<(u64, u64)> = None;
    let mut last_state_ns = mono_ns();
    // The plant's stamp on the last state answered, and on its last announced stop.
    let mut last_state_publish_ns = 0;
    let mut plant_stopped_ns: Option<u64> = None;
    let mut silent = false;
    let mut cmd_seq: u64 = 0;
    let envelope = Envelope::from_config(&cfg);
    let mut refusals = ReportLimiter::new(REFUSAL_REPORT_INTERVAL_NS);
    let mut refused_total: u64 = 0;
    let mut settings = Settings::from_config(&cfg);
    let mut new_settings: Option<Settings> = None;
    let mut settings_refusals = ReportLimiter::new(REFUSAL_REPORT_INTERVAL_NS);
    let period_s = cfg.control_period_s();
    let mut fallback_reports = ReportLimiter::new(FALLBACK_REPORT_INTERVAL_NS);
    let mut fallbacks_seen: u64 = 0;

    while !stop_requested() {
        let woke = states.wait(wait)?;
        // Taken as they come: a stopped plant's samples may vanish with it.
        if let Some(at) = plant_stop(&event_sub)? {
            plant_stopped_ns = Some(at);
        }
        // After the wake: settings published before a state (a lockstep plant playing its
        // script) are adopted at that state.
        while let Some(m) = settings_sub.try_recv()? {
            match Settings::decode(&m, &cfg.controller, period_s) {
                Ok(s) if s.seq != settings.seq => new_settings = Some(s),
                Ok(_) => {}
                Err(why) => {
                    let what = format_args!("settings {} refused: {why}", m.seq);
                    let (severity, code) = (Severity::Error, EventCode::StateRejected);
                    events.send_limited(&mut settings_refusals, mono_ns(), severity, code, &what);
                }
            }
        }
        // Answer the newest state only: older ones are stale (in lockstep there is only one).
        let mut newest = None;
        while let Some(s) = states.try_recv()? {
            newest = Some(s);
        }
        let now = mono_ns();
        if let Some(state) = newest.filter(|s| last != Some((s.seq, s.tick_target_ns))) {
            let recv_ns = now;
            let input = controller.observe(&state);
            // Nothing the law cannot act on reaches it: no command for such a state, so a
            // plant sending them meets its own watchdog.
            let refusal = 'answer: {
                if let Err(why) = envelope.check(&input) {
                    break 'answer Some(why);
                }
                if last.is_some_and(|(prev, _)| state.seq <= prev) {
                    controller.reset();
                    warn!(seq = state.seq, "plant restarted; integrator reset");
                    events.send(
                        Severity::Warning,
                        EventCode::PlantRestarted,
                        "plant sequence went back: plant restarted, integrator reset",
                    );
                }
                if silent {
                    silent = false;
                    info!("plant states again");
                    events.send(
                        Severity::Info,
                        EventCode::PlantResumed,
                        "plant states arriving again",
                    );
                }
                controller.set_mode(state.mode);
                if let Some(s) = new_settings.take() {
                    controller.adopt(&s, &input);
                    info!(seq = s.seq, law = %s.controller.law, "operator settings adopted");
                    settings = s;
                }
                let t0 = mono_ns();
                let out = controller.step(&input);
                let t1 = mono_ns();
                if !out.tau.iter().all(|x| x.is_finite()) {
                    // Cannot happen for a state in the envelope; never sent, and the law's state,
                    // which may hold the same values, is forgotten.
                    controller.reset();
                    break 'answer Some(Refusal::NonFiniteThrust);
                }
                let mut cmd = controller.command_message(&out, cmd_seq, state.seq, state.t);
                cmd.recv_ns = recv_ns;
                cmd.compute_ns = t1 - t0;
                cmd.publish_ns = mono_ns();
                cmd.publish_wall_ns = wall_ns();
                commands.send(cmd)?;
                if out.qp_fallbacks > fallbacks_seen {
                    fallbacks_seen = out.qp_fallbacks;
                    let status = crate::qp::QpStatus::from_u32(cmd.qp_status)
                        .map_or("unknown", crate::qp::QpStatus::name);
                    let what = format_args!(
                        "state {}: QP {status} after {} iterations, {} ns; clipped \
                         unconstrained law applied ({} fallbacks so far)",
                        state.seq, cmd.qp_iterations, cmd.qp_solve_ns, out.qp_fallbacks
                    );
                    let (severity, code) = (Severity::Warning, EventCode::QpFallback);
                    events.send_limited(&mut fallback_reports, now, severity, code, &what);
                }
                references.send(ReferenceMsg {
                    publish_ns: mono_ns(),
                    publish_wall_ns: wall_ns(),
                    ..Controller::reference_message(&out, state.seq, state.t)
                })?;
                cmd_seq += 1;
                last = Some((state.seq, state.tick_target_ns));
                last_state_ns = now;
                last_state_publish_ns = state.publish_ns;
                window.record(recv_ns, 0, mono_ns() - recv_ns);
                None
            };
            if let Some(why) = refusal {
                refused_total += 1;
                let what = format_args!("state {} refused, no command: {why}", state.seq);
                let (severity, code) = (Severity::Error, EventCode::StateRejected);
                events.send_limited(&mut refusals, now, severity, code, &what);
            }
        } else if !woke
            && !silent
            && last.is_some()
            && now - last_state_ns > silence.as_nanos() as u64
        {
            silent = true;
            if plant_stopped_ns.is_some_and(|at| at >= last_state_publish_ns) {
                info!("the plant stopped after its last state");
            } else {
                warn!("no plant state for {:?}", silence);
                events.send(
                    Severity::Warning,
                    EventCode::PlantSilent,
                    "plant silent: no state within the silence timeout",
                );
            }
        }
        if now >= next_stats_ns {
            next_stats_ns = now + stats_ns;
            window.report(&mut stats, now);
            stats_pub.send(stats)?;
        }
        heartbeat.beat(now);
    }
    // The last, partial window of statistics.
    window.report(&mut stats, mono_ns());
    stats_pub.send(stats)?;
    if refused_total > 0 {
        warn!(refused_total, "states refused over the run");
    }
    if fallbacks_seen > 0 {
        warn!(
            qp_fallbacks = fallbacks_seen,
            "QP steps fell back to the clipped unconstrained law over the run"
        );
    }
    info!("controller stopped by signal");
    events.send(Severity::Info, EventCode::Stopped, "controller stopped");
    heartbeat.stopping();
    Ok(())
}

/// The stamp (CLOCK_MONOTONIC) of the newest stop the plant announced (event `Stopped`) among
/// the queued events, which it takes.
fn plant_stop(events: &Sub<Event>) -> Result<Option<u64>, IpcError> {
    let (mut stopped, mut any) = (None, false);
    while let Some(e) = events.try_recv()? {
        any = true;
        if e.source == Source::Plant as u32 && e.code == EventCode::Stopped as u32 {
            stopped = Some(e.stamp_ns);
        }
    }
    // Their wake-ups too (only then: no system call in a tick without events).
    if any {
        events.drain_wakeups()?;
    }
    Ok(stopped)
}
