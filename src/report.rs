//! Human-readable tables of the SPEC §5 metrics.

use std::fmt::Write;

use asv_shared::metrics::Metrics;

/// A number with four decimals, or in scientific notation when that would hide it.
pub fn num(x: f64) -> String {
    if x == 0.0 || x.abs() >= 1e-3 || !x.is_finite() {
        format!("{x:.4}")
    } else {
        format!("{x:.2e}")
    }
}

const ERRORS: [&str; 3] = ["x", "y", "psi"];
const THRUST: [&str; 3] = ["surge", "sway", "yaw"];

/// What a table shows for a metric the run does not have (a diverged run's steady error).
pub const NO_VALUE: &str = "—";

/// Three per-axis values in scientific notation, 11 columns each, or [`NO_VALUE`] for each.
pub fn axes(v: Option<[f64; 3]>) -> String {
    match v {
        Some(v) => format!("{:>11.4e} {:>11.4e} {:>11.4e}", v[0], v[1], v[2]),
        None => format!("{NO_VALUE:>11} {NO_VALUE:>11} {NO_VALUE:>11}"),
    }
}

/// A per-axis metric: its key, its axis names and how to read it (`None`: not defined for
/// this run).
type AxisMetric = (
    &'static str,
    [&'static str; 3],
    fn(&Metrics) -> Option<[f64; 3]>,
);

/// The per-axis metrics in table order; `overshoot_x` follows `max_error_steady`.
const AXES: [AxisMetric; 8] = [
    ("rms_error", ERRORS, |m| Some(m.rms_error)),
    ("rms_error_steady", ERRORS, |m| m.rms_error_steady),
    ("max_error_steady", ERRORS, |m| m.max_error_steady),
    ("settling_time", ERRORS, |m| m.settling_time),
    ("effort", THRUST, |m| Some(m.effort)),
    ("peak_thrust", THRUST, |m| Some(m.peak_thrust)),
    ("tv_rate_steady", THRUST, |m| m.tv_rate_steady),
    ("chatter_rms_steady", THRUST, |m| m.chatter_rms_steady),
];

/// A Markdown table: one row per metric component, one column per law.
pub fn metrics_table(scenario: &str, runs: &[(&str, Metrics)]) -> String {
    let mut s = format!("scenario: {scenario}\n\n| metric |");
    for (name, _) in runs {
        let _ = write!(s, " {name} |");
    }
    s.push_str("\n|---|");
    s.push_str(&"---:|".repeat(runs.len()));
    s.push('\n');
    let mut row = |label: &str, cell: &dyn Fn(&Metrics) -> String| {
        let _ = write!(s, "| {label} |");
        for (_, m) in runs {
            let _ = write!(s, " {} |", cell(m));
        }
        s.push('\n');
    };
    row("stable", &|m| m.stable.to_string());
    for (key, names, get) in AXES {
        if key == "settling_time" {
            row("overshoot_x", &|m| num(m.overshoot_x));
        }
        for (i, axis) in names.iter().enumerate() {
            row(&format!("{key} {axis}"), &|m| {
                get(m).map_or_else(|| NO_VALUE.to_owned(), |v| num(v[i]))
            });
        }
    }
    s
}

/// The `asv sim --json` object: the scenario, each law's metrics, for a run that flew a
/// waypoint route its `route` object (waypoints reached, cross-track RMS), and with sensors or
/// the estimator on its `estimator` object (`asv_shared::estimation`).
pub fn sim_json(scenario: &str, runs: &[crate::sim::SimRun]) -> serde_json::Value {
    let controllers: serde_json::Map<String, serde_json::Value> = runs
        .iter()
        .map(|r| {
            let mut m = serde_json::to_value(r.metrics).unwrap_or_default();
            if let (Some(route), Some(obj)) = (&r.route, m.as_object_mut()) {
                obj.insert(
                    "route".into(),
                    serde_json::to_value(route).unwrap_or_default(),
                );
            }
            if let (Some(e), Some(obj)) = (&r.estimation, m.as_object_mut()) {
                obj.insert(
                    "estimator".into(),
                    serde_json::to_value(e).unwrap_or_default(),
                );
            }
            (r.law.name().to_owned(), m)
        })
        .collect();
    serde_json::json!({ "scenario": scenario, "controllers": controllers })
}
