//! Independent anchors: the model's matrices, the disturbance and each law's output, against
//! values computed here from the paper's equations (eq. 1, 3, 26, the inertia table; SPEC §1-3)
//! with the paper's numbers written out, never from the code's own output.

use std::f64::consts::PI;

use asv_controller::{ControlInput, Controller};
use asv_shared::config::{Config, LawKind};
use asv_shared::model::{Mat3, ModelPreset, Vec3, VesselModel, disturbance};

/// Velocities (u, v, r) covering signs, zero and the quadratic surge term.
const POINTS: [[f64; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [0.5, -0.2, 0.3],
    [-1.2, 0.7, -0.4],
    [2.0, 0.05, 1.5],
    [0.1, -0.02, 0.05],
];

/// The paper's inertia matrix as printed.
fn m_paper() -> Mat3 {
    Mat3::new(25.8, 0.0, 0.0, 0.0, 33.8, 1.0115, 0.0, 1.0115, 2.76)
}

/// SPEC §1's C(ν) for the paper's M, entry by entry.
fn c_paper(u: f64, v: f64, r: f64) -> Mat3 {
    let c13 = -(33.8 * v + 1.0115 * r);
    let c23 = 25.8 * u;
    Mat3::new(0.0, 0.0, c13, 0.0, 0.0, c23, -c13, -c23, 0.0)
}

/// Eq. 26, the paper's damping coefficients.
fn d_paper(u: f64, v: f64, r: f64) -> Mat3 {
    let (au, av, ar) = (u.abs(), v.abs(), r.abs());
    let d11 = 0.72 + 1.33 * au + 5.87 * u * u;
    let d22 = 0.8896 + 36.5 * av + 0.805 * ar;
    let d23 = 7.25 + 0.8451 * av + 3.45 * ar;
    let d32 = 0.0313 + 3.96 * av + 0.13 * ar;
    let d33 = 1.9 - 0.08 * av + 0.75 * ar;
    Mat3::new(d11, 0.0, 0.0, 0.0, d22, d23, 0.0, d32, d33)
}

/// Eq. 3.
fn gamma_paper(t: f64, u: f64, v: f64, r: f64) -> Vec3 {
    let s = 0.01 * t.sin();
    Vec3::new(
        0.1 * v * v * v + 0.06 * u + s,
        u * r + 0.1 * u + s,
        0.4 * u * r + v * v + s,
    )
}

fn close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
    (a - b).abs().max() <= tol
}

#[test]
fn the_formulas_here_agree_with_hand_worked_numbers() {
    // ν = (0.5, -0.2, 0.3) by hand: d11 = 0.72 + 0.665 + 1.4675, d22 = 0.8896 + 7.3 + 0.2415,
    // d23 = 7.25 + 0.16902 + 1.035, d32 = 0.0313 + 0.792 + 0.039, d33 = 1.9 - 0.016 + 0.225;
    // C13 = -(-6.76 + 0.30345), C23 = 12.9.
    let d = d_paper(0.5, -0.2, 0.3);
    let hand = Mat3::new(2.8525, 0.0, 0.0, 0.0, 8.4311, 8.45402, 0.0, 0.8623, 2.109);
    assert!(close(&d, &hand, 1e-12), "{d}");
    let c = c_paper(0.5, -0.2, 0.3);
    let hand = Mat3::new(0.0, 0.0, 6.45655, 0.0, 0.0, 12.9, -6.45655, -12.9, 0.0);
    assert!(close(&c, &hand, 1e-12), "{c}");
    // Γ(1 s, ν): -0.0008 + 0.03, 0.15 + 0.05, 0.06 + 0.04, each + 0.01 sin 1 = 0.0084147098.
    let g = gamma_paper(1.0, 0.5, -0.2, 0.3);
    let hand = Vec3::new(0.0376147098, 0.2084147098, 0.1084147098);
    assert!((g - hand).abs().max() < 1e-10, "{g}");
}

#[test]
fn model_matrices_match_the_papers_equations() {
    let m = VesselModel::preset(ModelPreset::Paper);
    assert_eq!(*m.mass(), m_paper());
    for [u, v, r] in POINTS {
        let nu = Vec3::new(u, v, r);
        assert!(
            close(&m.coriolis(&nu), &c_paper(u, v, r), 1e-12),
            "C at {nu}"
        );
        assert!(
            close(&m.damping(&nu), &d_paper(u, v, r), 1e-12),
            "D at {nu}"
        );
        for t in [0.0, 1.0, 7.3, 31.0] {
            let g = disturbance(t, &nu, 1.0);
            assert!(
                (g - gamma_paper(t, u, v, r)).abs().max() < 1e-15,
                "Γ({t}) at {nu}"
            );
            // The scale multiplies the whole of eq. 3.
            let g2 = disturbance(t, &nu, 2.0);
            assert!((g2 - 2.0 * gamma_paper(t, u, v, r)).abs().max() < 1e-15);
        }
    }
}

