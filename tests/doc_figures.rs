//! Deterministic figures the docs state in prose (docs/results.md, docs/operator.md,
//! docs/configuration.md), recomputed in process and asserted at the digits the docs print,
//! within 1 % of the figure (`common::figures`). Each test also checks that the doc still
//! prints the sentence, so a change on either side fails here until the two agree again.

mod common;

use std::path::Path;

use asv::log::disturbance::{DisturbanceEstimate, DisturbanceTally};
use asv::sim::{self, SimRun};
use asv_shared::config::{Config, LawKind};
use asv_shared::metrics::Metrics;
use common::figures::{assert_documented, assert_figure};
use common::runs::{run, step};

/// A shipped scenario, by file name in `configs/`.
fn scenario(file: &str) -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(file);
    Config::load(Some(path.as_path())).expect("the shipped scenario is valid")
}

/// The run of `law` among `runs` (one per law, `sim::compare`), which must be stable.
fn run_of(runs: &[SimRun], law: LawKind) -> &SimRun {
    let r = runs
        .iter()
        .find(|r| r.law == law)
        .unwrap_or_else(|| panic!("{law} was not run"));
    assert!(!r.diverged && r.metrics.stable, "{law} is not stable");
    r
}

fn metrics_of(runs: &[SimRun], law: LawKind) -> &Metrics {
    &run_of(runs, law).metrics
}

/// A length in metres against a figure the docs state in centimetres (`"2.5"`, `"57"`): the
/// value must round to it at the stated digits of a centimetre, within 1 % of it.
fn assert_cm(what: &str, value_m: f64, stated_cm: &str) {
    assert_figure(&format!("{what} (cm)"), value_m * 100.0, stated_cm);
}

#[test]
fn paper_comparison_with_cmpc_as_stated_in_results() {
    let runs = sim::compare(&Config::paper());
    assert_eq!(runs.len(), LawKind::ALL.len());

    // (1) Surge overshoot: cmpc 2.5 cm, lmpc 13.5 cm, STSMC and MP-STSMC within 1 mm.
    assert_cm(
        "paper: cmpc surge overshoot",
        metrics_of(&runs, LawKind::Cmpc).overshoot_x,
        "2.5",
    );
    assert_cm(
        "paper: lmpc surge overshoot",
        metrics_of(&runs, LawKind::Lmpc).overshoot_x,
        "13.5",
    );
    for law in [LawKind::Stsmc, LawKind::MpStsmc] {
        let overshoot = metrics_of(&runs, law).overshoot_x;
        eprintln!("paper: {law} surge overshoot {overshoot:.3e} m (stated: within 1 mm)");
        assert!(
            overshoot < 1e-3,
            "paper: {law} overshoots {overshoot} m, the docs say within 1 mm"
        );
    }

    // (2) Steady-state RMS error: cmpc 0.004–0.005 on every axis (each axis rounds into that
    // range at one significant digit), MP-STSMC 7e-7 on every axis.
    let cmpc = metrics_of(&runs, LawKind::Cmpc)
        .rms_error_steady
        .expect("cmpc has a steady window");
    let mp = metrics_of(&runs, LawKind::MpStsmc)
        .rms_error_steady
        .expect("mp-stsmc has a steady window");
    for (a, axis) in ["x", "y", "psi"].into_iter().enumerate() {
        eprintln!(
            "paper: steady RMS error {axis}: cmpc {:.4e} (stated 0.004–0.005), mp-stsmc {:.4e}",
            cmpc[a], mp[a]
        );
        assert!(
            (0.0035..0.0055).contains(&cmpc[a]),
            "paper: cmpc steady RMS error {axis} {}, the docs say 0.004–0.005 on every axis",
            cmpc[a]
        );
        assert_figure(
            &format!("paper: mp-stsmc steady RMS error {axis}"),
            mp[a],
            "7e-7",
        );
    }

    assert_documented(
        "docs/results.md",
        "(1) `cmpc` overshoots 2.5 cm in surge (`lmpc` 13.5 cm) where STSMC and MP-STSMC stay \
         within 1 mm; (2) its steady-state RMS error is 0.004–0.005 on every axis against \
         MP-STSMC's 7e-7;",
    );
}

