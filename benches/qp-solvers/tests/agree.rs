//! OSQP's solutions of captured QPs are feasible and match Clarabel's, to stated tolerances.
//! Run with `cargo test --release` in this crate.

use asv_controller::qp::QpSnapshot;
use asv_shared::config::LawKind;
use qp_solvers::{
    OsqpOptions, Outcome, capture, max_abs_diff, reference_budget, scenario_config, sim_budget,
    solve_clarabel, solve_osqp, violation,
};

/// The first `duration_s` of a scenario (the limits bind from the start).
fn captured(scenario: &str, law: LawKind, duration_s: f64) -> Vec<QpSnapshot> {
    let cfg = scenario_config(scenario, law, duration_s, 100.0).expect("config");
    capture(&cfg).expect("capture")
}

fn osqp(eps: f64, warm: bool) -> OsqpOptions {
    OsqpOptions {
        eps_abs: eps,
        eps_rel: eps,
        warm,
        polish: false,
        max_iter: 20_000,
    }
}

#[test]
fn cmpc_solves_one_qp_per_step_and_the_capture_is_the_controllers() {
    // cmpc under limits solves at every step.
    let qps = captured("tight-limits", LawKind::Cmpc, 1.0);
    assert_eq!(qps.len(), 100);
    let n = qps[0].q.len();
    assert!(
        qps.iter()
            .all(|q| q.q.len() == n && q.b.len() == q.a.nrows())
    );
}

#[test]
fn one_qp_osqp_is_feasible_and_matches_clarabel() {
    for (scenario, law) in [
        ("thrust-limits", LawKind::Cmpc),
        ("tight-limits", LawKind::Cmpc),
        ("tight-limits", LawKind::MpStsmcQp),
    ] {
        let qps = captured(scenario, law, 1.0);
        assert!(!qps.is_empty(), "{scenario} {}: no QP", law.name());
        // The last captured QP alone, on a fresh solver of each kind.
        let one = &qps[qps.len() - 1..];
        let reference = solve_clarabel(one, reference_budget());
        let ours = solve_clarabel(
            one,
            sim_budget(&scenario_config(scenario, law, 1.0, 100.0).expect("config")),
        );
        let tight = solve_osqp(one, &osqp(1e-9, false));
        for s in [&reference[0], &ours[0], &tight[0]] {
            assert_eq!(s.outcome, Outcome::Solved, "{scenario} {}", law.name());
        }
        // Feasible to 1e-6 of a limit's half-width; equal to the reference to 1e-4 (m/s²,
        // rad/s²).
        assert!(violation(&one[0], &tight[0].x) <= 1e-6);
        assert!(violation(&one[0], &reference[0].x) <= 1e-9);
        let dx = max_abs_diff(&tight[0].x, &reference[0].x);
        assert!(
            dx <= 1e-4,
            "{scenario} {}: |x_osqp - x_ref| = {dx:e}",
            law.name()
        );
        // Our Clarabel settings: within 2e-2 (the yaw axis's cost weight is 1e-3, so a gap of
        // 1e-7 leaves yaw components loose; docs/constrained-mpc.md, "Solver choice").
        let dx = max_abs_diff(&tight[0].x, &ours[0].x);
        assert!(
            dx <= 2e-2,
            "{scenario} {}: |x_osqp - x_clarabel| = {dx:e}",
            law.name()
        );
    }
}

#[test]
fn warm_started_sequence_stays_feasible_and_close() {
    let qps = captured("tight-limits", LawKind::MpStsmcQp, 2.0);
    let reference = solve_clarabel(&qps, reference_budget());
    let warm = solve_osqp(&qps, &osqp(1e-7, true));
    for ((qp, w), r) in qps.iter().zip(&warm).zip(&reference) {
        assert_eq!(w.outcome, Outcome::Solved);
        assert!(violation(qp, &w.x) <= 1e-5);
        assert!(max_abs_diff(&w.x, &r.x) <= 1e-3);
    }
}
