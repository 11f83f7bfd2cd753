use super::*;
use asv_shared::config::Config;
use asv_shared::operator::{Route, Waypoint};

fn controller(law: LawKind, f: impl FnOnce(&mut Config)) -> Controller {
    let mut cfg = Config::paper();
    cfg.controller.law = law;
    f(&mut cfg);
    cfg.validate().expect("valid test config");
    Controller::new(&cfg)
}

#[test]
fn sign_of_zero_is_zero() {
    assert_eq!(sign(0.0), 0.0);
    assert_eq!(sign(-0.0), 0.0);
    assert_eq!(sign(1e-300), 1.0);
    assert_eq!(sign(-3.0), -1.0);
}

fn at(t_s: f64) -> ControlInput {
    ControlInput {
        t_s,
        ..ControlInput::default()
    }
}

fn k2_of(law: LawKind) -> f64 {
    if law == LawKind::Stsmc { 0.2 } else { 0.07 }
}

#[test]
fn integrator_frozen_while_saturated() {
    for law in [LawKind::Stsmc, LawKind::MpStsmc] {
        // The paper's first step needs far more than 0.01 N of thrust: saturated.
        let mut c = controller(law, |cfg| {
            cfg.actuator.thrust_limit = Some([0.01, 0.01, 0.01])
        });
        for k in 0..10 {
            let out = c.step(&at(f64::from(k) * 0.01));
            assert!(out.saturated);
            assert!(out.tau.iter().all(|t| t.abs() <= 0.01));
            assert_eq!(out.z, Vec3::zeros(), "{law}");
        }
        // The plant reports that it applied less than was sent (its actuators saturated): the
        // period is not integrated; applied as sent, it is.
        let mut c = controller(law, |_| {});
        let first = c.step(&at(0.0));
        assert!(!first.saturated);
        let clipped = ControlInput {
            tau_applied: Some(first.tau * 0.5),
            ..at(0.01)
        };
        let second = c.step(&clipped);
        assert_eq!(second.z, Vec3::zeros(), "{law}");
        let as_sent = ControlInput {
            tau_applied: Some(second.tau),
            ..at(0.02)
        };
        let third = c.step(&as_sent);
        let expected = Vec3::from_fn(|i, _| -k2_of(law) * 0.01 * sign(second.sigma[i]));
        assert!((third.z - expected).norm() < 1e-15, "{law}");
        c.reset();
        assert_eq!(c.integrator(), Vec3::zeros());
    }
}

#[test]
fn integrator_advances_by_the_time_since_the_last_answered_state() {
    for law in [LawKind::Stsmc, LawKind::MpStsmc] {
        let k2 = k2_of(law);
        let mut c = controller(law, |_| {});
        let first = c.step(&at(0.0));
        assert_eq!(first.z, Vec3::zeros());
        assert!(first.sigma.iter().all(|s| *s != 0.0));
        // Every state answered: one period, z = -k2 Ts sign(σ) (SPEC §3).
        let second = c.step(&at(0.01));
        let one = Vec3::from_fn(|i, _| -k2 * 0.01 * sign(first.sigma[i]));
        assert!((second.z - one).norm() < 1e-15, "{law}");
        // Three stale states skipped by the daemon: four periods with the last σ answered.
        let third = c.step(&at(0.05));
        let four = Vec3::from_fn(|i, _| second.z[i] - k2 * 0.04 * sign(second.sigma[i]));
        assert!((third.z - four).norm() < 1e-15, "{law}");
        // A long silence is integrated over at most MAX_INTEGRATOR_PERIODS periods.
        let fourth = c.step(&at(60.0));
        let most = Vec3::from_fn(|i, _| third.z[i] - k2 * 0.1 * sign(third.sigma[i]));
        assert!((fourth.z - most).norm() < 1e-15, "{law}");
        // The same time again (no time passed) does not move it.
        let fifth = c.step(&at(60.0));
        assert_eq!(fifth.z, c.step(&at(60.0)).z);
    }
}

