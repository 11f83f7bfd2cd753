//! Thrust allocation: the law's generalized force `τ = [X N, Y N, N N·m]` (body frame) as the
//! thrusts `f` of the vessel's thrusters, `τ = B f`. Thruster `i` at `(x_i, y_i)` pushing along
//! the fixed angle `α_i` from the bow contributes the column
//! `B_i = [cos α_i, sin α_i, x_i sin α_i − y_i cos α_i]` (Fossen 2021, ch. 11, control
//! allocation). A step solves
//!
//! ```text
//!     minimise   ½ (B f − τ)ᵀ Q (B f − τ) + ½ ε fᵀ f
//!     subject to max(−reverse_i, f⁻_i − rate_i h) ≤ f_i ≤ min(forward_i, f⁻_i + rate_i h)
//! ```
//!
//! (`Q` = `allocation.error_weight`, `ε` = `allocation.effort_weight`, `f⁻` the previous
//! thrusts, `h` the control period) in three stages, each used only when the one before cannot
//! answer:
//!
//! 1. **Exact, unconstrained**: the least-effort thrusts `f = Bᵀ (B Bᵀ)⁺ τ`. When they achieve τ
//!    and lie within the bounds they are the optimum of the problem with `τ` reached (no QP).
//! 2. **Nearest, by QP** (Clarabel, [`crate::qp`]), then *polished*: with the thrusters the QP
//!    leaves at a bound held there, the least-effort thrusts of the others that reach τ; kept
//!    when they do and stay within their bounds (so an attainable τ is reached to rounding, not
//!    to the solver's tolerance), otherwise the QP's answer, clamped to its bounds.
//! 3. **Fallback**, when the solver fails: stage 1's thrusts clamped to the bounds.
//!
//! Pure: no I/O, no clock; the arrays are fixed-size ([`MAX_THRUSTERS`]). A non-finite τ is
//! refused and the previous thrusts are held. Clarabel is an interior-point solver, which does
//! not warm-start; stage 1 answers every step in which no limit binds.

use asv_shared::model::{Mat3, Vec3};
use asv_shared::thrusters::ThrusterConfig;
use nalgebra::{DMatrix, SMatrix, SVector};

use crate::qp::{Qp, QpBudget, QpSetupError, QpStats};

pub use asv_shared::thrusters::MAX_THRUSTERS;

/// `B`, its unused columns zero.
type Columns = SMatrix<f64, 3, MAX_THRUSTERS>;
/// Thrusts, the unused entries zero.
type Thrusts = SVector<f64, MAX_THRUSTERS>;

/// Which bound a thruster's allocated thrust sits on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Binding {
    #[default]
    Free,
    /// Its forward (positive) thrust limit.
    Forward,
    /// Its reverse (negative) thrust limit.
    Reverse,
    /// Its rate limit, rising.
    RateUp,
    /// Its rate limit, falling.
    RateDown,
}

/// Which stage answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Exact,
    Nearest,
    Fallback,
}

/// One step's allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// The thrusts (N) of the layout's thrusters, in its order (the first `n` entries).
    pub thrust: [f64; MAX_THRUSTERS],
    /// `B f`: the generalized force the thrusts achieve.
    pub achieved: Vec3,
    /// The bound each thruster sits on.
    pub binding: [Binding; MAX_THRUSTERS],
    pub stage: Stage,
    /// The QP's status (`None` when stage 1 answered).
    pub qp: QpStats,
}

/// A τ that cannot be allocated: a non-finite component (the previous thrusts are held).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("thrust allocation refused a non-finite generalized force {0:?}")]
pub struct Refused(pub [f64; 3]);

/// The allocator of one layout; it remembers the last thrusts (for the rate limits).
#[derive(Debug, Clone)]
pub struct Allocator {
    n: usize,
    /// `B` (its columns past `n` zero).
    b: Columns,
    /// `Bᵀ (B Bᵀ)⁺`.
    pinv: SMatrix<f64, MAX_THRUSTERS, 3>,
    forward: [f64; MAX_THRUSTERS],
    reverse: [f64; MAX_THRUSTERS],
    rate: [Option<f64>; MAX_THRUSTERS],
    error_weight: Vec3,
    /// `Q^½`.
    q_sqrt: Vec3,
    qp: Qp,
    previous: [f64; MAX_THRUSTERS],
    fallbacks: u64,
}

