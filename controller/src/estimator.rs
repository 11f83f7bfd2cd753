//! The state estimator (`[estimator]`, docs/estimation.md): an extended Kalman filter on the
//! vessel's six states `[x, y, psi, u, v, r]`. It predicts with the controller's nominal model
//! (eq. 1 without the disturbance, which it cannot know) under the thrust the plant reports
//! applied, and corrects with the measured channels that are fresh at this state. Pure: no
//! I/O, no clock, no allocation in a step (static nalgebra matrices).

use asv_shared::config::{Config, EstimatorConfig, SensorsConfig};
use asv_shared::messages::{MEAS_BIT_OF, VesselState};
use asv_shared::model::{Vec3, VesselModel};
use nalgebra::{Matrix6, Vector6};

/// Longest gap between two states the filter predicts over (s); after a longer one (or when
/// time goes back: a plant restart) it starts again from the measurement.
pub const MAX_PREDICT_S: f64 = 1.0;

/// Variance given to a component that has no measurement when the filter starts (its unit²):
/// "unknown" against any measurement noise.
pub const UNKNOWN_VARIANCE: f64 = 1e4;

/// What the filter reads from one plant state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Plant time (s).
    pub t_s: f64,
    /// Measured pose `[x m, y m, psi rad]`.
    pub eta: Vec3,
    /// Measured body velocity `[u m/s, v m/s, r rad/s]`.
    pub nu: Vec3,
    /// The channels sampled at this state (`MEAS_*` bits); the others are not used.
    pub fresh: u32,
    /// The body thrust applied over the period that ended at this state `[N, N, N·m]`.
    pub tau_applied: Vec3,
}

impl Observation {
    /// The measurements of one state message.
    pub fn from_state(state: &VesselState) -> Self {
        Self {
            t_s: state.t,
            eta: Vec3::from(state.eta_meas),
            nu: Vec3::from(state.nu_meas),
            fresh: state.meas_fresh,
            tau_applied: Vec3::from(state.tau_applied),
        }
    }
}

/// The filter's output at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// `[x m, y m, psi rad]`.
    pub eta: Vec3,
    /// `[u m/s, v m/s, r rad/s]`.
    pub nu: Vec3,
    /// The standard deviation the filter claims for each of `[x, y, psi, u, v, r]`.
    pub std: [f64; 6],
}

/// The extended Kalman filter.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    model: VesselModel,
    /// Power spectral density of the unmodelled body acceleration per axis.
    accel_psd: Vec3,
    /// Measurement variance per component.
    meas_var: [f64; 6],
    x: Vector6<f64>,
    p: Matrix6<f64>,
    /// Time of the last state (`None`: not started).
    t_s: Option<f64>,
}

impl Estimator {
    /// A filter on the nominal `model` with the noise of `cfg` (measurement noise defaulting to
    /// `sensors`' standard deviations).
    pub fn new(model: VesselModel, cfg: &EstimatorConfig, sensors: &SensorsConfig) -> Self {
        Self {
            model,
            accel_psd: Vec3::from(cfg.accel_std.map(|s| s * s)),
            meas_var: cfg.measurement_std(sensors).map(|s| s * s),
            x: Vector6::zeros(),
            p: Matrix6::zeros(),
            t_s: None,
        }
    }

    /// The filter of a validated `cfg` (the controller's nominal model).
    pub fn from_config(cfg: &Config) -> Self {
        Self::new(cfg.nominal_model(), &cfg.estimator, &cfg.sensors)
    }

    /// Forgets the state: the next observation starts the filter again.
    pub fn reset(&mut self) {
        self.t_s = None;
    }

    /// The current estimate (zero before the first observation).
    pub fn estimate(&self) -> Estimate {
        let x = &self.x;
        Estimate {
            eta: Vec3::new(x[0], x[1], x[2]),
            nu: Vec3::new(x[3], x[4], x[5]),
            std: std::array::from_fn(|i| self.p[(i, i)].max(0.0).sqrt()),
        }
    }