#[test]
fn laws_differ_only_in_their_terms() {
    let input = ControlInput {
        t_s: 3.0,
        eta: Vec3::new(0.2, 0.05, 1.0),
        nu: Vec3::new(0.1, -0.02, 0.05),
        tau_applied: None,
    };
    let outs: Vec<ControlOutput> = LawKind::ALL
        .iter()
        .map(|&l| controller(l, |_| {}).step(&input))
        .collect();
    // Same error and sliding variable for all laws.
    for o in &outs[1..] {
        assert_eq!(o.error, outs[0].error);
        assert_eq!(o.sigma, outs[0].sigma);
    }
    // sm-mpc: a = eta_d_ddot - lambda e_dot - k_mp sigma, checked through the thrust map.
    let c = controller(LawKind::SmMpc, |_| {});
    let r = outs[1].reference;
    let e_dot = rotation(input.eta[2]) * input.nu - r.eta_d_dot;
    let a = r.eta_d_ddot - e_dot - 0.75 * outs[1].sigma;
    let tau = c.thrust_for_acceleration(input.eta[2], &input.nu, &a);
    assert!((tau - outs[1].tau).norm() < 1e-12);
    // e(3 s) for the paper reference: x - 0.5, y - 0.1 cos(3π/20), psi - π cos(3π/20).
    let w = std::f64::consts::PI / 20.0;
    let e = Vec3::new(
        0.2 - 0.5,
        0.05 - 0.1 * (3.0 * w).cos(),
        1.0 - std::f64::consts::PI * (3.0 * w).cos(),
    );
    assert!((outs[0].error - e).norm() < 1e-12);
}

#[test]
fn lmpc_gains_stabilise_the_double_integrator() {
    let ts = 0.01;
    let LmpcGains { kp, kd } = lmpc_gains(ts, 100, 1.0, 0.0, 0.25);
    assert!(kp > 0.0 && kd > 0.0, "kp={kp} kd={kd}");
    // Closed loop x+ = (A - B K) x has spectral radius < 1.
    let a = Matrix2::new(
        1.0 - ts * ts / 2.0 * kp,
        ts - ts * ts / 2.0 * kd,
        -ts * kp,
        1.0 - ts * kd,
    );
    let (tr, det) = (a.trace(), a.determinant());
    let disc = tr * tr - 4.0 * det;
    let radius = if disc < 0.0 {
        det.sqrt()
    } else {
        (tr.abs() + disc.sqrt()) / 2.0
    };
    assert!(radius < 1.0, "spectral radius {radius}");
    // A one-step horizon penalises only the next state: its gain is the one-step optimum.
    let LmpcGains { kp: kp1, kd: kd1 } = lmpc_gains(ts, 1, 1.0, 0.0, 0.25);
    let b1 = ts * ts / 2.0;
    assert!((kp1 - b1 / (0.25 + b1 * b1)).abs() < 1e-12);
    assert!((kd1 - b1 * ts / (0.25 + b1 * b1)).abs() < 1e-12);
    // Longer horizons converge to the infinite-horizon gain.
    let kp_a = lmpc_gains(ts, 2000, 1.0, 0.0, 0.25).kp;
    let kp_b = lmpc_gains(ts, 4000, 1.0, 0.0, 0.25).kp;
    assert!((kp_a - kp_b).abs() < 1e-6 * kp_b);
}

