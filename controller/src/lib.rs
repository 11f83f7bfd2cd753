//! The control laws of SPEC §3 (`sm-mpc`, `stsmc`, `mp-stsmc`, `lmpc`) and the constrained
//! laws of docs/constrained-mpc.md (`cmpc`, `mp-stsmc-qp`) behind one interface, [`Controller`]. Pure: no I/O, no clocks, no allocation in [`Controller::step`]. The daemon
//! that wires it to IPC is in [`daemon`].

pub mod allocation;
pub mod cmpc;
pub mod daemon;
pub mod estimator;
pub mod qp;

use asv_shared::config::{Config, ControllerConfig, LawKind, ReferenceConfig, SuperTwistingGains};
use asv_shared::messages::{
    MODE_ESTOP, MODE_HOLD, PlantMode, ReferenceKind, ReferenceMsg, ThrustCommand, VesselState,
};
use asv_shared::model::{Vec3, VesselModel, rotation, skew_yaw};
use asv_shared::operator::{ReferenceRequest, Settings};
use asv_shared::reference::{
    Reference, ReferenceSample, RouteFollower, RouteProgress, StationKeeping, Trajectory,
};
use nalgebra::{Matrix2, Vector2};

use crate::cmpc::{Cmpc, MpStsmcQp, QpMove, ThrustMap};
use crate::estimator::{Estimator, Observation};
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
    /// The body thrust the plant reports in effect over the period that ended at this state
    /// (`VesselState::tau_applied`), if known. When it differs from the command the controller
    /// last sent, the actuators saturated (or the command did not arrive) and the super-twisting
    /// integrator does not advance over that period.
    pub tau_applied: Option<Vec3>,
}

impl ControlInput {
    /// The input of one plant state message.
    pub fn from_state(state: &VesselState) -> Self {
        Self {
            t_s: state.t,
            eta: Vec3::from(state.eta),
            nu: Vec3::from(state.nu),
            tau_applied: Some(Vec3::from(state.tau_applied)),
        }
    }
}

/// What the controller acts on (docs/estimation.md): the truth while `[sensors]` and
/// `[estimator]` are off, the raw measurements with sensors on and no estimator, the
/// estimator's estimate with it on.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // fixed size on purpose: no heap in a step
pub enum StateSource {
    /// `VesselState::eta`, `nu`.
    Truth,
    /// `VesselState::eta_meas`, `nu_meas` (each channel's last sample).
    Measured,
    /// The Kalman filter's estimate from the measurements.
    Estimated(Estimator),
}

impl StateSource {
    /// The source a validated `cfg` configures.
    pub fn from_config(cfg: &Config) -> Self {
        if cfg.estimator.enabled {
            Self::Estimated(Estimator::from_config(cfg))
        } else if cfg.sensors.enabled {
            Self::Measured
        } else {
            Self::Truth
        }
    }

    /// The controller's input for `state` (the estimator, if any, steps on it).
    pub fn observe(&mut self, state: &VesselState) -> ControlInput {
        let truth = ControlInput::from_state(state);
        match self {
            Self::Truth => truth,
            Self::Measured => ControlInput {
                eta: Vec3::from(state.eta_meas),
                nu: Vec3::from(state.nu_meas),
                ..truth
            },
            Self::Estimated(f) => {
                let e = f.step(&Observation::from_state(state));
                ControlInput {
                    eta: e.eta,
                    nu: e.nu,
                    ..truth
                }
            }
        }
    }

    /// Forgets the estimator's state (after a plant restart).
    pub fn reset(&mut self) {
        if let Self::Estimated(f) = self {
            f.reset();
        }
    }
}

/// The super-twisting integrator advances by at most this many control periods between two
/// answered states (a longer silence is not integrated with a stale sign of σ).
pub const MAX_INTEGRATOR_PERIODS: f64 = 10.0;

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
#[derive(Debug, Clone, Copy, PartialEq)]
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
    /// The pose the law acted on (the input's: truth, measurement or estimate).
    pub eta: Vec3,
    /// The body velocity the law acted on.
    pub nu: Vec3,
    /// A thrust component was clipped (the integrator was frozen).
    pub saturated: bool,
    /// The reference tracked (its heading shifted by whole turns when wrapping is on).
    pub reference: ReferenceSample,
    /// What it is.
    pub kind: ReferenceKind,
    /// The active route's progress (`None` unless a route is active; reported in hold too).
    pub route: Option<RouteProgress>,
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

