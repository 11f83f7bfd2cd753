//! The control laws of SPEC §3 (`sm-mpc`, `stsmc`, `mp-stsmc`, `lmpc`) behind one interface,
//! [`Controller`]. Pure: no I/O, no clocks, no allocation in [`Controller::step`]. The daemon
//! that wires it to IPC is in [`daemon`].

pub mod cmpc;
pub mod daemon;
pub mod qp;

use asv_shared::config::{Config, LawKind, SuperTwistingGains};
use asv_shared::messages::ThrustCommand;
use asv_shared::model::{Vec3, VesselModel, rotation, skew_yaw};
use asv_shared::reference::{Reference, ReferenceSample, Trajectory};
use nalgebra::{Matrix2, Vector2};

use crate::cmpc::{Cmpc, MpStsmcQp, ThrustMap};
use crate::qp::QpStats;

/// What the controller needs from one plant state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlInput {
    /// Plant time (s).
    pub t_s: f64,
    /// Earth-fixed pose `[x, y, psi]`.
    pub eta: Vec3,
    /// Body velocity `[u, v, r]`.
    pub nu: Vec3,
}

/// Positions farther than this from the earth-frame origin (m) are not a vessel's.
pub const MAX_POSITION_M: f64 = 1e7;

/// The states the controller acts on: finite, moving no faster than the plant's divergence
/// speed, within [`MAX_POSITION_M`] of the origin, at a non-negative time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest |ν| (the plant's `plant.max_speed`).
    pub max_speed: f64,
    /// Largest |x| and |y| (m).
    pub max_position_m: f64,
}

/// Why the controller sent no command for a state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// A state field is NaN or infinite.
    NonFinite { field: &'static str, index: usize },
    /// A state field is finite but outside the [`Envelope`].
    OutsideEnvelope {
        field: &'static str,
        value: f64,
        limit: f64,
    },
    /// The law computed a non-finite thrust (never sent).
    NonFiniteThrust,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NonFinite { field, index } => write!(f, "{field}[{index}] is not finite"),
            Self::OutsideEnvelope {
                field,
                value,
                limit,
            } => write!(f, "{field} = {value} is outside the envelope ({limit})"),
            Self::NonFiniteThrust => f.write_str("the computed thrust is not finite"),
        }
    }
}

impl Envelope {
    /// The envelope of the vessel `cfg` configures.
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            max_speed: cfg.plant.max_speed,
            max_position_m: MAX_POSITION_M,
        }
    }

    /// Whether the controller may act on `input`.
    pub fn check(&self, input: &ControlInput) -> Result<(), Refusal> {
        let fields = [
            ("t", &[input.t_s][..]),
            ("eta", input.eta.as_slice()),
            ("nu", input.nu.as_slice()),
        ];
        for (field, xs) in fields {
            if let Some(index) = xs.iter().position(|x| !x.is_finite()) {
                return Err(Refusal::NonFinite { field, index });
            }
        }
        let outside = |field, value: f64, limit| Refusal::OutsideEnvelope {
            field,
            value,
            limit,
        };
        if input.t_s < 0.0 {
            return Err(outside("t", input.t_s, 0.0));
        }
        for (field, value) in [("x", input.eta[0]), ("y", input.eta[1])] {
            if value.abs() > self.max_position_m {
                return Err(outside(field, value, self.max_position_m));
            }
        }
        let speed = input.nu.norm();
        if speed > self.max_speed {
            return Err(outside("|nu|", speed, self.max_speed));
        }
        Ok(())
    }
}

/// One control step's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// Body thrust after saturation `[N, N, N·m]`.
    pub tau: Vec3,
    /// Body thrust before saturation.
    pub tau_unsaturated: Vec3,
    /// e = η - η_d (with the heading reference unwrapped when wrapping is on).
    pub error: Vec3,
    /// σ = ė + λ e.
    pub sigma: Vec3,
    /// Super-twisting integrator used in this step (zero for laws without one).
    pub z: Vec3,
    /// A thrust component was clipped (the integrator was frozen).
    pub saturated: bool,
    /// The reference tracked.
    pub reference: ReferenceSample,
    /// The QP solve of this step (status `None` for the unconstrained laws).
    pub qp: QpStats,
    /// Steps so far whose QP was not usable and fell back to the clipped unconstrained law.
    pub qp_fallbacks: u64,
}

/// `sign` with `sign(0) = 0` (eq. 22); `f64::signum` gives 1 for +0.
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The constant feedback gains of the unconstrained linear MPC: `a = ẍ_d - kp e - kd ė`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmpcGains {
    /// Position gain (1/s²).
    pub kp: f64,
    /// Velocity gain (1/s).
    pub kd: f64,
}

