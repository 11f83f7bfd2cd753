//! The two constrained laws of `docs/constrained-mpc.md`: `cmpc`, a linear MPC on the error
//! double integrator with the actuator limits as constraints, and `mp-stsmc-qp`, MP-STSMC whose
//! eq. 19 MPC part is solved subject to the same constraints. Both write their QP into a
//! [`Qp`] of fixed shape each step and fall back to the clipped unconstrained law when the
//! solve is not usable.

use asv_shared::config::{CmpcConfig, Config};
use asv_shared::model::{Mat3, Vec3, VesselModel, rotation, skew_yaw};
use asv_shared::reference::ReferenceSample;
use nalgebra::{DMatrix, Matrix2};

use crate::qp::{Qp, QpBudget, QpStats, QpStatus};
use crate::{ControlInput, LmpcGains, infinite_horizon_cost};

/// The nominal-model map of SPEC §3 at one state, written out as the affine map it is in the
/// earth-frame acceleration: `τ = A a + c`, `A = M̂ Rᵀ(ψ)`, `c = Ĉ(ν)ν + D̂(ν)ν - M̂ S(r) ν`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustMap {
    pub a: Mat3,
    pub c: Vec3,
    // The factors, to evaluate the map in the operation order of
    // `Controller::thrust_for_acceleration` (identical results without limits).
    mass: Mat3,
    r_t: Mat3,
    s_nu: Vec3,
    hydro: Vec3,
}

impl ThrustMap {
    /// The map of `nominal` at heading `psi` and body velocity `nu`.
    pub fn at(nominal: &VesselModel, psi: f64, nu: &Vec3) -> Self {
        let mass = *nominal.mass();
        let r_t = rotation(psi).transpose();
        let s_nu = skew_yaw(nu[2]) * nu;
        let hydro = nominal.hydrodynamic_force(nu);
        Self {
            a: mass * r_t,
            c: hydro - mass * s_nu,
            mass,
            r_t,
            s_nu,
            hydro,
        }
    }

    /// A map of ones, zero elsewhere: writing rows with it marks the constraint matrix's
    /// structural nonzeros.
    fn pattern() -> Self {
        Self {
            a: Mat3::repeat(1.0),
            c: Vec3::zeros(),
            mass: Mat3::zeros(),
            r_t: Mat3::zeros(),
            s_nu: Vec3::zeros(),
            hydro: Vec3::zeros(),
        }
    }

    /// Body thrust for the earth-frame acceleration `a_earth`.
    pub fn thrust(&self, a_earth: &Vec3) -> Vec3 {
        self.mass * (self.r_t * a_earth - self.s_nu) + self.hydro
    }
}

/// The actuator limits the QP laws honour (`actuator.thrust_limit`, `actuator.rate_limit`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// |τᵢ| ≤ thrustᵢ.
    pub thrust: Option<Vec3>,
    /// |τᵢ[k] - τᵢ[k-1]| ≤ rateᵢ Ts (per second).
    pub rate: Option<Vec3>,
}

impl Limits {
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            thrust: cfg.actuator.thrust_limit.map(Vec3::from),
            rate: cfg.actuator.rate_limit.map(Vec3::from),
        }
    }

    /// Constraint rows per move: two per component and limit.
    fn rows_per_move(&self) -> usize {
        6 * (usize::from(self.thrust.is_some()) + usize::from(self.rate.is_some()))
    }

    /// The box `[lo, hi]` the thrust may take this step, after `prev` over one period `ts`.
    pub fn bounds(&self, prev: &Vec3, ts: f64) -> (Vec3, Vec3) {
        let t = self.thrust.unwrap_or(Vec3::repeat(f64::INFINITY));
        let r = self.rate.map_or(Vec3::repeat(f64::INFINITY), |l| l * ts);
        let lo = Vec3::from_fn(|i, _| (-t[i]).max(prev[i] - r[i]));
        let hi = Vec3::from_fn(|i, _| t[i].min(prev[i] + r[i]));
        (lo, hi)
    }
}

/// What a QP law applies in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QpMove {
    /// Body thrust, inside the limits.
    pub tau: Vec3,
    /// The unconstrained law's thrust (what clipping would have started from).
    pub tau_unsaturated: Vec3,
    /// A thrust or rate constraint is active (or the fallback clipped).
    pub saturated: bool,
    /// The super-twisting integrator must not move this step (anti-windup).
    pub freeze_integrator: bool,
    pub stats: QpStats,
}

