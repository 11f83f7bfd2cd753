//! The supervisor under a fake clock: times are plain numbers, the physics is the real plant.

use super::*;

const PERIOD: u64 = 10_000_000; // 100 Hz
const SUB: u64 = 1_000_000; // 10 substeps
const WATCHDOG: u64 = 100_000_000;
const START: u64 = 5_000_000_000;

/// When tick `k` is due.
fn t(k: u64) -> u64 {
    START + k * PERIOD
}

fn calm() -> Config {
    let mut cfg = Config::paper();
    cfg.plant.disturbance_scale = 0.0;
    cfg
}

fn cmd(seq: u64, state_seq: u64, tau: [f64; 3]) -> ThrustCommand {
    ThrustCommand {
        seq,
        state_seq,
        tau,
        ..ThrustCommand::default()
    }
}

struct Rig {
    sup: Supervisor,
    plant: Plant,
    transitions: Vec<Transition>,
}

impl Rig {
    fn with(cfg: &Config) -> Self {
        let settings = SupervisorSettings {
            period_ns: PERIOD,
            substeps: 10,
            watchdog_ns: WATCHDOG,
        };
        Self {
            sup: Supervisor::new(settings, START),
            plant: Plant::new(cfg),
            transitions: Vec::new(),
        }
    }
    fn new() -> Self {
        Self::with(&calm())
    }
    fn tick(&mut self, k: u64) {
        let transitions = &mut self.transitions;
        self.sup
            .tick(k, t(k), &mut self.plant, |tr| transitions.push(tr));
    }
    fn receive(&mut self, c: ThrustCommand, recv_ns: u64) {
        assert_eq!(self.sup.receive(&c, recv_ns), Ok(()));
    }
    /// Ticks 0..=k, a command answering each state arriving `latency` after its tick.
    fn answered_ticks(&mut self, ks: std::ops::RangeInclusive<u64>, latency: u64) {
        for k in ks {
            self.tick(k);
            self.receive(cmd(k, k, [1.0, 0.0, 0.0]), t(k) + latency);
        }
    }
}

fn transition(from: PlantMode, to: PlantMode, cause: Cause, at_ns: u64) -> Transition {
    Transition {
        from,
        to,
        cause,
        at_ns,
    }
}

/// The watchdog's running → safe transition at `at_ns`.
fn watchdog_expiry(at_ns: u64) -> Transition {
    transition(
        PlantMode::Auto,
        PlantMode::Safe,
        Cause::WatchdogExpired,
        at_ns,
    )
}

/// The plant stepped by hand: zero thrust for `zero_substeps`, then `tau` for the rest of one
/// period.
fn stepped_by_hand(zero_substeps: u32, tau: [f64; 3]) -> Plant {
    let mut p = Plant::new(&calm());
    p.run_steps(zero_substeps);
    p.set_thrust(Vec3::from(tau)).ok();
    p.run_steps(10 - zero_substeps);
    p
}

fn same_state(a: &Plant, b: &Plant) -> bool {
    a.eta() == b.eta() && a.nu() == b.nu()
}

#[test]
fn a_command_takes_effect_at_the_first_substep_at_or_after_its_arrival() {
    let tau = [30.0, -10.0, 5.0];
    // Received exactly at the start of substep 3, and one nanosecond after it.
    for (recv_ns, first_substep) in [(t(0) + 3 * SUB, 3), (t(0) + 3 * SUB + 1, 4)] {
        let mut rig = Rig::new();
        rig.tick(0);
        rig.receive(cmd(7, 0, tau), recv_ns);
        rig.tick(1);
        assert!(same_state(&rig.plant, &stepped_by_hand(first_substep, tau)));
        assert!(!same_state(
            &rig.plant,
            &stepped_by_hand(first_substep - 1, tau)
        ));
        assert_eq!(rig.sup.cmd_seq(), 7);
        assert_eq!(rig.plant.thrust(), Vec3::from(tau));
    }
}

#[test]
fn watchdog_expires_at_exactly_the_watchdog_time_after_the_last_command() {
    // Received at the start of a substep: safe exactly WATCHDOG later, at the start of tick 11's
    // first substep (t(10)); every substep before it is still running.
    let mut rig = Rig::new();
    rig.tick(0);
    rig.receive(cmd(0, 0, [5.0, 0.0, 0.0]), t(0));
    for k in 1..=10 {
        rig.tick(k);
        assert_eq!(rig.sup.mode(), PlantMode::Auto, "tick {k}");
    }
    assert!(rig.transitions.is_empty());
    rig.tick(11);
    assert_eq!(rig.transitions, [watchdog_expiry(t(0) + WATCHDOG)]);
    assert_eq!(rig.plant.thrust(), Vec3::zeros());

    // Received one nanosecond later: at t(10) only WATCHDOG - 1 has passed, still running; the
    // next substep is the first at or past the watchdog time.
    let mut rig = Rig::new();
    rig.tick(0);
    rig.receive(cmd(0, 0, [5.0, 0.0, 0.0]), t(0) + 1);
    for k in 1..=11 {
        rig.tick(k);
    }
    assert_eq!(rig.transitions, [watchdog_expiry(t(10) + SUB)]);
}

