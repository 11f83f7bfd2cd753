//! The QP laws on limited scenarios, simulated in process: every command they send is inside
//! the thrust limits and the rate limit, whether a step's QP was solved or fell back, and the
//! vessel stays stable.

use std::path::Path;

use asv::sim;
use asv_controller::qp::QpStatus;
use asv_controller::{ControlInput, Controller};
use asv_shared::config::{Config, LawKind};

fn scenario(file: &str, law: LawKind) -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(file);
    let mut cfg = Config::load(Some(&path)).expect("the shipped scenario is valid");
    cfg.controller.law = law;
    cfg
}

#[test]
fn qp_laws_never_command_beyond_the_thrust_and_rate_limits() {
    for file in ["thrust-limits.toml", "tight-limits.toml"] {
        for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
            let cfg = scenario(file, law);
            let limit = cfg.actuator.thrust_limit.expect("a limited scenario");
            let step_limit = cfg
                .actuator
                .rate_limit
                .map(|r| r.map(|x| x * cfg.control_period_s()));
            let (mut prev, mut commands, mut solved, mut active) = ([0.0; 3], 0, 0, 0);
            let diverged = sim::run_observed(&cfg, |r| {
                let c = r.command;
                assert_eq!(c.controller_id, law.id());
                let status = QpStatus::from_u32(c.qp_status).expect("a known status");
                solved += usize::from(status.usable());
                active += usize::from(c.saturated == 1);
                for i in 0..3 {
                    assert!(
                        c.tau[i].abs() <= limit[i] * (1.0 + 1e-12),
                        "{file} {law}: tau {:?} at t = {}",
                        c.tau,
                        c.t
                    );
                    if let Some(s) = step_limit {
                        let d = (c.tau[i] - prev[i]).abs();
                        assert!(
                            d <= s[i] * (1.0 + 1e-9),
                            "{file} {law}: step {d} at {}",
                            c.t
                        );
                    }
                }
                prev = c.tau;
                commands += 1;
            });
            assert!(!diverged, "{file} {law} diverged");
            assert_eq!(commands, cfg.control_steps() as usize);
            // The limits bind, and (no time budget outside the daemon) every solve is usable.
            assert!(
                active > 100,
                "{file} {law}: limits active in {active} steps only"
            );
            assert_eq!(solved, commands, "{file} {law}: {solved}/{commands} solved");
        }
    }
}

fn metrics(file: &str, law: LawKind) -> asv_shared::metrics::Metrics {
    let run = sim::simulate(&scenario(file, law));
    assert!(
        !run.diverged && run.metrics.stable,
        "{file} {law} not stable"
    );
    run.metrics
}

#[test]
fn constrained_laws_beat_clipping_on_the_thrust_limits_scenario() {
    let file = "thrust-limits.toml";
    let lmpc = metrics(file, LawKind::Lmpc);
    let cmpc = metrics(file, LawKind::Cmpc);
    // Well below: at most half the clipped MPC's surge overshoot.
    assert!(
        cmpc.overshoot_x < 0.5 * lmpc.overshoot_x,
        "cmpc {} vs lmpc {}",
        cmpc.overshoot_x,
        lmpc.overshoot_x
    );
    let clipped = metrics(file, LawKind::MpStsmc);
    let qp = metrics(file, LawKind::MpStsmcQp);
    assert!(
        qp.overshoot_x <= clipped.overshoot_x,
        "{qp:?} vs {clipped:?}"
    );
    for i in 0..3 {
        assert!(
            qp.rms_error[i] <= clipped.rms_error[i],
            "axis {i}: {qp:?} vs {clipped:?}"
        );
    }
    for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
        metrics("tight-limits.toml", law);
    }
}