/// The per-axis error double integrator discretised at `ts` with the stage cost
/// `q e² + qd ė² + r_w w²`, and its Riccati step.
struct DoubleIntegratorLq {
    a: Matrix2<f64>,
    b: Vector2<f64>,
    q_m: Matrix2<f64>,
    r_w: f64,
}

impl DoubleIntegratorLq {
    fn new(ts: f64, q: f64, qd: f64, r_w: f64) -> Self {
        Self {
            a: Matrix2::new(1.0, ts, 0.0, 1.0),
            b: Vector2::new(ts * ts / 2.0, ts),
            q_m: Matrix2::new(q, 0.0, 0.0, qd),
            r_w,
        }
    }

    /// `K = (r + Bᵀ P B)⁻¹ Bᵀ P A` for the cost-to-go `P`.
    fn gain(&self, p: &Matrix2<f64>) -> LmpcGains {
        let k =
            (self.b.transpose() * p * self.a) / (self.r_w + (self.b.transpose() * p * self.b)[0]);
        LmpcGains { kp: k[0], kd: k[1] }
    }

    /// One step back: `P ← Q + Aᵀ P A - Aᵀ P B K`.
    fn back(&self, p: &Matrix2<f64>) -> Matrix2<f64> {
        let g = self.gain(p);
        let k = nalgebra::RowVector2::new(g.kp, g.kd);
        self.q_m + self.a.transpose() * p * self.a - self.a.transpose() * p * self.b * k
    }
}

/// The gains of the unconstrained linear MPC (SPEC §3): a backward Riccati recursion over `n`
/// steps of the double integrator discretised at `ts`, started from the state weight, first
/// move applied.
pub fn lmpc_gains(ts: f64, n: usize, q: f64, qd: f64, r_w: f64) -> LmpcGains {
    let lq = DoubleIntegratorLq::new(ts, q, qd, r_w);
    let mut p = lq.q_m;
    for _ in 1..n {
        p = lq.back(&p);
    }
    lq.gain(&p)
}

/// Iterations [`infinite_horizon_cost`] runs at most.
pub const RICCATI_MAX_ITERATIONS: usize = 1_000_000;

