//! Every class of invalid configuration gives an error that names the offending key.
mod common;

use asv_shared::config::{Config, ConfigError};

const CASES: &[(&str, &str)] = &[
    // (TOML, key the error must name)
    ("duration_s = -1.0", "duration_s"),
    ("duration_s = nan", "duration_s"),
    ("duration_s = \"long\"", "duration_s"),
    ("name = \"\"", "name"),
    ("[gateway]\nnice = -5", "gateway.nice"),
    ("[gateway]\nnice = 20", "gateway.nice"),
    ("[gateway]\nmax_rate_hz = 0.0", "gateway.max_rate_hz"),
    ("[gateway]\nlisten = \"localhost\"", "gateway.listen"),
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
    ("[plant.model]\nd33 = [0.1, -1.0, 0.0]", "plant.model.d33"),
    (
        "[plant.model]\nd11 = [0.72, nan, 1.0]",
        "plant.model.d11[1]",
    ),
    ("[plant.model]\nd11 = [1.0, -4.0, 1.0]", "plant.model.d11"),
    (
        "[controller.nominal]\nd22 = [-1.0, 0.0, 0.0]",
        "controller.nominal.d22",
    ),
    ("[plant]\nmax_speed = 30.0", "plant.model.d33"),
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
    ("[allocation]\nlayout = \"barge\"", "barge"),
    ("[allocation]\nlayout = \"custom\"", "allocation.thruster"),
    (
        "[allocation]\nlayout = \"otter\"\n[[allocation.thruster]]\nname = \"a\"\nx_m = 0.0\ny_m = 0.0\nmax_forward_n = 10.0\nmax_reverse_n = 5.0\n",
        "allocation.thruster",
    ),
    (
        "[allocation]\nlayout = \"custom\"\n[[allocation.thruster]]\nname = \"a\"\nx_m = 0.0\ny_m = 0.0\nmax_forward_n = 0.0\nmax_reverse_n = 5.0",
        "allocation.thruster[0].max_forward_n",
    ),
    (
        "[allocation]\nlayout = \"custom\"\n[[allocation.thruster]]\nname = \"a\"\nx_m = 0.0\ny_m = 0.0\nmax_forward_n = 10.0\nmax_reverse_n = 5.0\n[[allocation.thruster]]\nname = \"a\"\nx_m = 0.0\ny_m = 0.0\nmax_forward_n = 10.0\nmax_reverse_n = 5.0\n",
        "allocation.thruster[1].name",
    ),
    (
        "[allocation]\nlayout = \"custom\"\n[[allocation.thruster]]\nname = \"a\"\nx_m = 0.0\ny_m = 0.0\nmax_forward_n = 10.0",
        "max_reverse_n",
    ),
    (
        "[allocation]\neffort_weight = 2.0",
        "allocation.effort_weight",
    ),
    ("[allocation]\nlayout = \"otter\"", "allocation.layout"),
    (
        "[allocation]\nerror_weight = [1.0, 0.0, 1.0]",
        "allocation.error_weight[1]",
    ),
    ("[plant.disturbance]\nkind = \"storm\"", "storm"),
    (
        "[plant.disturbance]\nkind = \"paper\"\ncurrent_m_s = [0.1, 0.0]",
        "plant.disturbance.current_m_s",
    ),
    (
        "[plant.disturbance]\nkind = \"current-wind\"\ncurrent_m_s = [4.0, 4.0]",
        "plant.disturbance.current_m_s",
    ),
    (
        "[plant.disturbance]\nkind = \"current-wind\"\ncurrent_m_s = [0.1, nan]",
        "plant.disturbance.current_m_s[1]",
    ),
    (
        "[plant.disturbance]\nkind = \"current-wind\"\ncurrent_m_s = [0.1, 0.0, 0.0]",
        "plant.disturbance.current_m_s",
    ),
    (
        "[plant.disturbance]\nkind = \"current-wind\"\nwind_std = [1.0, -1.0, 0.0]",
        "plant.disturbance.wind_std[1]",
    ),
    (
        "[plant.disturbance]\nkind = \"current-wind\"\nwind_time_constant_s = 0.0",
        "plant.disturbance.wind_time_constant_s",
    ),
    (
        "[plant]\ndisturbance_scale = 2.0\n[plant.disturbance]\nkind = \"current-wind\"",
        "plant.disturbance_scale",
    ),
    (
        "[plant]\ninitial_nu = [0.0, inf, 0.0]",
        "plant.initial_nu[1]",
    ),
    ("[plant]\ninitial_eta = [0.0, 0.0]", "initial_eta"),
    // Too long: serde alone would keep the first three and drop the rest.
    (
        "[plant]\ninitial_eta = [0.0, 0.0, 0.0, 1.0]",
        "plant.initial_eta",
    ),
    (
        "[sensors]\nposition = { std = [0.1, 0.1, 0.1] }",
        "sensors.position.std",
    ),
    (
        "[controller.stsmc]\nk1 = [1.0, 1.0, 1.0, 1.0]\nk2 = [0.2, 0.2, 0.2]",
        "controller.stsmc.k1",
    ),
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

/// The paper's d33 = 1.9 − 0.08 |v| + 0.75 |r| turns negative beyond |v| = 1.9 / 0.08 =
/// 23.75 m/s (docs/configuration.md): a speed bound just below is accepted, just above refused.
#[test]
fn the_paper_d33_bounds_the_speed_at_23_75_m_s() {
    let below = Config::from_toml("[plant]\nmax_speed = 23.74", "below.toml");
    assert!(below.is_ok(), "{below:?}");
    let above = Config::from_toml("[plant]\nmax_speed = 23.76", "above.toml");
    let err = above.expect_err("refused");
    assert!(err.to_string().contains("plant.model.d33"), "{err}");
}

#[test]
fn defaults_and_shipped_configs_are_valid() {
    assert_eq!(
        Config::from_toml("", "empty").expect("empty is the paper scenario"),
        Config::paper()
    );
    // `Config::load(None)` returns the default without parsing: the shipped file must be it.
    assert_eq!(
        Config::from_toml(asv_shared::config::PAPER_TOML, "configs/paper.toml").expect("paper"),
        Config::paper()
    );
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
    // Every shipped scenario too (the recorder stores a run's config this way): thruster
    // tables, the disturbance's optional keys and scripted requests included.
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs")).expect("dir") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let cfg = Config::load(Some(&path)).expect("shipped config");
            let text = cfg.to_toml();
            let back = Config::from_toml(&text, "round trip")
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", path.display()));
            assert_eq!(back, cfg, "{}", path.display());
        }
    }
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
    assert_eq!(cfg.heartbeat_timeout_s(), 3.0);
    cfg.rates.control_hz = 5.0;
    cfg.validate().expect("5 Hz is valid");
    // Two 200 ms periods plus a physics step, however short the configured times.
    assert_eq!(cfg.watchdog_ns(), 401_000_000);
    assert!((cfg.silence_timeout_s() - 0.4).abs() < 1e-12);
    // The plant beats once a tick: a supervisor waits at least four of them.
    cfg.runtime.heartbeat_timeout_s = 0.5;
    assert!((cfg.heartbeat_timeout_s() - 0.8).abs() < 1e-12);
}