/// Rows `|A_τ (Σ sₖ u_{bₖ}) + c| ≤ w` of one move, normalised by `w`: two per thrust component.
struct MoveRows<'a> {
    /// `(block, matrix)` of each acceleration block in the row: the thrust is
    /// `Σ matrix · u_block + c`.
    terms: &'a [(usize, Mat3)],
    /// The thrust's constant part.
    c: Vec3,
    /// The half-width of the allowed interval.
    w: Vec3,
}

/// The part both QP laws share: the limits, the solver, the constraint matrix being written,
/// the previous thrust (for the rate limit) and the count of fallbacks.
#[derive(Debug, Clone)]
struct Constrained {
    limits: Limits,
    ts_s: f64,
    blocks: usize,
    /// `None` without limits: the unconstrained optimum is the answer.
    qp: Option<Qp>,
    a: DMatrix<f64>,
    prev_tau: Vec3,
    fallbacks: u64,
}

impl Constrained {
    /// `blocks` acceleration blocks (three variables each) with the cost `p` over them.
    /// `timed`: the solve is also bounded by the time budget (the real-time daemon only).
    fn new(
        cfg: &Config,
        timed: bool,
        p: DMatrix<f64>,
        blocks: usize,
        write: impl Fn(&mut Self),
    ) -> Self {
        let limits = Limits::from_config(cfg);
        let rows = limits.rows_per_move() * blocks;
        let mut this = Self {
            limits,
            ts_s: cfg.control_period_s(),
            blocks,
            qp: None,
            a: DMatrix::zeros(rows, 3 * blocks),
            prev_tau: Vec3::zeros(),
            fallbacks: 0,
        };
        if rows > 0 {
            // The pattern: every entry the law's row writer touches, found by writing once with
            // a map of ones.
            write(&mut this);
            let a = std::mem::replace(&mut this.a, DMatrix::zeros(rows, 3 * blocks));
            let budget = cmpc_budget(cfg, timed);
            this.qp = Qp::new(&p, rows, |r, col| a[(r, col)] != 0.0, budget).ok();
        }
        this
    }

    /// Writes `rows` of one move at `row` (of `self.a` and the QP's `b`).
    fn write(&mut self, row: usize, rows: &MoveRows<'_>) {
        let b = self.qp.as_mut().map(Qp::b_mut);
        let mut scratch = [0.0; 6];
        let b = match b {
            Some(b) => &mut b[row..row + 6],
            None => &mut scratch[..],
        };
        for i in 0..3 {
            for (block, m) in rows.terms {
                let block = *block;
                for j in 0..3 {
                    let v = m[(i, j)] / rows.w[i];
                    self.a[(row + 2 * i, j * self.blocks + block)] = v;
                    self.a[(row + 2 * i + 1, j * self.blocks + block)] = -v;
                }
            }
            b[2 * i] = 1.0 - rows.c[i] / rows.w[i];
            b[2 * i + 1] = 1.0 + rows.c[i] / rows.w[i];
        }
    }

    /// Solves the written QP; `Unconstrained` without limits.
    fn solve(&mut self) -> QpStats {
        match &mut self.qp {
            Some(qp) => {
                qp.set_a(&self.a);
                qp.solve()
            }
            None if self.limits.rows_per_move() == 0 => QpStats {
                status: QpStatus::Unconstrained,
                ..QpStats::default()
            },
            None => QpStats {
                status: QpStatus::Failed,
                ..QpStats::default()
            },
        }
    }

    /// The acceleration of axis `j` in the solution's first block.
    fn first_move(&self, j: usize) -> f64 {
        self.qp.as_ref().map_or(0.0, |qp| qp.x()[j * self.blocks])
    }

    /// The thrust of the solved first move added to `offset` (earth-frame acceleration), if the
    /// solve succeeded.
    fn solved_thrust(&self, stats: &QpStats, map: &ThrustMap, offset: &Vec3) -> Option<Vec3> {
        matches!(stats.status, QpStatus::Solved | QpStatus::AlmostSolved).then(|| {
            let first = Vec3::from_fn(|j, _| self.first_move(j));
            map.thrust(&(offset + first))
        })
    }