/// The infinite-horizon cost-to-go `P` of the double integrator at `ts` with the stage cost
/// `q e² + qd ė² + r_w w²` (the stage at the state itself included): the fixed point of the
/// Riccati recursion of [`lmpc_gains`], iterated from `Q` until no entry changes by more than
/// 1e-13 relative (at most [`RICCATI_MAX_ITERATIONS`]). `q` and `r_w` positive: the pair is
/// controllable and `e` observable, so the recursion converges.
pub fn infinite_horizon_cost(ts: f64, q: f64, qd: f64, r_w: f64) -> Matrix2<f64> {
    let lq = DoubleIntegratorLq::new(ts, q, qd, r_w);
    let mut p = lq.q_m;
    for _ in 0..RICCATI_MAX_ITERATIONS {
        let next = lq.back(&p);
        let change = (next - p).abs().max();
        p = next;
        if change <= 1e-13 * p.abs().max() {
            break;
        }
    }
    p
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
#[derive(Debug, Clone, Copy, PartialEq)]
enum Law {
    /// Eq. 19: `a = base - k_mp σ`.
    SmMpc { k_mp: f64 },
    /// Eq. 23: `a = base + twisting`.
    Stsmc(Twisting),
    /// Eqs. 24–25: `a = base - k_mp σ + twisting`.
    MpStsmc { k_mp: f64, twisting: Twisting },
    /// The unconstrained linear MPC.
    Lmpc(LmpcGains),
    /// The constrained linear MPC (`cmpc.rs`); the gains are its unconstrained first move,
    /// the law itself when no limit binds and its fallback otherwise.
    Cmpc(LmpcGains),
    /// MP-STSMC with the eq. 19 part solved under the limits (`cmpc.rs`); unconstrained it is
    /// MP-STSMC.
    MpStsmcQp { k_mp: f64, twisting: Twisting },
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

    fn twisting(&self) -> Option<&Twisting> {
        match self {
            Self::Stsmc(t)
            | Self::MpStsmc { twisting: t, .. }
            | Self::MpStsmcQp { twisting: t, .. } => Some(t),
            Self::SmMpc { .. } | Self::Lmpc(_) | Self::Cmpc(_) => None,
        }
    }
}

impl Law {
    /// The law `c.law` with the gains of `c`, for a control period of `ts` (s); `cmpc` the
    /// unconstrained first-move gains of the (fixed) `controller.cmpc` settings.
    fn from_config(c: &ControllerConfig, ts: f64, cmpc: LmpcGains) -> Self {
        let k_mp = 3.0 / (2.0 * c.t_d_s);
        match c.law {
            LawKind::SmMpc => Self::SmMpc { k_mp },
            LawKind::Stsmc => Self::Stsmc((&c.stsmc).into()),
            LawKind::MpStsmc => Self::MpStsmc {
                k_mp,
                twisting: (&c.mp_stsmc).into(),
            },
            LawKind::Lmpc => {
                let n = (c.lmpc.horizon_s / ts).round().max(1.0) as usize;
                Self::Lmpc(lmpc_gains(ts, n, c.lmpc.q, c.lmpc.qd, c.lmpc.r_w))
            }
            LawKind::Cmpc => Self::Cmpc(cmpc),
            LawKind::MpStsmcQp => Self::MpStsmcQp {
                k_mp,
                twisting: (&c.mp_stsmc).into(),
            },
        }
    }

    /// The earth-frame acceleration this law commands for `tracking` with integrator `z`, and
    /// σ = ė + λ e.
    fn acceleration(&self, lambda: &Vec3, tr: &Tracking, z: &Vec3) -> (Vec3, Vec3) {
        let sigma = tr.e_dot + lambda.component_mul(&tr.error);
        let base = tr.eta_d_ddot - lambda.component_mul(&tr.e_dot);
        let a = match self {
            Self::SmMpc { k_mp } => base - *k_mp * sigma,
            Self::Stsmc(t) => base + t.push(&sigma, z),
            Self::MpStsmc { k_mp, twisting: t } | Self::MpStsmcQp { k_mp, twisting: t } => {
                base - *k_mp * sigma + t.push(&sigma, z)
            }
            Self::Lmpc(g) | Self::Cmpc(g) => tr.eta_d_ddot - g.kp * tr.error - g.kd * tr.e_dot,
        };
        (a, sigma)
    }
}

impl Twisting {
    /// The super-twisting acceleration `-k1 √|σ| sign σ + z`.
    fn push(&self, sigma: &Vec3, z: &Vec3) -> Vec3 {
        Vec3::from_fn(|i, _| -self.k1[i] * sigma[i].abs().sqrt() * sign(sigma[i]) + z[i])
    }
}

/// The solver state of the two QP laws, set up once with the controller (the operator may
/// switch to either at run time, and a switch must not allocate).
#[derive(Debug, Clone)]
struct QpLaws {
    cmpc: Cmpc,
    mp_stsmc: MpStsmcQp,
}

/// The tracking errors of one state against one reference sample.
#[derive(Debug, Clone, Copy)]
struct Tracking {
    error: Vec3,
    e_dot: Vec3,
    eta_d_ddot: Vec3,
}

/// What the controller tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)] // fixed size on purpose: no heap in a step
enum Active {
    /// A trajectory of plant time (the paper's, a station).
    Trajectory(Reference),
    /// A waypoint route started at some pose and time.
    Route(RouteFollower),
}

impl Active {
    fn sample(&self, t_s: f64) -> ReferenceSample {
        match self {
            Self::Trajectory(r) => r.sample(t_s),
            Self::Route(f) => f.sample(t_s),
        }
    }

    fn kind(&self) -> ReferenceKind {
        match self {
            Self::Trajectory(Reference::Paper(_)) => ReferenceKind::Paper,
            Self::Trajectory(Reference::StationKeeping(_)) => ReferenceKind::Station,
            Self::Route(_) => ReferenceKind::Route,
        }
    }
}

/// The hold in force: the station at the pose of the first hold state, and when it began.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Hold {
    station: StationKeeping,
    since_s: f64,
}

