//! `asv tune`: the search is deterministic, never ends above the published gains, its TOML
//! reproduces the tuned run, and bad arguments are usage errors.

use std::process::Command;

use asv::{sim, tune};
use asv_shared::config::{Config, LawKind};

const BUDGET: u32 = 9;

#[test]
fn same_seed_same_result_and_never_worse_than_published() {
    let cfg = Config::paper();
    let a = tune::tune(&cfg, &LawKind::ALL, BUDGET, 7);
    let b = tune::tune(&cfg, &LawKind::ALL, BUDGET, 7);
    assert_eq!(
        tune::report(&cfg.name, &a, BUDGET, 7),
        tune::report(&cfg.name, &b, BUDGET, 7)
    );
    assert_eq!(
        tune::toml_snippets(&cfg.name, &a),
        tune::toml_snippets(&cfg.name, &b)
    );
    for t in &a {
        // The published gains are the first candidate and the paper scenario is stable.
        assert!(t.cost_published.is_finite(), "{}", t.law);
        assert_eq!(
            t.cost_published,
            tune::cost(
                &sim::simulate(&with_law(&cfg, t.law)).metrics,
                cfg.duration_s
            ),
            "{}: the first candidate is the published gains",
            t.law
        );
        assert!(t.cost_tuned <= t.cost_published, "{}", t.law);
        assert!(t.evaluations >= 1 && t.evaluations <= BUDGET, "{}", t.law);
        assert_eq!(t.cost_tuned, tune::cost(&t.metrics_tuned, cfg.duration_s));
    }
    // With 9 simulations the random points alone find something better for most laws on the
    // paper scenario (its published gains are not tuned for this cost).
    let improved = a.iter().filter(|t| t.cost_tuned < t.cost_published).count();
    assert!(improved >= 3, "{improved} laws improved");
    // A law tuned alone gets the same result as with all six (one random stream per law).
    let alone = tune::tune_law(&cfg, LawKind::Stsmc, BUDGET, 7);
    let all = a.iter().find(|t| t.law == LawKind::Stsmc).expect("stsmc");
    assert_eq!(alone.tuned, all.tuned);
    assert_eq!(alone.cost_tuned, all.cost_tuned);
}

fn with_law(cfg: &Config, law: LawKind) -> Config {
    let mut c = cfg.clone();
    c.controller.law = law;
    c
}

#[test]
fn the_toml_snippet_reruns_the_tuned_gains() {
    let cfg = Config::paper();
    for law in [LawKind::MpStsmc, LawKind::Lmpc] {
        let t = tune::tune_law(&cfg, law, BUDGET, 3);
        let snippet = Config::from_toml(&t.toml(), "snippet").expect("--config accepts it");
        assert_eq!(snippet.controller.law, law);
        assert_eq!(
            snippet.controller, t.tuned,
            "{law}: every tuned gain round-trips"
        );
        let run = sim::simulate(&snippet);
        assert_eq!(tune::cost(&run.metrics, cfg.duration_s), t.cost_tuned);
    }
}

#[test]
fn cost_of_a_diverged_run_is_infinite() {
    let mut cfg = Config::load(Some(
        format!("{}/configs/disturbance-2x.toml", env!("CARGO_MANIFEST_DIR")).as_ref(),
    ))
    .expect("scenario");
    cfg.controller.law = LawKind::Lmpc;
    let run = sim::simulate(&cfg);
    assert!(!run.metrics.stable);
    assert_eq!(tune::cost(&run.metrics, cfg.duration_s), f64::INFINITY);
}

fn asv_tune(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_asv"))
        .arg("tune")
        .args(args)
        .output()
        .expect("asv runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_are_usage_errors() {
    let (code, out, err) = asv_tune(&["--budget", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(out.is_empty());
    assert!(
        err.contains("--budget") && err.contains("0 is not in 1..="),
        "{err}"
    );
    let (code, _, err) = asv_tune(&["--law", "pid"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("unknown controller 'pid'"), "{err}");
    let (code, _, err) = asv_tune(&["--law", "stsmc", "--all"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("cannot be used with"), "{err}");
    let (code, _, err) = asv_tune(&["--duration", "0"]);
    assert_eq!(code, Some(2), "{err}");
}

#[test]
fn json_output_names_every_law_and_its_costs() {
    let (code, out, err) = asv_tune(&["--all", "--budget", "3", "--seed", "5", "--json"]);
    assert_eq!(code, Some(0), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    assert_eq!(v["budget"], 3);
    assert_eq!(v["seed"], 5);
    for law in LawKind::ALL {
        let l = &v["laws"][law.name()];
        let (p, t) = (
            l["cost_published"].as_f64().expect("finite"),
            l["cost_tuned"].as_f64().expect("finite"),
        );
        assert!(t <= p, "{law}: {t} > {p}");
        assert!(l["toml"].as_str().expect("toml").contains(law.name()));
    }
}
