//! Issue 9's acceptance on `asv sim` (deterministic): scripted operator requests — a law switch
//! mid-run, a hold under the paper disturbance, a square waypoint route, an estop — applied by
//! the same stepper as the lockstep plant.

mod common;

use asv::sim;
use asv_shared::config::{Config, LawKind, OperatorEntry};
use asv_shared::messages::{MODE_ESTOP, MODE_HOLD, ReferenceKind};
use common::figures::{assert_documented, assert_figure};
use common::runs::{Run, norm, run, step};

fn scripted(mut cfg: Config, duration_s: f64, script: &[(f64, &str)]) -> Config {
    cfg.duration_s = duration_s;
    cfg.operator = script
        .iter()
        .map(|&(at_s, request)| OperatorEntry {
            at_s,
            request: request.into(),
        })
        .collect();
    cfg.validate().expect("valid scripted config");
    cfg
}

/// RMS of each error component over the steps with `from_s <= t < to_s`.
fn rms_error(r: &Run, from_s: f64, to_s: f64) -> [f64; 3] {
    let picked: Vec<&[f64; 3]> =
        r.t.iter()
            .zip(&r.error)
            .filter(|(t, _)| **t >= from_s - 1e-9 && **t < to_s - 1e-9)
            .map(|(_, e)| e)
            .collect();
    assert!(!picked.is_empty());
    [0, 1, 2]
        .map(|a| (picked.iter().map(|e| e[a] * e[a]).sum::<f64>() / picked.len() as f64).sqrt())
}

#[test]
fn law_switch_mid_run_is_bumpless_and_settles_like_the_new_law() {
    let cfg = Config::load(Some("configs/law-switch.toml".as_ref())).expect("config");
    let r = run(&cfg);
    // The switch takes effect at the first step with t >= 20 s, and the log shows it.
    let k = r
        .settings_seq
        .iter()
        .position(|&s| s == 1)
        .expect("switched");
    assert!((r.t[k] - 20.0).abs() < 1e-9, "switched at {}", r.t[k]);
    assert!(r.law[..k].iter().all(|&l| l == LawKind::MpStsmc.id()));
    assert!(r.law[k..].iter().all(|&l| l == LawKind::Stsmc.id()));
    // The step into the first command of the new law, against the largest in the second
    // before it (the acceptance figure); the step after it, where the new law's own dynamics
    // start, against the new law's own steps over the same second of a run with it all along.
    let mut stsmc = cfg.clone();
    stsmc.operator.clear();
    stsmc.controller.law = LawKind::Stsmc;
    let all_along = run(&stsmc);
    let before = (k - 99..k).map(|i| step(&r.tau, i)).fold(0.0, f64::max);
    let own = (k + 1..k + 100)
        .map(|i| step(&all_along.tau, i))
        .fold(0.0, f64::max);
    let (into, after) = (step(&r.tau, k), step(&r.tau, k + 1));
    eprintln!(
        "law switch: thrust step into the switch {into:.3e} N, the next {after:.3e} N; largest \
         in the second before {before:.3e} N; stsmc's own largest over 20-21 s {own:.3e} N"
    );
    assert!(into <= 2.0 * before, "{into} vs {before}");
    assert!(after <= 2.0 * own, "{after} vs {own}");
    assert_figure("thrust step into the switch (N)", into, "2.16e-2");
    assert_figure("largest step in the second before (N)", before, "4.65e-2");
    // What "bumpless" guarantees (docs/operator.md): the first command of the new law is the
    // one the old law would have sent at that state (to rounding) ...
    let mut mp = cfg.clone();
    mp.operator.clear();
    let old_law = run(&mp);
    assert_eq!(r.eta[k], old_law.eta[k], "the same state at the switch");
    let gap = norm([0, 1, 2].map(|a| r.tau[k][a] - old_law.tau[k][a]));
    eprintln!(
        "first stsmc command vs mp-stsmc's at the same state: {gap:.3e} N (|tau| {:.3e} N)",
        norm(old_law.tau[k])
    );
    assert!(gap <= 1e-9 * (1.0 + norm(old_law.tau[k])), "{gap}");
    // ... and from the next step on the thrust is the new law's own, not the old law's.
    let next_gap = norm([0, 1, 2].map(|a| r.tau[k + 1][a] - old_law.tau[k + 1][a]));
    assert!(next_gap > 1e3 * gap.max(1e-12), "{next_gap} vs {gap}");
    // 10 s later the steady errors are those of stsmc all along, to the figures' digits.
    let (switched, reference) = (rms_error(&r, 30.0, 40.0), rms_error(&all_along, 30.0, 40.0));
    let stated_switched = ["1.98e-6", "2.16e-6", "2.15e-6"];
    let stated_reference = ["2.21e-6", "2.34e-6", "2.09e-6"];
    for (a, axis) in ["x", "y", "psi"].iter().enumerate() {
        assert_figure(
            &format!("rms {axis} 30-40 s, switched"),
            switched[a],
            stated_switched[a],
        );
        assert_figure(
            &format!("rms {axis} 30-40 s, stsmc all along"),
            reference[a],
            stated_reference[a],
        );
    }
    assert_documented(
        "docs/operator.md",
        &format!(
            "steps the thrust by 2.16e-2 N into the switch against 4.65e-2 N, the largest step \
             in the second before, and the steady RMS error 30–40 s is {} against {} for stsmc \
             all along",
            stated_switched.join(" / "),
            stated_reference.join(" / ")
        ),
    );
}