#[test]
fn heading_wrap_keeps_error_continuous() {
    let mut c = controller(LawKind::MpStsmc, |cfg| cfg.controller.wrap_heading = true);
    // The vessel has turned three times: psi near 6π while the reference starts at π.
    let turns = 3.0 * std::f64::consts::TAU;
    let mut prev: Option<f64> = None;
    for k in 0..200 {
        let t = k as f64 * 0.01;
        let psi = turns + 0.5 + 2.0 * t; // a fast turn through several wraps of ±π
        let out = c.step(&ControlInput {
            t_s: t,
            eta: Vec3::new(0.0, 0.0, psi),
            nu: Vec3::new(0.0, 0.0, 2.0),
            tau_applied: None,
        });
        // The reference reported (published, scored) is the one tracked.
        assert!((out.reference.eta_d[2] - (psi - out.error[2])).abs() < 1e-12);
        if k == 0 {
            // The first error is put in [-π, π).
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&out.error[2]));
        }
        assert!(
            out.error[2].abs() <= std::f64::consts::PI + 4.0,
            "error {}",
            out.error[2]
        );
        if let Some(p) = prev {
            assert!(
                (out.error[2] - p).abs() < 0.05,
                "jump from {p} to {} at k={k}",
                out.error[2]
            );
        }
        prev = Some(out.error[2]);
    }
    // Without wrapping the error is the raw difference.
    let mut c = controller(LawKind::MpStsmc, |_| {});
    let out = c.step(&ControlInput {
        t_s: 0.0,
        eta: Vec3::new(0.0, 0.0, turns),
        nu: Vec3::zeros(),
        tau_applied: None,
    });
    assert!((out.error[2] - (turns - std::f64::consts::PI)).abs() < 1e-12);
    // The paper's start, e = -π exactly, is already on the branch wrapping picks: on == off.
    let mut on = controller(LawKind::MpStsmc, |cfg| cfg.controller.wrap_heading = true);
    let mut off = controller(LawKind::MpStsmc, |_| {});
    let (a, b) = (on.step(&at(0.0)), off.step(&at(0.0)));
    assert_eq!(a.error[2], -std::f64::consts::PI);
    assert_eq!(a, b);
}

#[test]
fn the_envelope_refuses_what_the_law_cannot_act_on() {
    let env = Envelope::from_config(&Config::paper());
    let ok = ControlInput {
        t_s: 1.0,
        eta: Vec3::new(0.5, -0.1, 3.0),
        nu: Vec3::new(0.2, 0.0, 0.1),
        tau_applied: None,
    };
    assert_eq!(env.check(&ok), Ok(()));
    let with = |f: fn(&mut ControlInput)| {
        let mut i = ok;
        f(&mut i);
        env.check(&i)
    };
    assert_eq!(
        with(|i| i.eta[2] = f64::NAN),
        Err(Refusal::NonFinite {
            field: "eta",
            index: 2
        })
    );
    assert_eq!(
        with(|i| i.nu[1] = f64::NEG_INFINITY),
        Err(Refusal::NonFinite {
            field: "nu",
            index: 1
        })
    );
    assert_eq!(
        with(|i| i.t_s = f64::INFINITY),
        Err(Refusal::NonFinite {
            field: "t",
            index: 0
        })
    );
    assert!(matches!(
        with(|i| i.t_s = -1.0),
        Err(Refusal::OutsideEnvelope { field: "t", .. })
    ));
    assert!(matches!(
        with(|i| i.eta[1] = -2e7),
        Err(Refusal::OutsideEnvelope { field: "y", .. })
    ));
    // The plant's divergence speed (20 m/s in the paper config) bounds |ν|.
    assert!(matches!(
        with(|i| i.nu = Vec3::new(15.0, 15.0, 0.0)),
        Err(Refusal::OutsideEnvelope { field: "|nu|", .. })
    ));
    assert_eq!(with(|i| i.nu = Vec3::new(14.0, 14.0, 0.0)), Ok(()));
}

/// A smooth synthetic motion near the paper reference: the state at step `k`.
fn near_paper(k: usize) -> ControlInput {
    let t = k as f64 * 0.01;
    let r = asv_shared::reference::PaperTrajectory::default().sample(t);
    let wobble = Vec3::new(
        0.03 * (0.7 * t).sin(),
        -0.02 * (0.5 * t).cos(),
        0.05 * t.sin(),
    );
    let wobble_dot = Vec3::new(
        0.021 * (0.7 * t).cos(),
        0.01 * (0.5 * t).sin(),
        0.05 * t.cos(),
    );
    let eta = r.eta_d + wobble;
    ControlInput {
        t_s: t,
        eta,
        nu: rotation(eta[2]).transpose() * (r.eta_d_dot + wobble_dot),
        tau_applied: None,
    }
}

fn settings_of(c: &Controller, f: impl FnOnce(&mut Settings)) -> Settings {
    let mut cfg = Config::paper();
    cfg.controller = c.gains;
    let mut s = Settings::from_config(&cfg);
    f(&mut s);
    s.seq += 1;
    s
}

