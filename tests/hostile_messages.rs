//! Hostile messages into a running instance: NaN, infinite, future-stamped and seq-0 commands to
//! the plant and non-finite or out-of-envelope states to the controller. No non-finite thrust is
//! ever applied or sent, and each refusal is reported at most once a second with a count.

mod common;

use std::time::{Duration, Instant};

use asv::bench::{FOREIGN_CONTROLLER_ID, FOREIGN_WAKE_NS};
use asv::hostile_bench::{hostile_command, hostile_state};
use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{Event, EventCode, Source, ThrustCommand, VesselState, topic};
use common::{Daemon, Probe, instance, run_asv};

/// The test's own commands and states are told apart by these.
const HOSTILE_ID: u32 = FOREIGN_CONTROLLER_ID;
const HOSTILE_WAKE: u64 = FOREIGN_WAKE_NS;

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
    // A bounded flood: at most 3,000 of each, for at most 2.5 s.
    let start = Instant::now();
    let mut sent = 0u64;
    while sent < 3_000 && start.elapsed() < Duration::from_millis(2_500) {
        commands.send(hostile_command(sent)).expect("send command");
        states.send(hostile_state(sent)).expect("send state");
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

#[test]
fn the_hostile_bench_floods_side_by_side_and_counts_the_refusals() {
    let (status, out, stderr) = run_asv(&[
        "bench",
        "hostile",
        "--phase",
        "3",
        "--rounds",
        "1",
        "--flood-hz",
        "500",
        "--json",
    ]);
    assert!(status.success(), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let round = &r["rounds"][0];
    let flood = &round["flood"];
    let (sent, flood_s) = (
        flood["sent"].as_u64().expect("sent"),
        flood["flood_s"].as_f64().expect("s"),
    );
    assert!(sent >= 500, "{flood}");
    // Rate-limited: at most one report a second of flood (plus the first), at least one.
    let most = flood_s.ceil() as u64 + 1;
    for key in ["command_rejected_events", "state_rejected_events"] {
        let n = flood[key].as_u64().expect(key);
        assert!(
            (1..=most).contains(&n),
            "{key} {n} for {sent} in {flood_s} s"
        );
    }
    // Once a period's state is answered the plant sleeps to the tick: a flood of five
    // commands a tick adds a drain at the tick, not a wake-up each.
    let blocked = |k: &str| round[k].as_f64().expect(k);
    let (quiet, flooded) = (
        blocked("plant_blocked_per_tick_quiet"),
        blocked("plant_blocked_per_tick_flooded"),
    );
    assert!(
        flooded < quiet + 1.0,
        "plant blocked {flooded:.2} times a tick flooded, {quiet:.2} quiet"
    );
    // The loop's own figures exclude the hostile messages: about 3 s of 100 Hz ticks each.
    for phase in ["quiet", "flooded"] {
        let ticks = round[phase]["ticks"].as_u64().expect("ticks");
        assert!((250..=350).contains(&ticks), "{phase}: {ticks} ticks");
    }
}