    /// Ends a step: `tau` (the constrained thrust when `solved`, else the unconstrained one) is
    /// clipped into this step's box, remembered for the rate limit and returned with whether a
    /// bound is active.
    fn finish(&mut self, tau: Vec3, stats: &QpStats) -> (Vec3, bool) {
        let (lo, hi) = self.limits.bounds(&self.prev_tau, self.ts_s);
        let clipped = Vec3::from_fn(|i, _| tau[i].clamp(lo[i], hi[i]));
        // Active: on a bound within a small fraction of the box (the solver's tolerance).
        let active = (0..3).any(|i| {
            let tol = 1e-6 * (hi[i] - lo[i]).clamp(1e-9, 1e6);
            clipped[i] <= lo[i] + tol || clipped[i] >= hi[i] - tol
        });
        if !stats.status.usable() {
            self.fallbacks += 1;
        }
        self.prev_tau = clipped;
        (clipped, active)
    }
}

/// The solver budget of `controller.cmpc`: the iteration cap, and the time budget only when
/// `timed` (otherwise a solve's outcome would depend on the machine's load).
pub(crate) fn cmpc_budget(cfg: &Config, timed: bool) -> QpBudget {
    let c = &cfg.controller.cmpc;
    QpBudget {
        max_iter: c.max_iter,
        time_budget_s: if timed {
            c.time_budget_used_s(cfg.control_period_s())
        } else {
            f64::INFINITY
        },
        tolerance: c.tolerance,
    }
}

/// `controller.cmpc.axis_weight` scaled to a largest weight of 1.
fn axis_weights(cfg: &Config) -> Vec3 {
    let w = Vec3::from(cfg.controller.cmpc.axis_weight);
    w / w.max()
}

/// The condensed per-axis error double integrator with move blocking.
#[derive(Debug, Clone, PartialEq)]
pub struct Condensed {
    /// `H` (blocks × blocks) and `F` (blocks × 2) with `J = ½ uᵀ H u + (F s₀)ᵀ u + const`,
    /// both scaled so that `H`'s largest diagonal entry is 1.
    pub h: DMatrix<f64>,
    pub f: DMatrix<f64>,
    /// `G_b` (2 × blocks) of each block start: `s = Φ s₀ + G_b u` at the start of block b.
    pub starts: Vec<DMatrix<f64>>,
}

/// The weights of the condensed cost: per step `q e² + qd ė² + r_w w²`, and optionally the
/// terminal cost-to-go `s_Nᵀ P s_N` (`P` including the last step's state weight).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights {
    pub q: f64,
    pub qd: f64,
    pub r_w: f64,
    pub terminal: Option<Matrix2<f64>>,
}

impl CostWeights {
    /// The weights of `controller.cmpc` at the control period `ts`: the terminal cost, when
    /// `terminal_cost` is on, is the infinite-horizon Riccati solution of the unblocked double
    /// integrator with the same stage weights.
    pub fn from_config(c: &CmpcConfig, ts: f64) -> Self {
        Self {
            q: c.q,
            qd: c.qd,
            r_w: c.r_w,
            terminal: c
                .terminal_cost
                .then(|| infinite_horizon_cost(ts, c.q, c.qd, c.r_w)),
        }
    }
}

/// The condensed cost of `steps` steps at `ts` in blocks of `block_steps` with the weights `w`.
pub fn condensed_cost(ts: f64, steps: usize, block_steps: usize, w: &CostWeights) -> Condensed {
    let blocks = steps.div_ceil(block_steps);
    let q_m = Matrix2::new(w.q, 0.0, 0.0, w.qd);
    let mut h = DMatrix::<f64>::zeros(blocks, blocks);
    let mut f = DMatrix::<f64>::zeros(blocks, 2);
    // Column b of G_k: the effect of block b on s_k = [e, ė] after k steps.
    let mut g = DMatrix::<f64>::zeros(2, blocks);
    let mut starts = vec![g.clone()];
    for k in 1..=steps {
        // s_k = A s_{k-1} + B w_{k-1}: advance G by one step and add the input of step k-1.
        for b in 0..blocks {
            let (e, v) = (g[(0, b)], g[(1, b)]);
            g[(0, b)] = e + ts * v;
        }
        let b_in = (k - 1) / block_steps;
        g[(0, b_in)] += ts * ts / 2.0;
        g[(1, b_in)] += ts;
        // The last step's state weight is P's when there is a terminal cost.
        let weight = match w.terminal {
            Some(p) if k == steps => p,
            _ => q_m,
        };
        let phi = Matrix2::new(1.0, k as f64 * ts, 0.0, 1.0);
        let qg = weight * &g;
        h += g.transpose() * &qg;
        f += qg.transpose() * phi;
        h[(b_in, b_in)] += w.r_w;
        if k % block_steps == 0 && starts.len() < blocks {
            starts.push(g.clone());
        }
    }
    let scale = (0..blocks).map(|b| h[(b, b)]).fold(0.0, f64::max);
    Condensed {
        h: h / scale,
        f: f / scale,
        starts,
    }
}