#[test]
fn thrust_limits_overshoots_as_stated_in_results() {
    let cfg = scenario("thrust-limits.toml");
    let runs = sim::compare(&cfg);
    assert_eq!(runs.len(), LawKind::ALL.len());
    for (law, stated_cm) in [
        (LawKind::Stsmc, "10"),
        (LawKind::MpStsmc, "5"),
        (LawKind::Lmpc, "57"),
        (LawKind::Cmpc, "4"),
        (LawKind::MpStsmcQp, "5"),
    ] {
        assert_cm(
            &format!("thrust-limits: {law} surge overshoot"),
            metrics_of(&runs, law).overshoot_x,
            stated_cm,
        );
    }
    assert_documented(
        "docs/results.md",
        "Under thrust limits (`thrust-limits`) claim 1 fails for the clipped laws, whichever \
         MPC: clipped STSMC and MP-STSMC overshoot 10 and 5 cm, `lmpc` 57 cm, `cmpc` 4 cm, \
         `mp-stsmc-qp` 5 cm",
    );
}

#[test]
fn law_switch_next_step_as_stated_in_operator() {
    let cfg = scenario("law-switch.toml");
    let switched = run(&cfg);
    let k = switched
        .settings_seq
        .iter()
        .position(|&s| s == 1)
        .expect("the law switched");
    assert!(
        (switched.t[k] - 20.0).abs() < 1e-9,
        "switched at {}",
        switched.t[k]
    );
    // The same scenario with stsmc all along (no script).
    let mut stsmc = cfg.clone();
    stsmc.operator.clear();
    stsmc.controller.law = LawKind::Stsmc;
    let all_along = run(&stsmc);
    // As in tests/operator_sim.rs: the largest of mp-stsmc's steps in the second before the
    // switch; the step after the first command of stsmc (the next step); stsmc's own largest
    // step over the same second, 20–21 s, of the run with it all along.
    let before = (k - 99..k)
        .map(|i| step(&switched.tau, i))
        .fold(0.0, f64::max);
    let next = step(&switched.tau, k + 1);
    let own = (k + 1..k + 100)
        .map(|i| step(&all_along.tau, i))
        .fold(0.0, f64::max);
    assert_figure("law switch: the next step (N)", next, "9.5e-2");
    assert_figure(
        "law switch: largest step in the second before (N)",
        before,
        "4.6e-2",
    );
    assert_figure(
        "law switch: the next step / the largest before",
        next / before,
        "2.05",
    );
    assert_figure(
        "law switch: stsmc's own largest step, 20-21 s (N)",
        own,
        "2.3e-1",
    );
    assert!(
        next <= own,
        "the next step {next} N is not within stsmc's own {own} N"
    );
    assert_documented(
        "docs/operator.md",
        "stsmc's larger k1 makes the next step 2.05× the largest of mp-stsmc's steps in the \
         second before (9.5e-2 vs 4.6e-2 N), within stsmc's own steps in the same second of a \
         run with stsmc all along (2.3e-1 N)",
    );
}

