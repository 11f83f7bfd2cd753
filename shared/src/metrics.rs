//! Control-quality metrics of SPEC §5, computed from a trajectory sampled at the control period.

use serde::{Deserialize, Serialize};

/// One control tick: the plant state's pose, the reference and the thrust applied from it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingSample {
    pub t_s: f64,
    pub eta: [f64; 3],
    pub eta_d: [f64; 3],
    pub tau: [f64; 3],
}

/// Settling thresholds: 0.01 m for x and y, 0.02 rad for ψ.
pub const SETTLING_BAND: [f64; 3] = [0.01, 0.01, 0.02];
/// Start of the "steady" window (s).
pub const STEADY_FROM_S: f64 = 20.0;

/// How a run ended, as far as the metrics are concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunOutcome {
    /// The run reached its end (or was stopped) with a valid state.
    Completed,
    /// The plant stopped the run because its state left the valid range.
    Diverged,
}

impl RunOutcome {
    /// `Diverged` if `diverged`, else `Completed`.
    pub fn from_diverged(diverged: bool) -> Self {
        if diverged {
            Self::Diverged
        } else {
            Self::Completed
        }
    }
}

/// The SPEC §5 metrics of one run. Per-axis arrays are `[x, y, psi]` for errors and
/// `[surge, sway, yaw]` for thrust.
///
/// Metrics that need a steady window (t ≥ [`STEADY_FROM_S`]) or a settled run are `None`
/// (`null` in JSON, `—` in tables) when the run diverged, a sample is non-finite, or the run
/// ended before the window holds a sample (the chatter needs a window of samples on each side).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Metrics {
    /// The run ended without divergence and every sample is finite.
    pub stable: bool,
    /// Over the whole run (up to a divergence).
    pub rms_error: [f64; 3],
    pub rms_error_steady: Option<[f64; 3]>,
    pub max_error_steady: Option<[f64; 3]>,
    /// How far x goes past its target on the side away from where the run started (m):
    /// `max(0, max_t s (x(t) - x_d(t)))` with `s = sign(x_d(0) - x(0))`. A run that starts
    /// beyond the target and approaches it from there has not overshot, and a run that starts
    /// on the target (s = 0) has no side to overshoot to: 0. For the paper's run (x(0) = 0 below
    /// x_d = 0.5) this is SPEC §5's `max(0, max_t x(t) - x_d)`.
    pub overshoot_x: f64,
    /// Last time |e| exceeds its settling band (s); 0 if it never does; `None` if the run
    /// diverged (it never settled).
    pub settling_time: Option<[f64; 3]>,
    /// Σ|τ| Ts (N·s, N·s, N·m·s).
    pub effort: [f64; 3],
    pub peak_thrust: [f64; 3],
    /// Total variation of τ per second over the steady window.
    pub tv_rate_steady: Option<[f64; 3]>,
    /// RMS of τ minus its centred moving average (the odd number of samples nearest 0.2 s)
    /// over the steady window, one full window trimmed at each end of it.
    pub chatter_rms_steady: Option<[f64; 3]>,
}