/// The constrained linear MPC (`cmpc`).
#[derive(Debug, Clone)]
pub struct Cmpc {
    core: Constrained,
    block_steps: usize,
    f: DMatrix<f64>,
    starts: Vec<DMatrix<f64>>,
    /// `controller.cmpc.axis_weight`, largest 1.
    axis_w: Vec3,
    /// The reference acceleration at the start of each block (this step's).
    acc_d: Vec<Vec3>,
    /// The nominal-model map at the start of each block, along the predicted trajectory.
    maps: Vec<ThrustMap>,
    /// The last usable solution (zero after a fallback): the predicted trajectory.
    u_prev: Vec<f64>,
    /// The unconstrained first move, `w₀ = -kp e - kd ė` (the fallback and `tau_unsaturated`).
    kp: f64,
    kd: f64,
}

impl Cmpc {
    /// `timed`: solves bounded by the time budget too (see [`crate::Controller::real_time`]).
    pub fn new(cfg: &Config, timed: bool) -> Self {
        let c = &cfg.controller.cmpc;
        let ts = cfg.control_period_s();
        let (steps, block_steps) = c.steps(ts);
        let weights = CostWeights::from_config(c, ts);
        let Condensed { h, f, starts } = condensed_cost(ts, steps, block_steps, &weights);
        let blocks = h.nrows();
        let k = h
            .clone()
            .cholesky()
            .map(|ch| ch.solve(&f))
            .unwrap_or_else(|| DMatrix::zeros(blocks, 2));
        let axis_w = axis_weights(cfg);
        let p = DMatrix::from_fn(3 * blocks, 3 * blocks, |r, col| {
            if r / blocks == col / blocks {
                axis_w[r / blocks] * h[(r % blocks, col % blocks)]
            } else {
                0.0
            }
        });
        let zero_acc = vec![Vec3::zeros(); blocks];
        let ones = vec![ThrustMap::pattern(); blocks];
        let core = Constrained::new(cfg, timed, p, blocks, |core| {
            Self::write_rows(core, block_steps, &ones, &zero_acc);
        });
        Self {
            core,
            block_steps,
            f,
            starts,
            acc_d: zero_acc,
            maps: ones,
            u_prev: vec![0.0; 3 * blocks],
            axis_w,
            kp: k[(0, 0)],
            kd: k[(0, 1)],
        }
    }

    /// Number of acceleration blocks.
    pub fn blocks(&self) -> usize {
        self.core.blocks
    }

    /// The unconstrained first-move gains: `a = η̈_d - kp e - kd ė`.
    pub fn gains(&self) -> LmpcGains {
        LmpcGains {
            kp: self.kp,
            kd: self.kd,
        }
    }

    pub fn fallbacks(&self) -> u64 {
        self.core.fallbacks
    }

    /// The QP of the last step (`None` without limits: no QP is formed).
    pub fn qp(&self) -> Option<&Qp> {
        self.core.qp.as_ref()
    }

    /// The thrust the rate limit runs from (the last one sent; zero after a restart).
    pub fn set_previous_thrust(&mut self, tau: &Vec3) {
        self.core.prev_tau = *tau;
    }

    /// The thrust and rate rows of every block; `maps[b]` is the nominal-model map and
    /// `acc_d[b]` the reference acceleration at the start of block b.
    fn write_rows(core: &mut Constrained, block_steps: usize, maps: &[ThrustMap], acc_d: &[Vec3]) {
        let per_move = core.limits.rows_per_move();
        let ts = core.ts_s;
        let mut row = 0;
        // The thrust of block b at zero error acceleration.
        let c_of = |b: usize| maps[b].a * acc_d[b] + maps[b].c;
        for b in 0..core.blocks {
            let (a, c) = (maps[b].a, c_of(b));
            if let Some(l) = core.limits.thrust {
                let rows = MoveRows {
                    terms: &[(b, a)],
                    c,
                    w: l,
                };
                core.write(row, &rows);
                row += 6;
            }
            if let Some(r) = core.limits.rate {
                let rows = if b == 0 {
                    MoveRows {
                        terms: &[(0, a)],
                        c: c - core.prev_tau,
                        w: r * ts,
                    }
                } else {
                    MoveRows {
                        terms: &[(b, a), (b - 1, -maps[b - 1].a)],
                        c: c - c_of(b - 1),
                        w: r * (ts * block_steps as f64),
                    }
                };
                core.write(row, &rows);
                row += 6;
            }
            debug_assert_eq!(row, (b + 1) * per_move);
        }
    }