#[test]
fn without_any_command_the_watchdog_counts_from_the_start() {
    let mut rig = Rig::new();
    for k in 0..=11 {
        rig.tick(k);
    }
    assert_eq!(rig.transitions, [watchdog_expiry(START + WATCHDOG)]);
    let mut state = VesselState::default();
    rig.sup.annotate(&mut state);
    assert_eq!(
        (state.mode, state.cmd_seq, state.deadline_misses),
        (PlantMode::Safe as u32, u64::MAX, 11)
    );
}

#[test]
fn fresh_commands_bring_the_plant_back_from_the_safe_state() {
    let mut rig = Rig::new();
    for k in 0..=11 {
        rig.tick(k);
    }
    assert_eq!(rig.sup.mode(), PlantMode::Safe);
    let tau = [12.0, 3.0, -1.0];
    rig.receive(cmd(40, 11, tau), t(11) + 2 * SUB + 10);
    rig.tick(12);
    let back = transition(
        PlantMode::Safe,
        PlantMode::Auto,
        Cause::FreshCommand,
        t(11) + 3 * SUB,
    );
    assert_eq!(rig.transitions[1..], [back]);
    assert_eq!(rig.sup.mode(), PlantMode::Auto);
    assert_eq!(
        (rig.sup.cmd_seq(), rig.plant.thrust()),
        (40, Vec3::from(tau))
    );
    // And the watchdog runs again from that command.
    rig.answered_ticks(13..=20, 50_000);
    assert_eq!(rig.transitions.len(), 2);
}

#[test]
fn a_non_finite_command_is_refused_and_the_last_good_one_held() {
    let mut rig = Rig::new();
    rig.tick(0);
    rig.receive(cmd(1, 0, [4.0, 2.0, 1.0]), t(0) + 50_000);
    rig.tick(1);
    for (i, bad) in [[f64::NAN, 0.0, 0.0], [0.0, f64::INFINITY, 0.0]]
        .into_iter()
        .enumerate()
    {
        let c = cmd(2 + i as u64, 1, bad);
        assert!(rig.sup.receive(&c, t(1) + 50_000).is_err());
    }
    rig.tick(2);
    assert_eq!(rig.sup.cmd_seq(), 1);
    assert_eq!(rig.plant.thrust(), Vec3::new(4.0, 2.0, 1.0));
    // A refused answer is no answer: state 1 missed its deadline.
    assert_eq!(rig.sup.deadline_misses(), 1);
    assert!(rig.transitions.is_empty());
}

#[test]
fn a_command_stamped_in_the_future_does_not_block_later_ones() {
    let mut rig = Rig::new();
    rig.tick(0);
    let mut future = cmd(1, 0, [9.0, 0.0, 0.0]);
    future.publish_ns = u64::MAX;
    rig.receive(future, t(0) + 50_000);
    let mut later = cmd(2, 0, [3.0, 0.0, 0.0]);
    later.publish_ns = t(0) + 4 * SUB;
    rig.receive(later, t(0) + 4 * SUB + 50_000);
    rig.tick(1);
    assert_eq!(rig.sup.cmd_seq(), 2);
    assert_eq!(rig.plant.thrust(), Vec3::new(3.0, 0.0, 0.0));
    assert_eq!(rig.sup.deadline_misses(), 0);
}

#[test]
fn a_burst_of_100_commands_in_one_tick_keeps_the_newest() {
    let mut rig = Rig::new();
    rig.tick(0);
    for i in 0..100 {
        // All within the first substep, some stamped out of order.
        let recv = t(0) + 1000 + (i * 7919) % 500_000;
        rig.receive(cmd(i, 0, [i as f64, 0.0, 0.0]), recv);
        assert!(rig.sup.pending.len <= PENDING_CAPACITY);
    }
    rig.tick(1);
    assert_eq!(rig.sup.cmd_seq(), 99);
    assert_eq!(rig.plant.thrust(), Vec3::new(99.0, 0.0, 0.0));
    assert_eq!(rig.sup.pending.len, 0);
    assert_eq!(rig.sup.deadline_misses(), 0);

    // A burst arriving in one instant, and then nothing: the newest still wins.
    for i in 100..200 {
        rig.receive(cmd(i, 1, [1.0, i as f64, 0.0]), t(1) + 5 * SUB);
    }
    rig.tick(2);
    assert_eq!(rig.sup.cmd_seq(), 199);
    assert_eq!(rig.plant.thrust(), Vec3::new(1.0, 199.0, 0.0));
}

