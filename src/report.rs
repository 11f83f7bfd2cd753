//! Human-readable tables of the SPEC §5 metrics.

use std::fmt::Write;

use asv_shared::metrics::Metrics;

/// A number with four decimals, or in scientific notation when that would hide it.
fn num(x: f64) -> String {
    if x == 0.0 || x.abs() >= 1e-3 || !x.is_finite() { format!("{x:.4}") } else { format!("{x:.2e}") }
}

/// A Markdown table: one row per metric component, one column per law.
pub fn metrics_table(scenario: &str, runs: &[(&str, Metrics)]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "scenario: {scenario}\n");
    let _ = write!(s, "| metric |");
    for (name, _) in runs {
        let _ = write!(s, " {name} |");
    }
    let _ = write!(s, "\n|---|");
    for _ in runs {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    let mut row = |label: &str, f: &dyn Fn(&Metrics) -> String| {
        let _ = write!(s, "| {label} |");
        for (_, m) in runs {
            let _ = write!(s, " {} |", f(m));
        }
        s.push('\n');
    };
    row("stable", &|m| m.stable.to_string());
    let axes3 = |key: &'static str, names: [&'static str; 3], get: fn(&Metrics) -> [f64; 3]| {
        (0..3).map(move |i| (format!("{key} {}", names[i]), move |m: &Metrics| num(get(m)[i])))
    };
    let err = ["x", "y", "psi"];
    let thr = ["surge", "sway", "yaw"];
    let rows: Vec<(String, Box<dyn Fn(&Metrics) -> String>)> = axes3("rms_error", err, |m| m.rms_error)
        .map(|(l, f)| (l, Box::new(f) as Box<dyn Fn(&Metrics) -> String>))
        .chain(axes3("rms_error_steady", err, |m| m.rms_error_steady).map(|(l, f)| (l, Box::new(f) as _)))
        .chain(axes3("max_error_steady", err, |m| m.max_error_steady).map(|(l, f)| (l, Box::new(f) as _)))
        .chain(std::iter::once(("overshoot_x".to_owned(), Box::new(|m: &Metrics| num(m.overshoot_x)) as _)))
        .chain(axes3("settling_time", err, |m| m.settling_time).map(|(l, f)| (l, Box::new(f) as _)))
        .chain(axes3("effort", thr, |m| m.effort).map(|(l, f)| (l, Box::new(f) as _)))
        .chain(axes3("peak_thrust", thr, |m| m.peak_thrust).map(|(l, f)| (l, Box::new(f) as _)))
        .chain(axes3("tv_rate_steady", thr, |m| m.tv_rate_steady).map(|(l, f)| (l, Box::new(f) as _)))
        .chain(axes3("chatter_rms_steady", thr, |m| m.chatter_rms_steady).map(|(l, f)| (l, Box::new(f) as _)))
        .collect();
    for (label, f) in rows {
        row(&label, &*f);
    }
    s
}
