//! Issue 9's acceptance on `asv sim` (deterministic): scripted operator requests — a law switch
//! mid-run, a hold under the paper disturbance, a square waypoint route, an estop — applied by
//! the same stepper as the lockstep plant.

use asv::sim;
use asv_shared::config::{Config, LawKind, OperatorEntry};
use asv_shared::messages::{MODE_ESTOP, MODE_HOLD, ReferenceKind};

/// What a run produced, per control step.
#[derive(Default)]
struct Run {
    t: Vec<f64>,
    eta: Vec<[f64; 3]>,
    tau: Vec<[f64; 3]>,
    tau_applied: Vec<[f64; 3]>,
    error: Vec<[f64; 3]>,
    mode: Vec<u32>,
    law: Vec<u32>,
    settings_seq: Vec<u64>,
    kind: Vec<ReferenceKind>,
}

fn run(cfg: &Config) -> Run {
    let mut r = Run::default();
    let diverged = sim::run_observed(cfg, |s| {
        r.t.push(s.state.t);
        r.eta.push(s.state.eta);
        r.tau_applied.push(s.state.tau_applied);
        r.mode.push(s.state.mode);
        r.tau.push(s.command.tau);
        r.error.push(s.command.error);
        r.law.push(s.command.controller_id);
        r.settings_seq.push(s.command.settings_seq);
        r.kind.push(s.output.kind);
    });
    assert!(!diverged, "{} diverged", cfg.name);
    r
}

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

fn norm(v: [f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn step(tau: &[[f64; 3]], i: usize) -> f64 {
    norm([0, 1, 2].map(|a| tau[i][a] - tau[i - 1][a]))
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
    // 10 s later the steady errors are within 2x those of stsmc all along.
    let (switched, reference) = (rms_error(&r, 30.0, 40.0), rms_error(&all_along, 30.0, 40.0));
    eprintln!("rms error 30-40 s: switched {switched:?}, stsmc all along {reference:?}");
    for a in 0..3 {
        assert!(
            switched[a] <= 2.0 * reference[a],
            "axis {a}: {switched:?} vs {reference:?}"
        );
    }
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
    assert!(
        worst_m <= 0.05 && worst_rad <= 0.02,
        "{worst_m} m, {worst_rad} rad"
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
    assert!(
        route.cross_track_rms_m < 0.05,
        "{}",
        route.cross_track_rms_m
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
