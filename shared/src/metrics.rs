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

/// The SPEC §5 metrics of one run. Per-axis arrays are `[x, y, psi]` for errors and
/// `[surge, sway, yaw]` for thrust.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Metrics {
    /// The run ended without divergence and every sample is finite.
    pub stable: bool,
    pub rms_error: [f64; 3],
    pub rms_error_steady: [f64; 3],
    pub max_error_steady: [f64; 3],
    /// max(0, max_t x(t) - x_d(t)) (m).
    pub overshoot_x: f64,
    /// Last time |e| exceeds its settling band (s); 0 if it never does.
    pub settling_time: [f64; 3],
    /// Σ|τ| Ts (N·s, N·s, N·m·s).
    pub effort: [f64; 3],
    pub peak_thrust: [f64; 3],
    /// Total variation of τ per second over the steady window.
    pub tv_rate_steady: [f64; 3],
    /// RMS of τ minus its centred ~0.2 s moving average over the steady window.
    pub chatter_rms_steady: [f64; 3],
}

fn per_axis(f: impl Fn(usize) -> f64) -> [f64; 3] {
    [f(0), f(1), f(2)]
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

impl Metrics {
    /// Computes the metrics of `samples` taken every `ts_s` seconds. `diverged` marks a run the
    /// plant stopped because its state left the valid range.
    pub fn compute(samples: &[TrackingSample], ts_s: f64, diverged: bool) -> Self {
        let err = |s: &TrackingSample, i: usize| s.eta[i] - s.eta_d[i];
        let steady_start = samples
            .iter()
            .position(|s| s.t_s >= STEADY_FROM_S - 1e-9)
            .unwrap_or(samples.len());
        let steady = &samples[steady_start..];
        let finite = samples
            .iter()
            .all(|s| s.eta.iter().chain(&s.tau).all(|x| x.is_finite()));

        let overshoot_x = samples.iter().map(|s| err(s, 0)).fold(0.0, f64::max);
        let settling_time = per_axis(|i| {
            samples
                .iter()
                .rev()
                .find(|s| err(s, i).abs() > SETTLING_BAND[i])
                .map_or(0.0, |s| s.t_s)
        });
        let steady_duration = steady.len() as f64 * ts_s;
        let tv_rate_steady = per_axis(|i| {
            let tv: f64 = steady
                .windows(2)
                .map(|w| (w[1].tau[i] - w[0].tau[i]).abs())
                .sum();
            if steady_duration > 0.0 {
                tv / steady_duration
            } else {
                0.0
            }
        });
        // The odd window nearest 0.2 s, ties up (21 samples at 100 Hz, 5 at 25 Hz).
        let half = ((0.2 / ts_s + 1e-9) / 2.0).floor().max(1.0) as usize;
        let chatter_rms_steady = per_axis(|i| {
            let w = 2 * half + 1;
            rms(steady.windows(w).map(|win| {
                let mean = win.iter().map(|s| s.tau[i]).sum::<f64>() / w as f64;
                win[half].tau[i] - mean
            }))
        });
        Self {
            stable: !diverged && finite,
            rms_error: per_axis(|i| rms(samples.iter().map(|s| err(s, i)))),
            rms_error_steady: per_axis(|i| rms(steady.iter().map(|s| err(s, i)))),
            max_error_steady: per_axis(|i| {
                steady.iter().map(|s| err(s, i).abs()).fold(0.0, f64::max)
            }),
            overshoot_x,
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

    #[test]
    fn constant_signals() {
        let s = run(|_| ([0.6, 0.0, 0.0], [2.0, -1.0, 0.0]));
        let m = Metrics::compute(&s, 0.01, false);
        assert!(m.stable);
        assert!((m.rms_error[0] - 0.1).abs() < 1e-12);
        assert!((m.overshoot_x - 0.1).abs() < 1e-12);
        assert!((m.settling_time[0] - 39.99).abs() < 1e-9);
        assert_eq!(m.settling_time[1], 0.0);
        assert!((m.effort[0] - 80.0).abs() < 1e-9 && (m.effort[1] - 40.0).abs() < 1e-9);
        assert_eq!(m.peak_thrust, [2.0, 1.0, 0.0]);
        assert_eq!(m.tv_rate_steady, [0.0; 3]);
        assert!(m.chatter_rms_steady.iter().all(|c| c.abs() < 1e-12));
    }

    #[test]
    fn alternating_thrust_is_chatter() {
        // ±1 at every sample: total variation 2 per sample, and the 21-sample mean is ±1/21.
        let s = run(|t| {
            (
                [0.5, 0.0, 0.0],
                [
                    if ((t / 0.01).round() as i64) % 2 == 0 {
                        1.0
                    } else {
                        -1.0
                    },
                    0.0,
                    0.0,
                ],
            )
        });
        let m = Metrics::compute(&s, 0.01, false);
        assert!(
            (m.tv_rate_steady[0] - 2.0 * 1999.0 / 20.0).abs() < 1e-6,
            "{}",
            m.tv_rate_steady[0]
        );
        assert!(
            (m.chatter_rms_steady[0] - 20.0 / 21.0).abs() < 1e-9,
            "{}",
            m.chatter_rms_steady[0]
        );
        // A slow ramp has variation but no chatter.
        let s = run(|t| ([0.5, 0.0, 0.0], [t, 0.0, 0.0]));
        let m = Metrics::compute(&s, 0.01, false);
        assert!(m.chatter_rms_steady[0] < 1e-9 && m.tv_rate_steady[0] > 0.9);
    }

    #[test]
    fn divergence_and_non_finite_are_unstable() {
        let s = run(|_| ([0.5, 0.0, 0.0], [0.0; 3]));
        assert!(!Metrics::compute(&s, 0.01, true).stable);
        let s = run(|t| ([if t > 1.0 { f64::NAN } else { 0.5 }, 0.0, 0.0], [0.0; 3]));
        assert!(!Metrics::compute(&s, 0.01, false).stable);
    }
}