/// The gains of the unconstrained linear MPC (SPEC §3): a backward Riccati recursion over `n`
/// steps of the double integrator discretised at `ts`, started from the state weight, first
/// move applied.
pub fn lmpc_gains(ts: f64, n: usize, q: f64, qd: f64, r_w: f64) -> LmpcGains {
    let a = Matrix2::new(1.0, ts, 0.0, 1.0);
    let b = Vector2::new(ts * ts / 2.0, ts);
    let q_m = Matrix2::new(q, 0.0, 0.0, qd);
    // K = (r + Bᵀ P B)⁻¹ Bᵀ P A
    let gain = |p: &Matrix2<f64>| (b.transpose() * p * a) / (r_w + (b.transpose() * p * b)[0]);
    let mut p = q_m;
    for _ in 1..n {
        let k = gain(&p);
        p = q_m + a.transpose() * p * a - a.transpose() * p * b * k;
    }
    let k = gain(&p);
    LmpcGains { kp: k[0], kd: k[1] }
}

/// The super-twisting gains of one law (earth-frame acceleration units, per axis).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Twisting {
    k1: Vec3,
    k2: Vec3,
}

impl From<&SuperTwistingGains> for Twisting {
    fn from(g: &SuperTwistingGains) -> Self {
        Self {
            k1: Vec3::from(g.k1),
            k2: Vec3::from(g.k2),
        }
    }
}

/// A law with the parameters only it uses.
#[derive(Debug, Clone)]
enum Law {
    /// Eq. 19: `a = base - k_mp σ`.
    SmMpc { k_mp: f64 },
    /// Eq. 23: `a = base + twisting`.
    Stsmc(Twisting),
    /// Eqs. 24–25: `a = base - k_mp σ + twisting`.
    MpStsmc { k_mp: f64, twisting: Twisting },
    /// The unconstrained linear MPC.
    Lmpc(LmpcGains),
    /// The constrained linear MPC (`cmpc.rs`).
    Cmpc(Box<Cmpc>),
    /// MP-STSMC with the eq. 19 part solved under the limits (`cmpc.rs`).
    MpStsmcQp {
        twisting: Twisting,
        qp: Box<MpStsmcQp>,
    },
}

impl Law {
    fn kind(&self) -> LawKind {
        match self {
            Self::SmMpc { .. } => LawKind::SmMpc,
            Self::Stsmc(_) => LawKind::Stsmc,
            Self::MpStsmc { .. } => LawKind::MpStsmc,
            Self::Lmpc(_) => LawKind::Lmpc,
            Self::Cmpc(_) => LawKind::Cmpc,
            Self::MpStsmcQp { .. } => LawKind::MpStsmcQp,
        }
    }

    fn qp_fallbacks(&self) -> u64 {
        match self {
            Self::Cmpc(c) => c.fallbacks(),
            Self::MpStsmcQp { qp, .. } => qp.fallbacks(),
            _ => 0,
        }
    }

    fn twisting(&self) -> Option<&Twisting> {
        match self {
            Self::Stsmc(t)
            | Self::MpStsmc { twisting: t, .. }
            | Self::MpStsmcQp { twisting: t, .. } => Some(t),
            Self::SmMpc { .. } | Self::Lmpc(_) | Self::Cmpc(_) => None,
        }
    }
}

/// A control law with its state (the super-twisting integrator and the heading unwrap).
#[derive(Debug, Clone)]
pub struct Controller {
    law: Law,
    nominal: VesselModel,
    reference: Reference,
    lambda: Vec3,
    ts_s: f64,
    limit: Option<Vec3>,
    wrap_heading: bool,
    heading_offset: Option<f64>,
    z: Vec3,
}

impl Controller {
    /// The law `cfg.controller.law` configured from a validated `cfg`.
    pub fn new(cfg: &Config) -> Self {
        let c = &cfg.controller;
        let ts = cfg.control_period_s();
        let k_mp = 3.0 / (2.0 * c.t_d_s);
        let law = match c.law {
            LawKind::SmMpc => Law::SmMpc { k_mp },
            LawKind::Stsmc => Law::Stsmc((&c.stsmc).into()),
            LawKind::MpStsmc => Law::MpStsmc {
                k_mp,
                twisting: (&c.mp_stsmc).into(),
            },
            LawKind::Lmpc => {
                let n = (c.lmpc.horizon_s / ts).round().max(1.0) as usize;
                Law::Lmpc(lmpc_gains(ts, n, c.lmpc.q, c.lmpc.qd, c.lmpc.r_w))
            }
            LawKind::Cmpc => Law::Cmpc(Box::new(Cmpc::new(cfg))),
            LawKind::MpStsmcQp => Law::MpStsmcQp {
                twisting: (&c.mp_stsmc).into(),
                qp: Box::new(MpStsmcQp::new(cfg, k_mp)),
            },
        };
        Self {
            law,
            nominal: cfg.nominal_model(),
            reference: cfg.reference.build(),
            lambda: Vec3::from(c.lambda),
            ts_s: ts,
            limit: cfg.actuator.thrust_limit.map(Vec3::from),
            wrap_heading: c.wrap_heading,
            heading_offset: None,
            z: Vec3::zeros(),
        }
    }

    /// The law this controller runs.
    pub fn law(&self) -> LawKind {
        self.law.kind()
    }

