//! The paper scenario: all four laws are stable and the paper's four claims (SPEC §5) hold as
//! inequalities on the metrics computed by the code under test.

use asv::sim;
use asv_shared::config::{Config, LawKind};
use asv_shared::metrics::Metrics;

fn metrics(runs: &[sim::SimRun], law: LawKind) -> Metrics {
    runs.iter()
        .find(|r| r.law == law)
        .map(|r| r.metrics)
        .expect("law ran")
}

#[test]
fn paper_scenario_reproduces_the_papers_claims() {
    let runs = sim::compare(&Config::paper());
    for r in &runs {
        assert!(r.metrics.stable, "{} unstable", r.law);
        assert_eq!(r.samples.len(), 4000);
    }
    let (mpst, st, mpc) = (
        metrics(&runs, LawKind::MpStsmc),
        metrics(&runs, LawKind::Stsmc),
        metrics(&runs, LawKind::Lmpc),
    );
    // 1. Conventional MPC overshoots in surge; STSMC and MP-STSMC do not (1 mm tolerance).
    assert!(mpc.overshoot_x > 0.05, "lmpc overshoot {}", mpc.overshoot_x);
    assert!(
        st.overshoot_x < 1e-3 && mpst.overshoot_x < 1e-3,
        "{} {}",
        st.overshoot_x,
        mpst.overshoot_x
    );
    // 2. Conventional MPC keeps a larger steady-state error on every axis.
    let steady = |m: &Metrics| {
        (
            m.rms_error_steady.expect("stable run"),
            m.max_error_steady.expect("stable run"),
        )
    };
    let ((mpc_rms, mpc_max), (st_rms, st_max), (mpst_rms, mpst_max)) =
        (steady(&mpc), steady(&st), steady(&mpst));
    for i in 0..3 {
        assert!(mpc_rms[i] > 10.0 * st_rms[i].max(mpst_rms[i]), "axis {i}");
        assert!(mpc_max[i] > st_max[i].max(mpst_max[i]), "axis {i}");
    }
    // 3. MP-STSMC chatters less than STSMC, by both measures, on every thrust component.
    let chatter = |m: &Metrics| {
        (
            m.tv_rate_steady.expect("stable run"),
            m.chatter_rms_steady.expect("stable run"),
        )
    };
    let ((mpst_tv, mpst_ch), (st_tv, st_ch)) = (chatter(&mpst), chatter(&st));
    for i in 0..3 {
        assert!(mpst_tv[i] < st_tv[i], "tv axis {i}");
        assert!(mpst_ch[i] < st_ch[i], "chatter axis {i}");
    }
    // 4. MP-STSMC uses no more control effort than STSMC.
    for i in 0..3 {
        assert!(
            mpst.effort[i] <= st.effort[i],
            "effort axis {i}: {} > {}",
            mpst.effort[i],
            st.effort[i]
        );
    }
    // The paper's thrust-limit note: the reference needs ~5 N of sway force at peak or more.
    assert!(mpst.peak_thrust[1] > 5.0);
}

#[test]
fn sm_mpc_sliding_variable_decays_at_the_design_rate() {
    // Perfect nominal model, no disturbance: sigma_dot = -k_mp sigma, k_mp = 3 / (2 t_d).
    let mut cfg = Config::paper();
    cfg.controller.law = LawKind::SmMpc;
    cfg.plant.disturbance_scale = 0.0;
    cfg.plant.initial_eta = [0.3, -0.2, 0.4];
    cfg.reference = asv_shared::config::ReferenceConfig::StationKeeping { eta_d: [0.0; 3] };
    cfg.duration_s = 3.0;
    cfg.validate().expect("valid");
    let k_mp = 3.0 / (2.0 * cfg.controller.t_d_s);
    let mut sigmas = Vec::new();
    sim::run_observed(&cfg, |r| sigmas.push(r.command.sigma));
    let s0 = sigmas[0];
    for k in [100usize, 200, 299] {
        let t = k as f64 * cfg.control_period_s();
        for i in 0..3 {
            let rate = -(sigmas[k][i] / s0[i]).ln() / t;
            assert!(
                (rate - k_mp).abs() < 0.01 * k_mp,
                "axis {i} at t={t}: rate {rate}, design {k_mp}"
            );
        }
    }
}

#[test]
fn a_diverging_run_is_reported_not_a_crash() {
    let mut cfg = Config::paper();
    cfg.controller.law = LawKind::Lmpc;
    cfg.plant.disturbance_scale = 5.0;
    let run = sim::simulate(&cfg);
    assert!(run.diverged && !run.metrics.stable);
    let m = run.metrics;
    assert_eq!(
        (m.rms_error_steady, m.max_error_steady, m.settling_time),
        (None, None, None)
    );
    assert_eq!((m.tv_rate_steady, m.chatter_rms_steady), (None, None));
}

#[test]
fn lockstep_simulation_is_deterministic() {
    let cfg = Config::paper();
    let (a, b) = (sim::messages(&cfg), sim::messages(&cfg));
    assert_eq!(a.states, b.states);
    assert_eq!(a.commands, b.commands);
}

/// `asv sim` without `--plot` keeps no trajectory, and reports what a run that keeps it
/// reports, to the bit: on the paper scenario, one where lmpc goes unstable and a route.
#[test]
fn a_run_without_its_trajectory_measures_the_same() {
    let shipped = |f: &str| Config::load(Some(std::path::Path::new(f))).expect("shipped scenario");
    let mut unstable = 0;
    for cfg in [
        Config::paper(),
        shipped("configs/disturbance-2x.toml"),
        shipped("configs/waypoints-square.toml"),
    ] {
        let kept = sim::compare(&cfg);
        let dropped = sim::compare_with(&cfg, sim::Trajectory::Drop);
        for (k, d) in kept.iter().zip(&dropped) {
            assert!(!k.samples.is_empty() && d.samples.is_empty(), "{}", d.law);
            assert_eq!((k.law, k.diverged), (d.law, d.diverged));
            assert_eq!(k.metrics, d.metrics, "{} on {}", k.law, cfg.name);
            assert_eq!(k.route, d.route, "{} on {}", k.law, cfg.name);
            unstable += usize::from(!d.metrics.stable);
        }
    }
    assert!(unstable > 0, "no unstable run was compared");
}