/// Dotted key paths and the values set there.
type Pairs<'a> = &'a [(&'a str, f64)];

/// A config with `pairs` (dotted key path → value) set and everything else at its default (a
/// `[reference]` table is the paper trajectory's).
fn config_with(pairs: &[(&str, f64)]) -> String {
    let mut top = String::new();
    let mut sections: Vec<(&str, String)> = Vec::new();
    for &(path, value) in pairs {
        let line = |key: &str| format!("{key} = {value:?}\n");
        match path.rsplit_once('.') {
            None => top.push_str(&line(path)),
            Some((section, key)) => match sections.iter_mut().find(|(s, _)| *s == section) {
                Some((_, body)) => body.push_str(&line(key)),
                None if section == "reference" => {
                    sections.push((section, format!("kind = \"paper\"\n{}", line(key))))
                }
                None => sections.push((section, line(key))),
            },
        }
    }
    for (section, body) in sections {
        top.push_str(&format!("[{section}]\n{body}"));
    }
    top
}

fn assert_refused(pairs: &[(&str, f64)], key: &str) {
    let toml = config_with(pairs);
    match Config::from_toml(&toml, "case.toml") {
        Ok(_) => panic!("accepted out-of-bounds config:\n{toml}"),
        Err(e) => assert_eq!(e.key(), Some(key), "for\n{toml}: {e}"),
    }
}

fn assert_accepted(pairs: &[(&str, f64)]) {
    let toml = config_with(pairs);
    if let Err(e) = Config::from_toml(&toml, "case.toml") {
        panic!("refused in-bounds config:\n{toml}: {e}");
    }
}

#[test]
fn every_configured_bound_is_enforced_at_both_ends() {
    use asv_shared::config::limits::*;
    const FAST: &[(&str, f64)] = &[
        ("rates.physics_hz", 10_000.0),
        ("rates.control_hz", 10_000.0),
    ];
    // (key, limit, config the lower end needs, config the upper end needs)
    let cases: &[(&str, _, Pairs, Pairs)] = &[
        (
            "duration_s",
            DURATION_S,
            &[("rates.control_hz", 1000.0)],
            &[],
        ),
        (
            "rates.control_hz",
            CONTROL_HZ,
            &[],
            &[("rates.physics_hz", 10_000.0)],
        ),
        (
            "rates.physics_hz",
            PHYSICS_HZ,
            &[("rates.control_hz", 1.0)],
            &[],
        ),
        ("reference.period_s", REFERENCE_PERIOD_S, &[], &[]),
        ("controller.t_d_s", T_D_S, FAST, &[]),
        ("controller.lmpc.horizon_s", LMPC_HORIZON_S, FAST, &[]),
        ("runtime.watchdog_s", WATCHDOG_S, &[], &[]),
        ("runtime.silence_timeout_s", SILENCE_TIMEOUT_S, &[], &[]),
        ("runtime.heartbeat_timeout_s", HEARTBEAT_TIMEOUT_S, &[], &[]),
        ("runtime.stats_interval_s", STATS_INTERVAL_S, &[], &[]),
        ("recorder.chunk_interval_s", CHUNK_INTERVAL_S, &[], &[]),
    ];
    for &(key, limit, low_ctx, high_ctx) in cases {
        fn with<'a>(ctx: &[(&'a str, f64)], key: &'a str, v: f64) -> Vec<(&'a str, f64)> {
            [ctx, &[(key, v)]].concat()
        }
        assert_accepted(&with(low_ctx, key, limit.min));
        assert_refused(&with(low_ctx, key, limit.min * (1.0 - 1e-6)), key);
        assert_accepted(&with(high_ctx, key, limit.max));
        assert_refused(&with(high_ctx, key, limit.max * (1.0 + 1e-6)), key);
    }
}