    /// The super-twisting integrator (earth-frame acceleration).
    pub fn integrator(&self) -> Vec3 {
        self.z
    }

    /// Forgets the integrator and the heading unwrap (after a plant restart).
    pub fn reset(&mut self) {
        self.z = Vec3::zeros();
        self.heading_offset = None;
        match &mut self.law {
            Law::Cmpc(c) => c.reset(),
            Law::MpStsmcQp { qp, .. } => qp.reset(),
            _ => {}
        }
    }

    /// Turns an earth-frame acceleration command into body thrust with the nominal model:
    /// `τ = M̂ (Rᵀ a - S(r) ν) + Ĉ(ν) ν + D̂(ν) ν`.
    pub fn thrust_for_acceleration(&self, psi: f64, nu: &Vec3, a_earth: &Vec3) -> Vec3 {
        let nu_dot = rotation(psi).transpose() * a_earth - skew_yaw(nu[2]) * nu;
        self.nominal.mass() * nu_dot + self.nominal.hydrodynamic_force(nu)
    }

    /// One control step at the controller period.
    pub fn step(&mut self, input: &ControlInput) -> ControlOutput {
        let reference = self.reference.sample(input.t_s);
        let mut eta_d = reference.eta_d;
        if self.wrap_heading {
            let psi = input.eta[2];
            let offset = *self.heading_offset.get_or_insert_with(|| {
                std::f64::consts::TAU * ((psi - eta_d[2]) / std::f64::consts::TAU).round()
            });
            eta_d[2] += offset;
        }
        let psi = input.eta[2];
        let error = input.eta - eta_d;
        let e_dot = rotation(psi) * input.nu - reference.eta_d_dot;
        let sigma = e_dot + self.lambda.component_mul(&error);
        let base = reference.eta_d_ddot - self.lambda.component_mul(&e_dot);
        let z = self.z;
        let twisting = |k1: &Vec3| {
            Vec3::from_fn(|i, _| -k1[i] * sigma[i].abs().sqrt() * sign(sigma[i]) + z[i])
        };
        let map = ThrustMap::at(&self.nominal, psi, &input.nu);
        let constrained = match &mut self.law {
            Law::Cmpc(c) => Some(c.step(&map, &self.reference, input.t_s, &error, &e_dot)),
            Law::MpStsmcQp { twisting: t, qp } => {
                Some(qp.step(&map, &sigma, &base, &twisting(&t.k1)))
            }
            _ => None,
        };
        let (tau, tau_unsaturated, saturated, freeze, qp) = match constrained {
            Some(m) => (
                m.tau,
                m.tau_unsaturated,
                m.saturated,
                m.freeze_integrator,
                m.stats,
            ),
            None => {
                let a = match &self.law {
                    Law::SmMpc { k_mp } => base - *k_mp * sigma,
                    Law::Stsmc(t) => base + twisting(&t.k1),
                    Law::MpStsmc { k_mp, twisting: t } => base - *k_mp * sigma + twisting(&t.k1),
                    Law::Lmpc(g) => reference.eta_d_ddot - g.kp * error - g.kd * e_dot,
                    Law::Cmpc(_) | Law::MpStsmcQp { .. } => unreachable!("answered above"),
                };
                let tau_unsaturated = self.thrust_for_acceleration(psi, &input.nu, &a);
                let (tau, saturated) = match &self.limit {
                    Some(l) => {
                        let t = Vec3::from_fn(|i, _| tau_unsaturated[i].clamp(-l[i], l[i]));
                        (t, t != tau_unsaturated)
                    }
                    None => (tau_unsaturated, false),
                };
                (
                    tau,
                    tau_unsaturated,
                    saturated,
                    saturated,
                    QpStats::default(),
                )
            }
        };
        if let Some(t) = self.law.twisting()
            && !freeze
        {
            self.z = Vec3::from_fn(|i, _| z[i] - t.k2[i] * self.ts_s * sign(sigma[i]));
        }
        ControlOutput {
            tau,
            tau_unsaturated,
            error,
            sigma,
            z,
            saturated,
            reference,
            qp,
            qp_fallbacks: self.law.qp_fallbacks(),
        }
    }

    /// The command message for `out` (stamps left zero for the caller).
    pub fn command_message(
        &self,
        out: &ControlOutput,
        seq: u64,
        state_seq: u64,
        t_s: f64,
    ) -> ThrustCommand {
        ThrustCommand {
            seq,
            state_seq,
            t: t_s,
            controller_id: self.law().id(),
            saturated: u32::from(out.saturated),
            tau: out.tau.into(),
            tau_unsaturated: out.tau_unsaturated.into(),
            error: out.error.into(),
            sigma: out.sigma.into(),
            z: out.z.into(),
            qp_status: out.qp.status as u32,
            qp_iterations: out.qp.iterations,
            qp_solve_ns: out.qp.solve_ns,
            qp_fallbacks: out.qp_fallbacks,
            ..ThrustCommand::default()
        }
    }
}

#[cfg(test)]
mod tests;
