//! The comparison tables in docs/results.md (moved there from the README) are what the code
//! computes today (regenerate them with `scripts/readme-tables.sh`), for every shipped scenario.

use asv::{report, sim, tune};
use asv_shared::config::Config;
use asv_shared::config::LawKind;

#[test]
fn readme_tables_match_the_code_for_every_shipped_scenario() {
    let root = env!("CARGO_MANIFEST_DIR");
    let readme =
        std::fs::read_to_string(format!("{root}/docs/results.md")).expect("docs/results.md");
    let mut checked = 0;
    for entry in std::fs::read_dir(format!("{root}/configs")).expect("configs") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let cfg = Config::load(Some(&path)).expect("valid scenario");
        let runs = sim::compare(&cfg);
        let table = report::metrics_table(
            &cfg.name,
            &runs
                .iter()
                .map(|r| (r.law.name(), r.metrics))
                .collect::<Vec<_>>(),
        );
        assert!(
            readme.contains(&table),
            "docs/results.md's table for {} is stale or missing: run scripts/readme-tables.sh",
            path.display()
        );
        checked += 1;
    }
    assert!(checked >= 6, "{checked} scenarios");
}

/// The "Fair baselines" section of docs/results.md is `asv tune --all --budget 60 --seed 1` on
/// the paper scenario (the command scripts/readme-tables.sh runs).
#[test]
fn readme_fair_baselines_match_the_tuner() {
    let root = env!("CARGO_MANIFEST_DIR");
    let readme =
        std::fs::read_to_string(format!("{root}/docs/results.md")).expect("docs/results.md");
    let cfg = Config::paper();
    let results = tune::tune(&cfg, &LawKind::ALL, 60, 1);
    for part in [
        tune::report(&cfg.name, &results, 60, 1),
        tune::toml_snippets(&cfg.name, &results),
    ] {
        assert!(
            readme.contains(&part),
            "docs/results.md's fair-baselines section is stale: run scripts/readme-tables.sh"
        );
    }
}