/// What the integrator needs from the last answered state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Answered {
    t_s: f64,
    sigma: Vec3,
    /// The thrust sent (after the controller's own clipping).
    tau: Vec3,
    /// The controller clipped it (or a QP law cut its super-twisting term): the integrator
    /// does not advance over the next period.
    saturated: bool,
}

/// Whether the plant applied `sent` (to rounding): otherwise its actuators saturated or the
/// command did not take effect.
fn applied_as_sent(applied: &Vec3, sent: &Vec3) -> bool {
    applied
        .iter()
        .zip(sent.iter())
        .all(|(a, s)| (a - s).abs() <= 1e-9 * (1.0 + s.abs()))
}

/// The heading offset (a whole number of turns) that puts the first heading error
/// `psi - (psi_d + offset)` in [-π, π): at e = -π exactly (the paper's start) it is 0, so
/// wrapping leaves a run that needs none unchanged.
fn heading_branch(psi_minus_psi_d: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    TAU * ((psi_minus_psi_d + PI) / TAU).floor()
}

/// The reference tracked at `t_s`: the hold station or the active reference, its heading
/// shifted by the unwrap `heading_offset`.
fn sample_tracked(
    hold: Option<&Hold>,
    active: &Active,
    heading_offset: Option<f64>,
    t_s: f64,
) -> ReferenceSample {
    let mut r = match hold {
        Some(h) => h.station.sample(t_s),
        None => active.sample(t_s),
    };
    r.eta_d[2] += heading_offset.unwrap_or(0.0);
    r
}

/// A control law with its state (the super-twisting integrator, the heading unwrap, the
/// reference being tracked and the operator settings in force).
#[derive(Debug, Clone)]
pub struct Controller {
    law: Law,
    gains: ControllerConfig,
    nominal: VesselModel,
    configured: Reference,
    active: Active,
    /// The operator's reference request in force (`None`: the configured reference).
    requested: Option<ReferenceRequest>,
    settings_seq: u64,
    mode: u32,
    hold: Option<Hold>,
    /// When the hold just left began (a route pauses for it).
    resume_since_s: Option<f64>,
    lambda: Vec3,
    ts_s: f64,
    limit: Option<Vec3>,
    qp: Box<QpLaws>,
    /// The thrusters the law's force is allocated to (`None`: `allocation.layout = "ideal"`).
    allocator: Option<Box<allocation::Allocator>>,
    wrap_heading: bool,
    heading_offset: Option<f64>,
    z: Vec3,
    /// The last answered state (`None` at the start, after a reset, and right after a law
    /// change has set the integrator).
    last: Option<Answered>,
    /// Where the law's state comes from.
    source: StateSource,
}

/// The allocator of `cfg`'s thrusters (none for `ideal`); its QP is bounded as the QP laws'
/// are (the iteration cap, and in real time their time budget).
fn allocator(cfg: &Config, timed: bool) -> Option<Box<allocation::Allocator>> {
    let thrusters = cfg.allocation.thrusters();
    if thrusters.is_empty() {
        return None;
    }
    let budget = cmpc::cmpc_budget(cfg, timed);
    let a = &cfg.allocation;
    allocation::Allocator::new(&thrusters, a.error_weight, a.effort_weight, budget)
        .map(Box::new)
        .ok()
}

impl Controller {
    /// The law `cfg.controller.law` configured from a validated `cfg`. The QP laws' solves are
    /// bounded by the iteration cap only, so a run is the same on any machine (`asv sim`,
    /// `asv log resim`, tests); the daemon uses [`Controller::real_time`].
    pub fn new(cfg: &Config) -> Self {
        Self::with_budget(cfg, false)
    }