/// Thrust of `c` over steps `from..to` of [`near_paper`], with `switch` applied (adopt, then
/// step) at `at`.
fn thrusts(c: &mut Controller, to: usize, at: usize, switch: &Settings) -> Vec<Vec3> {
    (0..to)
        .map(|k| {
            let input = near_paper(k);
            if k == at {
                c.adopt(switch, &input);
            }
            c.step(&input).tau
        })
        .collect()
}

fn largest_step(taus: &[Vec3]) -> f64 {
    taus.windows(2)
        .map(|w| (w[1] - w[0]).norm())
        .fold(0.0, f64::max)
}

#[test]
fn law_switch_is_bumpless() {
    let at = 500;
    for (from, to) in [
        (LawKind::MpStsmc, LawKind::Stsmc),
        (LawKind::Stsmc, LawKind::MpStsmc),
        (LawKind::SmMpc, LawKind::Stsmc),
        (LawKind::Lmpc, LawKind::MpStsmc),
        // Without limits the QP laws are their unconstrained forms, and so is the switch.
        (LawKind::MpStsmc, LawKind::MpStsmcQp),
        (LawKind::MpStsmcQp, LawKind::Stsmc),
        (LawKind::Cmpc, LawKind::MpStsmcQp),
    ] {
        let mut c = controller(from, |_| {});
        let switch = settings_of(&c, |s| s.controller.law = to);
        let mut same = controller(from, |_| {});
        let taus = thrusts(&mut c, at + 100, at, &switch);
        let reference = thrusts(&mut same, at + 1, usize::MAX, &switch);
        assert_eq!(c.law(), to);
        assert_eq!(c.settings_seq(), 1);
        // The first command of the new law is the one the old law would have sent.
        assert!((taus[at] - reference[at]).norm() < 1e-9, "{from} -> {to}");
        // The step into the switch is like the old law's steps; the one after it like the new
        // law's own (stsmc's √|σ| term steps more than sm-mpc's linear feedback).
        let before = largest_step(&taus[at - 100..at]);
        let into = (taus[at] - taus[at - 1]).norm();
        assert!(into <= 2.0 * before, "{from} -> {to}: {into} vs {before}");
        let after = largest_step(&taus[at + 1..]);
        let out_of = (taus[at + 1] - taus[at]).norm();
        assert!(out_of <= 2.0 * after, "{from} -> {to}: {out_of} vs {after}");
        // Starting the new law afresh (z = 0) at the switch instead steps much more.
        let mut fresh = controller(to, |_| {});
        let fresh_tau = fresh.step(&near_paper(at)).tau;
        let naive = (fresh_tau - taus[at - 1]).norm();
        assert!(naive > 2.0 * before, "{from} -> {to}: {naive} vs {before}");
    }
}

#[test]
fn switching_to_a_law_without_integrator_drops_it() {
    let mut c = controller(LawKind::MpStsmc, |_| {});
    let switch = settings_of(&c, |s| s.controller.law = LawKind::SmMpc);
    thrusts(&mut c, 300, 200, &switch);
    assert_eq!(c.law(), LawKind::SmMpc);
    assert_eq!(c.integrator(), Vec3::zeros());
}

#[test]
fn gain_changes_are_bumpless_too() {
    let at = 400;
    let changes: [fn(&mut Settings); 3] = [
        |s| s.controller.mp_stsmc.k1 = [0.7; 3],
        |s| s.controller.lambda = [2.0, 1.5, 0.5],
        |s| s.controller.t_d_s = 0.5,
    ];
    for change in changes {
        let mut c = controller(LawKind::MpStsmc, |_| {});
        let switch = settings_of(&c, change);
        let mut same = controller(LawKind::MpStsmc, |_| {});
        let taus = thrusts(&mut c, at + 1, at, &switch);
        let reference = thrusts(&mut same, at + 1, usize::MAX, &switch);
        assert!((taus[at] - reference[at]).norm() < 1e-9);
        assert_eq!(c.gains, switch.controller);
    }
}

