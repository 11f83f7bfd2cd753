//! Clarabel against OSQP on the QPs the constrained laws (`cmpc`, `mp-stsmc-qp`) solve.
//!
//! [`capture`] runs a scenario in process (plant, controller, lockstep, as `asv sim` does) and
//! copies out every QP the controller's law handed to its solver (`Controller::qp`).
//!
//! [`solve_clarabel`] re-solves a captured sequence with the controller's own [`Qp`] (Clarabel,
//! our settings, data updated in place); [`solve_osqp`] with one OSQP problem whose `q`, `A` and
//! `b` are updated in place between steps, cold or warm started. [`summarise`] turns a run into
//! the reported figures. Run with `./run.sh` (see README.md).

use std::time::Instant;

use asv_controller::Controller;
use asv_controller::qp::{Qp, QpBudget, QpSnapshot, QpStatus};
use asv_plant::Health;
use asv_plant::lockstep::LockstepPlant;
use asv_shared::config::{Config, LawKind};
use serde::Serialize;

/// The scenarios of the benchmark (files under `configs/`).
pub const SCENARIOS: [&str; 2] = ["thrust-limits", "tight-limits"];
/// The laws that solve QPs.
pub const LAWS: [LawKind; 2] = [LawKind::Cmpc, LawKind::MpStsmcQp];

/// Why a scenario could not be captured.
#[derive(Debug)]
pub enum CaptureError {
    Config(String),
    /// The state diverged (the closed loop is unstable): no sequence to compare on.
    Unstable {
        step: u64,
    },
}

impl std::fmt::Display for CaptureError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "config: {e}"),
            Self::Unstable { step } => write!(f, "the closed loop diverged at step {step}"),
        }
    }
}

impl std::error::Error for CaptureError {}

/// `configs/<scenario>.toml` with `law`, `duration_s` seconds at `control_hz`.
pub fn scenario_config(
    scenario: &str,
    law: LawKind,
    duration_s: f64,
    control_hz: f64,
) -> Result<Config, CaptureError> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{scenario}.toml"));
    let mut cfg = Config::load(Some(&path)).map_err(|e| CaptureError::Config(e.to_string()))?;
    cfg.controller.law = law;
    cfg.duration_s = duration_s;
    cfg.rates.control_hz = control_hz;
    cfg.validate()
        .map_err(|e| CaptureError::Config(e.to_string()))?;
    Ok(cfg)
}

/// The budget the QP laws solve with in `asv sim` (iteration cap, no time limit).
pub fn sim_budget(cfg: &Config) -> QpBudget {
    let c = &cfg.controller.cmpc;
    QpBudget {
        max_iter: c.max_iter,
        time_budget_s: f64::INFINITY,
        tolerance: c.tolerance,
    }
}

/// Every QP the configured law (`cmpc` or `mp-stsmc-qp`) solved in the run of `cfg`, in order:
/// after each step the controller's own QP (`Controller::qp`) is copied out when the step's
/// status says it was handed to the solver.
pub fn capture(cfg: &Config) -> Result<Vec<QpSnapshot>, CaptureError> {
    if !LAWS.contains(&cfg.controller.law) {
        return Err(CaptureError::Config(format!(
            "{} solves no QP",
            cfg.controller.law.name()
        )));
    }
    let mut plant = LockstepPlant::new(cfg);
    let mut controller = Controller::new(cfg);
    let mut qps = Vec::new();
    while !plant.finished() {
        let script = plant.play_script(|_| {});
        let state = plant.state();
        let input = controller.observe(&state);
        controller.set_mode(state.mode);
        if let Some(settings) = &script.settings {
            controller.adopt(settings, &input);
        }
        let out = controller.step(&input);
        // A QP was handed to the solver unless the closed form answered.
        if !matches!(out.qp.status, QpStatus::None | QpStatus::Unconstrained)
            && let Some(qp) = controller.qp()
        {
            qps.push(qp.snapshot());
        }
        let command = controller.command_message(&out, state.seq, state.seq, state.t);
        if plant.answer(&command).health == Health::Diverged {
            return Err(CaptureError::Unstable { step: state.seq });
        }
    }
    Ok(qps)
}

/// How one solve ended, in the benchmark's terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// To the configured tolerance (Clarabel `Solved`/`AlmostSolved`, OSQP `Solved`): the
    /// controller would apply it.
    Solved,
    /// OSQP `SolvedInaccurate`.
    Inaccurate,
    /// Anything else (iteration cap, infeasible, numerical failure).
    NotSolved,
}

/// One solve of a sequence.
#[derive(Debug, Clone)]
pub struct Solve {
    /// Wall time of the data update and the solve (ns).
    pub wall_ns: u64,
    /// The thread's CPU time over the same span (ns): without the host's preemption.
    pub cpu_ns: u64,
    pub iterations: u32,
    pub outcome: Outcome,
    pub x: Vec<f64>,
}