/// A QP thrust this close to a bound (relative to the bounds' span) is put on it.
const SNAP: f64 = 1e-6;
/// A QP thrust this close to a bound is held there by the polish.
const NEAR: f64 = 1e-4;

impl Allocator {
    /// The allocator of `thrusters` (1 to [`MAX_THRUSTERS`], validated by the config), all
    /// thrusts starting at zero.
    pub fn new(
        thrusters: &[ThrusterConfig],
        error_weight: [f64; 3],
        effort_weight: f64,
        budget: QpBudget,
    ) -> Result<Self, QpSetupError> {
        let n = thrusters.len().min(MAX_THRUSTERS);
        let b = Columns::from_fn(|row, i| thrusters.get(i).map_or(0.0, |t| t.column()[row]));
        let q_sqrt = Vec3::from(error_weight).map(f64::sqrt);
        let pinv = least_squares(&b, &q_sqrt);
        // P = Bᵀ Q B + ε I over the n thrusters; A = [I; −I] (upper bounds, then lower).
        let q = Mat3::from_diagonal(&Vec3::from(error_weight));
        let bq = b.transpose() * q * b;
        let p = DMatrix::from_fn(n, n, |r, c| bq[(r, c)]) + DMatrix::identity(n, n) * effort_weight;
        let mut qp = Qp::new(&p, 2 * n, |r, c| r % n == c, budget)?;
        qp.set_a(&DMatrix::from_fn(2 * n, n, |r, c| {
            match (r < n, r % n == c) {
                (_, false) => 0.0,
                (true, true) => 1.0,
                (false, true) => -1.0,
            }
        }));
        let mut a = Self {
            n,
            b,
            pinv,
            forward: [0.0; MAX_THRUSTERS],
            reverse: [0.0; MAX_THRUSTERS],
            rate: [None; MAX_THRUSTERS],
            error_weight: Vec3::from(error_weight),
            q_sqrt,
            qp,
            previous: [0.0; MAX_THRUSTERS],
            fallbacks: 0,
        };
        for (i, t) in thrusters.iter().take(n).enumerate() {
            a.forward[i] = t.max_forward_n;
            a.reverse[i] = t.max_reverse_n;
            a.rate[i] = t.rate_n_s;
        }
        Ok(a)
    }

    /// Thrusters.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Never: a layout has at least one thruster.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Column `i` of `B`: what a newton of thruster `i` does to `[X, Y, N]`.
    pub fn column(&self, i: usize) -> Vec3 {
        self.b.column(i).into()
    }

    /// Steps the solver failed and stage 3 answered.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// The thrusts of the last allocation (zero before the first).
    pub fn previous(&self) -> &[f64] {
        &self.previous[..self.n]
    }

    /// `B f` of the last allocation's thrusts.
    pub fn previous_achieved(&self) -> Vec3 {
        self.achieved(&self.previous)
    }

    /// Sets the thrusts the next step's rate limits start from (a restart, a test).
    pub fn set_previous(&mut self, thrust: &[f64]) {
        for (p, &f) in self.previous.iter_mut().zip(thrust) {
            *p = f;
        }
    }

    /// The bounds of thruster `i` for a step of `dt_s` from its previous thrust: the limits,
    /// narrowed by its rate limit, and which bound each one is.
    pub fn bounds(&self, i: usize, dt_s: f64) -> ((f64, Binding), (f64, Binding)) {
        let (mut lo, mut hi) = (
            (-self.reverse[i], Binding::Reverse),
            (self.forward[i], Binding::Forward),
        );
        if let Some(rate) = self.rate[i] {
            let p = self.previous[i];
            if p - rate * dt_s > lo.0 {
                lo = (p - rate * dt_s, Binding::RateDown);
            }
            if p + rate * dt_s < hi.0 {
                hi = (p + rate * dt_s, Binding::RateUp);
            }
        }
        (lo, hi)
    }

