//! The 3-DOF vessel model of SPEC §1: inertia, Coriolis–centripetal, damping and the
//! disturbance of eq. 3. Pure functions of their inputs; nothing here allocates.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// A 3-vector of `f64` (earth-fixed `[x, y, psi]` or body-fixed `[u, v, r]`, see each use).
pub type Vec3 = Vector3<f64>;
/// A 3×3 matrix of `f64`.
pub type Mat3 = Matrix3<f64>;

/// The parameter sets SPEC §1 names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelPreset {
    /// The values as printed in the paper (default).
    Paper,
    /// CyberShip II as in the literature (Skjetne et al.).
    Cybership2,
}

/// One damping coefficient `d = a0 + a1 |x1| + a2 |x2|` (or `a2 x1²` for d11, see [`Damping`]).
pub type Coeff = [f64; 3];

/// Damping coefficients of eq. 26.
///
/// `d11 = a0 + a1 |u| + a2 u²`; `d22`, `d23`, `d32`, `d33` are `a0 + a1 |v| + a2 |r|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    pub d11: Coeff,
    pub d22: Coeff,
    pub d23: Coeff,
    pub d32: Coeff,
    pub d33: Coeff,
}

/// Rigid-body and hydrodynamic parameters of one vessel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VesselParams {
    pub m11: f64,
    pub m22: f64,
    pub m23: f64,
    pub m33: f64,
    pub damping: Damping,
}

impl VesselParams {
    /// The parameter set of SPEC §1's table.
    pub fn preset(preset: ModelPreset) -> Self {
        match preset {
            ModelPreset::Paper => Self {
                m11: 25.8,
                m22: 33.8,
                m23: 1.0115,
                m33: 2.76,
                damping: Damping {
                    d11: [0.72, 1.33, 5.87],
                    d22: [0.8896, 36.5, 0.805],
                    d23: [7.25, 0.8451, 3.45],
                    d32: [0.0313, 3.96, 0.13],
                    d33: [1.9, -0.08, 0.75],
                },
            },
            ModelPreset::Cybership2 => Self {
                m11: 25.8,
                m22: 33.8,
                m23: 1.0948,
                m33: 2.76,
                damping: Damping {
                    d11: [0.72253, 1.32742, 5.86643],
                    d22: [0.88965, 36.47287, 0.805],
                    d23: [7.25, 0.845, 3.45],
                    d32: [-0.0313, -3.95645, -0.130],
                    d33: [1.9, -0.08, 0.75],
                },
            },
        }
    }

    /// The same vessel with inertia scaled by `inertia` and every damping coefficient by `damping`
    /// (used for a controller's deliberately wrong nominal model).
    pub fn scaled(mut self, inertia: f64, damping: f64) -> Self {
        self.m11 *= inertia;
        self.m22 *= inertia;
        self.m23 *= inertia;
        self.m33 *= inertia;
        let d = &mut self.damping;
        for c in [&mut d.d11, &mut d.d22, &mut d.d23, &mut d.d32, &mut d.d33] {
            for a in c.iter_mut() {
                *a *= damping;
            }
        }
        self
    }
}

/// A vessel model ready for evaluation: the parameters and the precomputed inverse inertia.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VesselModel {
    pub params: VesselParams,
    mass: Mat3,
    mass_inv: Mat3,
}

/// Why a parameter set cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ModelError {
    /// M is not symmetric positive definite (needs m11 > 0, m22 > 0, m22 m33 - m23² > 0).
    #[error(
        "inertia matrix M is not positive definite (need m11 > 0, m22 > 0, m22*m33 - m23^2 > 0)"
    )]
    InertiaNotPositiveDefinite,
}

impl VesselModel {
    /// Builds the model, checking that M is symmetric positive definite.
    pub fn new(params: VesselParams) -> Result<Self, ModelError> {
        let p = &params;
        let mass = Mat3::new(p.m11, 0.0, 0.0, 0.0, p.m22, p.m23, 0.0, p.m23, p.m33);
        let positive_definite = p.m11 > 0.0 && p.m22 > 0.0 && p.m22 * p.m33 - p.m23 * p.m23 > 0.0;
        let mass_inv = mass.try_inverse().filter(|_| positive_definite);
        match mass_inv {
            Some(mass_inv) => Ok(Self {
                params,
                mass,
                mass_inv,
            }),
            None => Err(ModelError::InertiaNotPositiveDefinite),
        }
    }

