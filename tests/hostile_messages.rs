//! Hostile messages into a running instance: NaN, infinite, future-stamped and seq-0 commands to
//! the plant and non-finite or out-of-envelope states to the controller. No non-finite thrust is
//! ever applied or sent, and each refusal is reported at most once a second with a count.

mod common;

use std::time::{Duration, Instant};

use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{Event, EventCode, Source, ThrustCommand, VesselState, topic};
use common::{Daemon, Probe, instance};

/// A controller id no law has: the test's own commands are told apart by it.
const HOSTILE_ID: u32 = 999;
/// A wake stamp no plant writes: the test's own states are told apart by it.
const HOSTILE_WAKE: u64 = u64::MAX;

/// Asserts that a state the plant published applied finite thrust; true for the test's own.
fn applied_finite_thrust(s: &VesselState) -> bool {
    if s.tick_wake_ns != HOSTILE_WAKE {
        assert!(
            s.tau_applied.iter().all(|x| x.is_finite()),
            "non-finite thrust applied: {s:?}"
        );
    }
    true
}

#[test]
fn hostile_commands_and_states_are_refused_and_reported_at_most_once_a_second() {
    let inst = instance("hostile");
    let probe = Probe::new(&inst);
    let controller = Daemon::start("controller", &["--instance", &inst]);
    let plant = Daemon::start("plant", &["--instance", &inst, "--duration", "60"]);
    let first = probe.state_where(Duration::from_secs(10), |s| s.cmd_seq != u64::MAX);

    let ipc = Ipc::open(&inst, "hostile", TopicSettings::real_time()).expect("ipc");
    let commands = ipc
        .publisher::<ThrustCommand>(topic::COMMAND)
        .expect("command publisher");
    let states = ipc
        .publisher::<VesselState>(topic::STATE)
        .expect("state publisher");
    let bad_command = |i: u64| {
        let mut tau = [0.0; 3];
        tau[(i % 3) as usize] = if i.is_multiple_of(2) {
            f64::NAN
        } else {
            f64::INFINITY
        };
        ThrustCommand {
            seq: if i.is_multiple_of(5) { 0 } else { i },
            state_seq: i,
            controller_id: HOSTILE_ID,
            tau,
            publish_ns: if i.is_multiple_of(7) { u64::MAX } else { i },
            ..ThrustCommand::default()
        }
    };
    let bad_state = |i: u64| {
        let mut s = VesselState {
            seq: if i.is_multiple_of(5) { 0 } else { 1 << 40 | i },
            tick_target_ns: i,
            tick_wake_ns: HOSTILE_WAKE,
            ..VesselState::default()
        };
        match i % 3 {
            0 => s.eta[2] = f64::NAN,
            1 => s.nu[0] = f64::NEG_INFINITY,
            _ => s.nu = [1e3, 0.0, 0.0],
        }
        s
    };
    // A bounded flood: at most 3,000 of each, for at most 2.5 s.
    let start = Instant::now();
    let mut sent = 0u64;
    while sent < 3_000 && start.elapsed() < Duration::from_millis(2_500) {
        commands.send(bad_command(sent)).expect("send command");
        states.send(bad_state(sent)).expect("send state");
        sent += 1;
        if sent.is_multiple_of(100) {
            std::thread::sleep(Duration::from_millis(50)); // pacing the flood over seconds
        }
    }
    let flood_s = start.elapsed().as_secs_f64();
    // Every state through a second after the flood applied finite thrust, and the plant still
    // runs on the controller's commands.
    let until_t = first.t + flood_s + 1.0;
    let end = probe.state_where(Duration::from_secs(10), |s| {
        applied_finite_thrust(s) && s.tick_wake_ns != HOSTILE_WAKE && s.t >= until_t
    });
    assert!(end.cmd_seq != u64::MAX, "{end:?}");
    for c in probe.drain_commands() {
        if c.controller_id != HOSTILE_ID {
            assert!(
                c.tau.iter().all(|x| x.is_finite()),
                "controller sent non-finite thrust: {c:?}"
            );
        }
    }
    let events: Vec<Event> =
        std::iter::from_fn(|| probe.events.try_recv().expect("recv")).collect();
    let count = |source: Source, code: EventCode| {
        events
            .iter()
            .filter(|e| e.source == source as u32 && e.code == code as u32)
            .count()
    };
    let rejected_commands = count(Source::Plant, EventCode::CommandRejected);
    let rejected_states = count(Source::Controller, EventCode::StateRejected);
    // At least one report each, and no more than one per second of flood (plus the first).
    let most = flood_s.ceil() as usize + 1;
    assert!(
        (1..=most).contains(&rejected_commands),
        "{rejected_commands} CommandRejected events for {sent} bad commands in {flood_s:.1} s"
    );
    assert!(
        (1..=most).contains(&rejected_states),
        "{rejected_states} StateRejected events for {sent} bad states in {flood_s:.1} s"
    );
    assert!(plant.stop().success());
    assert!(controller.stop().success());
}
