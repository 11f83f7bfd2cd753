use super::*;
use asv_shared::model::{ModelPreset, rotation};

fn calm(preset: ModelPreset) -> Config {
    let mut cfg = Config::paper();
    cfg.plant.model.preset = preset;
    cfg.plant.disturbance_scale = 0.0;
    cfg
}

/// With no thrust and no disturbance dE/dt = -νᵀ D(ν) ν (C does no work). For `cybership2` the
/// symmetric part of D is indefinite at small sway speed (d23 + d32 ≈ 7.2 against
/// d22 d33 ≈ 1.7), so E can rise briefly there: pure yaw at 0.5 rad/s does, by about 1e-8 J.
/// We assert the power balance at every step, that E never rises while νᵀ D ν ≥ 0, and that it
/// decays overall.
#[test]
fn kinetic_energy_never_increases_without_thrust() {
    let cfg = calm(ModelPreset::Cybership2);
    let dt = cfg.physics_dt_s();
    let mut rises_outside_dissipative_region = 0;
    for &(u, v, r) in &[
        (1.0, 0.0, 0.0),
        (0.5, 0.3, 0.2),
        (-0.4, 0.5, -0.3),
        (0.8, -0.6, 0.4),
        (0.0, 0.0, 0.5),
        (1.5, 1.0, -0.8),
        (0.0, 0.1, -0.2),
    ] {
        let mut p = Plant::new(&cfg);
        let nu0 = Vec3::new(u, v, r);
        p.set_state(Vec3::zeros(), nu0);
        let m = *p.model();
        let dissipation = |nu: &Vec3| nu.dot(&(m.damping(nu) * nu));
        let mut e_prev = m.kinetic_energy(&nu0);
        for _ in 0..20_000 {
            let (nu_a, d_a) = (p.nu(), dissipation(&p.nu()));
            assert_eq!(p.step(), Health::Ok);
            let (nu_b, d_b) = (p.nu(), dissipation(&p.nu()));
            let e = m.kinetic_energy(&nu_b);
            let expected = -0.5 * (d_a + d_b) * dt;
            assert!(
                (e - e_prev - expected).abs() <= 1e-2 * (d_a.abs() + d_b.abs()) * dt + 1e-12,
                "power balance at nu={nu_a:?}: dE={} expected {expected}",
                e - e_prev
            );
            if d_a >= 0.0 && d_b >= 0.0 {
                assert!(
                    e <= e_prev + 1e-15,
                    "energy rose from {e_prev} to {e} at nu={nu_b:?} (nu0={nu0:?})"
                );
            } else if e > e_prev {
                rises_outside_dissipative_region += 1;
            }
            e_prev = e;
        }
        assert!(
            e_prev < 0.5 * m.kinetic_energy(&nu0),
            "energy should decay, still {e_prev} (nu0={nu0:?})"
        );
    }
    // The indefinite region is real for this parameter set, not an integration artefact.
    assert!(rises_outside_dissipative_region > 0);
}