/// Fed the states of clipped MP-STSMC's own run on `configs/thrust-limits.toml`, `mp-stsmc-qp`
/// sends exactly MP-STSMC's thrust in every step MP-STSMC does not clip, and its integrator
/// follows MP-STSMC's throughout (both freeze it in the clipped steps): the two laws differ only
/// in how a thrust outside the limits is brought inside them.
#[test]
fn mp_stsmc_qp_is_mp_stsmc_wherever_clipping_would_not_act() {
    let clipped = scenario("thrust-limits.toml", LawKind::MpStsmc);
    let mut inputs = Vec::new();
    let diverged = sim::run_observed(&clipped, |r| {
        // The applied thrust is left out: each law's anti-windup sees its own commands only.
        let input = ControlInput {
            tau_applied: None,
            ..ControlInput::from_state(r.state)
        };
        inputs.push((input, r.command.saturated == 1));
    });
    assert!(!diverged);
    let mut plain = Controller::new(&clipped);
    let mut qp = Controller::new(&scenario("thrust-limits.toml", LawKind::MpStsmcQp));
    let (mut same, mut constrained) = (0, 0);
    for (input, was_clipped) in &inputs {
        let (a, b) = (plain.step(input), qp.step(input));
        assert_eq!(a.saturated, *was_clipped, "t = {}", input.t_s);
        assert_eq!((a.z, a.sigma), (b.z, b.sigma), "t = {}", input.t_s);
        assert_eq!(a.saturated, b.saturated, "t = {}", input.t_s);
        if a.saturated {
            constrained += 1;
            assert!(b.qp.status.usable(), "t = {}: {:?}", input.t_s, b.qp);
        } else {
            same += 1;
            assert_eq!(a.tau, b.tau, "t = {}", input.t_s);
            assert_eq!(b.qp.status, QpStatus::Unconstrained);
        }
    }
    assert!(
        constrained > 100 && same > 1000,
        "{constrained} clipped, {same} not"
    );
}

/// With limits that never bind, a closed-loop run of `mp-stsmc-qp` is MP-STSMC's: the same
/// commands, to the bit.
#[test]
fn wide_limits_make_mp_stsmc_qp_exactly_mp_stsmc() {
    let run = |law| {
        let mut cfg = scenario("thrust-limits.toml", law);
        cfg.actuator.thrust_limit = Some([1e3, 1e3, 1e3]);
        cfg.actuator.rate_limit = Some([1e5, 1e5, 1e5]);
        let mut taus = Vec::new();
        assert!(!sim::run_observed(&cfg, |r| taus.push(r.command.tau)));
        taus
    };
    let (plain, qp) = (run(LawKind::MpStsmc), run(LawKind::MpStsmcQp));
    assert_eq!(plain.len(), qp.len());
    assert!(plain == qp, "the commands differ");
}

/// The paper's claims 1 and 2 (tests/scenario.rs checks them with lmpc) with `cmpc` as the
/// conventional MPC, on the paper scenario, where no limit is set and `cmpc` is its
/// unconstrained first move (the infinite-horizon terminal cost included): it overshoots in
/// surge, by less than lmpc but over ten times the 1 mm within which STSMC and MP-STSMC stay,
/// and keeps a steady-state error over ten times theirs on every axis.
#[test]
fn the_papers_mpc_claims_hold_with_cmpc_as_the_conventional_mpc() {
    let runs = sim::compare(&Config::paper());
    let of = |law| {
        runs.iter()
            .find(|r| r.law == law)
            .map(|r| r.metrics)
            .expect("law ran")
    };
    let (cmpc, lmpc, st, mpst) = (
        of(LawKind::Cmpc),
        of(LawKind::Lmpc),
        of(LawKind::Stsmc),
        of(LawKind::MpStsmc),
    );
    assert!(cmpc.overshoot_x > 1e-2 && cmpc.overshoot_x < lmpc.overshoot_x);
    assert!(st.overshoot_x < 1e-3 && mpst.overshoot_x < 1e-3);
    let steady = |m: &asv_shared::metrics::Metrics| m.rms_error_steady.expect("stable run");
    for i in 0..3 {
        assert!(
            steady(&cmpc)[i] > 10.0 * steady(&st)[i].max(steady(&mpst)[i]),
            "axis {i}"
        );
    }
}

/// `asv sim --json` on a QP law, twice: the same bytes (no time budget outside the daemon, so
/// the machine's load cannot change a solve).
#[test]
fn qp_sims_are_deterministic() {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/thrust-limits.toml");
    let run = || {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_asv"))
            .args(["sim", "--controller", "cmpc", "--json", "--config"])
            .arg(&config)
            .output()
            .expect("asv runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out.stdout
    };
    let first = run();
    assert!(
        first.starts_with(b"{"),
        "{}",
        String::from_utf8_lossy(&first)
    );
    assert_eq!(first, run());
}
