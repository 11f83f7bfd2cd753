use super::*;
use crate::qp::QpBudget;
use crate::{ControlInput, Controller, lmpc_gains};
use asv_shared::config::LawKind;

fn config(law: LawKind, f: impl FnOnce(&mut Config)) -> Config {
    let mut cfg = Config::paper();
    cfg.controller.law = law;
    f(&mut cfg);
    cfg.validate().expect("valid test config");
    cfg
}

/// States away from the start, where every law's thrust is of the order of newtons.
fn inputs() -> impl Iterator<Item = ControlInput> {
    (0..40).map(|k| {
        let s = f64::from(k);
        ControlInput {
            t_s: 0.37 * s,
            eta: Vec3::new(
                0.3 + 0.01 * s,
                0.05 * (0.3 * s).sin(),
                2.0 * (0.1 * s).cos(),
            ),
            nu: Vec3::new(0.05 * (0.2 * s).cos(), -0.02, 0.1 * (0.25 * s).sin()),
            tau_applied: None,
        }
    })
}

#[test]
fn thrust_map_is_the_nominal_map_written_out() {
    let cfg = config(LawKind::Cmpc, |_| {});
    let c = Controller::new(&cfg);
    let nominal = cfg.nominal_model();
    for (k, input) in inputs().enumerate() {
        let a = Vec3::new(0.3, -0.2, 0.1 * k as f64 - 1.0);
        let map = ThrustMap::at(&nominal, input.eta[2], &input.nu);
        let want = c.thrust_for_acceleration(input.eta[2], &input.nu, &a);
        assert!((map.thrust(&a) - want).norm() < 1e-12 * want.norm().max(1.0));
    }
}

/// Both gains within `rel` of `want`'s, relative.
fn assert_gains_near(got: &LmpcGains, want: &LmpcGains, rel: f64) {
    let near = |a: f64, b: f64| (a - b).abs() < rel * b.abs();
    assert!(
        near(got.kp, want.kp) && near(got.kd, want.kd),
        "{got:?} vs {want:?}"
    );
}

#[test]
fn one_step_blocks_give_the_lmpc_gains() {
    // Move blocking off (blocks of one period): the condensed finite-horizon optimum's first
    // move is the Riccati gain of lmpc.
    for (horizon_s, q, qd, r_w) in [(0.3, 1.0, 0.0, 0.25), (0.5, 2.0, 0.5, 1.0)] {
        let cfg = config(LawKind::Cmpc, |c| {
            c.controller.cmpc.horizon_s = horizon_s;
            c.controller.cmpc.block_s = 0.01;
            c.controller.cmpc.q = q;
            c.controller.cmpc.qd = qd;
            c.controller.cmpc.r_w = r_w;
            c.controller.cmpc.terminal_cost = false;
        });
        let cmpc = Cmpc::new(&cfg, false);
        let n = (horizon_s / 0.01_f64).round() as usize;
        assert_eq!(cmpc.blocks(), n);
        let got = cmpc.gains();
        let want = lmpc_gains(0.01, n, q, qd, r_w);
        assert_gains_near(&got, &want, 1e-8);
    }
}

#[test]
fn the_riccati_terminal_cost_gives_the_infinite_horizon_gains_at_any_horizon() {
    // Blocks of one period: with the infinite-horizon cost-to-go at the end of the horizon,
    // the first move is the infinite-horizon LQ gain whatever the horizon; lmpc's finite
    // recursion reaches it only over a long horizon (here 60 s = 6000 steps).
    let (q, qd, r_w) = (1.0, 0.0, 0.25);
    let far = lmpc_gains(0.01, 6000, q, qd, r_w);
    let short = lmpc_gains(0.01, 100, q, qd, r_w);
    assert!(
        (short.kd - far.kd).abs() > 1e-3 * far.kd,
        "{short:?} {far:?}"
    );
    for horizon_s in [0.05, 0.2, 0.5] {
        let cfg = config(LawKind::Cmpc, |c| {
            c.controller.cmpc.horizon_s = horizon_s;
            c.controller.cmpc.block_s = 0.01;
            c.controller.cmpc.terminal_cost = true;
        });
        let got = Cmpc::new(&cfg, false).gains();
        assert_gains_near(&got, &far, 1e-7);
    }
}

#[test]
fn far_limits_give_the_unconstrained_optimum() {
    // Limits that never bind: the QP's first move is the closed-form optimum (tolerance 1e-7
    // relative on the thrust).
    let far = Some([1e4, 1e4, 1e4]);
    for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
        let mut c = Controller::new(&config(law, |c| c.actuator.thrust_limit = far));
        let mut solved = 0;
        for input in inputs() {
            let out = c.step(&input);
            // Far bounds are a harder scaling: reduced accuracy is expected and usable. A
            // loaded machine may exhaust the time budget: that step is the fallback, which here
            // is the unconstrained law itself.
            solved += usize::from(out.qp.status.usable());
            let d = (out.tau - out.tau_unsaturated).norm();
            assert!(d < 1e-5 * out.tau_unsaturated.norm().max(1.0), "{law}: {d}");
            assert!(!out.saturated);
        }
        assert!(solved > 20, "{law}: only {solved} of 40 solves usable");
    }
}