#[test]
fn literature_damping_has_the_opposite_d32() {
    // SPEC §1's cybership2 row: d32 = -0.0313 - 3.95645|v| - 0.130|r|, m23 = 1.0948.
    let m = VesselModel::preset(ModelPreset::Cybership2);
    for [u, v, r] in POINTS {
        let d = m.damping(&Vec3::new(u, v, r));
        let d32 = -0.0313 - 3.95645 * v.abs() - 0.130 * r.abs();
        let d11 = 0.72253 + 1.32742 * u.abs() + 5.86643 * u * u;
        assert!((d[(2, 1)] - d32).abs() < 1e-12 && (d[(0, 0)] - d11).abs() < 1e-12);
    }
    assert_eq!(m.mass()[(1, 2)], 1.0948);
}

/// Eq. 1 solved for ν̇ by Cramer's rule on the paper's M: M ν̇ = τ - C ν - D ν + M Rᵀ Γ.
#[test]
fn acceleration_solves_equation_1() {
    let m = VesselModel::preset(ModelPreset::Paper);
    let det = 25.8 * (33.8 * 2.76 - 1.0115 * 1.0115);
    for (k, [u, v, r]) in POINTS.into_iter().enumerate() {
        let nu = Vec3::new(u, v, r);
        let psi = 0.7 * k as f64 - 1.0;
        let tau = Vec3::new(3.0, -2.0, 0.5 * k as f64);
        let t = 2.0 * k as f64;
        let g = gamma_paper(t, u, v, r);
        let (s, c) = psi.sin_cos();
        let g_body = Vec3::new(c * g[0] + s * g[1], -s * g[0] + c * g[1], g[2]);
        let rhs = tau - c_paper(u, v, r) * nu - d_paper(u, v, r) * nu + m_paper() * g_body;
        // M = [[a, 0, 0], [0, b, e], [0, e, d]]: ν̇_u = rhs_u / a, and the 2×2 yaw-sway block.
        let nu_dot = Vec3::new(
            rhs[0] / 25.8,
            25.8 * (rhs[1] * 2.76 - 1.0115 * rhs[2]) / det,
            25.8 * (33.8 * rhs[2] - 1.0115 * rhs[1]) / det,
        );
        let got = m.nu_dot(psi, &nu, &tau, &g);
        assert!((got - nu_dot).abs().max() < 1e-12, "{got} vs {nu_dot}");
    }
}

/// A state worked by hand: the paper's reference at `t`, the pose and velocity given.
struct Worked {
    t: f64,
    eta: Vec3,
    nu: Vec3,
}

impl Worked {
    /// Eq. 27 and its derivatives, ω = π/20.
    fn reference(&self) -> (Vec3, Vec3, Vec3) {
        let w = PI / 20.0;
        let (s, c) = (w * self.t).sin_cos();
        (
            Vec3::new(0.5, 0.1 * c, PI * c),
            Vec3::new(0.0, -0.1 * w * s, -PI * w * s),
            Vec3::new(0.0, -0.1 * w * w * c, -PI * w * w * c),
        )
    }

    /// (e, ė, σ) of eqs. 5-7 with λ = 1.
    fn errors(&self) -> (Vec3, Vec3, Vec3) {
        let (eta_d, eta_d_dot, _) = self.reference();
        let (s, c) = self.eta[2].sin_cos();
        let (u, v, r) = (self.nu[0], self.nu[1], self.nu[2]);
        let eta_dot = Vec3::new(c * u - s * v, s * u + c * v, r);
        let e = self.eta - eta_d;
        let e_dot = eta_dot - eta_d_dot;
        (e, e_dot, e_dot + e)
    }

    /// SPEC §3's thrust map with the paper's model: τ = M (Rᵀ a - S(r) ν) + C ν + D ν.
    fn thrust(&self, a: Vec3) -> Vec3 {
        let (s, c) = self.eta[2].sin_cos();
        let (u, v, r) = (self.nu[0], self.nu[1], self.nu[2]);
        let body = Vec3::new(c * a[0] + s * a[1], -s * a[0] + c * a[1], a[2]);
        let s_nu = Vec3::new(-r * v, r * u, 0.0);
        m_paper() * (body - s_nu) + c_paper(u, v, r) * self.nu + d_paper(u, v, r) * self.nu
    }

    fn input(&self) -> ControlInput {
        ControlInput {
            t_s: self.t,
            eta: self.eta,
            nu: self.nu,
            tau_applied: None,
        }
    }
}

fn law(kind: LawKind, f: impl FnOnce(&mut Config)) -> Controller {
    let mut cfg = Config::paper();
    cfg.controller.law = kind;
    f(&mut cfg);
    cfg.validate().expect("valid");
    Controller::new(&cfg)
}