#[test]
fn rk4_is_fourth_order() {
    let mut cfg = Config::paper();
    cfg.plant.disturbance_scale = 1.0;
    let run = |dt: f64| {
        let mut p = Plant::new(&cfg).with_dt(dt);
        p.set_state(Vec3::new(0.0, 0.0, 0.2), Vec3::new(0.6, 0.3, 0.2));
        p.set_thrust(Vec3::new(20.0, 8.0, 6.0)).ok();
        let n = (1.0 / dt).round() as usize;
        for _ in 0..n {
            p.step();
        }
        let mut x = [0.0; 6];
        x[..3].copy_from_slice(p.eta().as_slice());
        x[3..].copy_from_slice(p.nu().as_slice());
        x
    };
    let exact = run(1e-4);
    let err = |dt: f64| {
        let x = run(dt);
        x.iter()
            .zip(&exact)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let (e1, e2) = (err(0.04), err(0.02));
    let ratio = e1 / e2;
    assert!(
        (12.0..20.0).contains(&ratio),
        "error ratio {ratio} (errors {e1:e}, {e2:e})"
    );
}

#[test]
fn earth_frame_form_matches_body_thrust() {
    // tau* in the earth frame with M* = R M Rᵀ etc. gives the same motion as tau = Rᵀ tau*.
    let m = VesselModel::preset(ModelPreset::Paper);
    for &(psi, nu) in &[
        (0.3, Vec3::new(0.5, -0.2, 0.1)),
        (-2.0, Vec3::new(-0.1, 0.4, -0.3)),
        (3.0, Vec3::new(1.0, 0.0, 0.7)),
    ] {
        let r = rotation(psi);
        let eta_dot = r * nu;
        let a = Vec3::new(0.3, -0.1, 0.05); // desired earth-frame acceleration
        let s = asv_shared::model::skew_yaw(nu[2]);
        let m_star = r * m.mass() * r.transpose();
        let c_star = r * (m.coriolis(&nu) - m.mass() * s) * r.transpose();
        let d_star = r * m.damping(&nu) * r.transpose();
        let tau_star = m_star * a + c_star * eta_dot + d_star * eta_dot;
        let tau = r.transpose() * tau_star;
        // The body-frame dynamics under tau reproduce eta_ddot = a.
        let nu_dot = m.nu_dot(psi, &nu, &tau, &Vec3::zeros());
        let eta_ddot = r * nu_dot + r * s * nu;
        assert!((eta_ddot - a).norm() < 1e-10, "{eta_ddot:?} vs {a:?}");
    }
}

#[test]
fn non_finite_thrust_is_rejected_and_previous_held() {
    let mut p = Plant::new(&Config::paper());
    p.set_thrust(Vec3::new(1.0, 2.0, 3.0)).ok();
    assert!(p.set_thrust(Vec3::new(f64::NAN, 0.0, 0.0)).is_err());
    assert!(p.set_thrust(Vec3::new(0.0, f64::INFINITY, 0.0)).is_err());
    assert_eq!(p.thrust(), Vec3::new(1.0, 2.0, 3.0));
}

#[test]
fn actuator_saturates() {
    let mut cfg = Config::paper();
    cfg.actuator.thrust_limit = Some([8.0, 6.0, 2.0]);
    let mut p = Plant::new(&cfg);
    assert_eq!(
        p.set_thrust(Vec3::new(100.0, -100.0, 1.0)),
        Ok(Vec3::new(8.0, -6.0, 1.0))
    );
}

#[test]
fn divergence_is_detected_and_state_frozen() {
    let mut cfg = calm(ModelPreset::Paper);
    cfg.plant.max_speed = 2.0;
    let mut p = Plant::new(&cfg);
    p.set_thrust(Vec3::new(1e4, 0.0, 0.0)).ok();
    let mut diverged_at = None;
    for k in 0..10_000 {
        if p.step() == Health::Diverged {
            diverged_at = Some(k);
            break;
        }
    }
    assert!(diverged_at.is_some());
    let frozen = (p.eta(), p.nu());
    assert_eq!(p.step(), Health::Diverged);
    assert_eq!((p.eta(), p.nu()), frozen);
    assert!(p.nu().norm() <= 2.0);
    assert_eq!(
        p.state_message(0, Vec3::zeros()).mode,
        PlantMode::Diverged as u32
    );
}

/// The RK4 step of SPEC §1 written the plain way on the model's public functions: libm's sin and
/// cos at every stage, the dense products M⁻¹ (τ − C ν − D ν) + Rᵀ Γ and η̇ = R ν.
fn reference_step(p: &Plant, scale: f64, t: f64, h: f64, x: &[f64; 6]) -> [f64; 6] {
    use asv_shared::model::disturbance;
    let m = p.model();
    let tau = p.thrust();
    let f = |t: f64, x: &[f64; 6]| -> [f64; 6] {
        let nu = Vec3::new(x[3], x[4], x[5]);
        let gamma = disturbance(t, &nu, scale);
        let eta_dot = rotation(x[2]) * nu;
        let nu_dot = m.mass_inv() * (tau - m.coriolis(&nu) * nu - m.damping(&nu) * nu)
            + rotation(x[2]).transpose() * gamma;
        [
            eta_dot[0], eta_dot[1], eta_dot[2], nu_dot[0], nu_dot[1], nu_dot[2],
        ]
    };
    let add = |x: &[f64; 6], k: &[f64; 6], a: f64| -> [f64; 6] {
        std::array::from_fn(|i| x[i] + a * k[i])
    };
    let k1 = f(t, x);
    let k2 = f(t + h / 2.0, &add(x, &k1, h / 2.0));
    let k3 = f(t + h / 2.0, &add(x, &k2, h / 2.0));
    let k4 = f(t + h, &add(x, &k3, h));
    std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// The plant's `[x, y, ψ, u, v, r]`.
fn state_of(p: &Plant) -> [f64; 6] {
    let (eta, nu) = (p.eta(), p.nu());
    [eta[0], eta[1], eta[2], nu[0], nu[1], nu[2]]
}

/// The plant's step (on the model's `nu_dot`, the code the laws and the estimator share)
/// against RK4 over eq. 1 in its dense matrix form from the same state at every step, with the
/// thrust changed every 10 steps as a controller would: the one-step difference stays within
/// rounding, on a run that turns through a whole revolution (ψ crosses ±π and grows past 2π).
/// Printed: the worst difference per step size.
#[test]
fn step_matches_rk4_over_the_matrix_form_of_eq_1() {
    let cfg = Config::paper();
    let scale = cfg.plant.disturbance_scale;
    for dt in [1e-3, 1e-2, 0.1] {
        let mut p = Plant::new(&cfg).with_dt(dt);
        p.set_state(Vec3::new(0.0, 0.0, -3.0), Vec3::new(0.4, -0.2, 0.9));
        let mut worst = 0.0_f64;
        for k in 0..20_000_u32 {
            if k % 10 == 0 {
                let a = f64::from(k) * 1e-3;
                p.set_thrust(Vec3::new(
                    3.0 * a.sin(),
                    2.0 * a.cos(),
                    1.5 + (3.0 * a).sin(),
                ))
                .ok();
            }
            let x0 = state_of(&p);
            let want = reference_step(&p, scale, p.t_s(), dt, &x0);
            assert_eq!(p.step(), Health::Ok);
            let got = state_of(&p);
            // Relative to the size of the state and of its change over the step.
            for i in 0..6 {
                let size = x0[i].abs().max(1.0);
                worst = worst.max((got[i] - want[i]).abs() / size);
            }
        }
        println!("dt = {dt}: worst one-step difference {worst:e}");
        assert!(worst <= 1e-14, "dt = {dt}: one-step difference {worst:e}");
        assert!(
            p.eta()[2].abs() > 2.0 * std::f64::consts::PI,
            "ψ = {}",
            p.eta()[2]
        );
    }
}

/// The ground-truth disturbance force of the state message is `M Rᵀ Γ` of eq. 3 at every tick
/// of a turning run.
#[test]
fn disturbance_force_agrees_with_the_model_function() {
    use asv_shared::model::{disturbance, disturbance_force_body};
    let cfg = Config::paper();
    let mut p = Plant::new(&cfg);
    p.set_state(Vec3::new(0.0, 0.0, 2.5), Vec3::new(0.5, -0.3, 1.1));
    p.set_thrust(Vec3::new(4.0, 3.0, 1.0)).ok();
    for tick in 0..500 {
        let gamma = disturbance(p.t_s(), &p.nu(), cfg.plant.disturbance_scale);
        let want = disturbance_force_body(p.model(), p.eta()[2], &gamma);
        let got = p.disturbance_force();
        assert!(
            (got - want).amax() <= 1e-14 * want.amax().max(1.0),
            "tick {tick}: {got:?} vs {want:?}"
        );
        p.run_steps(10);
    }
}

/// A non-finite component anywhere in the state is divergence, and the state is kept as it was.
#[test]
fn a_non_finite_state_is_divergence() {
    let cfg = Config::paper();
    for i in 0..6 {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut x = [0.1, -0.2, 0.3, 0.4, 0.0, -0.1];
            x[i] = bad;
            let mut p = Plant::new(&cfg);
            p.set_state(Vec3::new(x[0], x[1], x[2]), Vec3::new(x[3], x[4], x[5]));
            assert_eq!(p.step(), Health::Diverged, "component {i} = {bad}");
            assert_eq!(p.t_s(), 0.0);
        }
    }
}

/// Properties of the model and the step over random states, step sizes and vessels (the two
/// presets and `configs/vessel-example.toml`'s).
mod properties {
    use super::*;
    use crate::disturbance::PaperDisturbance;
    use crate::physics::{State, rk4_step};
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn vessels() -> Vec<VesselModel> {
        let example = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/vessel-example.toml"
        );
        let cfg = Config::load(Some(std::path::Path::new(example))).expect("vessel-example.toml");
        vec![
            VesselModel::preset(ModelPreset::Paper),
            VesselModel::preset(ModelPreset::Cybership2),
            cfg.plant_model(),
        ]
    }

    const CALM: PaperDisturbance = PaperDisturbance { scale: 0.0 };

    fn state() -> impl Strategy<Value = State> {
        (
            (-50.0..50.0, -50.0..50.0, -PI..PI),
            (-2.0..2.0, -1.0..1.0, -1.0..1.0),
        )
            .prop_map(|((x, y, psi), (u, v, r))| State {
                eta: Vec3::new(x, y, psi),
                nu: Vec3::new(u, v, r),
            })
    }

    fn thrust() -> impl Strategy<Value = Vec3> {
        (-20.0..20.0, -20.0..20.0, -5.0..5.0).prop_map(|(a, b, c)| Vec3::new(a, b, c))
    }

    /// Moving on every axis, with small thrust (runs whose velocity still crosses zero, where
    /// |u|, |v|, |r| in D(ν) bend the right-hand side and RK4's order drops, are set aside).
    fn cruising() -> impl Strategy<Value = (State, Vec3)> {
        (
            state(),
            (0.6..2.0, 0.3..1.0, 0.3..1.0),
            (-2.0..2.0, -2.0..2.0, -0.5..0.5),
        )
            .prop_map(|(s, (u, v, r), (a, b, c))| {
                (
                    State {
                        eta: s.eta,
                        nu: Vec3::new(u, v, r),
                    },
                    Vec3::new(a, b, c),
                )
            })
    }

    proptest! {
        // Deterministic: the same cases on every run, no regression files.
        #![proptest_config(ProptestConfig {
            cases: 64,
            rng_seed: proptest::test_runner::RngSeed::Fixed(1),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// Without thrust or disturbance, C(ν) does no work: over a step the kinetic energy
        /// changes by the damping's power, −νᵀ D(ν) ν integrated by the trapezoid rule.
        #[test]
        fn unforced_energy_changes_only_by_the_damping(x in state(), vessel in 0usize..3, h in 1e-4..1e-2) {
            let m = vessels()[vessel];
            let next = rk4_step(&m, &CALM, 0.0, &x, &Vec3::zeros(), h);
            let power = |nu: &Vec3| -nu.dot(&(m.damping(nu) * nu));
            let (pa, pb) = (power(&x.nu), power(&next.nu));
            let de = m.kinetic_energy(&next.nu) - m.kinetic_energy(&x.nu);
            prop_assert!(
                (de - 0.5 * (pa + pb) * h).abs() <= 1e-2 * (pa.abs() + pb.abs()) * h + 1e-13,
                "dE {de:e} against the damping's {:e}", 0.5 * (pa + pb) * h
            );
        }

        /// With Γ = 0 the earth frame's orientation does not matter: turning the start pose by α
        /// about the origin turns the stepped pose by α and leaves ν (body frame) as it was.
        #[test]
        fn a_turned_earth_frame_commutes_with_the_step(
            x in state(), tau in thrust(), alpha in -PI..PI, vessel in 0usize..3, h in 1e-4..1e-2
        ) {
            let m = vessels()[vessel];
            let turn = |s: &State| State {
                eta: rotation(alpha) * Vec3::new(s.eta[0], s.eta[1], 0.0)
                    + Vec3::new(0.0, 0.0, s.eta[2] + alpha),
                nu: s.nu,
            };
            let a = turn(&rk4_step(&m, &CALM, 0.0, &x, &tau, h));
            let b = rk4_step(&m, &CALM, 0.0, &turn(&x), &tau, h);
            let size = 1.0 + x.eta.norm();
            prop_assert!((a.eta - b.eta).amax() <= 1e-12 * size, "{:?} vs {:?}", a.eta, b.eta);
            prop_assert!((a.nu - b.nu).amax() <= 1e-12, "{:?} vs {:?}", a.nu, b.nu);
        }

        /// RK4 is fourth order: halving the step divides the error over a fixed time by about
        /// 2⁴ = 16 (against a run at a step 1/16 of the finer one), under the paper
        /// disturbance, wherever the right-hand side is smooth.
        #[test]
        fn rk4_is_fourth_order_while_cruising((x, tau) in cruising(), vessel in 0usize..3) {
            let m = vessels()[vessel];
            let sea = PaperDisturbance { scale: 1.0 };
            // The state after 0.4 s at step h, and whether a velocity component changed sign
            // on the way (where |·| bends the right-hand side).
            let run = |h: f64| {
                let (mut s, mut crossed) = (x, false);
                let n = (0.4 / h).round() as u32;
                for k in 0..n {
                    let next = rk4_step(&m, &sea, f64::from(k) * h, &s, &tau, h);
                    crossed |= (0..3).any(|i| next.nu[i].signum() != s.nu[i].signum());
                    s = next;
                }
                (s, crossed)
            };
            let (exact, crossed) = run(0.02 / 16.0);
            prop_assume!(!crossed);
            let err = |h: f64| {
                let (s, _) = run(h);
                (s.eta - exact.eta).norm() + (s.nu - exact.nu).norm()
            };
            let (coarse, fine) = (err(0.04), err(0.02));
            // Where both errors are at rounding level there is no order to see.
            prop_assume!(fine > 1e-12);
            let ratio = coarse / fine;
            prop_assert!((12.0..20.0).contains(&ratio), "ratio {ratio} ({coarse:e} / {fine:e})");
        }
    }
}

