//! Sensors and estimation end to end (docs/estimation.md): the noisy scenario runs every law
//! on the estimate, the estimate is better than the raw measurements, the truth stays in the
//! messages, runs are reproducible, and bad `[sensors]`/`[estimator]` values name their key.

use asv::sim;
use asv_shared::config::{Config, ConfigError, LawKind};
use asv_shared::messages::{MEAS_ALL, MEAS_HEADING, MEAS_POSITION, MEAS_VELOCITY};

fn noisy() -> Config {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/sensor-noise.toml");
    Config::load(Some(std::path::Path::new(path))).expect("configs/sensor-noise.toml")
}

#[test]
fn every_law_runs_on_the_estimate_and_it_beats_the_raw_measurements() {
    let cfg = noisy();
    assert!(cfg.sensors.enabled && cfg.estimator.enabled);
    let runs = sim::compare(&cfg);
    assert_eq!(runs.len(), LawKind::ALL.len());
    for r in &runs {
        let law = r.law;
        assert!(
            !r.diverged && r.metrics.stable,
            "{law} unstable under noise"
        );
        let e = r.estimation.expect("the estimator object");
        assert!(e.sensors_enabled);
        assert_eq!(e.samples, cfg.control_steps());
        let (est, meas) = (e.estimate_rms.to_array(), e.measurement_rms.to_array());
        // The raw error is the configured noise (no bias): within 10 % over the run.
        let std = cfg.sensors.std6();
        for i in 0..6 {
            assert!(
                (meas[i] - std[i]).abs() < 0.1 * std[i],
                "{law} [{i}]: {meas:?}"
            );
        }
        // Pose channels: the estimate is well below the raw noise.
        for (i, name) in ["x", "y", "psi"].into_iter().enumerate() {
            assert!(
                est[i] < 0.7 * meas[i],
                "{law} {name}: estimate RMS {} vs measurement RMS {}",
                est[i],
                meas[i]
            );
        }
        // 10 Hz position, 50 Hz heading and velocity over 4000 ticks at 100 Hz.
        assert_eq!(e.measurement_samples, [400, 400, 2000, 2000, 2000, 2000]);
    }
    // The JSON of `asv sim --json` carries it.
    let json = asv::report::sim_json(&cfg.name, &runs);
    let obj = &json["controllers"]["mp-stsmc"]["estimator"];
    assert!(obj["estimate_rms"]["psi"].as_f64().is_some_and(|v| v > 0.0));
    assert!(
        obj["measurement_rms"]["x"]
            .as_f64()
            .is_some_and(|v| v > 0.0)
    );
}

#[test]
fn the_truth_stays_in_the_messages_and_one_seed_is_one_run() {
    let mut cfg = noisy();
    cfg.duration_s = 2.0;
    let a = sim::messages(&cfg);
    assert_eq!(a.states.len(), 200);
    for (s, c) in a.states.iter().zip(&a.commands) {
        assert_eq!(s.sensors_enabled, 1);
        assert_ne!(s.eta_meas, s.eta, "state {}", s.seq);
        // The law acted on the estimate: neither the truth nor the measurement (the filter
        // starts from the first measurement).
        assert_ne!(c.eta_est, s.eta);
        if s.seq > 0 {
            assert_ne!(c.eta_est, s.eta_meas, "state {}", s.seq);
        }
        let expect = match s.seq % 10 {
            0 => MEAS_ALL,
            k if k % 2 == 0 => MEAS_HEADING | MEAS_VELOCITY,
            _ => 0,
        };
        assert_eq!(s.meas_fresh, expect, "state {}", s.seq);
        if s.meas_fresh & MEAS_POSITION == 0 {
            let prev = &a.states[s.seq as usize - 1];
            assert_eq!(s.eta_meas[..2], prev.eta_meas[..2]);
        }
    }
    let b = sim::messages(&cfg);
    assert_eq!(a.states, b.states);
    assert_eq!(a.commands, b.commands);
    cfg.sensors.seed += 1;
    assert_ne!(sim::messages(&cfg).states, a.states);
}

#[test]
fn without_sensors_the_measurement_and_the_input_are_the_truth() {
    let mut cfg = Config::paper();
    cfg.duration_s = 1.0;
    let m = sim::messages(&cfg);
    for (s, c) in m.states.iter().zip(&m.commands) {
        assert_eq!((s.eta_meas, s.nu_meas), (s.eta, s.nu));
        assert_eq!((s.meas_fresh, s.sensors_enabled), (MEAS_ALL, 0));
        assert_eq!((c.eta_est, c.nu_est), (s.eta, s.nu));
    }
    assert!(sim::simulate(&cfg).estimation.is_none());
    // Sensors on without the estimator: the law acts on the held raw measurement.
    let mut raw = noisy();
    raw.duration_s = 1.0;
    raw.estimator.enabled = false;
    let m = sim::messages(&raw);
    for (s, c) in m.states.iter().zip(&m.commands) {
        assert_eq!((c.eta_est, c.nu_est), (s.eta_meas, s.nu_meas));
    }
    assert_eq!(MEAS_ALL, MEAS_POSITION | MEAS_HEADING | MEAS_VELOCITY);
}

#[test]
fn bad_sensor_and_estimator_values_name_their_key() {
    let cases = [
        (
            "[sensors]\nposition = { std = [-0.1, 0.0] }",
            "sensors.position.std[0]",
        ),
        (
            "[sensors]\nvelocity = { std = [0.0, 0.0, nan] }",
            "sensors.velocity.std[2]",
        ),
        (
            "[sensors]\nheading = { bias = [inf] }",
            "sensors.heading.bias[0]",
        ),
        (
            "[sensors]\nposition = { rate_hz = 0.0 }",
            "sensors.position.rate_hz",
        ),
        (
            "[sensors]\nvelocity = { rate_hz = 200.0 }",
            "sensors.velocity.rate_hz",
        ),
        (
            "[estimator]\naccel_std = [0.1, -1.0, 0.1]",
            "estimator.accel_std[1]",
        ),
        (
            "[estimator]\nmeasurement_std = [0.1, 0.1, 0.1, 0.1, 0.1, nan]",
            "estimator.measurement_std[5]",
        ),
    ];
    for (toml, key) in cases {
        match Config::from_toml(toml, "test") {
            Err(e @ ConfigError::Invalid { .. }) => assert_eq!(e.key(), Some(key), "{toml}: {e}"),
            other => panic!("{toml}: expected an error naming {key}, got {other:?}"),
        }
    }
    // Too short an array and unknown keys are parse errors that name the field.
    for (toml, word) in [
        ("[sensors]\nvelocity = { std = [0.1, 0.1] }", "velocity"),
        ("[sensors]\nheading = { noise = [0.1] }", "noise"),
    ] {
        match Config::from_toml(toml, "test") {
            Err(e @ ConfigError::Parse { .. }) => {
                assert!(e.to_string().contains(word), "{toml}: {e}")
            }
            other => panic!("{toml}: expected a parse error, got {other:?}"),
        }
    }
    // A rate equal to the tick rate is fine.
    let ok = "[sensors]\nenabled = true\nvelocity = { std = [0.1, 0.1, 0.1], rate_hz = 100.0 }";
    assert!(Config::from_toml(ok, "test").is_ok());
}