    /// As [`Controller::new`], with the QP solves also bounded by
    /// `controller.cmpc.time_budget_s` (at most half the control period): a solve that runs out
    /// falls back, whatever the machine's load. For the real-time daemon only.
    pub fn real_time(cfg: &Config) -> Self {
        Self::with_budget(cfg, true)
    }

    fn with_budget(cfg: &Config, timed: bool) -> Self {
        let c = &cfg.controller;
        let ts = cfg.control_period_s();
        let configured = cfg.reference.build();
        let qp = Box::new(QpLaws {
            cmpc: Cmpc::new(cfg, timed),
            mp_stsmc: MpStsmcQp::new(cfg, timed),
        });
        Self {
            law: Law::from_config(c, ts, qp.cmpc.gains()),
            gains: *c,
            nominal: cfg.nominal_model(),
            configured,
            active: Active::Trajectory(configured),
            requested: None,
            settings_seq: 0,
            mode: PlantMode::Auto as u32,
            hold: None,
            resume_since_s: None,
            lambda: Vec3::from(c.lambda),
            ts_s: ts,
            limit: cfg.actuator.thrust_limit.map(Vec3::from),
            qp,
            allocator: allocator(cfg, timed),
            wrap_heading: c.wrap_heading,
            heading_offset: None,
            z: Vec3::zeros(),
            last: None,
            source: StateSource::from_config(cfg),
        }
    }

    /// The input for the plant state `state`: its truth, its measurements or the estimate
    /// from them, as configured (the estimator steps here: call once per answered state).
    pub fn observe(&mut self, state: &VesselState) -> ControlInput {
        self.source.observe(state)
    }

    /// Where the law's state comes from.
    pub fn source(&self) -> &StateSource {
        &self.source
    }

    /// The law this controller runs.
    pub fn law(&self) -> LawKind {
        self.law.kind()
    }

    /// The QP the running law wrote in its last step (`cmpc`, `mp-stsmc-qp` with limits; `None`
    /// for the other laws), as handed to the solver: for solver benchmarks.
    pub fn qp(&self) -> Option<&qp::Qp> {
        match self.law.kind() {
            LawKind::Cmpc => self.qp.cmpc.qp(),
            LawKind::MpStsmcQp => self.qp.mp_stsmc.qp(),
            _ => None,
        }
    }

    /// The super-twisting integrator used in the last step (earth-frame acceleration).
    pub fn integrator(&self) -> Vec3 {
        self.z
    }

    /// `Settings::seq` of the settings adopted last (0: as configured).
    pub fn settings_seq(&self) -> u64 {
        self.settings_seq
    }

    /// What is being tracked now.
    pub fn reference_kind(&self) -> ReferenceKind {
        if self.hold.is_some() {
            ReferenceKind::Hold
        } else {
            self.active.kind()
        }
    }

    /// Forgets the integrator, the heading unwrap, the last thrust and the estimator's state
    /// (after a plant restart).
    pub fn reset(&mut self) {
        self.source.reset();
        self.z = Vec3::zeros();
        self.heading_offset = None;
        self.last = None;
        self.qp.cmpc.set_previous_thrust(&Vec3::zeros());
        self.qp.mp_stsmc.set_previous_thrust(&Vec3::zeros());
    }

    /// Advances the super-twisting integrator over the time since the last answered state:
    /// `z -= k2 dt sign(σ_last)`, with `dt` that time rounded to whole control periods (states
    /// come at ticks) and clamped to `0..=MAX_INTEGRATOR_PERIODS` periods; one period when every
    /// state is answered (lockstep, `asv sim`), more when the daemon skipped stale ones. Frozen
    /// (anti-windup) when the last thrust was clipped by the controller, the plant reports
    /// that it applied something else, or the plant is in estop.
    fn advance_integrator(&mut self, input: &ControlInput) {
        let (Some(t), Some(last)) = (self.law.twisting(), self.last) else {
            return;
        };
        let plant_saturated = input
            .tau_applied
            .is_some_and(|applied| !applied_as_sent(&applied, &last.tau));
        if last.saturated || plant_saturated || self.mode == MODE_ESTOP {
            return;
        }
        let periods = ((input.t_s - last.t_s) / self.ts_s)
            .round()
            .clamp(0.0, MAX_INTEGRATOR_PERIODS);
        let dt = periods * self.ts_s;
        self.z = Vec3::from_fn(|i, _| self.z[i] - t.k2[i] * dt * sign(last.sigma[i]));
    }

