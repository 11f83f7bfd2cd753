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

/// The estimate's figures over the steady window of `run`, controlled every `ts_s`; `None` if
/// no state there was answered by an integrating law.
pub fn of_run(run: &LastRun, nominal: &VesselModel, ts_s: f64) -> Option<DisturbanceEstimate> {
    let pairs: Vec<(Vec3, Vec3)> = run
        .states
        .iter()
        .filter(|a| a.state.t >= STEADY_FROM_S)
        .filter_map(|a| {
            let c = a.command?;
            integrates(LawKind::from_id(c.controller_id)).then(|| {
                (
                    estimate(nominal, a.state, c),
                    Vec3::from(a.state.tau_disturbance),
                )
            })
        })
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let zero = Vec3::zeros();
    let (rms_error, n) = rms_of(pairs.iter().copied());
    let (rms_truth, _) = rms_of(pairs.iter().map(|&(_, t)| (t, zero)));
    let max_lag = ((MAX_LAG_S / ts_s) as usize).min(n / 2);
    let shifted = |lag: usize| {
        rms_of(
            pairs[lag..]
                .iter()
                .zip(&pairs)
                .map(|(&(est, _), &(_, truth))| (est, truth)),
        )
        .0
    };
    let best = |lags: &mut dyn Iterator<Item = usize>| {
        lags.map(|lag| (lag, shifted(lag)))
            .min_by(|a, b| a.1.iter().sum::<f64>().total_cmp(&b.1.iter().sum::<f64>()))
            .unwrap_or((0, rms_error))
    };
    // Every `step`-th lag, then every lag within a step of the best: the work is bounded by
    // about 2·COARSE_LAGS passes over the window whatever the control rate.
    let step = max_lag.div_ceil(COARSE_LAGS).max(1);
    let (coarse, _) = best(&mut (0..=max_lag).step_by(step));
    let (lag, rms_error_at_lag) =
        best(&mut (coarse.saturating_sub(step)..=(coarse + step).min(max_lag)));
    Some(DisturbanceEstimate {
        samples: n as u64,
        rms_error,
        rms_truth,
        lag_s: lag as f64 * ts_s,
        rms_error_at_lag,
    })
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