    /// Allocates `tau` for a step of `dt_s` seconds (the rate limits' window).
    pub fn allocate(&mut self, tau: &Vec3, dt_s: f64) -> Result<Allocation, Refused> {
        if !tau.iter().all(|x| x.is_finite()) {
            return Err(Refused((*tau).into()));
        }
        let n = self.n;
        let (mut lo, mut hi) = ([0.0; MAX_THRUSTERS], [0.0; MAX_THRUSTERS]);
        let (mut lo_is, mut hi_is) = (
            [Binding::Free; MAX_THRUSTERS],
            [Binding::Free; MAX_THRUSTERS],
        );
        for i in 0..n {
            ((lo[i], lo_is[i]), (hi[i], hi_is[i])) = self.bounds(i, dt_s);
        }
        let exact = self.least_squares_thrust(tau);
        let (thrust, stage, qp) = if within(&exact, &lo, &hi, n) {
            (exact, Stage::Exact, QpStats::default())
        } else {
            self.nearest(tau, &lo, &hi, &exact)
        };
        let mut binding = [Binding::Free; MAX_THRUSTERS];
        for (i, b) in binding.iter_mut().enumerate().take(n) {
            let slack = 1e-9 * (hi[i] - lo[i]).abs().max(1.0);
            if thrust[i] >= hi[i] - slack {
                *b = hi_is[i];
            } else if thrust[i] <= lo[i] + slack {
                *b = lo_is[i];
            }
        }
        self.previous = thrust;
        Ok(Allocation {
            thrust,
            achieved: self.achieved(&thrust),
            binding,
            stage,
            qp,
        })
    }

    /// `B f`.
    pub fn achieved(&self, f: &[f64; MAX_THRUSTERS]) -> Vec3 {
        self.b * Thrusts::from(*f)
    }

    fn least_squares_thrust(&self, tau: &Vec3) -> [f64; MAX_THRUSTERS] {
        (self.pinv * tau).into()
    }

    /// `(B f − τ)ᵀ Q (B f − τ)`.
    fn error(&self, f: &[f64; MAX_THRUSTERS], tau: &Vec3) -> f64 {
        (self.achieved(f) - tau)
            .component_mul(&self.q_sqrt)
            .norm_squared()
    }

    /// Stages 2 and 3.
    fn nearest(
        &mut self,
        tau: &Vec3,
        lo: &[f64; MAX_THRUSTERS],
        hi: &[f64; MAX_THRUSTERS],
        exact: &[f64; MAX_THRUSTERS],
    ) -> ([f64; MAX_THRUSTERS], Stage, QpStats) {
        let n = self.n;
        // q = −Bᵀ Q τ; b = [hi; −lo].
        let btq_tau = self.b.transpose() * self.error_weight.component_mul(tau);
        for (q, x) in self.qp.q_mut().iter_mut().zip(btq_tau.iter()) {
            *q = -x;
        }
        let rhs = self.qp.b_mut();
        for i in 0..n {
            rhs[i] = hi[i];
            rhs[n + i] = -lo[i];
        }
        let stats = self.qp.solve();
        let mut f = [0.0; MAX_THRUSTERS];
        if !stats.status.usable() {
            self.fallbacks += 1;
            for i in 0..n {
                f[i] = exact[i].clamp(lo[i], hi[i]);
            }
            return (f, Stage::Fallback, stats);
        }
        // Clamped to the bounds, and onto a bound the interior-point method only approached.
        for (i, &x) in self.qp.x().iter().enumerate().take(n) {
            let snap = SNAP * (hi[i] - lo[i]).abs().max(1.0);
            f[i] = match x.clamp(lo[i], hi[i]) {
                x if x >= hi[i] - snap => hi[i],
                x if x <= lo[i] + snap => lo[i],
                x => x,
            };
        }
        if let Some(polished) = self.polish(&f, tau, lo, hi) {
            f = polished;
        }
        (f, Stage::Nearest, stats)
    }

