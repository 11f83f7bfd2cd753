//! How well the controller knew the state (docs/estimation.md): the RMS error of the state it
//! acted on (`ThrustCommand::eta_est`, `nu_est`) and of the raw measurements
//! (`VesselState::eta_meas`, `nu_meas`, fresh samples only) against the plant's truth, per
//! component. `asv sim --json` and `asv log stats` report it as their `estimator` object.

use serde::Serialize;

use crate::messages::{MEAS_BIT_OF, VesselState};

/// One value per state component.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Components {
    /// m
    pub x: f64,
    /// m
    pub y: f64,
    /// rad
    pub psi: f64,
    /// m/s
    pub u: f64,
    /// m/s
    pub v: f64,
    /// rad/s
    pub r: f64,
}

impl From<[f64; 6]> for Components {
    fn from(c: [f64; 6]) -> Self {
        Self {
            x: c[0],
            y: c[1],
            psi: c[2],
            u: c[3],
            v: c[4],
            r: c[5],
        }
    }
}

impl Components {
    /// `[x, y, psi, u, v, r]`.
    pub fn to_array(&self) -> [f64; 6] {
        [self.x, self.y, self.psi, self.u, self.v, self.r]
    }
}

/// The `estimator` object of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimationReport {
    /// States paired with the command that answered them.
    pub samples: u64,
    /// Whether the plant's sensor model was on (`VesselState::sensors_enabled`).
    pub sensors_enabled: bool,
    /// RMS of (the state the law acted on − truth) over every answered state.
    pub estimate_rms: Components,
    /// RMS of (measurement − truth) over the states where the channel was fresh: the raw
    /// sensor error (noise and bias).
    pub measurement_rms: Components,
    /// Fresh samples per component.
    pub measurement_samples: [u64; 6],
}

/// Accumulates an [`EstimationReport`] state by state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EstimationTally {
    samples: u64,
    sensors_enabled: bool,
    estimate_sq: [f64; 6],
    measurement_sq: [f64; 6],
    measurement_samples: [u64; 6],
}

fn six(a: &[f64; 3], b: &[f64; 3]) -> [f64; 6] {
    [a[0], a[1], a[2], b[0], b[1], b[2]]
}

impl EstimationTally {
    /// Adds the state `s` and the pose and velocity the command answering it acted on.
    pub fn record(&mut self, s: &VesselState, eta_est: &[f64; 3], nu_est: &[f64; 3]) {
        let truth = six(&s.eta, &s.nu);
        let est = six(eta_est, nu_est);
        let meas = six(&s.eta_meas, &s.nu_meas);
        self.samples += 1;
        self.sensors_enabled |= s.sensors_enabled != 0;
        for i in 0..6 {
            self.estimate_sq[i] += (est[i] - truth[i]).powi(2);
            if s.meas_fresh & MEAS_BIT_OF[i] != 0 {
                self.measurement_sq[i] += (meas[i] - truth[i]).powi(2);
                self.measurement_samples[i] += 1;
            }
        }
    }

    /// The report (`None` before the first sample).
    pub fn report(&self) -> Option<EstimationReport> {
        if self.samples == 0 {
            return None;
        }
        let n = self.samples as f64;
        Some(EstimationReport {
            samples: self.samples,
            sensors_enabled: self.sensors_enabled,
            estimate_rms: self.estimate_sq.map(|s| (s / n).sqrt()).into(),
            measurement_rms: std::array::from_fn(|i| {
                let m = self.measurement_samples[i].max(1) as f64;
                (self.measurement_sq[i] / m).sqrt()
            })
            .into(),
            measurement_samples: self.measurement_samples,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{MEAS_ALL, MEAS_VELOCITY};

    #[test]
    fn rms_per_component_and_measurements_only_when_fresh() {
        let mut t = EstimationTally::default();
        assert_eq!(t.report(), None);
        let mut s = VesselState {
            eta: [1.0, 2.0, 3.0],
            nu: [0.0; 3],
            eta_meas: [1.5, 2.0, 3.0],
            nu_meas: [0.0, 0.0, 0.25],
            meas_fresh: MEAS_ALL,
            sensors_enabled: 1,
            ..VesselState::default()
        };
        t.record(&s, &[1.0, 2.0, 3.0], &[0.0; 3]);
        // Second state: a stale, wildly wrong position (not fresh, not counted), estimate off.
        s.eta_meas[0] = 100.0;
        s.meas_fresh = MEAS_VELOCITY;
        t.record(&s, &[1.0, 2.0, 3.2], &[0.0; 3]);
        let r = t.report().expect("two samples");
        assert_eq!(r.samples, 2);
        assert!(r.sensors_enabled);
        assert_eq!(r.measurement_samples, [1, 1, 1, 2, 2, 2]);
        assert!((r.measurement_rms.x - 0.5).abs() < 1e-12);
        assert!((r.measurement_rms.r - 0.25).abs() < 1e-12);
        // sqrt((0 + 0.2²) / 2)
        assert!((r.estimate_rms.psi - (0.02f64).sqrt()).abs() < 1e-12);
        assert_eq!(r.estimate_rms.x, 0.0);
    }
}
