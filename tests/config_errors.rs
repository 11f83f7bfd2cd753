//! Every class of invalid configuration gives an error that names the offending key.

use asv_shared::config::{Config, ConfigError};

const CASES: &[(&str, &str)] = &[
    // (TOML, key the error must name)
    ("duration_s = -1.0", "duration_s"),
    ("duration_s = nan", "duration_s"),
    ("duration_s = \"long\"", "duration_s"),
    ("name = \"\"", "name"),
    ("[rates]\ncontrol_hz = 0.0", "rates.control_hz"),
    ("[rates]\ncontrol_hz = 300.0", "rates.control_hz"),
    ("[rates]\nphysics_hz = inf", "rates.physics_hz"),
    ("[rates]\nphysics_hz = 50.0", "rates.control_hz"),
    (
        "[reference]\nkind = \"paper\"\nperiod_s = 0.0",
        "reference.period_s",
    ),
    ("[reference]\nkind = \"figure-eight\"", "figure-eight"),
    (
        "[reference]\nkind = \"station-keeping\"\neta_d = [0.0, nan, 0.0]",
        "reference.eta_d[1]",
    ),
    ("[plant.model]\nm23 = 10.0", "plant.model.m23"),
    ("[plant.model]\nm11 = -25.8", "plant.model.m11"),
    ("[controller.nominal]\nm33 = 0.0", "controller.nominal.m33"),
    ("[plant.model]\npreset = \"titanic\"", "titanic"),
    (
        "[plant.model]\ndamping_scale = 0.0",
        "plant.model.damping_scale",
    ),
    (
        "[plant]\ndisturbance_scale = -1.0",
        "plant.disturbance_scale",
    ),
    (
        "[plant]\ninitial_nu = [0.0, inf, 0.0]",
        "plant.initial_nu[1]",
    ),
    ("[plant]\ninitial_eta = [0.0, 0.0]", "initial_eta"),
    ("[plant]\nmax_speed = 0.0", "plant.max_speed"),
    (
        "[actuator]\nthrust_limit = [8.0, 0.0, 2.0]",
        "actuator.thrust_limit[1]",
    ),
    ("[controller]\nlaw = \"pid\"", "pid"),
    (
        "[controller]\nlambda = [1.0, -1.0, 1.0]",
        "controller.lambda[1]",
    ),
    ("[controller]\nt_d_s = 0.0", "controller.t_d_s"),
    (
        "[controller.nominal]\ninertia_scale = 0.0",
        "controller.nominal.inertia_scale",
    ),
    (
        "[controller.stsmc]\nk1 = [1.0, 1.0, 0.0]\nk2 = [0.2, 0.2, 0.2]",
        "controller.stsmc.k1[2]",
    ),
    (
        "[controller.mp_stsmc]\nk1 = [0.35, 0.35, 0.35]\nk2 = [0.07, -0.07, 0.07]",
        "controller.mp_stsmc.k2[1]",
    ),
    ("[controller.lmpc]\nr_w = 0.0", "controller.lmpc.r_w"),
    ("[controller.lmpc]\nqd = -1.0", "controller.lmpc.qd"),
    (
        "[controller.lmpc]\nhorizon_s = 0.001",
        "controller.lmpc.horizon_s",
    ),
    ("[runtime]\ninstance = \"a/b\"", "runtime.instance"),
    ("[runtime]\nwatchdog_s = 0.0", "runtime.watchdog_s"),
    (
        "[runtime]\nsilence_timeout_s = -1.0",
        "runtime.silence_timeout_s",
    ),
    (
        "[runtime]\nsched_fifo_priority = 120",
        "runtime.sched_fifo_priority",
    ),
    (
        "[runtime]\nspin_margin_us = 20000",
        "runtime.spin_margin_us",
    ),
    (
        "[recorder]\nchunk_interval_s = 0.0",
        "recorder.chunk_interval_s",
    ),
    ("[recorder]\nout_dir = \"\"", "recorder.out_dir"),
    // Unknown keys, at the top and nested.
    ("bogus = 1", "bogus"),
    ("[plant]\nwat = 1", "wat"),
    (
        "[controller.stsmc]\nk1 = [1.0, 1.0, 1.0]\nk2 = [0.2, 0.2, 0.2]\nk3 = 1.0",
        "k3",
    ),
    ("[runtime]\nwatchdog = 0.1", "watchdog"),
    // Malformed TOML.
    ("[rates\ncontrol_hz = 100", "rates"),
];

#[test]
fn every_invalid_value_names_its_key() {
    for (toml, key) in CASES {
        match Config::from_toml(toml, "case.toml") {
            Ok(_) => panic!("accepted invalid config:\n{toml}"),
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(key),
                    "error for\n{toml}\ndoes not name `{key}`: {msg}"
                );
                if let ConfigError::Invalid { key: k, .. } = &e {
                    assert_eq!(k, key, "for\n{toml}");
                }
            }
        }
    }
}

#[test]
fn defaults_and_shipped_configs_are_valid() {
    assert_eq!(
        Config::from_toml("", "empty").expect("empty is the paper scenario"),
        Config::paper()
    );
    assert_eq!(Config::load(None).expect("embedded"), Config::paper());
    let mut n = 0;
    for dir in ["configs", "configs/realtime"] {
        for entry in
            std::fs::read_dir(format!("{}/{dir}", env!("CARGO_MANIFEST_DIR"))).expect("configs dir")
        {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(Some(&path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
    }
    assert!(
        n >= 9,
        "expected the shipped scenarios and real-time examples, found {n}"
    );
}

#[test]
fn config_round_trips_through_toml() {
    let mut cfg = Config::paper();
    cfg.actuator.thrust_limit = Some([8.0, 6.0, 2.0]);
    cfg.runtime.cpu_affinity = vec![1];
    let back = Config::from_toml(&cfg.to_toml(), "round trip").expect("round trip");
    assert_eq!(back, cfg);
}

#[test]
fn missing_file_is_a_read_error() {
    let e = Config::load(Some(std::path::Path::new("/nonexistent/x.toml"))).expect_err("missing");
    assert!(matches!(e, ConfigError::Read { .. }), "{e}");
}

#[test]
fn timeouts_never_trip_between_commands_at_a_slow_rate() {
    let mut cfg = Config::paper();
    assert_eq!(cfg.watchdog_ns(), 100_000_000);
    assert_eq!(cfg.silence_timeout_s(), 0.05);
    cfg.rates.control_hz = 5.0;
    cfg.validate().expect("5 Hz is valid");
    // Two 200 ms periods plus a physics step, however short the configured times.
    assert_eq!(cfg.watchdog_ns(), 401_000_000);
    assert!((cfg.silence_timeout_s() - 0.4).abs() < 1e-12);
}