#[test]
fn combinations_that_size_buffers_or_steps_are_bounded() {
    // Shorter than one control period: a run of zero steps, or a horizon the law cannot have.
    assert_refused(&[("duration_s", 0.005)], "duration_s");
    assert_accepted(&[("duration_s", 0.01)]);
    // Exactly 0: until stopped (no step count); just above it is still a too-short run.
    assert_accepted(&[("duration_s", 0.0)]);
    let forever = Config::from_toml(&config_with(&[("duration_s", 0.0)]), "case.toml")
        .expect("duration_s = 0 is valid");
    assert!(forever.until_stopped());
    assert_eq!(forever.control_steps(), 0);
    assert_refused(&[("duration_s", 1e-9)], "duration_s");
    assert_refused(&[("controller.t_d_s", 0.005)], "controller.t_d_s");
    // The lmpc Riccati recursion at start-up: 600 s at 1 kHz is 600,000 steps.
    let khz = ("rates.control_hz", 1000.0);
    assert_refused(
        &[khz, ("controller.lmpc.horizon_s", 600.0)],
        "controller.lmpc.horizon_s",
    );
    assert_accepted(&[khz, ("controller.lmpc.horizon_s", 100.0)]);
    // The loop-statistics window buffer: 60 s at 10 kHz is 600,000 ticks, 10 s is 100,000.
    let fast = [
        ("rates.physics_hz", 10_000.0),
        ("rates.control_hz", 10_000.0),
    ];
    assert_refused(
        &[fast[0], fast[1], ("runtime.stats_interval_s", 60.0)],
        "runtime.stats_interval_s",
    );
    assert_accepted(&[fast[0], fast[1], ("runtime.stats_interval_s", 10.0)]);
}

#[test]
fn an_own_vessel_sets_every_coefficient_of_m_and_d() {
    use asv_shared::model::{ModelPreset, VesselModel};
    // configs/vessel-example.toml writes out CyberShip II coefficient by coefficient on top of
    // the paper preset: every value must land where the cybership2 preset has it.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/vessel-example.toml");
    let cfg = Config::load(Some(&path)).expect("vessel example");
    assert_eq!(cfg.plant.model.preset, ModelPreset::Paper);
    let cybership2 = VesselModel::preset(ModelPreset::Cybership2);
    assert_eq!(cfg.plant_model(), cybership2);
    assert_eq!(cfg.nominal_model(), cybership2);
    assert_ne!(cybership2, VesselModel::preset(ModelPreset::Paper));
}

/// A boat that cannot push sideways (the Otter's two stern propellers, B of rank 2) cannot
/// track the paper's reference with these laws: refused at load, exit 2, the message naming
/// the rank and the axis.
#[test]
fn a_vessel_without_sway_thrust_is_refused_for_the_paper_reference() {
    let dir = common::TempDir::new("otter-refused");
    let cfg = dir.path().join("otter.toml");
    std::fs::write(&cfg, "[allocation]\nlayout = \"otter\"\n").expect("config");
    let (status, _, stderr) = common::run_asv(&["sim", "--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(status.code(), Some(2), "{stderr}");
    for part in ["allocation.layout", "rank 2", "no sway force"] {
        assert!(stderr.contains(part), "{part:?} not in: {stderr}");
    }
}