#[test]
fn deadline_misses_count_states_not_answered_by_the_next_tick() {
    let mut rig = Rig::new();
    rig.tick(0);
    assert_eq!(
        rig.sup.deadline_misses(),
        0,
        "the first tick has nothing to answer"
    );
    rig.receive(cmd(0, 0, [1.0; 3]), t(1) - 1);
    rig.tick(1);
    assert_eq!(
        rig.sup.deadline_misses(),
        0,
        "answered 1 ns before the deadline"
    );
    rig.tick(2);
    assert_eq!(rig.sup.deadline_misses(), 1, "state 1 never answered");
    rig.receive(cmd(1, 1, [1.0; 3]), t(2) + 100);
    rig.receive(cmd(2, 2, [1.0; 3]), t(3));
    rig.tick(3);
    assert_eq!(rig.sup.deadline_misses(), 1, "answered at the deadline");
    rig.receive(cmd(3, 3, [1.0; 3]), t(4) + 1);
    rig.tick(4);
    assert_eq!(rig.sup.deadline_misses(), 2, "answered 1 ns late");
    // A late answer still takes effect, from the next period on.
    rig.tick(5);
    assert_eq!(rig.sup.cmd_seq(), 3);
    assert_eq!(rig.sup.deadline_misses(), 3);
}

#[test]
fn divergence_zeroes_thrust_and_holds_whatever_is_sent() {
    let mut cfg = calm();
    cfg.plant.max_speed = 2.0;
    let mut rig = Rig::with(&cfg);
    rig.tick(0);
    rig.receive(cmd(0, 0, [1e4, 0.0, 0.0]), t(0));
    let mut k = 1;
    while rig.sup.mode() != PlantMode::Diverged {
        assert!(k < 1000, "never diverged");
        rig.tick(k);
        rig.receive(cmd(k, k, [1e4, 0.0, 0.0]), t(k) + 50_000);
        k += 1;
    }
    assert_eq!(rig.transitions.len(), 1);
    let tr = rig.transitions[0];
    assert_eq!(
        (tr.from, tr.to, tr.cause),
        (PlantMode::Auto, PlantMode::Diverged, Cause::Diverged)
    );
    assert!(tr.at_ns >= t(k - 2) && tr.at_ns < t(k - 1));
    assert_eq!(rig.plant.thrust(), Vec3::zeros());
    let held = rig.sup.cmd_seq();
    // Commands keep coming, then stop for longer than the watchdog: no thrust, no other mode.
    rig.answered_ticks(k..=k + 5, 50_000);
    for j in k + 6..k + 30 {
        rig.tick(j);
    }
    assert_eq!(rig.sup.mode(), PlantMode::Diverged);
    assert_eq!(rig.sup.cmd_seq(), held);
    assert_eq!(rig.plant.thrust(), Vec3::zeros());
    assert_eq!(rig.transitions.len(), 1);
}

#[test]
fn estop_zeroes_thrust_from_the_first_substep_after_receipt_and_is_latched() {
    let mut rig = Rig::new();
    rig.answered_ticks(0..=4, 50_000);
    rig.tick(5);
    rig.receive(cmd(5, 5, [1.0, 0.0, 0.0]), t(5) + 50_000);
    // Received 1 ns after substep 3 began: substeps 0..=3 still carry the command.
    rig.sup
        .request_mode(OperatorMode::Estop, t(5) + 3 * SUB + 1);
    let before = rig.plant.clone();
    rig.tick(6);
    let estop = transition(
        PlantMode::Auto,
        PlantMode::Estop,
        Cause::Operator,
        t(5) + 4 * SUB,
    );
    assert_eq!(rig.transitions, [estop]);
    assert_eq!(rig.plant.thrust(), Vec3::zeros());
    let mut by_hand = before;
    by_hand.run_steps(4);
    by_hand.set_thrust(Vec3::zeros()).ok();
    by_hand.run_steps(6);
    assert!(same_state(&rig.plant, &by_hand));

    // Commands keep coming: ignored. Then none for twice the watchdog: still estop, no safe.
    rig.answered_ticks(7..=20, 50_000);
    for k in 21..=45 {
        rig.tick(k);
    }
    assert_eq!(rig.sup.mode(), PlantMode::Estop);
    assert_eq!(rig.sup.cmd_seq(), 5, "no command took effect in estop");
    assert_eq!(rig.plant.thrust(), Vec3::zeros());
    assert_eq!(rig.transitions, [estop]);
    // A (re)started controller's commands do not leave it either.
    rig.answered_ticks(46..=50, 50_000);
    assert_eq!(rig.sup.mode(), PlantMode::Estop);

    // Only an explicit auto does; the next command then applies.
    rig.sup.request_mode(OperatorMode::Auto, t(50) + 60_000);
    rig.tick(51);
    let auto = transition(
        PlantMode::Estop,
        PlantMode::Auto,
        Cause::Operator,
        t(50) + SUB,
    );
    assert_eq!(rig.transitions[1..], [auto]);
    assert_eq!(rig.sup.cmd_seq(), 50);
    assert_eq!(rig.plant.thrust(), Vec3::new(1.0, 0.0, 0.0));
}

