use super::*;
use crate::Config;

fn paper() -> (Settings, f64) {
    let cfg = Config::paper();
    (Settings::from_config(&cfg), cfg.control_period_s())
}

fn req(text: &str) -> Request {
    Request::parse(text).unwrap()
}

#[test]
fn parses_every_request_form() {
    assert_eq!(Request::parse("status"), Ok(Request::Status));
    assert_eq!(
        Request::parse(" mode  estop "),
        Ok(Request::Mode(OperatorMode::Estop))
    );
    assert_eq!(
        Request::parse("law stsmc"),
        Ok(Request::Law(LawKind::Stsmc))
    );
    assert_eq!(
        Request::parse("reference station 1 -2 0.5"),
        Ok(Request::Reference(ReferenceRequest::Station {
            eta_d: [1.0, -2.0, 0.5]
        }))
    );
    let Ok(Request::Gains(g)) = Request::parse("gains k2.sway=3 lambda=0.5 lmpc.r_w=2") else {
        panic!("gains did not parse");
    };
    let change = |key, axis, value| GainChange { key, axis, value };
    assert_eq!(
        g.as_slice(),
        &[
            change(GainKey::K2, Some(1), 3.0),
            change(GainKey::Lambda, None, 0.5),
            change(GainKey::LmpcRw, None, 2.0),
        ]
    );
}

#[test]
fn refuses_malformed_requests_by_name() {
    assert_eq!(Request::parse("mode fast"), Err(Refusal::UnknownMode));
    assert_eq!(Request::parse("law pid"), Err(Refusal::UnknownLaw));
    assert_eq!(Request::parse("gains k9=1"), Err(Refusal::UnknownGain));
    assert_eq!(
        Request::parse("gains t_d.surge=1"),
        Err(Refusal::UnknownGain)
    );
    assert_eq!(Request::parse("gains k1"), Err(Refusal::Syntax));
    assert_eq!(Request::parse("gains k1=abc"), Err(Refusal::Syntax));
    assert_eq!(Request::parse(""), Err(Refusal::Syntax));
    assert_eq!(
        Request::parse("reference station NaN 0 0"),
        Err(Refusal::StationPose)
    );
    let many = format!("gains {}", vec!["k1=1"; MAX_GAIN_CHANGES + 1].join(" "));
    assert_eq!(
        Request::parse(&many),
        Err(Refusal::GainCount {
            count: MAX_GAIN_CHANGES + 1
        })
    );
    // The reason names what is wrong.
    assert!(Refusal::UnknownLaw.to_string().contains("mp-stsmc"));
}

#[test]
fn settings_change_only_when_accepted() {
    let (s, ts) = paper();
    let law = s.apply(&req("law stsmc"), ts).unwrap().unwrap();
    assert_eq!((law.seq, law.controller.law), (1, LawKind::Stsmc));
    assert_eq!(s.apply(&Request::Mode(OperatorMode::Hold), ts), Ok(None));

    let tuned = law
        .apply(&req("gains k2.yaw=7 lambda=0.4"), ts)
        .unwrap()
        .unwrap();
    assert_eq!(tuned.controller.stsmc.k2[2], 7.0);
    assert_eq!(tuned.controller.stsmc.k2[..2], law.controller.stsmc.k2[..2]);
    assert_eq!(tuned.controller.mp_stsmc, law.controller.mp_stsmc);
    assert_eq!(tuned.controller.lambda, [0.4; 3]);
    assert_eq!(tuned.seq, 2);

    for bad in [
        "gains lambda=-1",
        "gains k1=NaN",
        "gains t_d=0",
        "gains lmpc.r_w=0",
    ] {
        let err = law.apply(&req(bad), ts).unwrap_err();
        assert!(matches!(err, Refusal::Gain(_)), "{bad}: {err}");
    }
    // All or none: a valid change beside an invalid one is not applied either.
    assert!(law.apply(&req("gains lambda=0.3 k1=-2"), ts).is_err());

    let lmpc = s.apply(&req("law lmpc"), ts).unwrap().unwrap();
    assert_eq!(
        lmpc.apply(&req("gains k1=1"), ts),
        Err(Refusal::NoSuperTwisting { law: LawKind::Lmpc })
    );
}

#[test]
fn routes_are_bounded_and_checked() {
    let wp = |x: f64| Waypoint {
        x,
        y: 0.0,
        psi: 0.0,
        speed: 0.5,
    };
    let leg = "[[waypoint]]\nx = 5.0\ny = 0.0\npsi = 0.0\nspeed = 0.5\n";
    let ok = Route::from_toml(&format!("arrival_radius_m = 0.3\n{leg}")).unwrap();
    assert_eq!(ok.points(), &[wp(5.0)]);
    assert_eq!(ok.arrival_radius_m, 0.3);

    assert_eq!(
        Route::new(&[], 1.0),
        Err(Refusal::WaypointCount { count: 0 })
    );
    assert_eq!(
        Route::new(&[wp(f64::INFINITY)], 1.0),
        Err(Refusal::Waypoint {
            index: 0,
            field: "x"
        })
    );
    let stopped = Waypoint {
        speed: 0.0,
        ..wp(2.0)
    };
    assert_eq!(
        Route::new(&[wp(1.0), stopped], 1.0),
        Err(Refusal::Waypoint {
            index: 1,
            field: "speed"
        })
    );
    assert_eq!(Route::new(&[wp(1.0)], 0.0), Err(Refusal::ArrivalRadius));
    let nan = format!("arrival_radius_m = 0.3\n{}", leg.replace("5.0", "nan"));
    assert_eq!(
        Route::from_toml(&nan),
        Err(Refusal::Waypoint {
            index: 0,
            field: "x"
        })
    );
    assert_eq!(
        Route::from_toml(&leg.repeat(1000)),
        Err(Refusal::WaypointCount { count: 1000 })
    );
    assert!(matches!(
        Route::from_toml("waypoint = 3"),
        Err(Refusal::RouteFile {
            reason: RouteFileError::Parse(_)
        })
    ));
}
