//! One convex quadratic program of fixed shape, `min ½ xᵀ P x + qᵀ x` subject to `A x ≤ b`
//! (every row a half-space), solved by Clarabel's interior-point method.
//!
//! The shape (`n` variables, `m` rows, the structural nonzeros of `A`, the constant `P`) is fixed
//! at construction, where everything is allocated. Each control step the law writes `q`, the
//! values of `A` and `b` in place ([`Qp::q_mut`], [`Qp::set_a`], [`Qp::b_mut`]) and calls
//! [`Qp::solve`], which hands them to the solver without rebuilding it. The outcome is a status,
//! not an error ([`QpStatus`]): a law falls back when it is anything but solved.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

/// How a step's QP ended, as carried in `ThrustCommand::qp_status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u32)]
pub enum QpStatus {
    /// The law solves no QP (the four unconstrained laws).
    #[default]
    None = 0,
    /// Solved to the configured tolerance.
    Solved = 1,
    /// Solved to the solver's reduced tolerance; used.
    AlmostSolved = 2,
    /// The iteration cap ran out: the step fell back.
    MaxIterations = 3,
    /// The time budget ran out: the step fell back.
    MaxTime = 4,
    /// The solver found the constraints infeasible: the step fell back.
    Infeasible = 5,
    /// Numerical trouble or no progress: the step fell back.
    Failed = 6,
    /// No limit binds the closed form: no thrust or rate limit is configured, or
    /// (`mp-stsmc-qp`) the unconstrained law's thrust is inside them, so it is the optimum.
    Unconstrained = 7,
}

impl QpStatus {
    /// Every status, in id order.
    pub const ALL: [QpStatus; 8] = [
        Self::None,
        Self::Solved,
        Self::AlmostSolved,
        Self::MaxIterations,
        Self::MaxTime,
        Self::Infeasible,
        Self::Failed,
        Self::Unconstrained,
    ];

    /// The status with id `v`, if any.
    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u32 == v)
    }

    /// The name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Solved => "solved",
            Self::AlmostSolved => "almost-solved",
            Self::MaxIterations => "max-iterations",
            Self::MaxTime => "max-time",
            Self::Infeasible => "infeasible",
            Self::Failed => "failed",
            Self::Unconstrained => "unconstrained",
        }
    }

    /// Whether the solution may be applied.
    pub fn usable(self) -> bool {
        matches!(
            self,
            Self::Solved | Self::AlmostSolved | Self::Unconstrained
        )
    }

    fn from_solver(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Solved => Self::Solved,
            SolverStatus::AlmostSolved => Self::AlmostSolved,
            SolverStatus::MaxIterations => Self::MaxIterations,
            SolverStatus::MaxTime => Self::MaxTime,
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => Self::Infeasible,
            _ => Self::Failed,
        }
    }
}

/// The statistics of one step's solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QpStats {
    pub status: QpStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Solver wall time (ns), as the solver measured it.
    pub solve_ns: u64,
}

/// The solver budget and tolerances (from `controller.cmpc`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpBudget {
    pub max_iter: u32,
    pub time_budget_s: f64,
    pub tolerance: f64,
}

/// Why a QP could not be set up (an inconsistent shape: a bug of the law, not of the input).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("QP setup failed: {0}")]
pub struct QpSetupError(String);

/// A QP of fixed shape with its solver.
pub struct Qp {
    solver: DefaultSolver<f64>,
    /// `(row, column)` of each stored entry of `A`, in the solver's (column-major) order.
    a_entries: Vec<(usize, usize)>,
    a_values: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    /// The upper triangle of `P`, column by column (the solver's order), and whether it
    /// changed since the last solve.
    p_values: Vec<f64>,
    p_changed: bool,
    /// Kept to rebuild the solver for [`Clone`].
    p: DMatrix<f64>,
    budget: QpBudget,
}

impl std::fmt::Debug for Qp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Qp")
            .field("n", &self.q.len())
            .field("m", &self.b.len())
            .field("a_nonzeros", &self.a_entries.len())
            .field("budget", &self.budget)
            .finish()
    }
}

