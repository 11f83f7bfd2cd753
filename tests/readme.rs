//! The README's comparison tables are what the code computes today (regenerate them with
//! `scripts/readme-tables.sh`), for every shipped scenario.

use asv::{report, sim};
use asv_shared::config::Config;

#[test]
fn readme_tables_match_the_code_for_every_shipped_scenario() {
    let root = env!("CARGO_MANIFEST_DIR");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).expect("README.md");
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
            "README.md's table for {} is stale or missing: run scripts/readme-tables.sh",
            path.display()
        );
        checked += 1;
    }
    assert!(checked >= 6, "{checked} scenarios");
}