fn per_axis(f: impl Fn(usize) -> f64) -> [f64; 3] {
    [f(0), f(1), f(2)]
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// The overshoot of `x` past its target, see [`Metrics::overshoot_x`].
fn overshoot_x(samples: &[TrackingSample]) -> f64 {
    let below = |s: &TrackingSample| s.eta_d[0] - s.eta[0];
    let side = samples.first().map_or(0.0, |s| {
        let d = below(s);
        if d > 0.0 {
            1.0
        } else if d < 0.0 {
            -1.0
        } else {
            0.0
        }
    });
    if side == 0.0 {
        return 0.0;
    }
    samples.iter().map(|s| -side * below(s)).fold(0.0, f64::max)
}

/// Residual RMS of `tau[i]` about its centred `2 half + 1` moving average; the centres start and
/// end one full window inside `steady`. `None` when no centre is left.
fn chatter_rms(steady: &[TrackingSample], half: usize, i: usize) -> Option<f64> {
    let w = 2 * half + 1;
    let centres = w..steady.len().checked_sub(w)?;
    if centres.is_empty() {
        return None;
    }
    Some(rms(centres.map(|c| {
        let win = &steady[c - half..=c + half];
        let mean = win.iter().map(|s| s.tau[i]).sum::<f64>() / w as f64;
        steady[c].tau[i] - mean
    })))
}

impl Metrics {
    /// Computes the metrics of `samples` taken every `ts_s` seconds in a run that ended as
    /// `outcome`.
    pub fn compute(samples: &[TrackingSample], ts_s: f64, outcome: RunOutcome) -> Self {
        let err = |s: &TrackingSample, i: usize| s.eta[i] - s.eta_d[i];
        let finite = samples.iter().all(|s| {
            s.eta
                .iter()
                .chain(&s.eta_d)
                .chain(&s.tau)
                .all(|x| x.is_finite())
        });
        let stable = outcome == RunOutcome::Completed && finite;
        let steady_start = samples
            .iter()
            .position(|s| s.t_s >= STEADY_FROM_S - 1e-9)
            .unwrap_or(samples.len());
        let steady = Some(&samples[steady_start..]).filter(|s| stable && !s.is_empty());

        let settling_time = stable.then(|| {
            per_axis(|i| {
                samples
                    .iter()
                    .rev()
                    .find(|s| err(s, i).abs() > SETTLING_BAND[i])
                    .map_or(0.0, |s| s.t_s)
            })
        });
        let tv_rate_steady = steady.map(|steady| {
            let duration = steady.len() as f64 * ts_s;
            per_axis(|i| {
                let tv: f64 = steady
                    .windows(2)
                    .map(|w| (w[1].tau[i] - w[0].tau[i]).abs())
                    .sum();
                tv / duration
            })
        });
        // The odd window nearest 0.2 s, ties up (21 samples at 100 Hz, 5 at 25 Hz).
        let half = ((0.2 / ts_s + 1e-9) / 2.0).floor().max(1.0) as usize;
        let chatter_rms_steady = steady.and_then(|steady| {
            let c = [0, 1, 2].map(|i| chatter_rms(steady, half, i));
            Some([c[0]?, c[1]?, c[2]?])
        });
        Self {
            stable,
            rms_error: per_axis(|i| rms(samples.iter().map(|s| err(s, i)))),
            rms_error_steady: steady
                .map(|steady| per_axis(|i| rms(steady.iter().map(|s| err(s, i))))),
            max_error_steady: steady.map(|steady| {
                per_axis(|i| steady.iter().map(|s| err(s, i).abs()).fold(0.0, f64::max))
            }),
            overshoot_x: overshoot_x(samples),
            settling_time,
            effort: per_axis(|i| samples.iter().map(|s| s.tau[i].abs()).sum::<f64>() * ts_s),
            peak_thrust: per_axis(|i| samples.iter().map(|s| s.tau[i].abs()).fold(0.0, f64::max)),
            tv_rate_steady,
            chatter_rms_steady,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(f: impl Fn(f64) -> ([f64; 3], [f64; 3])) -> Vec<TrackingSample> {
        (0..4000)
            .map(|k| {
                let t = k as f64 * 0.01;
                let (eta, tau) = f(t);
                TrackingSample {
                    t_s: t,
                    eta,
                    eta_d: [0.5, 0.0, 0.0],
                    tau,
                }
            })
            .collect()
    }

    fn completed(s: &[TrackingSample]) -> Metrics {
        Metrics::compute(s, 0.01, RunOutcome::Completed)
    }

    #[test]
    fn constant_signals() {
        let s = run(|_| ([0.6, 0.0, 0.0], [2.0, -1.0, 0.0]));
        let m = completed(&s);
        assert!(m.stable);
        assert!((m.rms_error[0] - 0.1).abs() < 1e-12);
        let settling = m.settling_time.expect("settling time of a completed run");
        assert!((settling[0] - 39.99).abs() < 1e-9);
        assert_eq!(settling[1], 0.0);
        assert!((m.effort[0] - 80.0).abs() < 1e-9 && (m.effort[1] - 40.0).abs() < 1e-9);
        assert_eq!(m.peak_thrust, [2.0, 1.0, 0.0]);
        assert_eq!(m.tv_rate_steady, Some([0.0; 3]));
        let chatter = m.chatter_rms_steady.expect("chatter of a completed run");
        assert!(chatter.iter().all(|c| c.abs() < 1e-12));
    }

    #[test]
    fn overshoot_is_a_crossing_of_the_target() {
        // Starting beyond the target (x = 0.6 > 0.5) and staying there is no overshoot.
        assert_eq!(
            completed(&run(|_| ([0.6, 0.0, 0.0], [0.0; 3]))).overshoot_x,
            0.0
        );
        // Starting beyond it and falling 0.02 m short of it on the other side is.
        let s = run(|t| ([if t < 10.0 { 0.6 } else { 0.48 }, 0.0, 0.0], [0.0; 3]));
        assert!((completed(&s).overshoot_x - 0.02).abs() < 1e-12);
        // Starting below (the paper's run) and passing 0.03 m beyond it.
        let s = run(|t| ([if t < 10.0 { 0.0 } else { 0.53 }, 0.0, 0.0], [0.0; 3]));
        assert!((completed(&s).overshoot_x - 0.03).abs() < 1e-12);
        // Starting on the target there is no side to overshoot to.
        let s = run(|t| ([if t < 10.0 { 0.5 } else { 0.7 }, 0.0, 0.0], [0.0; 3]));
        assert_eq!(completed(&s).overshoot_x, 0.0);
    }

    #[test]
    fn alternating_thrust_is_chatter() {
        // ±1 at every sample: total variation 2 per sample, and the 21-sample mean is ±1/21.
        let s = run(|t| {
            let sign = if ((t / 0.01).round() as i64) % 2 == 0 {
                1.0
            } else {
                -1.0
            };
            ([0.5, 0.0, 0.0], [sign, 0.0, 0.0])
        });
        let m = completed(&s);
        let tv = m.tv_rate_steady.expect("tv")[0];
        assert!((tv - 2.0 * 1999.0 / 20.0).abs() < 1e-6, "{tv}");
        let chatter = m.chatter_rms_steady.expect("chatter")[0];
        assert!((chatter - 20.0 / 21.0).abs() < 1e-9, "{chatter}");
        // A slow ramp has variation but no chatter.
        let m = completed(&run(|t| ([0.5, 0.0, 0.0], [t, 0.0, 0.0])));
        assert!(m.chatter_rms_steady.expect("chatter")[0] < 1e-9);
        assert!(m.tv_rate_steady.expect("tv")[0] > 0.9);
    }

    #[test]
    fn chatter_trims_one_full_window_at_each_end() {
        // One unit impulse in the steady window (2000 samples from t = 20 s, index j within
        // it). The 21-sample centred mean is 1/21 at the 21 centres within 10 samples of j, so
        // the residual is 20/21 at j and -1/21 at 20 others. The centres kept are 21..1979
        // (2000 - 2·21 = 1958 of them).
        let impulse = |j: usize| {
            let at = 2000 + j;
            let s = run(move |t| {
                let k = (t / 0.01).round() as usize;
                ([0.5, 0.0, 0.0], [if k == at { 1.0 } else { 0.0 }, 0.0, 0.0])
            });
            completed(&s).chatter_rms_steady.expect("chatter")[0]
        };
        let centred = ((400.0 / 441.0 + 20.0 / 441.0) / 1958.0_f64).sqrt();
        assert!((impulse(1000) - centred).abs() < 1e-12, "{}", impulse(1000));
        // j = 5: no kept centre is within 10 samples of it (a half-window trim would keep 10..).
        assert_eq!(impulse(5), 0.0);
        // j = 15: the kept centres 21..=25 see it in their mean only.
        let edge = (5.0 / 441.0 / 1958.0_f64).sqrt();
        assert!((impulse(15) - edge).abs() < 1e-12, "{}", impulse(15));
    }

    #[test]
    fn divergence_and_non_finite_have_no_steady_metrics() {
        let s = run(|_| ([0.5, 0.0, 0.0], [1.0; 3]));
        let nan = run(|t| ([if t > 1.0 { f64::NAN } else { 0.5 }, 0.0, 0.0], [0.0; 3]));
        for m in [
            Metrics::compute(&s, 0.01, RunOutcome::Diverged),
            completed(&nan),
        ] {
            assert!(!m.stable);
            assert_eq!(m.rms_error_steady, None);
            assert_eq!(m.max_error_steady, None);
            assert_eq!(m.settling_time, None);
            assert_eq!(m.tv_rate_steady, None);
            assert_eq!(m.chatter_rms_steady, None);
        }
        // Whole-run metrics are still reported: the effort up to the divergence.
        let m = Metrics::compute(&s, 0.01, RunOutcome::Diverged);
        assert!((m.effort[0] - 40.0).abs() < 1e-9);
        let json = serde_json::to_value(m).expect("json");
        assert!(json["rms_error_steady"].is_null() && json["tv_rate_steady"].is_null());
        // A completed run shorter than the steady window has none either, but settles.
        let short = &s[..1500];
        let m = completed(short);
        assert!(m.stable && m.rms_error_steady.is_none() && m.settling_time.is_some());
    }
}