/// The calling thread's CPU time (ns).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec for the call to write.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Solves `qps` in order with one [`Qp`] of the controller (Clarabel, our settings, `budget`),
/// writing each QP's data into it in place as the law does.
///
/// # Panics
/// If `qps` is empty or its QPs differ in shape (one law's sequence never does).
pub fn solve_clarabel(qps: &[QpSnapshot], budget: QpBudget) -> Vec<Solve> {
    let first = &qps[0];
    let pattern = &first.a_pattern;
    let mut qp = Qp::new(
        &first.p_upper,
        first.b.len(),
        |r, c| pattern.contains(&(r, c)),
        budget,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    qps.iter()
        .map(|s| {
            assert!(s.a_pattern == first.a_pattern);
            let (t0, c0) = (Instant::now(), thread_cpu_ns());
            // `mp-stsmc-qp`'s metric changes with the heading; cmpc's P is constant.
            if s.p_upper != first.p_upper {
                qp.set_p(&s.p_upper);
            }
            qp.q_mut().copy_from_slice(s.q.as_slice());
            qp.b_mut().copy_from_slice(s.b.as_slice());
            qp.set_a(&s.a);
            let stats = qp.solve();
            let (wall_ns, cpu_ns) = (t0.elapsed().as_nanos() as u64, thread_cpu_ns() - c0);
            Solve {
                wall_ns,
                cpu_ns,
                iterations: stats.iterations,
                outcome: if stats.status.usable() {
                    Outcome::Solved
                } else {
                    Outcome::NotSolved
                },
                x: qp.x().to_vec(),
            }
        })
        .collect()
}

/// The OSQP settings of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OsqpOptions {
    pub eps_abs: f64,
    pub eps_rel: f64,
    /// Start each solve from the previous one's primal and dual iterates.
    pub warm: bool,
    /// OSQP's solution polishing (an active-set refinement after ADMM).
    pub polish: bool,
    pub max_iter: u32,
}

/// OSQP's "no bound" (`OSQP_INFTY`).
const OSQP_INFTY: f64 = 1e30;

/// A CSC matrix of `dense` with exactly the entries of `pattern` (column-major order), zeros
/// included, so that later value updates keep one structure.
fn csc(dense: &nalgebra::DMatrix<f64>, pattern: &[(usize, usize)]) -> osqp::CscMatrix<'static> {
    let mut indptr = vec![0; dense.ncols() + 1];
    for &(_, c) in pattern {
        indptr[c + 1] += 1;
    }
    for c in 0..dense.ncols() {
        indptr[c + 1] += indptr[c];
    }
    osqp::CscMatrix {
        nrows: dense.nrows(),
        ncols: dense.ncols(),
        indptr: indptr.into(),
        indices: pattern.iter().map(|&(r, _)| r).collect::<Vec<_>>().into(),
        data: pattern
            .iter()
            .map(|&(r, c)| dense[(r, c)])
            .collect::<Vec<_>>()
            .into(),
    }
}

/// Solves `qps` in order with one OSQP problem, set up on the first and updated in place
/// (`q`, the values of `A`, `b`, and of `P` where it changed) for each.
///
/// # Panics
/// If `qps` is empty, differ in shape, or OSQP refuses the setup.
pub fn solve_osqp(qps: &[QpSnapshot], opts: &OsqpOptions) -> Vec<Solve> {
    let first = &qps[0];
    let n = first.q.len();
    let m = first.b.len();
    let p_pattern: Vec<(usize, usize)> =
        (0..n).flat_map(|c| (0..=c).map(move |r| (r, c))).collect();
    let settings = osqp::Settings::default()
        .verbose(false)
        .eps_abs(opts.eps_abs)
        .eps_rel(opts.eps_rel)
        .max_iter(opts.max_iter)
        .polishing(opts.polish)
        .warm_starting(opts.warm);
    let lower = vec![-OSQP_INFTY; m];
    let mut problem = osqp::Problem::new(
        csc(&first.p_upper, &p_pattern),
        first.q.as_slice(),
        csc(&first.a, &first.a_pattern),
        &lower,
        first.b.as_slice(),
        &settings,
    )
    .unwrap_or_else(|e| panic!("OSQP setup: {e}"));
    let mut a = csc(&first.a, &first.a_pattern);
    qps.iter()
        .map(|s| {
            assert!(s.a_pattern == first.a_pattern);
            let (t0, c0) = (Instant::now(), thread_cpu_ns());
            if s.p_upper != first.p_upper {
                problem.update_P(csc(&s.p_upper, &p_pattern));
            }
            for (v, &(r, c)) in a.data.to_mut().iter_mut().zip(&s.a_pattern) {
                *v = s.a[(r, c)];
            }
            problem.update_lin_cost(s.q.as_slice());
            problem.update_A(&a);
            problem.update_upper_bound(s.b.as_slice());
            let status = problem.solve();
            let (wall_ns, cpu_ns) = (t0.elapsed().as_nanos() as u64, thread_cpu_ns() - c0);
            let (outcome, x) = match &status {
                osqp::Status::Solved(sol) => (Outcome::Solved, sol.x().to_vec()),
                osqp::Status::SolvedInaccurate(sol) => (Outcome::Inaccurate, sol.x().to_vec()),
                other => (
                    Outcome::NotSolved,
                    other.x().map_or_else(|| vec![f64::NAN; n], <[f64]>::to_vec),
                ),
            };
            Solve {
                wall_ns,
                cpu_ns,
                iterations: status.iter(),
                outcome,
                x,
            }
        })
        .collect()
}