#[test]
fn lmpc_gains_are_rebuilt_only_when_its_weights_change() {
    let input = near_paper(100);
    let mut c = controller(LawKind::Lmpc, |_| {});
    let Law::Lmpc(before) = c.law else {
        panic!("lmpc expected")
    };
    // A change elsewhere (λ is not used by lmpc) keeps the gains.
    let s = settings_of(&c, |s| s.controller.lambda = [3.0; 3]);
    c.adopt(&s, &input);
    assert_eq!(c.law, Law::Lmpc(before));
    let s = settings_of(&c, |s| s.controller.lmpc.q = 4.0);
    c.adopt(&s, &input);
    let Law::Lmpc(after) = c.law else {
        panic!("lmpc expected")
    };
    assert_eq!(after, lmpc_gains(0.01, 100, 4.0, 0.0, 0.25));
    assert!(after.kp > before.kp);
}

/// One 3 m leg along x at 0.2 m/s.
fn one_leg_route() -> Route {
    let w = Waypoint {
        x: 3.0,
        y: 0.0,
        psi: 0.0,
        speed: 0.2,
    };
    Route::new(&[w], 0.1).expect("route")
}

#[test]
fn a_new_reference_takes_effect_from_the_adopting_state() {
    let mut c = controller(LawKind::MpStsmc, |_| {});
    for k in 0..100 {
        c.step(&near_paper(k));
    }
    let z = c.integrator();
    let input = near_paper(100);
    let route = one_leg_route();
    let s = settings_of(&c, |s| s.reference = Some(ReferenceRequest::Route(route)));
    c.adopt(&s, &input);
    assert_eq!(c.integrator(), z, "a reference change resets nothing");
    let out = c.step(&input);
    assert_eq!(out.kind, ReferenceKind::Route);
    assert_eq!(
        out.reference.eta_d, input.eta,
        "the route starts at the vessel's pose"
    );
    let p = out.route.expect("route progress");
    assert_eq!((p.leg, p.legs, p.done), (0, 1, false));
    let msg = Controller::reference_message(&out, 7, input.t_s);
    assert_eq!(
        (msg.kind, msg.route_legs, msg.route_done),
        (ReferenceKind::Route as u32, 1, 0)
    );
    // Adopting the same settings again does not restart the route.
    let later = near_paper(300);
    let before = c.step(&later).reference;
    c.adopt(&s, &later);
    assert_eq!(c.step(&later).reference, before);
    // Station keeping, then back to the configured reference.
    let station = settings_of(&c, |s| {
        s.reference = Some(ReferenceRequest::Station {
            eta_d: [1.0, 2.0, 0.5],
        })
    });
    c.adopt(&station, &later);
    let out = c.step(&later);
    assert_eq!(out.reference.eta_d, Vec3::new(1.0, 2.0, 0.5));
    assert_eq!(out.kind, ReferenceKind::Station);
    c.adopt(&settings_of(&c, |s| s.reference = None), &later);
    let paper = asv_shared::reference::PaperTrajectory::default().sample(later.t_s);
    assert_eq!(c.step(&later).reference, paper);
    let cmd = c.command_message(&out, 1, 1, later.t_s);
    assert_eq!(cmd.settings_seq, c.settings_seq());
}

#[test]
fn hold_keeps_the_pose_of_the_first_hold_state_and_a_route_pauses() {
    let mut c = controller(LawKind::MpStsmc, |_| {});
    let route = one_leg_route();
    let at = |t: f64, x: f64| ControlInput {
        t_s: t,
        eta: Vec3::new(x, 0.0, 0.0),
        nu: Vec3::zeros(),
        tau_applied: None,
    };
    let s = settings_of(&c, |s| s.reference = Some(ReferenceRequest::Route(route)));
    c.adopt(&s, &at(0.0, 0.0));
    let on_route = c.step(&at(4.0, 0.0)).reference;
    c.set_mode(MODE_HOLD);
    let first = c.step(&at(4.0, 0.1));
    assert_eq!(first.kind, ReferenceKind::Hold);
    assert_eq!(first.reference.eta_d, Vec3::new(0.1, 0.0, 0.0));
    assert_eq!(first.reference.eta_d_dot, Vec3::zeros());
    let later = c.step(&at(9.0, 0.3));
    assert_eq!(later.reference.eta_d, Vec3::new(0.1, 0.0, 0.0));
    assert!(later.route.is_some(), "the route stays active in hold");
    // Leaving hold after 5 s + 5 s: the route continues where it paused.
    c.set_mode(PlantMode::Auto as u32);
    let resumed = c.step(&at(14.0, 0.1));
    assert_eq!(resumed.kind, ReferenceKind::Route);
    assert!((resumed.reference.eta_d - on_route.eta_d).norm() < 1e-12);
}

