//! How well the super-twisting integrator estimates the disturbance. The integrator `z` of
//! stsmc, mp-stsmc and mp-stsmc-qp converges to minus the lumped perturbation acceleration
//! (earth frame): the disturbance Γ plus whatever the nominal model gets wrong. As a body force
//! that is `d̂ = −M̂ Rᵀ(ψ) z`, comparable with the plant's ground truth `M Rᵀ(ψ) Γ`
//! (`VesselState::tau_disturbance`); with a wrong nominal model the difference includes the
//! model error, by design. The figures are over SPEC §5's steady window (t ≥ 20 s), like the
//! steady tracking metrics: before it the integrator is still converging from zero.

use asv_shared::config::LawKind;
use asv_shared::messages::{ThrustCommand, VesselState};
use asv_shared::metrics::STEADY_FROM_S;
use asv_shared::model::{Vec3, VesselModel, rotation};
use serde::Serialize;

use super::pairing::LastRun;

/// The longest lag searched, s.
const MAX_LAG_S: f64 = 2.0;
/// Lags tried on the coarse pass of the lag search.
const COARSE_LAGS: usize = 64;

/// The estimate against the ground truth over the steady window of the last plant run, per
/// axis (N, N, N·m).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DisturbanceEstimate {
    /// States of the steady window answered by an integrating law.
    pub samples: u64,
    /// RMS of the estimate minus the truth, at the same state.
    pub rms_error: [f64; 3],
    /// RMS of the truth (the scale of the error).
    pub rms_truth: [f64; 3],
    /// The delay of the estimate behind the truth that fits best (least summed squared error
    /// over the three axes, in whole control periods up to 2 s: 64 lags spread over that
    /// range, then every period within one spread of the best), s.
    pub lag_s: f64,
    /// RMS error with the estimate shifted back by that lag.
    pub rms_error_at_lag: [f64; 3],
}

/// Whether `law` has a super-twisting integrator.
fn integrates(law: Option<LawKind>) -> bool {
    matches!(
        law,
        Some(LawKind::Stsmc | LawKind::MpStsmc | LawKind::MpStsmcQp)
    )
}

/// The body-force estimate of command `c` answering state `s`.
pub fn estimate(nominal: &VesselModel, s: &VesselState, c: &ThrustCommand) -> Vec3 {
    -(nominal.mass() * (rotation(s.eta[2]).transpose() * Vec3::from(c.z)))
}

fn rms_of(pairs: impl Iterator<Item = (Vec3, Vec3)>) -> ([f64; 3], usize) {
    let mut sum = [0.0; 3];
    let mut n = 0;
    for (a, b) in pairs {
        for i in 0..3 {
            sum[i] += (a[i] - b[i]).powi(2);
        }
        n += 1;
    }
    (sum.map(|x| (x / n.max(1) as f64).sqrt()), n)
}

/// The lags the search tries first: every `step`-th up to `max_lag`, and that step.
fn coarse_lags(max_lag: usize) -> (Vec<usize>, usize) {
    let step = max_lag.div_ceil(COARSE_LAGS).max(1);
    ((0..=max_lag).step_by(step).collect(), step)
}

/// The lag search over `max_lag` with `shifted(lag)` the RMS error at a lag (`None`: not
/// tallied): every `step`-th lag, then every lag within a step of the best, so that the work
/// is bounded by about 2·COARSE_LAGS passes over the window whatever the control rate. `Err`:
/// the lags it needs that were not tallied.
fn lag_search(
    max_lag: usize,
    rms_error: [f64; 3],
    shifted: &dyn Fn(usize) -> Option<[f64; 3]>,
) -> Result<(usize, [f64; 3]), Vec<usize>> {
    let best = |lags: &[usize]| -> Result<(usize, [f64; 3]), Vec<usize>> {
        let mut found = Vec::with_capacity(lags.len());
        for &lag in lags {
            found.push((lag, shifted(lag).ok_or_else(|| lags.to_vec())?));
        }
        Ok(found
            .into_iter()
            .min_by(|a, b| a.1.iter().sum::<f64>().total_cmp(&b.1.iter().sum::<f64>()))
            .unwrap_or((0, rms_error)))
    };
    let (coarse, step) = coarse_lags(max_lag);
    let (best_coarse, _) = best(&coarse)?;
    let fine: Vec<usize> =
        (best_coarse.saturating_sub(step)..=(best_coarse + step).min(max_lag)).collect();
    best(&fine).map_err(|mut need| {
        need.extend(coarse);
        need.sort_unstable();
        need.dedup();
        need
    })
}