/// `max((A x - b)ᵢ, 0)` over the rows: how far `x` is outside the constraints, in units of a
/// row's half-width (the law divides each limit row by it: 1e-3 is 0.1 % of a limit).
pub fn violation(qp: &QpSnapshot, x: &[f64]) -> f64 {
    let x = nalgebra::DVector::from_column_slice(x);
    (&qp.a * x - &qp.b).iter().fold(0.0, |v, &r| v.max(r))
}

/// `max |x - reference|`.
pub fn max_abs_diff(x: &[f64], reference: &[f64]) -> f64 {
    x.iter()
        .zip(reference)
        .fold(0.0, |d, (a, b)| d.max((a - b).abs()))
}

/// The `p` quantile (0..=1) of sorted `v`, nearest rank.
fn quantile(sorted: &[u64], p: f64) -> u64 {
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[i - 1]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The budget of the reference solutions: Clarabel to a gap and feasibility tolerance of
/// 1e-11. Our tolerance (1e-7) is on the cost, which is flat along the yaw axis (its weight is
/// 1e-3), so our solutions can be off there by more than OSQP's at a tight `eps`: accuracy is
/// measured against this one.
pub fn reference_budget() -> QpBudget {
    QpBudget {
        max_iter: 500,
        time_budget_s: f64::INFINITY,
        tolerance: 1e-11,
    }
}

/// The figures of one solver on one law's sequence.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub qps: usize,
    /// Wall time: median over the repetitions of each repetition's percentile (µs).
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// The same of the thread's CPU time (what the solve costs, without preemption).
    pub cpu_p50_us: f64,
    pub cpu_p99_us: f64,
    pub cpu_max_us: f64,
    pub iterations_p50: u32,
    pub iterations_max: u32,
    /// Over the QPs both solved: `max |x - x_clarabel|` (Clarabel with our settings).
    pub max_dx_clarabel: f64,
    /// Over the QPs both solved: `max |x - x_reference|` ([`reference_budget`]).
    pub max_dx_reference: f64,
    /// Over the solved QPs: the largest constraint violation (row half-widths).
    pub max_violation: f64,
    pub inaccurate: usize,
    pub not_solved: usize,
}

/// The summary of `runs` (repetitions of one solver on `qps`) against Clarabel's solutions with
/// our settings (`clarabel`) and the reference solutions (`reference`). Accuracy figures from
/// the first repetition (the solvers are deterministic: every repetition is the same).
pub fn summarise(
    qps: &[QpSnapshot],
    runs: &[Vec<Solve>],
    clarabel: &[Solve],
    reference: &[Solve],
) -> Summary {
    let per_run = |p: f64, time: fn(&Solve) -> u64| {
        median(
            runs.iter()
                .map(|r| {
                    let mut t: Vec<u64> = r.iter().map(time).collect();
                    t.sort_unstable();
                    quantile(&t, p) as f64 / 1e3
                })
                .collect(),
        )
    };
    let first = &runs[0];
    let mut iterations: Vec<u64> = first.iter().map(|s| u64::from(s.iterations)).collect();
    iterations.sort_unstable();
    let usable = |s: &Solve| s.outcome != Outcome::NotSolved;
    let (mut dx_clarabel, mut dx_reference, mut max_violation) = (0.0_f64, 0.0_f64, 0.0_f64);
    for (i, (qp, s)) in qps.iter().zip(first).enumerate() {
        if !usable(s) {
            continue;
        }
        max_violation = max_violation.max(violation(qp, &s.x));
        if usable(&clarabel[i]) {
            dx_clarabel = dx_clarabel.max(max_abs_diff(&s.x, &clarabel[i].x));
        }
        if usable(&reference[i]) {
            dx_reference = dx_reference.max(max_abs_diff(&s.x, &reference[i].x));
        }
    }
    let count = |o: Outcome| first.iter().filter(|s| s.outcome == o).count();
    Summary {
        qps: qps.len(),
        p50_us: per_run(0.5, |s| s.wall_ns),
        p99_us: per_run(0.99, |s| s.wall_ns),
        max_us: per_run(1.0, |s| s.wall_ns),
        cpu_p50_us: per_run(0.5, |s| s.cpu_ns),
        cpu_p99_us: per_run(0.99, |s| s.cpu_ns),
        cpu_max_us: per_run(1.0, |s| s.cpu_ns),
        iterations_p50: quantile(&iterations, 0.5) as u32,
        iterations_max: quantile(&iterations, 1.0) as u32,
        max_dx_clarabel: dx_clarabel,
        max_dx_reference: dx_reference,
        max_violation,
        inaccurate: count(Outcome::Inaccurate),
        not_solved: count(Outcome::NotSolved),
    }
}