    /// The model of a preset (always valid).
    pub fn preset(preset: ModelPreset) -> Self {
        match Self::new(VesselParams::preset(preset)) {
            Ok(m) => m,
            Err(_) => unreachable!("presets have positive definite inertia"),
        }
    }

    /// Inertia matrix M (kg, kg·m, kg·m²).
    pub fn mass(&self) -> &Mat3 {
        &self.mass
    }

    /// M⁻¹.
    pub fn mass_inv(&self) -> &Mat3 {
        &self.mass_inv
    }

    /// Coriolis–centripetal matrix C(ν) for this M (SPEC §1).
    pub fn coriolis(&self, nu_body: &Vec3) -> Mat3 {
        let p = &self.params;
        let (u, v, r) = (nu_body[0], nu_body[1], nu_body[2]);
        let a = p.m22 * v + p.m23 * r;
        let b = p.m11 * u;
        Mat3::new(0.0, 0.0, -a, 0.0, 0.0, b, a, -b, 0.0)
    }

    /// Damping matrix D(ν) of eq. 26.
    pub fn damping(&self, nu_body: &Vec3) -> Mat3 {
        let d = &self.params.damping;
        let (u, v, r) = (nu_body[0].abs(), nu_body[1].abs(), nu_body[2].abs());
        let lin = |c: &Coeff| c[0] + c[1] * v + c[2] * r;
        let d11 = d.d11[0] + d.d11[1] * u + d.d11[2] * u * u;
        Mat3::new(
            d11,
            0.0,
            0.0,
            0.0,
            lin(&d.d22),
            lin(&d.d23),
            0.0,
            lin(&d.d32),
            lin(&d.d33),
        )
    }

    /// `C(ν) ν + D(ν) ν`: the velocity-dependent forces the thrust works against (body frame).
    pub fn hydrodynamic_force(&self, nu_body: &Vec3) -> Vec3 {
        self.coriolis(nu_body) * nu_body + self.damping(nu_body) * nu_body
    }

    /// Body-frame acceleration ν̇ of eq. 1 under body thrust `tau_body` and the earth-frame
    /// disturbance acceleration `gamma_earth` (whose body-frame force is `M Rᵀ Γ`).
    pub fn nu_dot(&self, psi: f64, nu_body: &Vec3, tau_body: &Vec3, gamma_earth: &Vec3) -> Vec3 {
        self.nu_dot_rotated(psi.sin_cos(), nu_body, tau_body, gamma_earth)
    }

    /// [`Self::nu_dot`] with `(sin ψ, cos ψ)` given, written out over the nonzero entries of the
    /// 3-DOF matrices (M block-diagonal, C and D sparse). The sums run in the order of the dense
    /// products, so the result is the same to the last bit for finite inputs.
    pub fn nu_dot_rotated(
        &self,
        (s, c): (f64, f64),
        nu_body: &Vec3,
        tau_body: &Vec3,
        gamma_earth: &Vec3,
    ) -> Vec3 {
        let p = &self.params;
        let d = &p.damping;
        let (u, v, r) = (nu_body[0], nu_body[1], nu_body[2]);
        let (ua, va, ra) = (u.abs(), v.abs(), r.abs());
        let lin = |k: &Coeff| k[0] + k[1] * va + k[2] * ra;
        let a = p.m22 * v + p.m23 * r;
        let b = p.m11 * u;
        let d11 = d.d11[0] + d.d11[1] * ua + d.d11[2] * ua * ua;
        // C(ν) ν + D(ν) ν, term by term.
        let f0 = -a * r + d11 * u;
        let f1 = b * r + (lin(&d.d22) * v + lin(&d.d23) * r);
        let f2 = (a * u + -b * v) + (lin(&d.d32) * v + lin(&d.d33) * r);
        let (x0, x1, x2) = (tau_body[0] - f0, tau_body[1] - f1, tau_body[2] - f2);
        let mi = &self.mass_inv;
        let (g0, g1, g2) = (gamma_earth[0], gamma_earth[1], gamma_earth[2]);
        Vec3::new(
            mi[(0, 0)] * x0 + (c * g0 + s * g1),
            (mi[(1, 1)] * x1 + mi[(1, 2)] * x2) + (-s * g0 + c * g1),
            (mi[(2, 1)] * x1 + mi[(2, 2)] * x2) + g2,
        )
    }