/// The estimate against the truth tallied one state at a time, in memory bounded by the lag
/// range (2 s of control periods), not by the run's length. The RMS error at each lag is a sum
/// over the whole window, so only the lags asked for at the start are tallied
/// ([`DisturbanceTally::lags_for`]); [`DisturbanceTally::finish`] names the lags it still needs
/// when the search wanders off them (the caller goes over the states again with those).
#[derive(Debug, Clone)]
pub struct DisturbanceTally {
    nominal: VesselModel,
    ts_s: f64,
    /// The longest lag, in control periods.
    max_lag: usize,
    /// The lags tallied (ascending) and their sums of squared errors.
    lags: Vec<usize>,
    sums: Vec<[f64; 3]>,
    truth_sq: [f64; 3],
    /// The last `max_lag + 1` truths, newest first and twice over, so that the truth `lag`
    /// pairs back is `ring[newest + lag]`.
    ring: Vec<[f64; 3]>,
    newest: usize,
    /// The first pairs, while a window that short would limit the lag to half its length.
    head: Vec<(Vec3, Vec3)>,
    pairs: usize,
}

impl DisturbanceTally {
    /// The lags worth tallying in one pass at the control period `ts_s`: all of them when
    /// there are at most 256 (control rates up to 128 Hz), else the coarse ones.
    pub fn lags_for(ts_s: f64) -> Vec<usize> {
        let max_lag = (MAX_LAG_S / ts_s) as usize;
        if max_lag < 256 {
            (0..=max_lag).collect()
        } else {
            coarse_lags(max_lag).0
        }
    }

    /// An empty tally against `nominal`, controlled every `ts_s`, of the RMS error at `lags`.
    pub fn new(nominal: &VesselModel, ts_s: f64, lags: &[usize]) -> Self {
        let max_lag = (MAX_LAG_S / ts_s) as usize;
        let mut lags: Vec<usize> = lags.iter().copied().filter(|&l| l <= max_lag).collect();
        lags.sort_unstable();
        lags.dedup();
        Self {
            nominal: *nominal,
            ts_s,
            max_lag,
            sums: vec![[0.0; 3]; lags.len()],
            lags,
            truth_sq: [0.0; 3],
            ring: vec![[0.0; 3]; 2 * (max_lag + 1)],
            newest: 0,
            head: Vec::new(),
            pairs: 0,
        }
    }

    /// Adds state `s` answered by `c` (counted in the steady window, by an integrating law).
    pub fn record(&mut self, s: &VesselState, c: &ThrustCommand) {
        if s.t < STEADY_FROM_S || !integrates(LawKind::from_id(c.controller_id)) {
            return;
        }
        let (est, truth) = (estimate(&self.nominal, s, c), Vec3::from(s.tau_disturbance));
        let m = self.pairs;
        self.pairs += 1;
        if self.head.len() < 2 * self.max_lag + 2 && self.head.len() == m {
            self.head.push((est, truth));
        }
        let cap = self.max_lag + 1;
        self.newest = cap - 1 - m % cap;
        let t = [truth[0], truth[1], truth[2]];
        self.ring[self.newest] = t;
        self.ring[self.newest + cap] = t;
        for i in 0..3 {
            self.truth_sq[i] += (truth[i] - 0.0).powi(2);
        }
        for (sum, &lag) in self.sums.iter_mut().zip(&self.lags) {
            if lag > m {
                break;
            }
            let t = self.ring[self.newest + lag];
            for i in 0..3 {
                sum[i] += (est[i] - t[i]).powi(2);
            }
        }
    }

    /// The estimate's figures; `Ok(None)` if no state was counted; `Err`: the lags to tally
    /// in a tally over the same states for the search to finish.
    pub fn finish(&self) -> Result<Option<DisturbanceEstimate>, Vec<usize>> {
        let n = self.pairs;
        if n == 0 {
            return Ok(None);
        }
        let (rms_error, rms_truth, (lag, rms_error_at_lag)) = if self.head.len() == n {
            // Every pair kept: the search over them (the lag limited to half the window).
            let pairs = &self.head;
            let zero = Vec3::zeros();
            let (rms_error, _) = rms_of(pairs.iter().copied());
            let (rms_truth, _) = rms_of(pairs.iter().map(|&(_, t)| (t, zero)));
            let shifted = |lag: usize| {
                Some(
                    rms_of(
                        pairs[lag..]
                            .iter()
                            .zip(pairs)
                            .map(|(&(est, _), &(_, truth))| (est, truth)),
                    )
                    .0,
                )
            };
            let found = lag_search(self.max_lag.min(n / 2), rms_error, &shifted)?;
            (rms_error, rms_truth, found)
        } else {
            let rms = |sum: &[f64; 3], terms: usize| sum.map(|x| (x / terms.max(1) as f64).sqrt());
            let shifted = |lag: usize| {
                let k = self.lags.binary_search(&lag).ok()?;
                Some(rms(&self.sums[k], n - lag))
            };
            let rms_error = shifted(0).ok_or_else(|| vec![0])?;
            let found = lag_search(self.max_lag.min(n / 2), rms_error, &shifted)?;
            (rms_error, rms(&self.truth_sq, n), found)
        };
        Ok(Some(DisturbanceEstimate {
            samples: n as u64,
            rms_error,
            rms_truth,
            lag_s: lag as f64 * self.ts_s,
            rms_error_at_lag,
        }))
    }
}