#[test]
fn hold_applies_commands_and_the_watchdog_returns_to_hold() {
    let mut rig = Rig::new();
    rig.answered_ticks(0..=2, 50_000);
    rig.sup.request_mode(OperatorMode::Hold, t(2) + 60_000);
    rig.tick(3);
    assert_eq!(rig.sup.mode(), PlantMode::Hold);
    rig.receive(cmd(9, 3, [2.0, 1.0, 0.0]), t(3) + 50_000);
    rig.tick(4);
    assert_eq!(rig.plant.thrust(), Vec3::new(2.0, 1.0, 0.0));
    // Silence: safe, then fresh commands lead back to hold, not to running.
    for k in 5..=16 {
        rig.tick(k);
    }
    assert_eq!(rig.sup.mode(), PlantMode::Safe);
    rig.receive(cmd(10, 16, [3.0, 0.0, 0.0]), t(16) + 50_000);
    rig.tick(17);
    let modes: Vec<_> = rig.transitions.iter().map(|tr| (tr.to, tr.cause)).collect();
    assert_eq!(
        modes,
        [
            (PlantMode::Hold, Cause::Operator),
            (PlantMode::Safe, Cause::WatchdogExpired),
            (PlantMode::Hold, Cause::FreshCommand),
        ]
    );
    // Estop from safe works at once; a repeated request changes nothing.
    rig.sup.request_mode(OperatorMode::Estop, t(17));
    rig.tick(18);
    rig.sup.request_mode(OperatorMode::Estop, t(18));
    rig.tick(19);
    assert_eq!(rig.sup.mode(), PlantMode::Estop);
    assert_eq!(rig.transitions.len(), 4);
}

#[test]
fn operator_modes_do_not_leave_divergence() {
    let mut cfg = calm();
    cfg.plant.max_speed = 2.0;
    let mut rig = Rig::with(&cfg);
    rig.tick(0);
    rig.receive(cmd(0, 0, [1e4, 0.0, 0.0]), t(0));
    let mut k = 1;
    while rig.sup.mode() != PlantMode::Diverged {
        assert!(k < 1000, "never diverged");
        rig.tick(k);
        rig.receive(cmd(k, k, [1e4, 0.0, 0.0]), t(k) + 50_000);
        k += 1;
    }
    for (i, m) in OperatorMode::ALL.into_iter().enumerate() {
        rig.sup.request_mode(m, t(k + i as u64 - 1));
        rig.tick(k + i as u64);
        assert_eq!(rig.sup.mode(), PlantMode::Diverged);
        assert!(!rig.sup.mode_request_pending());
    }
    assert_eq!(rig.plant.thrust(), Vec3::zeros());
}

#[test]
fn a_state_is_answered_by_a_finite_command_for_it_or_a_newer_one() {
    let mut rig = Rig::new();
    rig.tick(0);
    assert!(!rig.sup.answered(0), "nothing received yet");
    // Refused commands answer nothing, whatever state they name.
    assert!(
        rig.sup
            .receive(&cmd(1, 0, [f64::NAN, 0.0, 0.0]), t(0) + 10)
            .is_err()
    );
    assert!(!rig.sup.answered(0));
    rig.receive(cmd(2, 0, [1.0; 3]), t(0) + 20);
    assert!(rig.sup.answered(0));
    assert!(
        !rig.sup.answered(1),
        "state 1 is not answered by state 0's command"
    );
    rig.tick(1);
    rig.receive(cmd(3, 2, [1.0; 3]), t(1) + 20);
    assert!(
        rig.sup.answered(1),
        "a command for a newer state answers the older"
    );
}