    /// `ẋ = f(x, τ)`: `η̇ = R(ψ) ν`, `ν̇` of eq. 1 without the disturbance.
    fn derivative(&self, x: &Vector6<f64>, tau: &Vec3) -> Vector6<f64> {
        let (s, c) = x[2].sin_cos();
        let nu = Vec3::new(x[3], x[4], x[5]);
        let nu_dot = self.model.nu_dot_rotated((s, c), &nu, tau, &Vec3::zeros());
        Vector6::new(
            c * nu[0] - s * nu[1],
            s * nu[0] + c * nu[1],
            nu[2],
            nu_dot[0],
            nu_dot[1],
            nu_dot[2],
        )
    }

    /// `∂f/∂x` at `x` by central differences (the damping's |·| terms have no derivative at 0,
    /// where a difference takes the mean of both sides).
    fn jacobian(&self, x: &Vector6<f64>, tau: &Vec3) -> Matrix6<f64> {
        let mut a = Matrix6::zeros();
        for j in 0..6 {
            let h = 1e-6 * x[j].abs().max(1.0);
            let (mut hi, mut lo) = (*x, *x);
            hi[j] += h;
            lo[j] -= h;
            let column = (self.derivative(&hi, tau) - self.derivative(&lo, tau)) / (2.0 * h);
            a.set_column(j, &column);
        }
        a
    }