/// The estimate's figures over the steady window of `run`, controlled every `ts_s`; `None` if
/// no state there was answered by an integrating law.
pub fn of_run(run: &LastRun, nominal: &VesselModel, ts_s: f64) -> Option<DisturbanceEstimate> {
    let tally = |lags: &[usize]| {
        let mut t = DisturbanceTally::new(nominal, ts_s, lags);
        for a in &run.states {
            if let Some(c) = a.command {
                t.record(a.state, c);
            }
        }
        t.finish()
    };
    match tally(&DisturbanceTally::lags_for(ts_s)) {
        Ok(found) => found,
        Err(need) => tally(&need).ok().flatten(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::pairing::AnsweredState;

    /// A run turning at `turn` rad per step whose integrator holds exactly minus the disturbance
    /// acceleration, `lag` steps late.
    fn run_with_lag(lag: usize, turn: f64) -> (Vec<VesselState>, Vec<ThrustCommand>) {
        let model = VesselModel::preset(asv_shared::model::ModelPreset::Paper);
        let gamma = |k: usize| Vec3::new((k as f64 * 0.05).sin(), 0.3, (k as f64 * 0.02).cos());
        let psi = |k: usize| 0.3 + turn * k as f64;
        let states: Vec<VesselState> = (0..400)
            .map(|k| VesselState {
                seq: k as u64,
                t: k as f64 * 0.1,
                eta: [0.0, 0.0, psi(k)],
                tau_disturbance: (model.mass() * (rotation(psi(k)).transpose() * gamma(k))).into(),
                ..VesselState::default()
            })
            .collect();
        let commands = (0..400)
            .map(|k: usize| ThrustCommand {
                seq: k as u64,
                state_seq: k as u64,
                controller_id: LawKind::MpStsmc.id(),
                z: (-gamma(k.saturating_sub(lag))).into(),
                ..ThrustCommand::default()
            })
            .collect();
        (states, commands)
    }

    /// The figures of state k answered by command k, controlled at 100 Hz (the lag's unit),
    /// paper nominal model.
    fn figures(states: &[VesselState], commands: &[ThrustCommand]) -> Option<DisturbanceEstimate> {
        let run = LastRun {
            states: states
                .iter()
                .zip(commands)
                .map(|(state, command)| AnsweredState {
                    state,
                    reference: None,
                    command: Some(command),
                })
                .collect(),
            commands,
            earlier_runs: 0,
        };
        let nominal = VesselModel::preset(asv_shared::model::ModelPreset::Paper);
        of_run(&run, &nominal, 0.01)
    }

    #[test]
    fn an_exact_estimate_has_no_error_and_a_late_one_its_lag() {
        let (states, commands) = run_with_lag(0, 0.01);
        let f = figures(&states, &commands).expect("figures");
        assert_eq!(f.samples, 200, "t >= 20 s");
        assert!(f.rms_error.iter().all(|&e| e < 1e-12), "{f:?}");
        assert!(f.rms_truth.iter().all(|&t| t > 0.1), "{f:?}");
        assert_eq!(f.lag_s, 0.0);

        // Heading held, so that the truth shifted by the lag is the estimate exactly. (100
        // lags searched in steps of 2, then one by one: an odd lag is found exactly.)
        let (states, commands) = run_with_lag(7, 0.0);
        let f = figures(&states, &commands).expect("figures");
        assert!((f.lag_s - 0.07).abs() < 1e-12, "{f:?}");
        assert!(f.rms_error_at_lag.iter().all(|&e| e < 1e-12), "{f:?}");
        assert!(f.rms_error[0] > 1e-3, "{f:?}");
    }

    #[test]
    fn laws_without_an_integrator_have_no_estimate() {
        let (states, mut commands) = run_with_lag(0, 0.01);
        for c in &mut commands {
            c.controller_id = LawKind::Lmpc.id();
        }
        assert_eq!(figures(&states, &commands), None);
    }
}
