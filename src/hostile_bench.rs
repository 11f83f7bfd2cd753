//! `asv bench hostile`: what a flood of hostile messages costs the control loop. Rounds
//! alternate a quiet phase with a flooded one, each a real controller and plant in real time;
//! in a flooded phase this process publishes invalid commands to the plant and invalid states
//! to the controller (NaN and infinite values, seq 0, stamps in the future, states outside the
//! envelope) at a bounded rate. The report gives each phase's deadline misses and wake jitter,
//! the flooded/quiet ratios (median over rounds), and how many rejection events each daemon
//! raised for how many hostile messages (at most one a second each, by design).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{Event, EventCode, Source, ThrustCommand, VesselState, topic};
use serde::Serialize;

use crate::bench::{
    ChildUsage, FOREIGN_CONTROLLER_ID, FOREIGN_WAKE_NS, check_phase, emit, loop_phase, median,
};
use crate::gateway_bench::{LoopFigures, loop_figures};

#[derive(Debug, Clone, clap::Args)]
pub struct HostileBenchArgs {
    /// Scenario config of the loop (its rate and real-time settings)
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Length of each phase (s)
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub phase: f64,
    /// Quiet/flooded pairs
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub rounds: u32,
    /// Hostile commands and hostile states published per second each in a flooded phase
    #[arg(long, default_value_t = 1000.0, value_name = "HZ")]
    pub flood_hz: f64,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

/// A command the plant must refuse: a NaN or infinite thrust component, every fifth with seq
/// 0, every seventh stamped in the future. Its controller id is no law's.
pub fn hostile_command(i: u64) -> ThrustCommand {
    let mut tau = [0.0; 3];
    tau[(i % 3) as usize] = if i.is_multiple_of(2) {
        f64::NAN
    } else {
        f64::INFINITY
    };
    ThrustCommand {
        seq: if i.is_multiple_of(5) { 0 } else { i },
        state_seq: i,
        controller_id: FOREIGN_CONTROLLER_ID,
        tau,
        publish_ns: if i.is_multiple_of(7) { u64::MAX } else { i },
        ..ThrustCommand::default()
    }
}

/// A state the controller must refuse: a NaN heading, an infinite surge speed or a speed of
/// 1 km/s in turn, every fifth with seq 0. Its wake stamp is no plant's.
pub fn hostile_state(i: u64) -> VesselState {
    let mut s = VesselState {
        seq: if i.is_multiple_of(5) { 0 } else { 1 << 40 | i },
        tick_target_ns: i,
        tick_wake_ns: FOREIGN_WAKE_NS,
        ..VesselState::default()
    };
    match i % 3 {
        0 => s.eta[2] = f64::NAN,
        1 => s.nu[0] = f64::NEG_INFINITY,
        _ => s.nu = [1e3, 0.0, 0.0],
    }
    s
}

/// The hostile side of a flooded phase.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FloodFigures {
    /// Hostile commands sent (as many hostile states).
    pub sent: u64,
    pub flood_s: f64,
    /// The plant's `CommandRejected` and the controller's `StateRejected` events.
    pub command_rejected_events: usize,
    pub state_rejected_events: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct Round {
    pub quiet: LoopFigures,
    pub flooded: LoopFigures,
    pub flood: FloodFigures,
    /// How often the plant blocked per tick (voluntary context switches over ticks): about
    /// two, the answer and the tick, when a flood does not wake it.
    pub plant_blocked_per_tick_quiet: f64,
    pub plant_blocked_per_tick_flooded: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct HostileReport {
    pub rate_hz: f64,
    pub phase_s: f64,
    pub flood_hz: f64,
    pub rounds: Vec<Round>,
    /// Medians over the rounds: flooded / quiet wake p99, flooded − quiet deadline misses.
    pub median_wake_p99_ratio: f64,
    pub median_deadline_miss_difference: f64,
}

/// Publishes hostile commands and states into `instance` at `hz` each until `stop` (or
/// `hard`), counting the rejection events as they come (a publisher's samples go with it when
/// its process ends, so they are taken while the daemons run).
fn flood(
    instance: &str,
    hz: f64,
    stop: &AtomicBool,
    hard: Instant,
) -> Result<FloodFigures, DaemonError> {
    let ipc = Ipc::open(instance, "bench-hostile", TopicSettings::real_time())?;
    let commands = ipc.publisher::<ThrustCommand>(topic::COMMAND)?;
    let states = ipc.publisher::<VesselState>(topic::STATE)?;
    let events = ipc.subscriber::<Event>(topic::EVENTS, 1024)?;
    let start = Instant::now();
    let mut f = FloodFigures {
        sent: 0,
        flood_s: 0.0,
        command_rejected_events: 0,
        state_rejected_events: 0,
    };
    while !stop.load(Ordering::Relaxed) && Instant::now() < hard {
        commands.send(hostile_command(f.sent))?;
        states.send(hostile_state(f.sent))?;
        f.sent += 1;
        while let Some(e) = events.try_recv()? {
            let is = |source: Source, code: EventCode| {
                e.source == source as u32 && e.code == code as u32
            };
            f.command_rejected_events += usize::from(is(Source::Plant, EventCode::CommandRejected));
            f.state_rejected_events +=
                usize::from(is(Source::Controller, EventCode::StateRejected));
        }
        // Paced on absolute deadlines; behind schedule it sends at once.
        let due = start + Duration::from_secs_f64(f.sent as f64 / hz);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    f.flood_s = start.elapsed().as_secs_f64();
    Ok(f)
}

fn flooded_phase(
    args: &HostileBenchArgs,
    exe: &std::path::Path,
    instance: &str,
) -> Result<(LoopFigures, f64, FloodFigures), DaemonError> {
    let stop = AtomicBool::new(false);
    let hard = Instant::now() + Duration::from_secs_f64(args.phase + 60.0);
    let (analysis, flood) = std::thread::scope(|s| {
        let flooder = s.spawn(|| flood(instance, args.flood_hz, &stop, hard));
        let analysis = loop_phase(exe, &args.config, instance, args.phase);
        stop.store(true, Ordering::Relaxed);
        let flood = flooder
            .join()
            .unwrap_or_else(|_| Err(DaemonError::Usage("the flood thread panicked".into())));
        (analysis, flood)
    });
    let (analysis, usage) = analysis?;
    Ok((
        loop_figures(&analysis),
        blocked_per_tick(&analysis, usage),
        flood?,
    ))
}

fn blocked_per_tick(a: &crate::log::LoopAnalysis, usage: ChildUsage) -> f64 {
    usage.blocked as f64 / a.ticks.max(1) as f64
}

pub fn run(args: &HostileBenchArgs) -> Result<(), DaemonError> {
    let cfg = args.config.load()?;
    check_phase(args.phase)?;
    if !(1..=100).contains(&args.rounds) {
        return Err(DaemonError::Usage("--rounds must be 1–100".into()));
    }
    if !(args.flood_hz.is_finite() && (1.0..=100_000.0).contains(&args.flood_hz)) {
        return Err(DaemonError::Usage(format!(
            "--flood-hz must be 1–100000, not {}",
            args.flood_hz
        )));
    }
    asv_shared::timing::install_stop_handler();
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("locating the asv executable", e))?;
    let instance = format!("bench-hostile-{}", std::process::id());
    let mut rounds = Vec::new();
    for round in 1..=args.rounds {
        tracing::info!("round {round}: quiet phase, {} s", args.phase);
        let (quiet, quiet_usage) = loop_phase(&exe, &args.config, &instance, args.phase)?;
        tracing::info!(
            "round {round}: flooded phase, {} hostile commands and states a second",
            args.flood_hz
        );
        let (flooded, flooded_blocked, flood) = flooded_phase(args, &exe, &instance)?;
        rounds.push(Round {
            quiet: loop_figures(&quiet),
            flooded,
            flood,
            plant_blocked_per_tick_quiet: blocked_per_tick(&quiet, quiet_usage),
            plant_blocked_per_tick_flooded: flooded_blocked,
        });
    }
    let of = |f: &dyn Fn(&Round) -> f64| median(rounds.iter().map(f).collect());
    let report = HostileReport {
        rate_hz: cfg.rates.control_hz,
        phase_s: args.phase,
        flood_hz: args.flood_hz,
        median_wake_p99_ratio: of(&|r| r.flooded.wake_jitter_p99_us / r.quiet.wake_jitter_p99_us),
        median_deadline_miss_difference: of(&|r| {
            r.flooded.deadline_misses as f64 - r.quiet.deadline_misses as f64
        }),
        rounds,
    };
    emit(&report, args.json, print_report)
}

fn print_report(r: &HostileReport) {
    println!(
        "hostile messages: {} bad commands + {} bad states a second, {} s phases at {} Hz\n",
        r.flood_hz, r.flood_hz, r.phase_s, r.rate_hz
    );
    println!(
        "| round | misses quiet | misses flooded | wake p99 quiet (µs) | wake p99 flooded (µs) | plant blocked/tick quiet | flooded | hostile sent | CommandRejected events | StateRejected events |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (i, x) in r.rounds.iter().enumerate() {
        println!(
            "| {} | {} | {} | {:.0} | {:.0} | {:.2} | {:.2} | {} in {:.1} s | {} | {} |",
            i + 1,
            x.quiet.deadline_misses,
            x.flooded.deadline_misses,
            x.quiet.wake_jitter_p99_us,
            x.flooded.wake_jitter_p99_us,
            x.plant_blocked_per_tick_quiet,
            x.plant_blocked_per_tick_flooded,
            x.flood.sent,
            x.flood.flood_s,
            x.flood.command_rejected_events,
            x.flood.state_rejected_events
        );
    }
    println!(
        "\nmedians: wake p99 flooded/quiet {:.2}, deadline misses flooded − quiet {:.0}",
        r.median_wake_p99_ratio, r.median_deadline_miss_difference
    );
}
