//! Reference trajectories η_d(t) with analytic first and second derivatives.

use std::f64::consts::PI;

use crate::model::Vec3;

/// The reference at one instant: pose, velocity and acceleration (earth-fixed).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceSample {
    pub eta_d: Vec3,
    pub eta_d_dot: Vec3,
    pub eta_d_ddot: Vec3,
}

/// A desired trajectory. Implementations are pure and do not allocate.
pub trait Trajectory {
    /// The reference at plant time `t_s`.
    fn sample(&self, t_s: f64) -> ReferenceSample;
}

/// Eq. 27: `x_d = x0`, `y_d = a_y cos(ω t)`, `ψ_d = a_ψ cos(ω t)`, with ω = π/20 in the paper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperTrajectory {
    pub x_d_m: f64,
    pub y_amplitude_m: f64,
    pub psi_amplitude_rad: f64,
    pub omega_rad_s: f64,
}

impl Default for PaperTrajectory {
    fn default() -> Self {
        Self {
            x_d_m: 0.5,
            y_amplitude_m: 0.1,
            psi_amplitude_rad: PI,
            omega_rad_s: PI / 20.0,
        }
    }
}

impl Trajectory for PaperTrajectory {
    fn sample(&self, t_s: f64) -> ReferenceSample {
        let w = self.omega_rad_s;
        let (s, c) = (w * t_s).sin_cos();
        let (ay, ap) = (self.y_amplitude_m, self.psi_amplitude_rad);
        ReferenceSample {
            eta_d: Vec3::new(self.x_d_m, ay * c, ap * c),
            eta_d_dot: Vec3::new(0.0, -ay * w * s, -ap * w * s),
            eta_d_ddot: Vec3::new(0.0, -ay * w * w * c, -ap * w * w * c),
        }
    }
}

/// Station keeping: hold a fixed pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationKeeping {
    pub eta_d: Vec3,
}

impl Trajectory for StationKeeping {
    fn sample(&self, _t_s: f64) -> ReferenceSample {
        ReferenceSample {
            eta_d: self.eta_d,
            ..ReferenceSample::default()
        }
    }
}

/// The trajectories a configuration can name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    Paper(PaperTrajectory),
    StationKeeping(StationKeeping),
}

impl Trajectory for Reference {
    fn sample(&self, t_s: f64) -> ReferenceSample {
        match self {
            Self::Paper(p) => p.sample(t_s),
            Self::StationKeeping(s) => s.sample(t_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_derivatives_match_finite_differences() {
        let r = PaperTrajectory::default();
        let h = 1e-5;
        for k in 0..40 {
            let t = f64::from(k) * 1.01;
            let (a, b, m) = (r.sample(t - h), r.sample(t + h), r.sample(t));
            let d = (b.eta_d - a.eta_d) / (2.0 * h);
            let dd = (b.eta_d_dot - a.eta_d_dot) / (2.0 * h);
            assert!((d - m.eta_d_dot).norm() < 1e-7, "t={t}");
            assert!((dd - m.eta_d_ddot).norm() < 1e-7, "t={t}");
        }
        let s0 = r.sample(0.0);
        assert_eq!(s0.eta_d, Vec3::new(0.5, 0.1, PI));
    }
}