#[test]
fn hold_under_the_paper_disturbance_keeps_the_pose_and_auto_resumes() {
    let cfg = scripted(
        Config::paper(),
        32.0,
        &[(10.0, "mode hold"), (30.0, "mode auto")],
    );
    let r = run(&cfg);
    let k = r
        .mode
        .iter()
        .position(|&m| m == MODE_HOLD)
        .expect("hold entered");
    assert!((r.t[k] - 10.0).abs() < 1e-9);
    assert_eq!(r.kind[k], ReferenceKind::Hold);
    let pose = r.eta[k];
    let (mut worst_m, mut worst_rad) = (0.0_f64, 0.0_f64);
    for i in k..r.t.len() {
        if r.t[i] >= r.t[k] + 10.0 - 1e-9 && r.mode[i] == MODE_HOLD {
            let e = r.eta[i];
            worst_m = worst_m.max((e[0] - pose[0]).hypot(e[1] - pose[1]));
            worst_rad = worst_rad.max((e[2] - pose[2]).abs());
        }
    }
    eprintln!(
        "hold: largest distance from the hold pose after 10 s {worst_m:.3e} m, {worst_rad:.3e} rad"
    );
    assert_figure("hold: distance from the hold pose (m)", worst_m, "1.4e-6");
    assert_figure(
        "hold: heading from the hold pose (rad)",
        worst_rad,
        "9.8e-6",
    );
    assert_documented(
        "docs/operator.md",
        "`hold` under the paper disturbance stays within 1.4e-6 m and 9.8e-6 rad of the hold pose",
    );
    // Auto: the paper reference again.
    let back = r.t.iter().position(|&t| t >= 30.0 - 1e-9).expect("auto");
    assert_eq!(r.mode[back], 0);
    assert_eq!(r.kind[back], ReferenceKind::Paper);
}