    /// Stage 2's polish, an active-set refinement of the QP's answer `f`: the thrusts the QP
    /// left near a bound are held there, the others get the least-effort least-squares thrusts
    /// for the rest of τ; a thrust that leaves its bounds is held at the bound it crossed and
    /// the rest solved again (at most n rounds). Kept when its error is no worse than `f`'s.
    fn polish(
        &self,
        f: &[f64; MAX_THRUSTERS],
        tau: &Vec3,
        lo: &[f64; MAX_THRUSTERS],
        hi: &[f64; MAX_THRUSTERS],
    ) -> Option<[f64; MAX_THRUSTERS]> {
        let n = self.n;
        let mut held: [Option<f64>; MAX_THRUSTERS] = [None; MAX_THRUSTERS];
        for i in 0..n {
            let near = NEAR * (hi[i] - lo[i]).abs().max(1.0);
            if f[i] >= hi[i] - near {
                held[i] = Some(hi[i]);
            } else if f[i] <= lo[i] + near {
                held[i] = Some(lo[i]);
            }
        }
        for _ in 0..=n {
            let mut rest = *tau;
            // B with the held thrusters' columns zeroed: its answer leaves them at 0.
            let mut b_free = self.b;
            for (i, h) in held.iter().enumerate().take(n) {
                if let Some(v) = h {
                    rest -= self.column(i) * *v;
                    b_free.column_mut(i).fill(0.0);
                }
            }
            let x = least_squares(&b_free, &self.q_sqrt) * rest;
            let mut worst: Option<(usize, f64, f64)> = None;
            for i in (0..n).filter(|&i| held[i].is_none()) {
                let (over, bound) = if x[i] > hi[i] {
                    (x[i] - hi[i], hi[i])
                } else {
                    (lo[i] - x[i], lo[i])
                };
                if over > 0.0 && worst.is_none_or(|(_, w, _)| over > w) {
                    worst = Some((i, over, bound));
                }
            }
            if let Some((i, _, bound)) = worst {
                held[i] = Some(bound);
                continue;
            }
            let mut out = [0.0; MAX_THRUSTERS];
            for i in 0..n {
                out[i] = held[i].unwrap_or(x[i]);
            }
            let tolerance = 1e-12 * (1.0 + tau.norm_squared());
            return (self.error(&out, tau) <= self.error(f, tau) + tolerance).then_some(out);
        }
        None
    }
}

/// Six thrusters for benchmarks and tests: `vectored-four` with a bow and a stern tunnel
/// thruster (25 N either way, at ±0.8 m).
pub fn six_thrusters() -> Vec<ThrusterConfig> {
    let mut t = asv_shared::thrusters::AllocationConfig {
        layout: asv_shared::thrusters::Layout::VectoredFour,
        ..Default::default()
    }
    .thrusters();
    for (name, x) in [("bow-tunnel", 0.8), ("stern-tunnel", -0.8)] {
        t.push(ThrusterConfig {
            name: name.into(),
            x_m: x,
            y_m: 0.0,
            angle_rad: std::f64::consts::FRAC_PI_2,
            max_forward_n: 25.0,
            max_reverse_n: 25.0,
            rate_n_s: Some(250.0),
            time_constant_s: 0.3,
        });
    }
    t
}

/// `(Bᵀ Q B)⁺ Bᵀ Q`: the least-norm `f` among those whose `B f` is nearest to τ in `Q`'s
/// metric. With `B̃ = Q^½ B` it is `B̃ᵀ (B̃ B̃ᵀ)⁺ Q^½`: a 3 × 3 SVD, on the stack.
fn least_squares(b: &Columns, q_sqrt: &Vec3) -> SMatrix<f64, MAX_THRUSTERS, 3> {
    let q = Mat3::from_diagonal(q_sqrt);
    let bq = q * b;
    let bbt: Mat3 = bq * bq.transpose();
    let inv = bbt
        .pseudo_inverse(1e-12 * bbt.norm().max(1.0))
        .unwrap_or_else(|_| Mat3::zeros());
    bq.transpose() * inv * q
}

