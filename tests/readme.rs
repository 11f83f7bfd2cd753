//! The comparison tables in docs/results.md (moved there from the README) are what the code
//! computes today (regenerate them with `scripts/readme-tables.sh`), for every shipped scenario.
//! The check compares numbers, not strings: each documented value must lie within one unit of
//! its last printed digit of what the code computes (so a rounding flip at the fifth digit is
//! not a failure, and any real change is); labels, laws and flags must match exactly.

use asv::{report, sim, tune};
use asv_shared::config::Config;
use asv_shared::config::LawKind;

/// The rows of the markdown table that follows `scenario: NAME` in `text`, each a list of cells.
fn table_rows(text: &str, name: &str) -> Option<Vec<Vec<String>>> {
    let start = text.find(&format!("scenario: {name}\n"))?;
    let rows = text[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_owned())
                .collect()
        })
        .collect();
    Some(rows)
}

/// One unit of the last digit printed in `s` (`0.0646` → 1e-4, `5.17e-7` → 1e-9).
fn last_digit_unit(s: &str) -> f64 {
    let (mantissa, exp) = s
        .split_once(['e', 'E'])
        .map_or((s, 0), |(m, e)| (m, e.parse::<i32>().unwrap_or(0)));
    let decimals = mantissa.split_once('.').map_or(0, |(_, d)| d.len() as i32);
    10f64.powi(exp - decimals)
}

/// Whether a documented cell states the computed one: the same text, or numbers within one
/// unit of the documented value's last digit.
fn agrees(documented: &str, computed: &str) -> bool {
    if documented == computed {
        return true;
    }
    match (documented.parse::<f64>(), computed.parse::<f64>()) {
        (Ok(d), Ok(c)) => (d - c).abs() <= last_digit_unit(documented) * (1.0 + 1e-9),
        _ => false,
    }
}

#[test]
fn the_number_comparison_allows_a_rounding_flip_and_nothing_more() {
    assert!(agrees("0.0646", "0.0646"));
    assert!(agrees("0.0646", "0.0645"));
    assert!(!agrees("0.0646", "0.0644"));
    assert!(agrees("5.17e-7", "5.18e-7"));
    assert!(!agrees("5.17e-7", "5.20e-7"));
    assert!(!agrees("true", "false"));
    assert_eq!(last_digit_unit("24.8546"), 1e-4);
    assert_eq!(last_digit_unit("3"), 1.0);
}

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
        let stale = format!(
            "docs/results.md's table for {} is stale or missing: run scripts/readme-tables.sh",
            path.display()
        );
        let computed = table_rows(&table, &cfg.name).expect("the table names its scenario");
        let documented = table_rows(&readme, &cfg.name).unwrap_or_else(|| panic!("{stale}"));
        assert_eq!(documented.len(), computed.len(), "{stale}: rows");
        for (d_row, c_row) in documented.iter().zip(&computed) {
            assert_eq!(d_row.len(), c_row.len(), "{stale}: {d_row:?}");
            for (d, c) in d_row.iter().zip(c_row) {
                assert!(
                    agrees(d, c),
                    "{stale}: {} documents {d}, the code gives {c}",
                    d_row[0]
                );
            }
        }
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