/// `[plant.disturbance] kind = "current-wind"` with the given current and wind.
fn current_wind(current_m_s: [f64; 2], wind_std: [f64; 3], seed: u64) -> Config {
    let mut cfg = Config::paper();
    cfg.plant.disturbance = asv_shared::config::DisturbanceConfig {
        kind: asv_shared::config::DisturbanceKind::CurrentWind,
        current_m_s: Some(current_m_s),
        wind_std: Some(wind_std),
        wind_time_constant_s: None,
        seed: Some(seed),
    };
    cfg.validate().expect("valid");
    cfg
}

/// In the equations of relative motion a vessel carried by the water feels nothing, and one
/// left alone ends up carried by it: from rest, with no thrust and no wind, its earth-frame
/// velocity tends to the current's and its yaw rate to zero.
#[test]
fn an_unpowered_vessel_drifts_with_the_current() {
    let current = [0.3, -0.2];
    let cfg = current_wind(current, [0.0; 3], 1);
    let mut p = Plant::new(&cfg);
    // Moving with the water, whatever the heading: the current's force is exactly the drag
    // and Coriolis force of moving through still water, so the vessel does not accelerate.
    for psi in [0.0, 0.7, -2.5] {
        let nu_c = rotation(psi).transpose() * Vec3::new(current[0], current[1], 0.0);
        p.set_state(Vec3::new(1.0, 2.0, psi), nu_c);
        let m = p.model();
        let still_water = m.coriolis(&nu_c) * nu_c + m.damping(&nu_c) * nu_c;
        let net = p.disturbance_force() - still_water;
        assert!(net.norm() < 1e-12, "ψ = {psi}: net force {net:?}");
    }
    p.set_state(Vec3::new(0.0, 0.0, 0.7), Vec3::zeros());
    let steps = (1000.0 / cfg.physics_dt_s()) as u32;
    assert_eq!(p.run_steps(steps), Health::Ok);
    let earth = rotation(p.eta()[2]) * p.nu();
    assert!(
        (earth[0] - current[0]).abs() < 1e-8 && (earth[1] - current[1]).abs() < 1e-8,
        "earth velocity {earth:?} after 1000 s"
    );
    assert!(earth[2].abs() < 1e-9, "yaw rate {}", earth[2]);
}