    /// Kinetic energy ½ νᵀ M ν (J).
    pub fn kinetic_energy(&self, nu_body: &Vec3) -> f64 {
        0.5 * nu_body.dot(&(self.mass * nu_body))
    }
}

/// Rotation R(ψ) from body-fixed to earth-fixed coordinates.
pub fn rotation(psi: f64) -> Mat3 {
    let (s, c) = psi.sin_cos();
    Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// S(r): the skew matrix with Ṙ = R S(r).
pub fn skew_yaw(r: f64) -> Mat3 {
    Mat3::new(0.0, -r, 0.0, r, 0.0, 0.0, 0.0, 0.0, 0.0)
}

/// The disturbance acceleration Γ(t, ν) of eq. 3 (earth-fixed, m/s², rad/s²), scaled.
pub fn disturbance(t_s: f64, nu_body: &Vec3, scale: f64) -> Vec3 {
    disturbance_with_sin(t_s.sin(), nu_body, scale)
}

/// [`disturbance`] given `sin t` (an integrator evaluating several stages at one time).
pub fn disturbance_with_sin(sin_t: f64, nu_body: &Vec3, scale: f64) -> Vec3 {
    let (u, v, r) = (nu_body[0], nu_body[1], nu_body[2]);
    let s = 0.01 * sin_t;
    scale
        * Vec3::new(
            0.1 * v * v * v + 0.06 * u + s,
            u * r + 0.1 * u + s,
            0.4 * u * r + v * v + s,
        )
}

/// Body-frame disturbance force `M Rᵀ Γ` (N, N, N·m).
pub fn disturbance_force_body(model: &VesselModel, psi: f64, gamma_earth: &Vec3) -> Vec3 {
    model.mass() * (rotation(psi).transpose() * gamma_earth)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn velocities() -> impl Iterator<Item = Vec3> {
        let vals = [-1.3, -0.2, 0.0, 0.05, 0.7, 2.0];
        vals.into_iter().flat_map(move |u| {
            vals.into_iter()
                .flat_map(move |v| vals.into_iter().map(move |r| Vec3::new(u, v, r)))
        })
    }

    #[test]
    fn coriolis_does_no_work() {
        for preset in [ModelPreset::Paper, ModelPreset::Cybership2] {
            let m = VesselModel::preset(preset);
            for nu in velocities() {
                let p = nu.dot(&(m.coriolis(&nu) * nu));
                assert!(p.abs() < 1e-12, "{preset:?} nu={nu:?}: nu^T C nu = {p}");
                // C(nu) is skew-symmetric for this M, not just on the diagonal of nu.
                let c = m.coriolis(&nu);
                assert!((c + c.transpose()).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn sparse_nu_dot_matches_the_dense_products() {
        let tau = Vec3::new(3.1, -1.7, 0.4);
        for preset in [ModelPreset::Paper, ModelPreset::Cybership2] {
            let m = VesselModel::preset(preset);
            for (i, nu) in velocities().enumerate() {
                let psi = -3.0 + 0.37 * i as f64;
                let gamma = disturbance(0.01 * i as f64, &nu, 1.5);
                let dense = m.mass_inv() * (tau - m.coriolis(&nu) * nu - m.damping(&nu) * nu)
                    + rotation(psi).transpose() * gamma;
                let sparse = m.nu_dot(psi, &nu, &tau, &gamma);
                assert!(
                    (sparse - dense).amax() <= 1e-12 * (1.0 + dense.amax()),
                    "{preset:?} nu={nu:?} psi={psi}: {sparse:?} vs {dense:?}"
                );
            }
        }
    }

    #[test]
    fn inertia_must_be_positive_definite() {
        let mut p = VesselParams::preset(ModelPreset::Paper);
        p.m23 = 10.0; // m22 m33 = 93.3 < m23² = 100
        assert_eq!(
            VesselModel::new(p),
            Err(ModelError::InertiaNotPositiveDefinite)
        );
        p.m23 = 1.0;
        p.m11 = -1.0;
        assert_eq!(
            VesselModel::new(p),
            Err(ModelError::InertiaNotPositiveDefinite)
        );
    }
}
