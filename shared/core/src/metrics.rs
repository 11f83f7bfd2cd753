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

/// The most samples the chatter's moving window keeps (a window and a half plus one): a
/// control period under about 4.6 µs (0.2 s over 43 690 samples) gives no chatter figure.
pub const CHATTER_BUFFER_MAX: usize = 1 << 16;

/// The metrics of SPEC §5 computed one sample at a time, in memory independent of the run's
/// length: [`Metrics::compute`] is this over a slice. Bit for bit the same figures as the
/// definitions over the whole trajectory (the same sums in the same order).
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    ts_s: f64,
    /// Half the chatter window (samples), and `None` when the window exceeds
    /// [`CHATTER_BUFFER_MAX`].
    half: Option<usize>,
    samples: usize,
    finite: bool,
    err_sq: [f64; 3],
    /// `sign(x_d(0) - x(0))`, from the first sample.
    side: Option<f64>,
    overshoot_x: f64,
    last_outside: [f64; 3],
    abs_tau: [f64; 3],
    peak_thrust: [f64; 3],
    steady: usize,
    steady_err_sq: [f64; 3],
    steady_max_err: [f64; 3],
    tv: [f64; 3],
    prev_tau: Option<[f64; 3]>,
    /// The last steady thrusts, as many as the chatter of the centre a window back needs.
    window: std::collections::VecDeque<[f64; 3]>,
    chatter_sq: [f64; 3],
    chatter_centres: usize,
}

impl MetricsAccumulator {
    /// No samples yet; they will be `ts_s` seconds apart.
    pub fn new(ts_s: f64) -> Self {
        // The odd window nearest 0.2 s, ties up (21 samples at 100 Hz, 5 at 25 Hz).
        let half = ((0.2 / ts_s + 1e-9) / 2.0).floor().max(1.0);
        let half = (half < (CHATTER_BUFFER_MAX / 3) as f64).then_some(half as usize);
        let zero_sum = std::iter::empty::<f64>().sum::<f64>();
        Self {
            ts_s,
            half,
            samples: 0,
            finite: true,
            err_sq: [0.0; 3],
            side: None,
            overshoot_x: 0.0,
            last_outside: [0.0; 3],
            abs_tau: [zero_sum; 3],
            peak_thrust: [0.0; 3],
            steady: 0,
            steady_err_sq: [0.0; 3],
            steady_max_err: [0.0; 3],
            tv: [zero_sum; 3],
            prev_tau: None,
            window: std::collections::VecDeque::new(),
            chatter_sq: [0.0; 3],
            chatter_centres: 0,
        }
    }

    /// Samples so far.
    pub fn len(&self) -> usize {
        self.samples
    }

    /// Whether no sample has been added.
    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// Adds the next sample.
    pub fn push(&mut self, s: &TrackingSample) {
        let err = per_axis(|i| s.eta[i] - s.eta_d[i]);
        self.samples += 1;
        self.finite &= s
            .eta
            .iter()
            .chain(&s.eta_d)
            .chain(&s.tau)
            .all(|x| x.is_finite());
        for i in 0..3 {
            self.err_sq[i] += err[i] * err[i];
            if err[i].abs() > SETTLING_BAND[i] {
                self.last_outside[i] = s.t_s;
            }
            self.abs_tau[i] += s.tau[i].abs();
            self.peak_thrust[i] = f64::max(self.peak_thrust[i], s.tau[i].abs());
        }
        let below = s.eta_d[0] - s.eta[0];
        let side = *self.side.get_or_insert(if below > 0.0 {
            1.0
        } else if below < 0.0 {
            -1.0
        } else {
            0.0
        });
        self.overshoot_x = f64::max(self.overshoot_x, -side * below);
        let in_steady = self.steady > 0 || s.t_s >= STEADY_FROM_S - 1e-9;
        if !in_steady {
            return;
        }
        self.steady += 1;
        for i in 0..3 {
            self.steady_err_sq[i] += err[i] * err[i];
            self.steady_max_err[i] = f64::max(self.steady_max_err[i], err[i].abs());
            if let Some(prev) = self.prev_tau {
                self.tv[i] += (s.tau[i] - prev[i]).abs();
            }
        }
        self.prev_tau = Some(s.tau);
        let Some(half) = self.half else { return };
        // The centre `w` samples back, once it is `w` or more into the window: its residual
        // about the centred mean of `w` samples (the centres kept start and end a whole window
        // inside the steady window, so a centre counts once `w` samples follow it).
        let w = 2 * half + 1;
        self.window.push_back(s.tau);
        if self.window.len() > w + half + 1 {
            self.window.pop_front();
        }
        let j = self.steady - 1;
        if j >= 2 * w {
            for i in 0..3 {
                let mean = self.window.range(0..w).map(|t| t[i]).sum::<f64>() / w as f64;
                let r = self.window[half][i] - mean;
                self.chatter_sq[i] += r * r;
            }
            self.chatter_centres += 1;
        }
    }

    /// The metrics of the samples added, for a run that ended as `outcome`.
    pub fn finish(&self, outcome: RunOutcome) -> Metrics {
        let rms = |sum: f64, n: usize| if n == 0 { 0.0 } else { (sum / n as f64).sqrt() };
        let stable = outcome == RunOutcome::Completed && self.finite;
        let steady = stable && self.steady > 0;
        let duration = self.steady as f64 * self.ts_s;
        let chatter = self.chatter_centres > 0;
        Metrics {
            stable,
            rms_error: per_axis(|i| rms(self.err_sq[i], self.samples)),
            rms_error_steady: steady.then(|| per_axis(|i| rms(self.steady_err_sq[i], self.steady))),
            max_error_steady: steady.then_some(self.steady_max_err),
            overshoot_x: if self.side == Some(0.0) {
                0.0
            } else {
                self.overshoot_x
            },
            settling_time: stable.then_some(self.last_outside),
            effort: per_axis(|i| self.abs_tau[i] * self.ts_s),
            peak_thrust: self.peak_thrust,
            tv_rate_steady: steady.then(|| per_axis(|i| self.tv[i] / duration)),
            chatter_rms_steady: (steady && chatter)
                .then(|| per_axis(|i| rms(self.chatter_sq[i], self.chatter_centres))),
        }
    }
}

impl Metrics {
    /// Computes the metrics of `samples` taken every `ts_s` seconds in a run that ended as
    /// `outcome`.
    pub fn compute(samples: &[TrackingSample], ts_s: f64, outcome: RunOutcome) -> Self {
        let mut acc = MetricsAccumulator::new(ts_s);
        for s in samples {
            acc.push(s);
        }
        acc.finish(outcome)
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