fn within(
    f: &[f64; MAX_THRUSTERS],
    lo: &[f64; MAX_THRUSTERS],
    hi: &[f64; MAX_THRUSTERS],
    n: usize,
) -> bool {
    (0..n).all(|i| lo[i] <= f[i] && f[i] <= hi[i])
}

#[cfg(test)]
mod tests {
    use super::*;
    use asv_shared::thrusters::{AllocationConfig, Layout, OTTER_LEVER_ARM_M};
    use proptest::prelude::*;

    const BUDGET: QpBudget = QpBudget {
        max_iter: 200,
        time_budget_s: f64::INFINITY,
        tolerance: 1e-10,
    };
    const H: f64 = 0.01;

    fn layout(layout: Layout) -> Vec<ThrusterConfig> {
        AllocationConfig {
            layout,
            ..AllocationConfig::default()
        }
        .thrusters()
    }

    fn allocator(layout: Layout, rate: Option<f64>) -> Allocator {
        let mut thrusters = self::layout(layout);
        for t in &mut thrusters {
            t.rate_n_s = rate;
        }
        Allocator::new(&thrusters, [1.0; 3], 1e-6, BUDGET).expect("allocator")
    }

    /// The Otter as Fossen's Python Vehicle Simulator publishes it (vehicles/otter.py,
    /// github.com/cybergalactic/PythonVehicleSimulator): propellers at y = ∓0.395 m, so
    /// `τ_X = T₁ + T₂`, `τ_N = 0.395 (T₁ − T₂)` (its `B = k_pos [[1, 1], [−l1, −l2]]` on
    /// `n|n|`); at most 0.5 · 24.4 · 9.81 = 119.682 N ahead and 0.5 · 13.6 · 9.81 = 66.708 N
    /// astern per propeller; no sway force. Its `controlAllocation(100, 10)` inverts B:
    /// T₁ = 50 + 10 / 0.79 = 62.658227848 N, T₂ = 37.341772152 N.
    #[test]
    fn the_otter_is_fossens_otter() {
        let t = layout(Layout::Otter);
        assert_eq!(t.len(), 2);
        assert!(
            (t[0].max_forward_n - 119.682).abs() < 1e-9,
            "{}",
            t[0].max_forward_n
        );
        assert!(
            (t[0].max_reverse_n - 66.708).abs() < 1e-9,
            "{}",
            t[0].max_reverse_n
        );
        let mut a = allocator(Layout::Otter, None);
        assert_eq!(a.column(0), Vec3::new(1.0, 0.0, OTTER_LEVER_ARM_M));
        assert_eq!(a.column(1), Vec3::new(1.0, 0.0, -OTTER_LEVER_ARM_M));
        assert_eq!(
            asv_shared::thrusters::rank(&t),
            (2, "sway"),
            "an Otter cannot push sideways"
        );
        let out = a.allocate(&Vec3::new(100.0, 0.0, 10.0), H).expect("finite");
        assert_eq!(out.stage, Stage::Exact);
        assert!(
            (out.thrust[0] - 62.658_227_848).abs() < 1e-8,
            "{:?}",
            out.thrust
        );
        assert!(
            (out.thrust[1] - 37.341_772_152).abs() < 1e-8,
            "{:?}",
            out.thrust
        );
        // A sway force it cannot make: the nearest it can, the rest of τ reached.
        let out = a.allocate(&Vec3::new(100.0, 5.0, 10.0), H).expect("finite");
        assert!(
            (out.achieved - Vec3::new(100.0, 0.0, 10.0)).norm() < 1e-6,
            "{out:?}"
        );
    }