#[test]
fn square_route_is_flown_in_order_within_the_arrival_radius() {
    let cfg = Config::load(Some("configs/waypoints-square.toml".as_ref())).expect("config");
    let run = sim::simulate(&cfg);
    let route = run.route.as_ref().expect("a route was flown");
    eprintln!("square route: {route:?}");
    assert!(route.done, "not every waypoint reached: {route:?}");
    assert_eq!(route.legs, 4);
    assert_eq!(route.waypoints.len(), 4);
    for w in route.waypoints.windows(2) {
        assert!(w[0].reached_s < w[1].reached_s);
    }
    // Independently of the follower: the vessel passed each corner, in order, within the radius.
    let corners = [(5.0, 0.0), (5.0, 5.0), (0.0, 5.0), (0.0, 0.0)];
    let mut after = 0;
    for (x, y) in corners {
        let (i, d) = run.samples[after..]
            .iter()
            .map(|s| (s.eta[0] - x).hypot(s.eta[1] - y))
            .enumerate()
            .fold(
                (0, f64::MAX),
                |best, (i, d)| if d < best.1 { (i, d) } else { best },
            );
        assert!(d <= route.arrival_radius_m, "corner ({x}, {y}): {d} m");
        // The next corner is looked for only after this one (the start is the last corner).
        after += i + 1;
    }
    for (w, stated) in route.waypoints.iter().zip(["24.7", "49.4", "74.1", "98.8"]) {
        assert_figure("corner reached (s)", w.reached_s, stated);
    }
    let worst_arrival = route
        .waypoints
        .iter()
        .map(|w| w.distance_m)
        .fold(0.0, f64::max);
    assert_figure("largest distance at arrival (m)", worst_arrival, "2.3e-6");
    assert_figure("cross-track RMS (m)", route.cross_track_rms_m, "9.3e-7");
    assert_documented(
        "docs/operator.md",
        "reaches its corners in order (24.7, 49.4, 74.1, 98.8 s; ≤ 2.3e-6 m at arrival, radius \
         0.25 m), cross-track RMS 9.3e-7 m",
    );
    // And in `asv sim --json`.
    let json = asv::report::sim_json(&cfg.name, std::slice::from_ref(&run));
    let obj = &json["controllers"]["mp-stsmc"]["route"];
    assert_eq!(obj["legs"], 4);
    assert_eq!(obj["done"], true);
    assert!(obj["cross_track_rms_m"].as_f64().is_some());
}

#[test]
fn estop_zeroes_the_applied_thrust_from_the_next_step_and_scripted_runs_repeat() {
    let cfg = scripted(
        Config::paper(),
        8.0,
        &[(5.0, "mode estop"), (6.0, "mode auto")],
    );
    let r = run(&cfg);
    for i in 0..r.t.len() {
        let t = r.t[i];
        // tau_applied of a state is the thrust over the step that ended at t.
        // The state of the tick a request falls due already shows its mode.
        let estopped = (5.0 - 1e-9..6.0 - 1e-9).contains(&t);
        assert_eq!(r.mode[i], if estopped { MODE_ESTOP } else { 0 }, "t = {t}");
        // The thrust over the step that ended at t: zero from the first step after the
        // request to the step in which auto arrived.
        let zero = t > 5.0 + 1e-9 && t < 6.0 + 1e-9;
        if i > 0 {
            assert_eq!(r.tau_applied[i] == [0.0; 3], zero, "t = {t}");
        }
    }
    assert_eq!(sim::messages(&cfg).commands, sim::messages(&cfg).commands);
    assert_eq!(sim::messages(&cfg).states, sim::messages(&cfg).states);
}

#[test]
fn scripted_requests_are_checked_at_load() {
    let cases = [
        (vec![(1.0, "law pid")], "operator[0].request"),
        (vec![(1.0, "gains k1=-1")], "operator[0].request"),
        (vec![(1.0, "gains lambda=nan")], "operator[0].request"),
        (
            vec![(1.0, "law sm-mpc"), (2.0, "gains k2=0.1")],
            "operator[1].request",
        ),
        (
            vec![(2.0, "mode hold"), (1.0, "mode auto")],
            "operator[1].at_s",
        ),
        (vec![(-1.0, "mode hold")], "operator[0].at_s"),
        (
            vec![(1.0, "reference waypoints /nonexistent/route.toml")],
            "operator[0].request",
        ),
    ];
    for (script, key) in cases {
        let mut cfg = Config::paper();
        cfg.operator = script
            .iter()
            .map(|&(at_s, request)| OperatorEntry {
                at_s,
                request: request.into(),
            })
            .collect();
        let err = cfg.validate().expect_err("refused");
        assert_eq!(err.key(), Some(key), "{script:?}: {err}");
    }
    // A scripted config survives the round trip through the log's TOML.
    let cfg = Config::load(Some("configs/law-switch.toml".as_ref())).expect("config");
    let back = Config::from_toml(&cfg.to_toml(), "round trip").expect("parses");
    assert_eq!(back, cfg);
}