#[test]
fn without_limits_mp_stsmc_qp_is_mp_stsmc() {
    let mut qp = Controller::new(&config(LawKind::MpStsmcQp, |_| {}));
    let mut plain = Controller::new(&config(LawKind::MpStsmc, |_| {}));
    for input in inputs() {
        let (a, b) = (qp.step(&input), plain.step(&input));
        assert_eq!(a.qp.status, QpStatus::Unconstrained);
        assert_eq!((a.tau, a.z, a.sigma), (b.tau, b.z, b.sigma));
    }
}

#[test]
fn binding_limits_hold_and_the_constrained_move_differs_from_clipping() {
    let limits = [2.0, 1.5, 0.5];
    let rate = [20.0, 15.0, 5.0];
    for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
        let cfg = config(law, |c| {
            c.actuator.thrust_limit = Some(limits);
            c.actuator.rate_limit = Some(rate);
        });
        let mut c = Controller::new(&cfg);
        let mut prev = Vec3::zeros();
        let (mut active, mut solved) = (0, 0);
        for input in inputs() {
            // Limits hold whether the solve succeeded or the step fell back (a loaded machine
            // can exhaust the time budget).
            let out = c.step(&input);
            solved += usize::from(out.qp.status.usable());
            for i in 0..3 {
                assert!(
                    out.tau[i].abs() <= limits[i] * (1.0 + 1e-12),
                    "{law}: {:?}",
                    out.tau
                );
                let step = (out.tau[i] - prev[i]).abs();
                assert!(step <= rate[i] * 0.01 * (1.0 + 1e-9), "{law}: rate {step}");
            }
            active += usize::from(out.saturated);
            prev = out.tau;
        }
        assert!(
            active > 10,
            "{law}: the limits bound in only {active} steps"
        );
        assert!(solved > 20, "{law}: only {solved} of 40 solves usable");
    }
}

#[test]
fn exhausted_budget_falls_back_to_the_clipped_unconstrained_law() {
    let limits = [2.0, 1.5, 0.5];
    for law in [LawKind::Cmpc, LawKind::MpStsmcQp] {
        let cfg = config(law, |c| {
            c.actuator.thrust_limit = Some(limits);
            c.controller.cmpc.max_iter = 1;
        });
        let mut c = Controller::new(&cfg);
        let mut fell_back = 0;
        for input in inputs() {
            let out = c.step(&input);
            let clipped = Vec3::from_fn(|i, _| out.tau_unsaturated[i].clamp(-limits[i], limits[i]));
            assert_eq!(out.tau, clipped, "{law}");
            // mp-stsmc-qp solves only when its closed form is outside the limits.
            if out.qp.status == QpStatus::Unconstrained {
                assert_eq!(law, LawKind::MpStsmcQp);
                assert_eq!(out.tau, out.tau_unsaturated);
            } else {
                assert_eq!(out.qp.status, QpStatus::MaxIterations, "{law}");
                fell_back += 1;
            }
            assert_eq!(out.qp_fallbacks, fell_back);
        }
        assert!(fell_back > 10, "{law}: {fell_back} fallbacks");
    }
}

#[test]
fn mp_stsmc_qp_solves_only_where_its_closed_form_is_outside_the_limits() {
    // Limits at the 80th percentile of MP-STSMC's unlimited thrust on these states: some
    // steps inside them, some outside.
    let mut plain = Controller::new(&config(LawKind::MpStsmc, |_| {}));
    let taus: Vec<Vec3> = inputs().map(|input| plain.step(&input).tau).collect();
    let limits: [f64; 3] = std::array::from_fn(|i| {
        let mut xs: Vec<f64> = taus.iter().map(|t| t[i].abs()).collect();
        xs.sort_by(f64::total_cmp);
        xs[xs.len() * 4 / 5]
    });
    let cfg = config(LawKind::MpStsmcQp, |c| {
        c.actuator.thrust_limit = Some(limits)
    });
    let mut c = Controller::new(&cfg);
    let (mut solved, mut free) = (0, 0);
    for input in inputs() {
        let out = c.step(&input);
        let outside = (0..3).any(|i| out.tau_unsaturated[i].abs() > limits[i]);
        if outside {
            // The constrained optimum sits on the boundary of the box (to the interior-point
            // solver's distance from it).
            assert!(matches!(
                out.qp.status,
                QpStatus::Solved | QpStatus::AlmostSolved
            ));
            assert!(out.saturated);
            let on_bound = (0..3).any(|i| (out.tau[i].abs() - limits[i]).abs() < 1e-3 * limits[i]);
            assert!(on_bound, "{:?} in {limits:?}", out.tau);
            solved += 1;
        } else {
            assert_eq!(out.qp.status, QpStatus::Unconstrained);
            assert_eq!(out.tau, out.tau_unsaturated);
            assert!(!out.saturated);
            free += 1;
        }
    }
    assert!(solved > 5 && free > 5, "{solved} solved, {free} free");
}