    #[test]
    fn a_non_finite_force_is_refused_and_the_thrusts_held() {
        let mut a = allocator(Layout::VectoredFour, None);
        let first = a.allocate(&Vec3::new(10.0, -5.0, 2.0), H).expect("finite");
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(a.allocate(&Vec3::new(1.0, bad, 0.0), H).is_err());
            assert_eq!(a.previous(), &first.thrust[..4]);
        }
    }

    /// The stated problem's KKT conditions, checked without the solver: with
    /// `g = Bᵀ Q (B f − τ) + ε f`, a free thrust has g = 0, one at its upper bound g ≤ 0 and one
    /// at its lower bound g ≥ 0 (within `tol`).
    fn kkt(a: &Allocator, out: &Allocation, tau: &Vec3, tol: f64) -> Result<(), String> {
        let residual = out.achieved - tau;
        for i in 0..a.len() {
            let g = a.column(i).dot(&residual) + 1e-6 * out.thrust[i];
            let ok = match out.binding[i] {
                Binding::Free => g.abs() <= tol,
                Binding::Forward | Binding::RateUp => g <= tol,
                Binding::Reverse | Binding::RateDown => g >= -tol,
            };
            if !ok {
                return Err(format!("thruster {i} {:?}: g = {g}", out.binding[i]));
            }
        }
        Ok(())
    }

    fn layouts() -> impl Strategy<Value = Layout> {
        prop_oneof![Just(Layout::VectoredFour), Just(Layout::Otter)]
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 256,
            rng_seed: proptest::test_runner::RngSeed::Fixed(28),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// A τ the thrusters can make (B of thrusts within their bounds) is reached to 1e-9,
        /// every thrust within its bounds.
        #[test]
        fn an_attainable_force_is_reached(
            layout in layouts(),
            share in prop::array::uniform8(-1.0f64..=1.0),
            previous in prop::array::uniform8(-1.0f64..=1.0),
        ) {
            let mut a = allocator(layout, Some(2000.0));
            let n = a.len();
            let start: Vec<f64> = (0..n).map(|i| previous[i] * 20.0).collect();
            a.set_previous(&start);
            // Within both the limits and this step's rate window.
            let mut f = [0.0; MAX_THRUSTERS];
            for (i, fi) in f.iter_mut().enumerate().take(n) {
                let ((lo, _), (hi, _)) = a.bounds(i, H);
                *fi = lo + (share[i] + 1.0) / 2.0 * (hi - lo);
            }
            let tau = a.achieved(&f);
            let out = a.allocate(&tau, H).expect("finite");
            prop_assert!((out.achieved - tau).norm() <= 1e-9 * (1.0 + tau.norm()),
                "{:?}: τ {tau:?} achieved {:?} ({:?})", layout, out.achieved, out.stage);
            for i in 0..n {
                let ((lo, _), (hi, _)) = (
                    ((-a.reverse[i]).max(start[i] - 2000.0 * H), ()),
                    (a.forward[i].min(start[i] + 2000.0 * H), ()),
                );
                prop_assert!(lo - 1e-12 <= out.thrust[i] && out.thrust[i] <= hi + 1e-12);
            }
        }

        /// Any τ, attainable or not: the thrusts are finite and within their limits and rates,
        /// and the answer meets the stated problem's KKT conditions.
        #[test]
        fn any_force_gets_the_optimum_within_the_bounds(
            layout in layouts(),
            tau in prop::array::uniform3(-400.0f64..=400.0),
        ) {
            let mut a = allocator(layout, Some(500.0));
            let tau = Vec3::from(tau);
            for _ in 0..3 {
                let before: Vec<f64> = a.previous().to_vec();
                let out = a.allocate(&tau, H).expect("finite");
                prop_assert!(out.stage != Stage::Fallback, "{:?}", out.qp);
                for i in 0..a.len() {
                    let f = out.thrust[i];
                    prop_assert!(f.is_finite());
                    prop_assert!(-a.reverse[i] - 1e-12 <= f && f <= a.forward[i] + 1e-12);
                    prop_assert!((f - before[i]).abs() <= 500.0 * H + 1e-12);
                }
                let scale = 1.0 + tau.norm();
                // The polished answer differs from the weighted optimum by O(ε f).
                kkt(&a, &out, &tau, 1e-6 * (scale + 100.0)).map_err(TestCaseError::fail)?;
            }
        }
    }
}