    /// Tells the controller the plant's mode (`VesselState::mode`) for the next steps. In hold
    /// ([`MODE_HOLD`]) it tracks the pose of the first state stepped in hold, with zero
    /// velocity; leaving hold resumes the active reference (a route continues where it
    /// paused; trajectories of plant time continue at the current time). In estop
    /// ([`MODE_ESTOP`]) the plant applies no thrust, so the integrator is frozen.
    pub fn set_mode(&mut self, mode: u32) {
        if mode != MODE_HOLD
            && let Some(h) = self.hold.take()
        {
            self.resume_since_s = Some(h.since_s);
        }
        self.mode = mode;
    }

    /// Adopts operator `settings` at the state `input`: law and gains switched **bumplessly**,
    /// the reference replaced if it changed. Nothing is reset.
    ///
    /// Bumpless: the new law, evaluated on `input`, commands the acceleration the old law
    /// commands there, so the next step's thrust is the one the old law would have sent. For a
    /// super-twisting law (`stsmc`, `mp-stsmc`) with `a = base(λ) - k_mp σ - k1 √|σ| sgn σ + z`,
    /// solving `a_new(σ_new, z) = a_old` gives `z = a_old - a_new(σ_new, 0)` (σ and the base
    /// term with the new λ). `sm-mpc` and `lmpc` have no state to initialise: their thrust is
    /// a function of the state alone, so switching to them is continuous only in the state
    /// (the thrust steps by the difference of the two laws' feedback, including the dropped
    /// integrator, the old law's disturbance estimate); their z is zero. lmpc gains are rebuilt
    /// only when its weights or horizon change. Before the first step there is no output to be
    /// continuous with, and the new law starts as configured (z = 0). The QP laws are their
    /// unconstrained forms here (`mp-stsmc-qp` is `mp-stsmc`, `cmpc` its first-move gains, like
    /// `lmpc`): where no limit binds that is the law; where one does, the new law answers
    /// `input` inside the limits and, with a rate limit, within one rate step of the last
    /// thrust sent, whichever law sent it.
    ///
    /// A changed reference takes effect from `input`: a route starts at `input`'s pose and
    /// time; the heading unwrap is recomputed against it.
    pub fn adopt(&mut self, settings: &Settings, input: &ControlInput) {
        let c = &settings.controller;
        let lambda = Vec3::from(c.lambda);
        let reuse_lmpc =
            c.law == LawKind::Lmpc && self.gains.law == LawKind::Lmpc && c.lmpc == self.gains.lmpc;
        let law = if reuse_lmpc {
            self.law
        } else {
            Law::from_config(c, self.ts_s, self.qp.cmpc.gains())
        };
        if law != self.law || lambda != self.lambda {
            if let Some(last) = self.last {
                if law.kind() != self.law.kind() {
                    // The rate limit runs from the thrust the old law sent.
                    self.qp.cmpc.set_previous_thrust(&last.tau);
                    self.qp.mp_stsmc.set_previous_thrust(&last.tau);
                }
                // The old law's integrator as its step on `input` would use it; the new law's
                // z then replaces it, and that step does not advance it again.
                self.advance_integrator(input);
                self.last = None;
                let tr = self.tracking(input, &self.peek(input.t_s));
                let (a_old, _) = self.law.acceleration(&self.lambda, &tr, &self.z);
                self.z = match law.twisting() {
                    Some(_) => a_old - law.acceleration(&lambda, &tr, &Vec3::zeros()).0,
                    None => Vec3::zeros(),
                };
            } else {
                self.z = Vec3::zeros();
            }
            self.law = law;
            self.lambda = lambda;
        }
        self.gains = *c;
        if settings.reference != self.requested {
            self.active = match &settings.reference {
                None => Active::Trajectory(self.configured),
                Some(ReferenceRequest::Paper) => {
                    Active::Trajectory(ReferenceConfig::paper().build())
                }
                Some(ReferenceRequest::Station { eta_d }) => {
                    Active::Trajectory(Reference::StationKeeping(StationKeeping {
                        eta_d: Vec3::from(*eta_d),
                    }))
                }
                Some(ReferenceRequest::Route(route)) => {
                    Active::Route(RouteFollower::new(route, input.eta, input.t_s))
                }
            };
            self.requested = settings.reference;
            self.heading_offset = None;
        }
        self.settings_seq = settings.seq;
    }