/// The wind force is first-order Gauss–Markov: its standard deviation is the configured one
/// from the start, and its autocorrelation one time constant apart is e⁻¹. (A statistic of
/// 50,000 s of one seeded sequence: the bounds are sampling bounds, about 4 standard errors.)
#[test]
fn the_wind_force_has_the_configured_spread_and_correlation_time() {
    use crate::disturbance::{CurrentWind, Disturbance};
    let (std, t_c, h) = ([2.0, 1.0, 0.5], 20.0, 0.1);
    let model = VesselModel::preset(ModelPreset::Paper);
    let mut d = CurrentWind::new(model, [0.0, 0.0], std, t_c, 7);
    let lag = (t_c / h) as usize;
    let n = 500_000;
    let mut b = Vec::with_capacity(n);
    for _ in 0..n {
        b.push(d.force());
        d.advance(h);
    }
    for (i, &s) in std.iter().enumerate() {
        let mean = b.iter().map(|f| f[i]).sum::<f64>() / n as f64;
        let var = b.iter().map(|f| (f[i] - mean).powi(2)).sum::<f64>() / n as f64;
        let cov = (0..n - lag)
            .map(|k| (b[k][i] - mean) * (b[k + lag][i] - mean))
            .sum::<f64>()
            / (n - lag) as f64;
        let (sd, rho) = (var.sqrt(), cov / var);
        assert!((sd / s - 1.0).abs() < 0.05, "axis {i}: std {sd} for {s}");
        assert!(
            (rho - (-1.0f64).exp()).abs() < 0.05,
            "axis {i}: ρ(T) = {rho}"
        );
        assert!(mean.abs() < 0.1 * s, "axis {i}: mean {mean}");
    }
}

/// One seed, one sea: the same seed gives the same run to the bit, another seed another run.
#[test]
fn a_seeded_wind_is_reproducible() {
    let run = |seed| {
        let mut p = Plant::new(&current_wind([0.1, 0.0], [1.0, 1.0, 0.2], seed));
        p.set_thrust(Vec3::new(1.0, 0.0, 0.0)).expect("thrust");
        assert_eq!(p.run_steps(5_000), Health::Ok);
        (p.eta(), p.nu())
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}