#[test]
fn estop_freezes_the_integrator() {
    let mut c = controller(LawKind::Stsmc, |_| {});
    c.step(&near_paper(0));
    let z = c.integrator();
    c.set_mode(MODE_ESTOP);
    for k in 1..50 {
        c.step(&near_paper(k));
    }
    assert_eq!(c.integrator(), z);
    c.set_mode(PlantMode::Auto as u32);
    c.step(&near_paper(50));
    assert_ne!(c.integrator(), z);
}

#[test]
fn switching_to_and_from_the_qp_laws_keeps_the_limits_and_the_rate() {
    let (limit, rate) = ([8.0, 6.0, 2.0], [20.0, 15.0, 5.0]);
    let at = 300;
    for (from, to) in [
        (LawKind::MpStsmc, LawKind::Cmpc),
        (LawKind::Cmpc, LawKind::MpStsmc),
        (LawKind::MpStsmc, LawKind::MpStsmcQp),
        (LawKind::MpStsmcQp, LawKind::Cmpc),
        (LawKind::MpStsmcQp, LawKind::MpStsmc),
    ] {
        let mut c = controller(from, |cfg| {
            cfg.actuator.thrust_limit = Some(limit);
            cfg.actuator.rate_limit = Some(rate);
        });
        let switch = settings_of(&c, |s| s.controller.law = to);
        let taus = thrusts(&mut c, at + 50, at, &switch);
        assert_eq!(c.law(), to);
        for (k, t) in taus.iter().enumerate() {
            assert!(
                (0..3).all(|i| t[i].abs() <= limit[i] * (1.0 + 1e-12)),
                "{from} -> {to}"
            );
            // The QP laws hold the rate limit from the last thrust sent, whichever law sent it.
            if k > 0 && [from, to][usize::from(k >= at)] != LawKind::MpStsmc {
                for i in 0..3 {
                    let d = (t[i] - taus[k - 1][i]).abs();
                    assert!(
                        d <= rate[i] * 0.01 * (1.0 + 1e-9),
                        "{from} -> {to} at {k}: {d}"
                    );
                }
            }
        }
    }
}

/// With thrusters configured, the command is what they achieve of the law's force, and while
/// they fall short the super-twisting integrator is frozen, as for any saturation.
#[test]
fn thrusters_that_fall_short_saturate_the_command_and_freeze_the_integrator() {
    use asv_shared::thrusters::{AllocationConfig, Layout};
    let tiny = |cfg: &mut Config| {
        let mut t = AllocationConfig {
            layout: Layout::VectoredFour,
            ..AllocationConfig::default()
        }
        .thrusters();
        for th in &mut t {
            th.max_forward_n = 0.01;
            th.max_reverse_n = 0.01;
        }
        cfg.allocation.layout = Layout::Custom;
        cfg.allocation.thruster = t;
    };
    for law in [LawKind::Stsmc, LawKind::MpStsmc] {
        let mut c = controller(law, tiny);
        for k in 0..10 {
            let out = c.step(&at(f64::from(k) * 0.01));
            assert!(out.saturated, "{law}");
            // Four thrusters of 0.01 N at 45°: at most 4 · 0.01 · cos 45° of surge.
            assert!(out.tau[0].abs() <= 0.04 * std::f64::consts::FRAC_1_SQRT_2 + 1e-12);
            assert_ne!(out.tau, out.tau_unsaturated);
            assert_eq!(out.z, Vec3::zeros(), "{law}");
        }
        // Thrusters large enough: the law's own force, and the integrator runs.
        let mut c = controller(law, |cfg| {
            cfg.allocation.layout = Layout::VectoredFour;
        });
        let ideal = controller(law, |_| {}).step(&at(0.0));
        let first = c.step(&at(0.0));
        assert!(!first.saturated);
        assert!((first.tau - ideal.tau).norm() < 1e-9 * (1.0 + ideal.tau.norm()));
        let second = c.step(&at(0.01));
        assert_ne!(second.z, Vec3::zeros(), "{law}");
    }
}