/// `k sqrt|σ| sign σ` per axis.
fn twist(k: f64, sigma: &Vec3) -> Vec3 {
    sigma.map(|s| k * s.abs().sqrt() * s.signum())
}

#[test]
fn the_paper_start_by_hand() {
    // t = 0 at rest at the origin: e = (-0.5, -0.1, -π), ė = 0, σ = e, ψ = 0 so τ = M a.
    let w2 = (PI / 20.0).powi(2);
    let start = ControlInput::default();
    let sm = law(LawKind::SmMpc, |_| {}).step(&start);
    // sm-mpc: a = η̈_d - 0.75 σ = (0.375, -0.1 ω² + 0.075, -π ω² + 0.75 π).
    let (a_v, a_r) = (-0.1 * w2 + 0.075, -PI * w2 + 0.75 * PI);
    let hand = Vec3::new(
        25.8 * 0.375,
        33.8 * a_v + 1.0115 * a_r,
        1.0115 * a_v + 2.76 * a_r,
    );
    assert!((sm.tau - hand).abs().max() < 1e-12, "{} vs {hand}", sm.tau);
    assert!((hand[0] - 9.675).abs() < 1e-12);
    // stsmc: a = η̈_d + 1.0 sqrt|σ| (σ < 0 on every axis).
    let st = law(LawKind::Stsmc, |_| {}).step(&start);
    let (a_v, a_r) = (-0.1 * w2 + 0.1f64.sqrt(), -PI * w2 + PI.sqrt());
    let hand = Vec3::new(
        25.8 * 0.5f64.sqrt(),
        33.8 * a_v + 1.0115 * a_r,
        1.0115 * a_v + 2.76 * a_r,
    );
    assert!((st.tau - hand).abs().max() < 1e-12, "{} vs {hand}", st.tau);
}

#[test]
fn each_law_on_a_moving_state() {
    let state = Worked {
        t: 3.0,
        eta: Vec3::new(0.2, 0.05, 1.0),
        nu: Vec3::new(0.1, -0.02, 0.05),
    };
    let (_, _, eta_d_ddot) = state.reference();
    let (e, e_dot, sigma) = state.errors();
    let k_mp = 3.0 / (2.0 * 2.0);
    let base = eta_d_ddot - e_dot;
    let expected = [
        (LawKind::SmMpc, base - k_mp * sigma),
        (LawKind::Stsmc, base - twist(1.0, &sigma)),
        (LawKind::MpStsmc, base - k_mp * sigma - twist(0.35, &sigma)),
    ];
    for (kind, a) in expected {
        let out = law(kind, |_| {}).step(&state.input());
        assert!((out.error - e).abs().max() < 1e-12);
        assert!((out.sigma - sigma).abs().max() < 1e-12);
        let tau = state.thrust(a);
        assert!(
            (out.tau - tau).abs().max() < 1e-10,
            "{kind}: {} vs {tau}",
            out.tau
        );
    }

    // The integrator: a second step one period later carries z = -k2 Ts sign(σ(3 s)).
    let mut st = law(LawKind::MpStsmc, |_| {});
    st.step(&state.input());
    let later = Worked { t: 3.01, ..state };
    let (_, _, dd) = later.reference();
    let (_, e_dot1, sigma1) = later.errors();
    let z = sigma.map(|s| -0.07 * 0.01 * s.signum());
    let a = dd - e_dot1 - k_mp * sigma1 - twist(0.35, &sigma1) + z;
    let out = st.step(&later.input());
    assert!((out.z - z).abs().max() < 1e-15);
    assert!((out.tau - later.thrust(a)).abs().max() < 1e-10);

    // lmpc with a one-step horizon, worked from its cost: e1 = e0 + Ts ė0 + b w, ė1 = ė0 + Ts w
    // (b = Ts²/2); minimising q e1² + qd ė1² + r w² over w gives
    // w = -(q b e0 + (q b Ts + qd Ts) ė0) / (r + q b² + qd Ts²).
    let (ts, q, qd, r) = (0.01, 1.0, 0.5, 0.25);
    let b = ts * ts / 2.0;
    let den = r + q * b * b + qd * ts * ts;
    let w = -(q * b * e + (q * b * ts + qd * ts) * e_dot) / den;
    let mpc = law(LawKind::Lmpc, |cfg| {
        cfg.controller.lmpc.horizon_s = ts;
        cfg.controller.lmpc.qd = qd;
    })
    .step(&state.input());
    let tau = state.thrust(eta_d_ddot + w);
    assert!(
        (mpc.tau - tau).abs().max() < 1e-10,
        "lmpc: {} vs {tau}",
        mpc.tau
    );
}