    /// Turns an earth-frame acceleration command into body thrust with the nominal model:
    /// `τ = M̂ (Rᵀ a - S(r) ν) + Ĉ(ν) ν + D̂(ν) ν`.
    pub fn thrust_for_acceleration(&self, psi: f64, nu: &Vec3, a_earth: &Vec3) -> Vec3 {
        let nu_dot = rotation(psi).transpose() * a_earth - skew_yaw(nu[2]) * nu;
        self.nominal.mass() * nu_dot + self.nominal.hydrodynamic_force(nu)
    }

    /// The reference at `t_s` as tracked (hold station or active reference, heading
    /// unwrapped), without advancing anything.
    fn peek(&self, t_s: f64) -> ReferenceSample {
        sample_tracked(self.hold.as_ref(), &self.active, self.heading_offset, t_s)
    }

    fn tracking(&self, input: &ControlInput, r: &ReferenceSample) -> Tracking {
        Tracking {
            error: input.eta - r.eta_d,
            e_dot: rotation(input.eta[2]) * input.nu - r.eta_d_dot,
            eta_d_ddot: r.eta_d_ddot,
        }
    }

    /// Advances the reference state to `input` (hold entry, heading unwrap, route legs) and
    /// returns the sample to track.
    fn advance_reference(&mut self, input: &ControlInput) -> ReferenceSample {
        if let Some(since) = self.resume_since_s.take()
            && let Active::Route(f) = &mut self.active
        {
            f.delay(input.t_s - since);
        }
        if self.mode == MODE_HOLD && self.hold.is_none() {
            // The hold station in the unwrapped heading frame, so it is the vessel's own pose.
            let offset = self.heading_offset.unwrap_or(0.0);
            let station = StationKeeping {
                eta_d: input.eta - Vec3::new(0.0, 0.0, offset),
            };
            self.hold = Some(Hold {
                station,
                since_s: input.t_s,
            });
        }
        if let Some(h) = &self.hold {
            let mut r = h.station.sample(input.t_s);
            r.eta_d[2] += self.heading_offset.unwrap_or(0.0);
            return r;
        }
        if let Active::Route(f) = &mut self.active {
            f.advance(input.t_s, &input.eta);
        }
        let mut r = self.active.sample(input.t_s);
        if self.wrap_heading {
            // Unwrapped once onto the vessel's branch, then tracked continuously (SPEC §2); the
            // shifted reference is the one reported, published and scored.
            let offset = *self
                .heading_offset
                .get_or_insert_with(|| heading_branch(input.eta[2] - r.eta_d[2]));
            r.eta_d[2] += offset;
        }
        r
    }

    /// The active route, if one is.
    pub fn route(&self) -> Option<&asv_shared::operator::Route> {
        match &self.active {
            Active::Route(f) => Some(f.route()),
            Active::Trajectory(_) => None,
        }
    }

    /// Progress of the active route at `input` (`None` unless a route is active).
    pub fn route_progress(&self, input: &ControlInput) -> Option<RouteProgress> {
        match &self.active {
            Active::Route(f) => Some(f.progress(input.t_s, &input.eta)),
            Active::Trajectory(_) => None,
        }
    }