    /// Propagates the mean (one RK4 step of `dt_s`, thrust held) and the covariance
    /// (`P ← F P Fᵀ + Q`, `F = I + A dt + A² dt²/2`, `Q` of white acceleration noise).
    fn predict(&mut self, dt_s: f64, tau: &Vec3) {
        let a = self.jacobian(&self.x, tau);
        let x = self.x;
        let k1 = self.derivative(&x, tau);
        let k2 = self.derivative(&(x + k1 * (dt_s / 2.0)), tau);
        let k3 = self.derivative(&(x + k2 * (dt_s / 2.0)), tau);
        let k4 = self.derivative(&(x + k3 * dt_s), tau);
        self.x = x + (k1 + 2.0 * k2 + 2.0 * k3 + k4) * (dt_s / 6.0);
        let f = Matrix6::identity() + a * dt_s + a * a * (dt_s * dt_s / 2.0);
        // White acceleration w of density q on ν̇ (body frame), entering η̇ through R(ψ):
        // Q = [[R Q_c Rᵀ dt³/3, R Q_c dt²/2], [Q_c Rᵀ dt²/2, Q_c dt]].
        let (s, c) = x[2].sin_cos();
        let rot = asv_shared::model::Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let qc = asv_shared::model::Mat3::from_diagonal(&self.accel_psd);
        let (dt2, dt3) = (dt_s * dt_s, dt_s * dt_s * dt_s);
        let mut q = Matrix6::zeros();
        q.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(rot * qc * rot.transpose() * (dt3 / 3.0)));
        q.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(rot * qc * (dt2 / 2.0)));
        q.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(qc * rot.transpose() * (dt2 / 2.0)));
        q.fixed_view_mut::<3, 3>(3, 3).copy_from(&(qc * dt_s));
        self.p = f * self.p * f.transpose() + q;
    }

    /// Corrects with one measured component `i` (scalar update; the noises are independent,
    /// so one component after another is the joint update).
    fn update(&mut self, i: usize, z: f64) {
        let s = self.p[(i, i)] + self.meas_var[i];
        let k: Vector6<f64> = self.p.column(i) / s;
        self.x += k * (z - self.x[i]);
        let row = self.p.row(i).into_owned();
        self.p -= k * row;
        // Keep P symmetric against rounding.
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// Starts from the fresh components of `obs` (the others zero and unknown).
    fn start(&mut self, obs: &Observation, z: &[f64; 6]) {
        self.x = Vector6::zeros();
        self.p = Matrix6::zeros();
        for i in 0..6 {
            let usable = obs.fresh & MEAS_BIT_OF[i] != 0 && z[i].is_finite();
            if usable {
                self.x[i] = z[i];
                self.p[(i, i)] = self.meas_var[i];
            } else {
                self.p[(i, i)] = UNKNOWN_VARIANCE;
            }
        }
        self.t_s = Some(obs.t_s);
    }

    /// One filter step at the state `obs`: predict from the last state with the thrust applied
    /// since, then correct with the fresh, finite components. A non-finite time or thrust, a
    /// gap over [`MAX_PREDICT_S`] or time going back starts it again.
    pub fn step(&mut self, obs: &Observation) -> Estimate {
        let z = [
            obs.eta[0], obs.eta[1], obs.eta[2], obs.nu[0], obs.nu[1], obs.nu[2],
        ];
        let dt = self.t_s.map(|t| obs.t_s - t);
        let usable_thrust = obs.tau_applied.iter().all(|x| x.is_finite());
        match dt {
            Some(dt) if (0.0..=MAX_PREDICT_S).contains(&dt) && usable_thrust => {
                if dt > 0.0 {
                    self.predict(dt, &obs.tau_applied);
                }
                self.t_s = Some(obs.t_s);
                for (i, &zi) in z.iter().enumerate() {
                    if obs.fresh & MEAS_BIT_OF[i] != 0 && zi.is_finite() {
                        self.update(i, zi);
                    }
                }
                let finite = self.x.iter().chain(self.p.iter()).all(|v| v.is_finite());
                if !finite {
                    self.start(obs, &z);
                }
            }
            _ if obs.t_s.is_finite() => self.start(obs, &z),
            _ => {}
        }
        self.estimate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asv_shared::config::SensorChannel;
    use asv_shared::messages::{MEAS_ALL, MEAS_HEADING, MEAS_POSITION, MEAS_VELOCITY};
    use asv_shared::model::ModelPreset;

    /// A Gaussian deviate from a fixed linear congruential sequence (test-local, so these tests
    /// do not depend on the plant's generator).
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) + 1) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (a, b) = (self.uniform(), self.uniform());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        }
    }

    const STD: [f64; 6] = [0.5, 0.5, 0.01, 0.05, 0.05, 0.01];

    fn sensors() -> SensorsConfig {
        SensorsConfig {
            enabled: true,
            position: SensorChannel {
                std: [STD[0], STD[1]],
                ..SensorChannel::default()
            },
            heading: SensorChannel {
                std: [STD[2]],
                ..SensorChannel::default()
            },
            velocity: SensorChannel {
                std: [STD[3], STD[4], STD[5]],
                ..SensorChannel::default()
            },
            ..SensorsConfig::default()
        }
    }

    /// A known trajectory: the vessel turning in a circle under constant thrust, integrated
    /// with the same nominal model (fine Euler steps, independent of the filter's RK4).
    fn circle(steps: usize, dt: f64) -> Vec<(f64, Vec3, Vec3)> {
        let model = VesselModel::preset(ModelPreset::Paper);
        let tau = Vec3::new(4.0, 0.5, 0.3);
        let (mut eta, mut nu) = (Vec3::new(1.0, -2.0, 0.3), Vec3::zeros());
        let fine = 100;
        let h = dt / f64::from(fine);
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            out.push((k as f64 * dt, eta, nu));
            for _ in 0..fine {
                let psi = eta[2];
                let eta_dot = asv_shared::model::rotation(psi) * nu;
                let nu_dot = model.nu_dot(psi, &nu, &tau, &Vec3::zeros());
                eta += eta_dot * h;
                nu += nu_dot * h;
            }
        }
        out
    }

    /// Runs the filter over `circle` with noisy measurements, position fresh every
    /// `position_every` ticks and the channels in `fresh_mask` only; returns the RMS error
    /// (after the first 2 s) of the estimate and of the raw measurement, per component.
    fn run(position_every: usize, fresh_mask: u32) -> ([f64; 6], [f64; 6], Estimate) {
        let dt = 0.01;
        let tau = Vec3::new(4.0, 0.5, 0.3);
        let cfg = EstimatorConfig {
            enabled: true,
            ..EstimatorConfig::default()
        };
        let mut f = Estimator::new(VesselModel::preset(ModelPreset::Paper), &cfg, &sensors());
        let mut noise = Noise(11);
        let (mut est_sq, mut meas_sq, mut n) = ([0.0; 6], [0.0; 6], 0.0);
        let mut last = f.estimate();
        for (k, (t, eta, nu)) in circle(2000, dt).into_iter().enumerate() {
            let truth = [eta[0], eta[1], eta[2], nu[0], nu[1], nu[2]];
            let z: [f64; 6] = std::array::from_fn(|i| truth[i] + STD[i] * noise.normal());
            let mut fresh = fresh_mask & (MEAS_HEADING | MEAS_VELOCITY);
            if k % position_every == 0 {
                fresh |= fresh_mask & MEAS_POSITION;
            }
            last = f.step(&Observation {
                t_s: t,
                eta: Vec3::new(z[0], z[1], z[2]),
                nu: Vec3::new(z[3], z[4], z[5]),
                fresh,
                tau_applied: tau,
            });
            if t >= 2.0 {
                let e = [
                    last.eta[0],
                    last.eta[1],
                    last.eta[2],
                    last.nu[0],
                    last.nu[1],
                    last.nu[2],
                ];
                for i in 0..6 {
                    est_sq[i] += (e[i] - truth[i]).powi(2);
                    meas_sq[i] += (z[i] - truth[i]).powi(2);
                }
                n += 1.0;
            }
        }
        (
            est_sq.map(|s| (s / n).sqrt()),
            meas_sq.map(|s| (s / n).sqrt()),
            last,
        )
    }

    #[test]
    fn converges_below_the_measurement_noise() {
        let (est, meas, _) = run(10, MEAS_ALL);
        for i in 0..6 {
            assert!(
                est[i] < 0.5 * meas[i],
                "component {i}: {} vs {}",
                est[i],
                meas[i]
            );
        }
        // The raw noise is what was put in (a check of the test itself).
        assert!((meas[0] - STD[0]).abs() < 0.1 * STD[0]);
    }

    #[test]
    fn a_channel_never_fresh_is_predicted_from_the_others() {
        // No velocity measurement ever: u, v, r come from the model and the pose fixes. The
        // vessel moves at about 0.77 m/s (4 N of surge against d11), turning at ~0.1 rad/s;
        // from 0.5 m position noise the velocity is known to about a tenth of that.
        let (est, _, last) = run(1, MEAS_POSITION | MEAS_HEADING);
        assert!(est[0] < STD[0] && est[2] < STD[2], "{est:?}");
        assert!(
            est[3] < 0.1 && est[4] < 0.1 && est[5] < 0.02,
            "velocities {est:?}"
        );
        assert!(last.std.iter().all(|s| s.is_finite()));
    }

    #[test]
    fn bad_inputs_do_not_poison_the_estimate() {
        let cfg = EstimatorConfig::default();
        let mut f = Estimator::new(VesselModel::preset(ModelPreset::Paper), &cfg, &sensors());
        let obs = |t_s, x: f64| Observation {
            t_s,
            eta: Vec3::new(x, 0.0, 0.0),
            nu: Vec3::zeros(),
            fresh: MEAS_ALL,
            tau_applied: Vec3::zeros(),
        };
        f.step(&obs(0.0, 1.0));
        let e = f.step(&obs(0.01, f64::NAN));
        assert!(e.eta.iter().chain(e.nu.iter()).all(|v| v.is_finite()));
        assert!((e.eta[0] - 1.0).abs() < 1e-9);
        let e = f.step(&Observation {
            tau_applied: Vec3::new(f64::INFINITY, 0.0, 0.0),
            ..obs(0.02, 2.0)
        });
        // Restarted from the measurement.
        assert_eq!(e.eta[0], 2.0);
        // Time going back (a plant restart) starts again too.
        assert_eq!(f.step(&obs(0.0, -3.0)).eta[0], -3.0);
    }
}