    /// The maps and reference accelerations of the block starts: block 0 at `input`, block b
    /// on the reference at its start time plus the error the last solution predicted there
    /// (heading ψ_d + e_ψ for `A(ψ)`, velocity η̇_d + ė for `c(ν)`).
    fn predict(
        &mut self,
        nominal: &VesselModel,
        preview: &impl Fn(f64) -> ReferenceSample,
        input: &ControlInput,
        e: &Vec3,
        e_dot: &Vec3,
    ) {
        let blocks = self.core.blocks;
        let dt_block = self.block_steps as f64 * self.core.ts_s;
        let u = &self.u_prev;
        for b in 0..blocks {
            let t_b = b as f64 * dt_block;
            let r = preview(input.t_s + t_b);
            self.acc_d[b] = r.eta_d_ddot;
            self.maps[b] = if b == 0 {
                ThrustMap::at(nominal, input.eta[2], &input.nu)
            } else {
                let g = &self.starts[b];
                let planned = |j: usize, row: usize| -> f64 {
                    (0..blocks).map(|c| g[(row, c)] * u[j * blocks + c]).sum()
                };
                let e_b = Vec3::from_fn(|j, _| e[j] + t_b * e_dot[j] + planned(j, 0));
                let e_dot_b = Vec3::from_fn(|j, _| e_dot[j] + planned(j, 1));
                let psi_b = r.eta_d[2] + e_b[2];
                let nu_b = rotation(psi_b).transpose() * (r.eta_d_dot + e_dot_b);
                ThrustMap::at(nominal, psi_b, &nu_b)
            };
        }
    }

    /// One step on `input` with the errors `e`, `ė` (earth frame); `preview(t)` is the
    /// reference tracked at plant time t, `tau_free` the unconstrained first move's thrust.
    pub fn step(
        &mut self,
        nominal: &VesselModel,
        preview: &impl Fn(f64) -> ReferenceSample,
        input: &ControlInput,
        e: &Vec3,
        e_dot: &Vec3,
        tau_free: &Vec3,
    ) -> QpMove {
        let blocks = self.core.blocks;
        if self.core.qp.is_some() {
            self.predict(nominal, preview, input, e, e_dot);
        }
        let acc_d = &self.acc_d;
        if let Some(qp) = &mut self.core.qp {
            let q = qp.q_mut();
            for j in 0..3 {
                for b in 0..blocks {
                    q[j * blocks + b] =
                        self.axis_w[j] * (self.f[(b, 0)] * e[j] + self.f[(b, 1)] * e_dot[j]);
                }
            }
        }
        Self::write_rows(&mut self.core, self.block_steps, &self.maps, acc_d);
        let (acc_d0, map) = (acc_d[0], self.maps[0]);
        let stats = self.core.solve();
        match (&self.core.qp, stats.status.usable()) {
            (Some(qp), true) => self.u_prev.copy_from_slice(qp.x()),
            _ => self.u_prev.fill(0.0),
        }
        let tau_unsaturated = *tau_free;
        let tau = self
            .core
            .solved_thrust(&stats, &map, &acc_d0)
            .unwrap_or(tau_unsaturated);
        let (tau, active) = self.core.finish(tau, &stats);
        QpMove {
            tau,
            tau_unsaturated,
            saturated: active,
            freeze_integrator: true,
            stats,
        }
    }
}

/// MP-STSMC with its eq. 19 MPC part solved under the limits (`mp-stsmc-qp`).
#[derive(Debug, Clone)]
pub struct MpStsmcQp {
    core: Constrained,
    /// The step's cost matrix (the metric), written before each solve.
    p: DMatrix<f64>,
    /// `diag(1, 1, √heading_weight)`.
    heading_scale: Mat3,
}

