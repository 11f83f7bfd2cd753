//! `controller.wrap_heading`: the heading reference is unwrapped once onto the vessel's branch
//! and then tracked continuously (SPEC §2); the shifted reference is the one the metrics score.

use std::f64::consts::{PI, TAU};

use asv::sim;
use asv_shared::config::{Config, ReferenceConfig};

#[test]
fn wrapping_leaves_the_paper_run_unchanged() {
    let off = Config::paper();
    let mut on = Config::paper();
    on.controller.wrap_heading = true;
    // e_psi(0) = -π exactly: the branch wrapping picks is the reference's own.
    assert_eq!(sim::simulate(&on).metrics, sim::simulate(&off).metrics);
    let (a, b) = (sim::messages(&on), sim::messages(&off));
    assert_eq!(a.commands, b.commands);
}

#[test]
fn a_reference_crossing_pi_many_times_settles_with_bounded_heading_error() {
    // The vessel starts three turns round; the reference heading swings ±4.5π, crossing an odd
    // multiple of π (a wrap of ±π) eight times in 40 s.
    let mut cfg = Config::paper();
    cfg.name = "heading-wrap".into();
    cfg.controller.wrap_heading = true;
    cfg.plant.initial_eta = [0.0, 0.0, 3.0 * TAU + 0.3];
    cfg.reference = ReferenceConfig::Paper {
        x_d_m: 0.5,
        y_amplitude_m: 0.1,
        psi_amplitude_rad: 4.5 * PI,
        period_s: 40.0,
    };
    cfg.validate().expect("valid");
    let run = sim::simulate(&cfg);
    assert!(run.metrics.stable);
    let crossings = run
        .samples
        .windows(2)
        .filter(|w| {
            let branch = |psi: f64| ((psi + PI) / TAU).floor();
            branch(w[0].eta_d[2]) != branch(w[1].eta_d[2])
        })
        .count();
    assert!(crossings >= 8, "{crossings} crossings of ±π");
    let mut prev: Option<f64> = None;
    for s in &run.samples {
        let e = s.eta[2] - s.eta_d[2];
        assert!(e.abs() <= PI, "t = {}: heading error {e}", s.t_s);
        // The scored reference is continuous: no jump of a turn.
        if let Some(p) = prev {
            assert!(
                (s.eta_d[2] - p).abs() < 0.05,
                "reference jumps at t = {}",
                s.t_s
            );
        }
        prev = Some(s.eta_d[2]);
    }
    let steady = run.metrics.max_error_steady.expect("stable run");
    assert!(steady[2] < 0.02, "steady heading error {}", steady[2]);
    let settled = run.metrics.settling_time.expect("stable run");
    assert!(settled[2] < 20.0, "settles at {} s", settled[2]);
}