    /// One control step at the controller period.
    pub fn step(&mut self, input: &ControlInput) -> ControlOutput {
        let reference = self.advance_reference(input);
        self.advance_integrator(input);
        let psi = input.eta[2];
        let tr = self.tracking(input, &reference);
        let z = self.z;
        let (a, sigma) = self.law.acceleration(&self.lambda, &tr, &z);
        let tau_unsaturated = self.thrust_for_acceleration(psi, &input.nu, &a);
        let constrained = match self.law {
            Law::Cmpc(_) => {
                let (hold, active, offset) =
                    (self.hold.as_ref(), &self.active, self.heading_offset);
                let preview = |t_s: f64| sample_tracked(hold, active, offset, t_s);
                Some(self.qp.cmpc.step(
                    &self.nominal,
                    &preview,
                    input,
                    &tr.error,
                    &tr.e_dot,
                    &tau_unsaturated,
                ))
            }
            Law::MpStsmcQp { k_mp, twisting } => {
                let map = ThrustMap::at(&self.nominal, psi, &input.nu);
                let base = tr.eta_d_ddot - self.lambda.component_mul(&tr.e_dot);
                let push = twisting.push(&sigma, &z);
                let qp = &mut self.qp.mp_stsmc;
                Some(qp.step(&map, k_mp, &sigma, &base, &push, &tau_unsaturated))
            }
            _ => None,
        };
        let QpMove {
            tau,
            saturated,
            freeze_integrator,
            stats: qp,
            ..
        } = constrained.unwrap_or_else(|| {
            let (tau, saturated) = match &self.limit {
                Some(l) => {
                    let t = Vec3::from_fn(|i, _| tau_unsaturated[i].clamp(-l[i], l[i]));
                    (t, t != tau_unsaturated)
                }
                None => (tau_unsaturated, false),
            };
            QpMove {
                tau,
                tau_unsaturated,
                saturated,
                freeze_integrator: saturated,
                stats: QpStats::default(),
            }
        });
        // The thrusters make what they can of τ; what they cannot counts as saturation, so the
        // super-twisting integrator is frozen then too (conditional integration).
        let (tau, saturated, freeze_integrator) = match self.allocator.as_mut() {
            None => (tau, saturated, freeze_integrator),
            Some(a) => match a.allocate(&tau, self.ts_s) {
                Ok(out) => {
                    let short = (out.achieved - tau).norm() > 1e-9 * (1.0 + tau.norm());
                    (out.achieved, saturated || short, freeze_integrator || short)
                }
                // Not finite: the laws' thrust always is; hold the thrusters' last.
                Err(_) => {
                    let held = a.previous_achieved();
                    (held, true, true)
                }
            },
        };
        self.last = Some(Answered {
            t_s: input.t_s,
            sigma,
            tau,
            saturated: freeze_integrator,
        });
        ControlOutput {
            tau,
            tau_unsaturated,
            error: tr.error,
            sigma,
            z,
            eta: input.eta,
            nu: input.nu,
            saturated,
            reference,
            kind: self.reference_kind(),
            route: self.route_progress(input),
            qp,
            qp_fallbacks: self.qp.cmpc.fallbacks() + self.qp.mp_stsmc.fallbacks(),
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
            settings_seq: self.settings_seq,
            qp_status: out.qp.status as u32,
            qp_iterations: out.qp.iterations,
            qp_solve_ns: out.qp.solve_ns,
            qp_fallbacks: out.qp_fallbacks,
            eta_est: out.eta.into(),
            nu_est: out.nu.into(),
            ..ThrustCommand::default()
        }
    }

    /// The reference message for `out`, answering state `seq` at plant time `t_s` (stamps left
    /// zero for the caller).
    pub fn reference_message(out: &ControlOutput, seq: u64, t_s: f64) -> ReferenceMsg {
        let route = out.route.unwrap_or_default();
        ReferenceMsg {
            seq,
            t: t_s,
            eta_d: out.reference.eta_d.into(),
            eta_d_dot: out.reference.eta_d_dot.into(),
            eta_d_ddot: out.reference.eta_d_ddot.into(),
            kind: out.kind as u32,
            route_leg: route.leg as u32,
            route_legs: route.legs as u32,
            route_done: u32::from(route.done),
            route_fraction: route.fraction,
            route_cross_track_m: route.cross_track_m,
            ..ReferenceMsg::default()
        }
    }
}

#[cfg(test)]
mod tests;