/// With heading weight 1 the QP moves the thrust the least in the nominal inertia's metric
/// (Gauss's least constraint): where only the sway limit binds, the change `δτ` from the
/// closed form is the minimiser of `δτᵀ M̂⁻¹ δτ` with its sway part fixed, so `M̂⁻¹ δτ` has no
/// surge or yaw component (the optimality condition, checked here without the law's algebra).
/// Surge is uncoupled in M̂, so clipping would leave yaw alone; the projection does not.
#[test]
fn mp_stsmc_qp_moves_the_thrust_least_in_the_inertia_metric() {
    let mut plain = Controller::new(&config(LawKind::MpStsmc, |_| {}));
    let sways: Vec<f64> = inputs().map(|i| plain.step(&i).tau[1].abs()).collect();
    let mut sorted = sways.clone();
    sorted.sort_by(f64::total_cmp);
    let sway_limit = sorted[sorted.len() / 2];
    let cfg = config(LawKind::MpStsmcQp, |c| {
        c.actuator.thrust_limit = Some([1e4, sway_limit, 1e4]);
        c.controller.cmpc.mp_stsmc_qp_heading_weight = 1.0;
    });
    let m_inv = cfg
        .nominal_model()
        .mass()
        .try_inverse()
        .expect("M̂ is invertible");
    let mut c = Controller::new(&cfg);
    let mut checked = 0;
    for input in inputs() {
        let out = c.step(&input);
        if out.qp.status != QpStatus::Solved {
            continue;
        }
        let d = out.tau - out.tau_unsaturated;
        // On the bound to the interior-point solver's distance from it.
        assert!((out.tau[1].abs() - sway_limit).abs() < 1e-3 * sway_limit);
        let g = m_inv * d;
        assert!(
            g[0].abs() < 1e-5 * g[1].abs() && g[2].abs() < 1e-5 * g[1].abs(),
            "M̂⁻¹ δτ = {g:?} for δτ = {d:?}"
        );
        assert!(d[2].abs() > 1e-3 * d[1].abs(), "yaw unchanged: {d:?}");
        checked += 1;
    }
    assert!(checked > 5, "{checked} steps with the sway limit binding");
}

#[test]
fn mp_stsmc_qp_freezes_the_integrator_when_a_limit_binds() {
    let cfg = config(LawKind::MpStsmcQp, |c| {
        c.actuator.thrust_limit = Some([0.01, 0.01, 0.01]);
    });
    let mut c = Controller::new(&cfg);
    for _ in 0..10 {
        let out = c.step(&ControlInput::default());
        assert!(out.saturated);
        assert!(out.tau.iter().all(|t| t.abs() <= 0.01 * (1.0 + 1e-12)));
    }
    assert_eq!(c.integrator(), Vec3::zeros());
}

#[test]
fn only_the_real_time_controller_has_a_time_budget() {
    // 10 µs: shorter than any 30-variable interior-point solve.
    let cfg = config(LawKind::Cmpc, |c| {
        c.actuator.thrust_limit = Some([2.0, 1.5, 0.5]);
        c.controller.cmpc.time_budget_s = 1e-5;
    });
    let (mut sim, mut daemon) = (Controller::new(&cfg), Controller::real_time(&cfg));
    let mut out_of_time = 0;
    for input in inputs() {
        assert!(sim.step(&input).qp.status.usable());
        out_of_time += usize::from(daemon.step(&input).qp.status == QpStatus::MaxTime);
    }
    assert!(out_of_time > 0);
}

#[test]
fn a_solve_reports_and_is_budgeted_its_own_time_only() {
    // |x_i| <= 1, min ½|x|² + qᵀx: x = clamp(-q). Clarabel 0.11's solve time includes its
    // setup and every earlier solve's post-processing unless `Qp::solve` forgets them: the
    // reported time then exceeds the wall time around the call within a few solves.
    let budget = QpBudget {
        max_iter: 50,
        time_budget_s: 1.0,
        tolerance: 1e-9,
    };
    let p = DMatrix::<f64>::identity(3, 3);
    let mut qp = Qp::new(&p, 6, |r, c| r / 2 == c, budget).expect("a valid shape");
    let a = DMatrix::from_fn(6, 3, |r, c| match (r / 2 == c, r % 2) {
        (true, 0) => 1.0,
        (true, _) => -1.0,
        _ => 0.0,
    });
    qp.set_a(&a);
    qp.b_mut().fill(1.0);
    for k in 0..500 {
        let q = [-3.0, 0.5 + 1e-3 * f64::from(k), 2.0];
        qp.q_mut().copy_from_slice(&q);
        let t0 = std::time::Instant::now();
        let stats = qp.solve();
        let wall_ns = t0.elapsed().as_nanos();
        assert_eq!(stats.status, QpStatus::Solved, "solve {k}");
        assert!(
            u128::from(stats.solve_ns) <= wall_ns,
            "solve {k}: {stats:?} in {wall_ns} ns"
        );
        let want = [1.0, -q[1], -1.0];
        for (x, w) in qp.x().iter().zip(want) {
            assert!((x - w).abs() < 1e-6, "solve {k}: {:?}", qp.x());
        }
    }
}
