//! Figures the docs state, checked at the precision they are stated.
//!
//! A deterministic result (`asv sim`, lockstep, a scripted operator run) is asserted against the
//! text the docs print: the value must round to the stated digits, give or take
//! [`MARGIN`] of the figure (room for another platform's libm, not for a regression), and the
//! document must still state it. A figure that changes fails here until the docs say the new one.

use std::path::Path;

/// The stated margin on every deterministic figure: 1 % of its value beyond its last digit.
pub const MARGIN: f64 = 0.01;

/// Half a unit of the last digit `stated` shows (`"1.4e-6"` → 0.05e-6, `"24.7"` → 0.05).
pub fn half_unit(stated: &str) -> f64 {
    let (mantissa, exp) = match stated.split_once(['e', 'E']) {
        Some((m, e)) => (m, e.parse::<i32>().expect("a numeric exponent")),
        None => (stated, 0),
    };
    let decimals = mantissa.split_once('.').map_or(0, |(_, f)| f.len()) as i32;
    0.5 * 10f64.powi(exp - decimals)
}

/// Asserts that `value` is the figure `stated` (digits as the docs print them) to its last
/// digit, within [`MARGIN`] of it.
pub fn assert_figure(what: &str, value: f64, stated: &str) {
    let s: f64 = stated.parse().expect("a stated figure parses as a number");
    let tol = half_unit(stated) + MARGIN * s.abs();
    eprintln!("{what}: {value:.4e} (stated {stated})");
    assert!(
        (value - s).abs() <= tol,
        "{what}: {value:e}, but the docs state {stated} (± {tol:.2e}): fix the regression or the docs"
    );
}

/// Asserts that `doc` (a path from the repository root) still contains `text`.
pub fn assert_documented(doc: &str, text: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(doc);
    let body = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{doc}: {e}"));
    // The docs wrap lines: compare with runs of white space as one space.
    let flat = body.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        flat.contains(text),
        "{doc} no longer states {text:?}: the test and the docs must agree"
    );
}