impl MpStsmcQp {
    /// `timed`: solves bounded by the time budget too (see [`crate::Controller::real_time`]).
    pub fn new(cfg: &Config, timed: bool) -> Self {
        let p = DMatrix::identity(3, 3);
        let core = Constrained::new(cfg, timed, p.clone(), 1, |core| {
            Self::write_rows(core, &Mat3::repeat(1.0), &Vec3::zeros());
        });
        let w = cfg.controller.cmpc.mp_stsmc_qp_heading_weight;
        let heading_scale = Mat3::from_diagonal(&Vec3::new(1.0, 1.0, w.sqrt()));
        Self {
            core,
            p,
            heading_scale,
        }
    }

    pub fn fallbacks(&self) -> u64 {
        self.core.fallbacks
    }

    /// The QP of the last step (`None` without limits: no QP is formed).
    pub fn qp(&self) -> Option<&Qp> {
        self.core.qp.as_ref()
    }

    /// The thrust the rate limit runs from (the last one sent; zero after a restart).
    pub fn set_previous_thrust(&mut self, tau: &Vec3) {
        self.core.prev_tau = *tau;
    }

    /// Rows of the one move; `c` is the thrust at `v = 0`.
    fn write_rows(core: &mut Constrained, map_a: &Mat3, c: &Vec3) {
        let mut row = 0;
        if let Some(l) = core.limits.thrust {
            let rows = MoveRows {
                terms: &[(0, *map_a)],
                c: *c,
                w: l,
            };
            core.write(row, &rows);
            row += 6;
        }
        if let Some(r) = core.limits.rate {
            let rows = MoveRows {
                terms: &[(0, *map_a)],
                c: c - core.prev_tau,
                w: r * core.ts_s,
            };
            core.write(row, &rows);
        }
    }

    /// One step. `base = η̈_d - λ ė`; `twisting` the super-twisting acceleration
    /// `-k1 √|σ| sign σ + z`; `tau_free` MP-STSMC's own thrust, `A (base - k_mp σ + twisting)
    /// + c`. When `tau_free` is inside this step's box it is the answer (the QP below is a
    /// projection of it, and a feasible point is its own projection): no solve, status
    /// `unconstrained`. Otherwise the eq. 19 part `v` minimises `½ (v + k_mp σ)ᵀ G (v + k_mp σ)`
    /// (its unconstrained optimum is eq. 19's; `G` the step's metric) with the limits on the
    /// whole thrust `A (base + twisting + v) + c`, and the integrator is frozen.
    pub fn step(
        &mut self,
        map: &ThrustMap,
        k_mp: f64,
        sigma: &Vec3,
        base: &Vec3,
        twisting: &Vec3,
        tau_free: &Vec3,
    ) -> QpMove {
        let free = *tau_free;
        let (lo, hi) = self.core.limits.bounds(&self.core.prev_tau, self.core.ts_s);
        let feasible = (0..3).all(|i| lo[i] <= free[i] && free[i] <= hi[i]);
        if feasible {
            let stats = QpStats {
                status: QpStatus::Unconstrained,
                ..QpStats::default()
            };
            let (tau, _) = self.core.finish(free, &stats);
            return QpMove {
                tau,
                tau_unsaturated: free,
                saturated: false,
                freeze_integrator: false,
                stats,
            };
        }
        if let Some(qp) = &mut self.core.qp {
            // The metric: the nominal inertia's in thrust space, δτᵀ M̂⁻¹ δτ = δaᵀ R M̂ Rᵀ δa
            // (Gauss's least constraint; scaled to a largest diagonal of 1), its heading row and
            // column weighted by `controller.cmpc.mp_stsmc_qp_heading_weight`.
            let g = map.r_t.transpose() * map.mass * map.r_t;
            let g = self.heading_scale * (g / g.diagonal().max()) * self.heading_scale;
            self.p.copy_from(&g);
            qp.set_p(&self.p);
            let q = g * (k_mp * sigma);
            qp.q_mut().copy_from_slice(q.as_slice());
        }
        let offset = base + twisting;
        Self::write_rows(&mut self.core, &map.a, &map.thrust(&offset));
        let stats = self.core.solve();
        // Unsolved: the clipped MP-STSMC (`finish` clips).
        let tau = self
            .core
            .solved_thrust(&stats, map, &offset)
            .unwrap_or(free);
        let (tau, _) = self.core.finish(tau, &stats);
        QpMove {
            tau,
            tau_unsaturated: free,
            saturated: true,
            freeze_integrator: true,
            stats,
        }
    }
}

#[cfg(test)]
mod tests;