#[test]
fn sensor_noise_filter_errors_as_stated_in_configuration() {
    let cfg = scenario("sensor-noise.toml");
    assert!(cfg.sensors.enabled && cfg.estimator.enabled);
    let runs = sim::compare(&cfg);
    assert_eq!(runs.len(), LawKind::ALL.len());
    // The doc names no law ("every law stays stable; the filter's RMS pose error is ..."): the
    // figures hold for each.
    let stated_estimate = ["0.008", "0.006", "0.0011"];
    let stated_measurement = ["0.020", "0.020", "0.0087"];
    for &law in &LawKind::ALL {
        let e = run_of(&runs, law)
            .estimation
            .expect("the estimator object of a run with sensors");
        let (est, meas) = (e.estimate_rms.to_array(), e.measurement_rms.to_array());
        for (i, axis) in ["x", "y", "psi"].into_iter().enumerate() {
            assert_figure(
                &format!("sensor-noise: {law} filter RMS pose error {axis}"),
                est[i],
                stated_estimate[i],
            );
            assert_figure(
                &format!("sensor-noise: {law} raw measurement RMS error {axis}"),
                meas[i],
                stated_measurement[i],
            );
        }
    }
    let surge_chatter = |law| {
        metrics_of(&runs, law)
            .chatter_rms_steady
            .expect("a steady window")[0]
    };
    assert_figure(
        "sensor-noise: mp-stsmc surge chatter RMS (N)",
        surge_chatter(LawKind::MpStsmc),
        "0.86",
    );
    assert_figure(
        "sensor-noise: stsmc surge chatter RMS (N)",
        surge_chatter(LawKind::Stsmc),
        "1.88",
    );
    assert_documented(
        "docs/configuration.md",
        "the filter's RMS pose error is 0.008 / 0.006 m / 0.0011 rad against 0.020 / 0.020 m / \
         0.0087 rad of the raw measurements (`asv sim --config configs/sensor-noise.toml \
         --compare --json`, `estimator` object), and MP-STSMC still chatters less than STSMC \
         (surge chatter RMS 0.86 vs 1.88 N)",
    );
}

/// What `asv log stats` reports as `disturbance` for the lockstep run of `cfg` (its states and
/// commands are `asv sim`'s, tests/runtime.rs), computed by the same tally over the same pairs.
fn disturbance(cfg: &Config) -> DisturbanceEstimate {
    let nominal = cfg.nominal_model();
    let ts_s = cfg.control_period_s();
    let tally = |lags: &[usize]| {
        let mut t = DisturbanceTally::new(&nominal, ts_s, lags);
        let diverged = sim::run_observed(cfg, |r| t.record(r.state, r.command));
        assert!(!diverged, "{} diverged", cfg.name);
        t.finish()
    };
    let found = match tally(&DisturbanceTally::lags_for(ts_s)) {
        Ok(found) => found,
        Err(need) => tally(&need).expect("the lags the search asked for"),
    };
    found.expect("states of the steady window answered by an integrating law")
}

#[test]
fn disturbance_estimate_as_stated_in_configuration() {
    let paper = Config::paper();
    assert_eq!(paper.controller.law, LawKind::MpStsmc);
    let d = disturbance(&paper);
    eprintln!("paper disturbance estimate: {d:?}");
    let stated_error = ["0.0146", "0.0197", "0.0018"];
    let stated_truth = ["0.217", "0.244", "0.019"];
    for (i, axis) in ["surge", "sway", "yaw"].into_iter().enumerate() {
        assert_figure(
            &format!("paper: disturbance estimate RMS error {axis}"),
            d.rms_error[i],
            stated_error[i],
        );
        assert_figure(
            &format!("paper: disturbance RMS {axis}"),
            d.rms_truth[i],
            stated_truth[i],
        );
    }
    let mismatch = disturbance(&scenario("mismatch-0.8.toml"));
    eprintln!("mismatch-0.8 disturbance estimate: {mismatch:?}");
    assert_figure(
        "mismatch-0.8: disturbance estimate RMS error sway",
        mismatch.rms_error[1],
        "0.61",
    );
    assert_documented(
        "docs/configuration.md",
        "against the plant's ground truth over t ≥ 20 s: on the paper run (lockstep) RMS error \
         0.0146 / 0.0197 / 0.0018 against a disturbance of RMS 0.217 / 0.244 / 0.019 (N, N, \
         N·m)",
    );
    assert_documented(
        "docs/configuration.md",
        "with `mismatch-0.8` the sway error is 0.61, the model error it also absorbs",
    );
}