impl Clone for Qp {
    fn clone(&self) -> Self {
        let mut copy = Self::build(&self.p, self.a_entries.clone(), self.b.len(), self.budget)
            .unwrap_or_else(|e| unreachable!("this shape was set up before: {e}"));
        copy.a_values.copy_from_slice(&self.a_values);
        copy.q.copy_from_slice(&self.q);
        copy.b.copy_from_slice(&self.b);
        copy
    }
}

impl Qp {
    /// A QP with the constant cost matrix `p` (symmetric positive definite, `n × n`), `m` rows,
    /// and `A`'s structural nonzeros where `pattern(row, column)` holds. `A`, `b` and `q` start
    /// at zero.
    pub fn new(
        p: &DMatrix<f64>,
        m: usize,
        pattern: impl Fn(usize, usize) -> bool,
        budget: QpBudget,
    ) -> Result<Self, QpSetupError> {
        let n = p.ncols();
        let entries = (0..n)
            .flat_map(|c| (0..m).map(move |r| (r, c)))
            .filter(|&(r, c)| pattern(r, c))
            .collect();
        Self::build(p, entries, m, budget)
    }

    fn build(
        p: &DMatrix<f64>,
        a_entries: Vec<(usize, usize)>,
        m: usize,
        budget: QpBudget,
    ) -> Result<Self, QpSetupError> {
        let n = p.ncols();
        if p.nrows() != n || n == 0 || m == 0 {
            return Err(QpSetupError(format!(
                "P is {}×{n} with {m} constraint rows",
                p.nrows()
            )));
        }
        // P: its upper triangle, column by column, every entry stored (so that it can change).
        let (mut colptr, mut rowval) = (vec![0], Vec::new());
        for c in 0..n {
            rowval.extend(0..=c);
            colptr.push(rowval.len());
        }
        let p_values = upper_triangle(p);
        let p_csc = CscMatrix::new(n, n, colptr, rowval, p_values.clone());
        // A: the pattern with ones, so that no entry is structurally zero.
        let mut colptr = vec![0; n + 1];
        for &(_, c) in &a_entries {
            colptr[c + 1] += 1;
        }
        for c in 0..n {
            colptr[c + 1] += colptr[c];
        }
        let rowval = a_entries.iter().map(|&(r, _)| r).collect();
        let a_csc = CscMatrix::new(m, n, colptr, rowval, vec![1.0; a_entries.len()]);
        let settings = DefaultSettings {
            max_iter: budget.max_iter,
            time_limit: budget.time_budget_s,
            verbose: false,
            tol_gap_abs: budget.tolerance,
            tol_gap_rel: budget.tolerance,
            tol_feas: budget.tolerance,
            // Data changes every step: no presolve or dropped zeros (both forbid updates), and
            // no equilibration computed from the setup data (the law scales its rows).
            presolve_enable: false,
            input_sparse_dropzeros: false,
            equilibrate_enable: false,
            max_threads: 1,
            ..DefaultSettings::default()
        };
        let q = vec![0.0; n];
        let b = vec![1.0; m];
        let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(m)];
        let solver = DefaultSolver::new(&p_csc, &q, &a_csc, &b, &cones, settings)
            .map_err(|e| QpSetupError(e.to_string()))?;
        Ok(Self {
            solver,
            a_values: vec![0.0; a_entries.len()],
            a_entries,
            q,
            b,
            p_values,
            p_changed: false,
            p: p.clone(),
            budget,
        })
    }

    /// Replaces the cost matrix `P` (symmetric positive definite, `n × n`; only its upper
    /// triangle is read) for the next solves.
    pub fn set_p(&mut self, p: &DMatrix<f64>) {
        let n = self.n();
        let mut k = 0;
        for c in 0..n {
            for r in 0..=c {
                self.p_values[k] = p[(r, c)];
                self.p[(r, c)] = p[(r, c)];
                self.p[(c, r)] = p[(r, c)];
                k += 1;
            }
        }
        self.p_changed = true;
    }

    /// Variables.
    pub fn n(&self) -> usize {
        self.q.len()
    }

    /// The linear cost, written by the law each step.
    pub fn q_mut(&mut self) -> &mut [f64] {
        &mut self.q
    }

    /// The right-hand sides of `A x ≤ b`, written by the law each step.
    pub fn b_mut(&mut self) -> &mut [f64] {
        &mut self.b
    }

    /// Copies `A` from `dense` (`m × n`); entries outside the pattern are ignored.
    pub fn set_a(&mut self, dense: &DMatrix<f64>) {
        for (v, &(r, c)) in self.a_values.iter_mut().zip(&self.a_entries) {
            *v = dense[(r, c)];
        }
    }

    /// Solves with the data as written; the solution is [`Qp::x`] when the status is usable.
    pub fn solve(&mut self) -> QpStats {
        let p_updated = if std::mem::take(&mut self.p_changed) {
            self.solver.update_P(&self.p_values)
        } else {
            Ok(())
        };
        let updated = p_updated
            .and_then(|()| self.solver.update_A(&self.a_values))
            .and_then(|()| self.solver.update_q(&self.q))
            .and_then(|()| self.solver.update_b(&self.b));
        if updated.is_err() {
            return QpStats {
                status: QpStatus::Failed,
                ..QpStats::default()
            };
        }
        // Clarabel 0.11 reports a solve's time, and checks it against `time_limit`, as the sum
        // of its root timers; it resets only "solve" before a solve, so the setup and every
        // earlier solve's "post-process" would count too (the real-time daemon's solves ran
        // out of time at iteration 0 after a few thousand steps). Forget them first (no
        // allocation: both entries exist, their sub-timer tables are empty).
        if let Some(timers) = self.solver.timers.as_mut() {
            timers.reset_timer("setup");
            timers.reset_timer("post-process");
        }
        self.solver.solve();
        let s = &self.solver.solution;
        let finite = s.x.iter().all(|x| x.is_finite());
        QpStats {
            status: match QpStatus::from_solver(s.status) {
                st if st.usable() && !finite => QpStatus::Failed,
                st => st,
            },
            iterations: s.iterations,
            solve_ns: (s.solve_time * 1e9) as u64,
        }
    }

    /// The last solution.
    pub fn x(&self) -> &[f64] {
        &self.solver.solution.x
    }

    /// A dense copy of the problem as written (what the last [`Qp::solve`] solved, if the law
    /// has not written since). Allocates: for benchmarks and tests, not the control step.
    pub fn snapshot(&self) -> QpSnapshot {
        let (n, m) = (self.q.len(), self.b.len());
        let mut a = DMatrix::zeros(m, n);
        for (&v, &(r, c)) in self.a_values.iter().zip(&self.a_entries) {
            a[(r, c)] = v;
        }
        QpSnapshot {
            p_upper: DMatrix::from_fn(n, n, |r, c| if r <= c { self.p[(r, c)] } else { 0.0 }),
            q: DVector::from_column_slice(&self.q),
            a,
            a_pattern: self.a_entries.clone(),
            b: DVector::from_column_slice(&self.b),
        }
    }
}

/// One QP `min ½ xᵀ P x + qᵀ x` subject to `A x ≤ b`, copied out of a [`Qp`].
#[derive(Debug, Clone, PartialEq)]
pub struct QpSnapshot {
    /// P's upper triangle (`n × n`, zero below the diagonal), as the solver is given it.
    pub p_upper: DMatrix<f64>,
    pub q: DVector<f64>,
    /// `m × n`, zero outside the pattern.
    pub a: DMatrix<f64>,
    /// `(row, column)` of A's structural nonzeros, column by column.
    pub a_pattern: Vec<(usize, usize)>,
    pub b: DVector<f64>,
}

/// The upper triangle of the square `p`, column by column.
fn upper_triangle(p: &DMatrix<f64>) -> Vec<f64> {
    (0..p.ncols())
        .flat_map(|c| (0..=c).map(move |r| p[(r, c)]))
        .collect()
}
