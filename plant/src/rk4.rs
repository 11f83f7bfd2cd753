//! One fixed RK4 step of the 6-state model of SPEC §1: the state `[x, y, ψ, u, v, r]`
//! (earth-fixed η, then body-fixed ν) and the thrust held over the step (zero-order hold).
//!
//! The right-hand side is SPEC's `ν̇ = M⁻¹ (τ − C(ν) ν − D(ν) ν) + Rᵀ(ψ) Γ` expanded once, when
//! the plant is built, into polynomials in `u, v, r, |u|, |v|, |r|`: every entry of C(ν) and D(ν)
//! is a polynomial in those (eq. 26 and the C of SPEC §1), so each row of `M⁻¹ (C ν + D ν)` is a fixed
//! combination of the same few products, grouped as eq. 26 groups them (`(a₀ + a₁|v| + a₂|r|) v`,
//! ...), and [`Rhs::new`] multiplies M⁻¹ into their coefficients. A stage then costs those
//! products and one multiply-add per coefficient: no matrix product and no M⁻¹ at run time. The
//! thrust enters as `M⁻¹ τ`, taken once while it is held. This is the same function as
//! [`VesselModel::nu_dot_rotated`]; only the order of the roundings differs (a test compares
//! them, and the step against a plain RK4).
//!
//! The step works on pairs of lanes ([`crate::lanes`]): the state as `[x, y]`, `[u, v]`,
//! `[ψ, r]`, the heading as `[cos ψ, sin ψ]`; sway and yaw, which share their products, are
//! summed side by side, and R(ψ) turns a pair at once.
//!
//! The sines and cosines are not taken from libm at every stage: ψ moves by r h/2 or r h
//! between stages, and t by h/2 or h, so each stage's `(sin, cos)` comes from the step's own by
//! the angle-sum formulas (the small heading increments through their Taylor series, the time
//! increments through `sin` and `1 − cos` of h/2 and h computed once). The caller carries the
//! result into the next step and takes them from libm again every [`ANCHOR_STEPS`] steps, so the
//! rounding of the sums cannot accumulate: each value is within a few units in the last place of
//! libm's (see the tests), and the integrator is the same fixed-step RK4.

use asv_shared::model::VesselModel;

use crate::lanes::Lanes;

/// The state `[x m, y m, ψ rad, u m/s, v m/s, r rad/s]`.
pub(crate) type State = [f64; 6];

/// The carried sines and cosines are taken from libm again at every step number divisible by this.
pub(crate) const ANCHOR_STEPS: u64 = 64;

/// The largest heading increment turned through the Taylor series (rad): |r| h up to
/// 31 rad/s at the default 1 ms step, 3.1 rad/s at 10 ms. A larger one (a long step at a high
/// yaw rate) takes libm's `sin_cos`. Up to it the series below are exact to better than 1e-17
/// relative.
const SMALL_ANGLE_RAD: f64 = 1.0 / 32.0;

/// `(sin a, cos a)` of an angle `a`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SinCos {
    pub(crate) sin: f64,
    pub(crate) cos: f64,
}

/// A turn by an angle `d`, kept as `sin d` and `1 − cos d` (the versine: cos d itself would
/// round away what makes the sum accurate when d is small).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Turn {
    sin: f64,
    vers: f64,
}

impl Turn {
    /// By libm, for any `d`.
    fn exact(d_rad: f64) -> Self {
        let half = (d_rad / 2.0).sin();
        Self {
            sin: d_rad.sin(),
            vers: 2.0 * half * half,
        }
    }
}

impl SinCos {
    /// By libm.
    pub(crate) fn of(a_rad: f64) -> Self {
        let (sin, cos) = a_rad.sin_cos();
        Self { sin, cos }
    }

    /// The angle turned by `t`: sin(a + d) = sin a + (cos a sin d − sin a (1 − cos d)), and
    /// likewise for cos.
    #[inline(always)]
    fn turned(self, t: &Turn) -> Self {
        Self {
            sin: self.sin + (self.cos * t.sin - self.sin * t.vers),
            cos: self.cos - (self.sin * t.sin + self.cos * t.vers),
        }
    }

    /// As lanes `[cos, sin]`.
    #[inline(always)]
    pub(crate) fn lanes<L: Lanes>(self) -> L {
        L::new(self.cos, self.sin)
    }

    /// From lanes `[cos, sin]`.
    #[inline(always)]
    pub(crate) fn from_lanes<L: Lanes>(h: L) -> Self {
        Self {
            sin: h.hi(),
            cos: h.lo(),
        }
    }
}

/// `[cos, sin]` of a heading turned by `d` (both lanes), by the Taylor series for
/// `|d| <= SMALL_ANGLE_RAD = 2⁻⁵`: sin d to the d⁷ term, 1 − cos d to the d⁸ term. The first
/// terms left out, d⁹/9! and d¹⁰/10!, are below 2⁻⁴⁰/9! ≈ 2.5e-18 of the result. The sum is
/// that of [`SinCos::turned`], lane by lane.
#[inline(always)]
fn turned_small<L: Lanes>(h: L, d: L) -> L {
    let c = L::splat;
    let z = d * d;
    let sin = d + (d * z) * (c(-1.0 / 6.0) + z * (c(1.0 / 120.0) + z * c(-1.0 / 5040.0)));
    let vers =
        z * (c(0.5) + z * (c(-1.0 / 24.0) + z * (c(1.0 / 720.0) + z * c(-1.0 / 40320.0))));
    // [cos − (sin ψ sin d + cos ψ vers d), sin + (cos ψ sin d − sin ψ vers d)].
    h + (h.swap() * sin.neg_lo() - h * vers)
}

/// [`turned_small`] where `d` is small enough, else `[cos, sin]` of `to_rad` (= ψ + d) from libm.
#[inline(always)]
fn turned_any<L: Lanes>(h: L, d: L, to_rad: f64) -> L {
    if d.lo().abs() <= SMALL_ANGLE_RAD {
        turned_small(h, d)
    } else {
        SinCos::of(to_rad).lanes()
    }
}

/// The turns of the time argument within a step of `h`: by h/2 and by h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TimeTurns {
    half: Turn,
    full: Turn,
}

impl TimeTurns {
    pub(crate) fn new(h_s: f64) -> Self {
        Self {
            half: Turn::exact(h_s / 2.0),
            full: Turn::exact(h_s),
        }
    }
}

/// The state in lanes: `[x, y]`, `[u, v]`, `[ψ, r]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LaneState<L> {
    xy: L,
    uv: L,
    pr: L,
}

impl<L: Lanes> LaneState<L> {
    #[inline(always)]
    pub(crate) fn new(x: &State) -> Self {
        Self {
            xy: L::new(x[0], x[1]),
            uv: L::new(x[3], x[4]),
            pr: L::new(x[2], x[5]),
        }
    }

    #[inline(always)]
    pub(crate) fn state(self) -> State {
        let (xy, uv, pr) = (self.xy, self.uv, self.pr);
        [xy.lo(), xy.hi(), pr.lo(), uv.lo(), uv.hi(), pr.hi()]
    }

    pub(crate) fn psi(self) -> f64 {
        self.pr.lo()
    }

    /// Whether η is finite and |ν| ≤ `max_speed` (false for a non-finite ν). Without
    /// short-circuits: no branch per component.
    #[inline(always)]
    pub(crate) fn is_valid(self, max_speed: f64) -> bool {
        let (xy, uv, r) = (self.xy, self.uv * self.uv, self.pr.hi());
        let eta_finite = xy.lo().is_finite() & xy.hi().is_finite() & self.pr.lo().is_finite();
        eta_finite && (uv.lo() + uv.hi() + r * r).sqrt() <= max_speed
    }

    /// `self + k a`, lane by lane.
    #[inline(always)]
    fn axpy(self, k: Self, a: L) -> Self {
        Self {
            xy: self.xy + k.xy * a,
            uv: self.uv + k.uv * a,
            pr: self.pr + k.pr * a,
        }
    }
}

/// The state after a step, with the sines and cosines of its heading (`[cos, sin]`) and time.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stepped<L> {
    pub(crate) x: LaneState<L>,
    pub(crate) heading: L,
    pub(crate) time: SinCos,
}

/// The right-hand side with its coefficients expanded (see the module's comment), in lanes.
///
/// `[sway, yaw]` of `−M⁻¹ (C ν + D ν)` is `u_terms · [u r, u v] + lin(v_terms) v +
/// lin(r_terms) r + vv v²` with `lin(k) = k₀ + k₁ |v| + k₂ |r|` (the grouping of eq. 26); yaw
/// also carries the state-dependent part of Γ_r, which is not rotated. Surge is
/// `(surge₀ v + surge₁ r) r + (surge₂ + surge₃ |u| + surge₄ u²) u`, in both lanes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rhs<L> {
    u_terms: [L; 2],
    v_terms: [L; 3],
    r_terms: [L; 3],
    vv: L,
    surge: [L; 5],
    /// Γ_u = `gamma_u[0] v³ + gamma_u[1] u + w` and Γ_v = `gamma_v[0] u r + gamma_v[1] u + w`,
    /// with `w = k 0.01 sin t` (eq. 3 times its scale k), in both lanes.
    gamma_u: [L; 2],
    gamma_v: [L; 2],
    disturbance_scale: f64,
    /// The nonzero entries of M⁻¹ (M is block-diagonal: surge apart from sway–yaw):
    /// `[(0,0), (1,1), (1,2), (2,1), (2,2)]`.
    mass_inv: [f64; 5],
}

/// `M⁻¹ τ` of the held thrust, the part of ν̇ that does not change while it is held:
/// surge in both lanes, and `[sway, yaw]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ThrustAccel<L> {
    surge: L,
    sway_yaw: L,
}

/// The parts of a stage's ν̇ that depend on the time and the thrust only: `w` of Γ in both
/// lanes, `[M⁻¹ τ]₀` in both lanes and `[M⁻¹ τ]₁,₂ + [0, w]`.
#[derive(Debug, Clone, Copy)]
struct StageTerms<L> {
    w: L,
    surge: L,
    sway_yaw: L,
}

impl<L: Lanes> Rhs<L> {
    pub(crate) fn new(model: &VesselModel, disturbance_scale: f64) -> Self {
        let p = &model.params;
        let d = &p.damping;
        let mi = model.mass_inv();
        let (m11, m22, m23) = (p.m11, p.m22, p.m23);
        // (C ν + D ν)₁ and ₂: C ν contributes m11 u r to the first, (m22 − m11) u v + m23 u r
        // to the second; D ν is lin(d22) v + lin(d23) r and lin(d32) v + lin(d33) r.
        let rows = |f1: [f64; 3], f2: [f64; 3]| -> [L; 3] {
            let row = |a: f64, b: f64, j: usize| -(a * f1[j] + b * f2[j]);
            std::array::from_fn(|j| {
                L::new(row(mi[(1, 1)], mi[(1, 2)], j), row(mi[(2, 1)], mi[(2, 2)], j))
            })
        };
        let k = disturbance_scale;
        let [ur, uv, _] = rows([m11, 0.0, 0.0], [m23, m22 - m11, 0.0]);
        let m0 = mi[(0, 0)];
        // (C ν + D ν)₀ = −(m22 v + m23 r) r + (d11₀ + d11₁ |u| + d11₂ u²) u.
        let surge = [m0 * m22, m0 * m23, -m0 * d.d11[0], -m0 * d.d11[1], -m0 * d.d11[2]];
        Self {
            // Γ_r = k (0.4 u r + v² + w): 0.4 k on u r, k on v² (yaw only, not rotated).
            u_terms: [ur + L::new(0.0, 0.4 * k), uv],
            v_terms: rows(d.d22, d.d32),
            r_terms: rows(d.d23, d.d33),
            vv: L::new(0.0, k),
            surge: surge.map(L::splat),
            gamma_u: [0.1 * k, 0.06 * k].map(L::splat),
            gamma_v: [k, 0.1 * k].map(L::splat),
            disturbance_scale,
            mass_inv: [m0, mi[(1, 1)], mi[(1, 2)], mi[(2, 1)], mi[(2, 2)]],
        }
    }

    /// The [`ThrustAccel`] of the held body thrust `tau`.
    #[inline(always)]
    pub(crate) fn thrust_accel(&self, tau: &[f64; 3]) -> ThrustAccel<L> {
        let mi = &self.mass_inv;
        ThrustAccel {
            surge: L::splat(mi[0] * tau[0]),
            sway_yaw: L::new(mi[1] * tau[1] + mi[2] * tau[2], mi[3] * tau[1] + mi[4] * tau[2]),
        }
    }

    /// The [`StageTerms`] at a stage time with sine `sin_t`.
    #[inline(always)]
    fn stage_terms(&self, sin_t: f64, accel: &ThrustAccel<L>) -> StageTerms<L> {
        let w = self.disturbance_scale * (0.01 * sin_t);
        StageTerms {
            w: L::splat(w),
            surge: accel.surge,
            sway_yaw: accel.sway_yaw + L::new(0.0, w),
        }
    }

    /// `ẋ` at state `x` with `[cos ψ, sin ψ]` of its heading.
    #[inline(always)]
    fn derivative(&self, x: &LaneState<L>, heading: L, terms: &StageTerms<L>) -> LaneState<L> {
        let (u, v, r) = (x.uv.splat_lo(), x.uv.splat_hi(), x.pr.splat_hi());
        let (ua, va, ra) = (u.abs(), v.abs(), r.abs());
        let (ur, vv) = (u * r, v * v);
        let lin = |k: &[L; 3]| k[0] + k[1] * va + k[2] * ra;
        let sway_yaw = terms.sway_yaw
            + (self.u_terms[0] * ur + self.u_terms[1] * (u * v))
            + (lin(&self.v_terms) * v + lin(&self.r_terms) * r)
            + self.vv * vv;
        let p = &self.surge;
        let surge =
            terms.surge + (p[0] * v + p[1] * r) * r + (p[2] + p[3] * ua + p[4] * (u * u)) * u;
        // Γ_u and Γ_v, earth-fixed; ν̇ takes them turned into the body frame (Rᵀ Γ).
        let (g, h) = (&self.gamma_u, &self.gamma_v);
        let gu = g[0] * vv * v + g[1] * u + terms.w;
        let gv = h[0] * ur + h[1] * u + terms.w;
        let sin_cos = heading.swap();
        let gamma_body = heading.neg_hi() * gu + sin_cos * gv;
        LaneState {
            // η̇ = R(ψ) ν: [cos u − sin v, sin u + cos v].
            xy: heading * u + sin_cos.neg_lo() * v,
            uv: surge.lo_lo(sway_yaw) + gamma_body,
            pr: r.lo_hi(sway_yaw),
        }
    }
}

/// One RK4 step of `h` seconds from `x` at time t, given the sines and cosines of its heading
/// (`[cos, sin]`) and of t, and the turns of t by h/2 and h.
///
/// The step is taken with every heading turn by the series, with no call and no branch on the
/// way (a call would make LLVM keep the stage values on the stack around it); only if one of
/// the turns was too large for the series is the step taken again by [`step_general`], which
/// takes those from libm. Both give the same bits wherever the turns are small.
#[inline(always)]
pub(crate) fn step<L: Lanes>(
    rhs: &Rhs<L>,
    x: &LaneState<L>,
    trig: (L, SinCos),
    dt: (f64, &TimeTurns),
    accel: &ThrustAccel<L>,
) -> Stepped<L> {
    // Whether every turn was small enough for the series (false for a NaN).
    let mut small = true;
    let stepped = step_turning(rhs, x, trig, dt, accel, |heading, d, _to| {
        small &= d.lo().abs() <= SMALL_ANGLE_RAD;
        turned_small(heading, d)
    });
    if small {
        stepped
    } else {
        step_general(rhs, x, trig, dt, accel)
    }
}

/// [`step`] for any turn: a turn too large for the series takes libm's `sin_cos`.
#[cold]
#[inline(never)]
fn step_general<L: Lanes>(
    rhs: &Rhs<L>,
    x: &LaneState<L>,
    trig: (L, SinCos),
    dt: (f64, &TimeTurns),
    accel: &ThrustAccel<L>,
) -> Stepped<L> {
    step_turning(rhs, x, trig, dt, accel, turned_any)
}

/// The RK4 step, with `turn(heading, d, to)` giving `[cos, sin]` of the heading `to` = ψ + d
/// from those (`heading`) of the step's own ψ, d in both lanes. At the stages d is the stage's
/// increment as RK4 forms it (`r h/2`, `r h`); at the end it is the difference of the new
/// heading and ψ, which is exact (|ψ| ≥ |d|, or ψ's own rounding is below d's), so the
/// sines and cosines carried into the next step are those of the stored heading and no
/// rounding of ψ builds up between anchors.
#[inline(always)]
fn step_turning<L: Lanes>(
    rhs: &Rhs<L>,
    x: &LaneState<L>,
    (heading, time): (L, SinCos),
    (h, turns): (f64, &TimeTurns),
    accel: &ThrustAccel<L>,
    mut turn: impl FnMut(L, L, f64) -> L,
) -> Stepped<L> {
    let mid = time.turned(&turns.half);
    let end = time.turned(&turns.full);
    let at_mid = rhs.stage_terms(mid.sin, accel);
    let (half, full) = (L::splat(h / 2.0), L::splat(h));
    let k1 = rhs.derivative(x, heading, &rhs.stage_terms(time.sin, accel));
    let xs = x.axpy(k1, half);
    let k2 = rhs.derivative(&xs, turn(heading, k1.pr.splat_lo() * half, xs.psi()), &at_mid);
    let xs = x.axpy(k2, half);
    let k3 = rhs.derivative(&xs, turn(heading, k2.pr.splat_lo() * half, xs.psi()), &at_mid);
    let xs = x.axpy(k3, full);
    let heading4 = turn(heading, k3.pr.splat_lo() * full, xs.psi());
    let k4 = rhs.derivative(&xs, heading4, &rhs.stage_terms(end.sin, accel));
    let (two, sixth) = (L::splat(2.0), L::splat(h / 6.0));
    let sum = |a: L, b: L, c: L, d: L| ((a + d) + two * (b + c)) * sixth;
    let dx = LaneState {
        xy: sum(k1.xy, k2.xy, k3.xy, k4.xy),
        uv: sum(k1.uv, k2.uv, k3.uv, k4.uv),
        pr: sum(k1.pr, k2.pr, k3.pr, k4.pr),
    };
    let next = LaneState {
        xy: x.xy + dx.xy,
        uv: x.uv + dx.uv,
        pr: x.pr + dx.pr,
    };
    Stepped {
        x: next,
        heading: turn(heading, (next.pr - x.pr).splat_lo(), next.psi()),
        time: end,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::Pair;
    use asv_shared::model::ModelPreset;

    /// Units in the last place of `b` by which `a` misses it (for |b| in [2^-1074, 1]).
    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (b.abs().max(f64::MIN_POSITIVE) * f64::EPSILON)
    }

    fn turn(from: SinCos, d: f64, to: f64) -> SinCos {
        SinCos::from_lanes(turned_any::<Pair>(from.lanes(), Pair::splat(d), to))
    }

    #[test]
    fn small_turns_agree_with_libm() {
        let mut worst = 0.0_f64;
        for i in 0..400 {
            let a = -7.0 + 0.0351 * i as f64;
            let from = SinCos::of(a);
            for d in [
                0.0,
                1e-12,
                -3.7e-7,
                2.5e-4,
                -1.0e-3,
                0.0031,
                -0.0099,
                0.02,
                SMALL_ANGLE_RAD,
                -SMALL_ANGLE_RAD,
            ] {
                let b = a + d;
                let got = turn(from, d, b);
                // The turn is by d exactly, b = a + d is rounded: libm at b, moved by the
                // rounding e = a + d − b (exact, |a| ≥ |d|) to first order.
                let e = d - (b - a);
                let at_b = SinCos::of(b);
                let want = SinCos {
                    sin: at_b.sin + at_b.cos * e,
                    cos: at_b.cos - at_b.sin * e,
                };
                // Absolute error against 1: the sum formula is accurate to the unit of the
                // result's magnitude class, and near a zero of sin the relative error is not
                // meaningful.
                let err = (got.sin - want.sin).abs().max((got.cos - want.cos).abs());
                worst = worst.max(err / f64::EPSILON);
            }
        }
        assert!(worst <= 2.0, "worst error {worst} × 2^-52");
    }

    #[test]
    fn large_increments_fall_back_to_libm() {
        let from = SinCos::of(0.4);
        assert_eq!(turn(from, 1.5, 1.9), SinCos::of(1.9));
        assert_eq!(turn(from, 0.04, 0.44), SinCos::of(0.44));
        assert_eq!(turn(from, -0.5, 0.4 - 0.5), SinCos::of(0.4 - 0.5));
        let nan = turn(from, f64::NAN, f64::NAN);
        assert!(nan.sin.is_nan() && nan.cos.is_nan());
    }

    #[test]
    fn exact_turns_by_the_step_agree_with_libm() {
        for h in [1e-5, 1e-3, 0.01, 0.5, 1.0] {
            let turns = TimeTurns::new(h);
            let mut t = SinCos::of(0.0);
            let mut worst = 0.0_f64;
            // As carried between anchors: ANCHOR_STEPS turns in a row.
            for k in 1..=ANCHOR_STEPS {
                t = t.turned(&turns.full);
                let want = SinCos::of(k as f64 * h);
                worst = worst.max((t.sin - want.sin).abs().max((t.cos - want.cos).abs()));
            }
            assert!(worst <= 64.0 * f64::EPSILON, "h = {h}: {worst:e}");
            let mid = SinCos::of(0.3).turned(&turns.half);
            assert!(ulps(mid.sin, (0.3 + h / 2.0).sin()) <= 2.0, "h = {h}");
        }
    }

    fn velocities() -> impl Iterator<Item = [f64; 3]> {
        let vals = [-1.3, -0.2, 0.0, 0.05, 0.7, 2.0];
        vals.into_iter().flat_map(move |u| {
            vals.into_iter()
                .flat_map(move |v| vals.into_iter().map(move |r| [u, v, r]))
        })
    }

    /// The expanded right-hand side is the model's ν̇ (matrix form, with Γ of eq. 3) and
    /// R(ψ) ν, to rounding, for both parameter sets, several disturbance scales and headings.
    #[test]
    fn expanded_derivative_is_the_models() {
        use asv_shared::model::{Vec3, disturbance_with_sin};
        let mut worst = 0.0_f64;
        for preset in [ModelPreset::Paper, ModelPreset::Cybership2] {
            let model = VesselModel::preset(preset);
            for k in [0.0, 1.0, 2.5] {
                let rhs = Rhs::<Pair>::new(&model, k);
                for (i, [u, v, r]) in velocities().enumerate() {
                    let psi = -3.0 + 0.37 * i as f64;
                    let (sin_t, tau) = ((0.1 * i as f64).sin(), [3.0, -1.5, 0.7]);
                    let x = [1.0, -2.0, psi, u, v, r];
                    let got = rhs
                        .derivative(
                            &LaneState::new(&x),
                            SinCos::of(psi).lanes(),
                            &rhs.stage_terms(sin_t, &rhs.thrust_accel(&tau)),
                        )
                        .state();
                    let nu = Vec3::new(u, v, r);
                    let gamma = disturbance_with_sin(sin_t, &nu, k);
                    let nu_dot = model.nu_dot(psi, &nu, &Vec3::from(tau), &gamma);
                    let (s, c) = psi.sin_cos();
                    let want = [c * u - s * v, s * u + c * v, r, nu_dot[0], nu_dot[1], nu_dot[2]];
                    for (g, w) in got.iter().zip(want) {
                        worst = worst.max((g - w).abs() / w.abs().max(1.0));
                    }
                }
            }
        }
        assert!(worst <= 1e-13, "worst relative difference {worst:e}");
    }

    /// The bits of a step's state and heading.
    fn bits<L: Lanes>(s: &Stepped<L>) -> Vec<u64> {
        let heading = SinCos::from_lanes(s.heading);
        let mut b: Vec<u64> = s.x.state().iter().map(|v| v.to_bits()).collect();
        b.extend([heading.sin, heading.cos].map(f64::to_bits));
        b
    }

    /// Where every turn is small the step takes the series path, and it is the general path to
    /// the bit; where one is not (a 0.1 s step at 1 rad/s) it is the general path's result.
    #[test]
    fn fast_path_is_the_general_step() {
        let rhs = Rhs::<Pair>::new(&VesselModel::preset(ModelPreset::Paper), 1.0);
        // The last but one: the half-step turns are small, the full-step ones are not.
        for (h, r) in [
            (1e-3, 0.3),
            (1e-3, -3.5),
            (1e-2, 0.2),
            (0.1, 1.0),
            (1e-3, 40.0),
            (1e-3, f64::NAN),
        ] {
            let turns = TimeTurns::new(h);
            let x = LaneState::new(&[0.4, -0.1, 2.0, 0.3, -0.2, r]);
            let trig = (SinCos::of(2.0).lanes(), SinCos::of(1.7));
            let tau = [2.0, -1.0, 0.4];
            let accel = rhs.thrust_accel(&tau);
            let fast = step(&rhs, &x, trig, (h, &turns), &accel);
            let general = step_general(&rhs, &x, trig, (h, &turns), &accel);
            assert_eq!(bits(&fast), bits(&general), "h = {h}, r = {r}");
            if (r * h).abs() > SMALL_ANGLE_RAD {
                // The general path took libm there: the end heading is libm's to the bit.
                let end = SinCos::from_lanes(general.heading);
                assert_eq!(end, SinCos::of(general.x.psi()), "h = {h}, r = {r}");
            }
        }
    }

    /// The SSE2 lanes and the portable ones step to the same bits, on the series path and on
    /// the general one, so a vessel computer that is not x86-64 simulates the same vessel.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn sse2_and_portable_lanes_step_alike() {
        use crate::lanes::Sse2;
        let model = VesselModel::preset(ModelPreset::Cybership2);
        let (portable, sse2) = (Rhs::<Pair>::new(&model, 1.5), Rhs::<Sse2>::new(&model, 1.5));
        for (h, x0) in [
            (1e-3, [0.4, -0.1, 2.0, 0.3, -0.2, 0.1]),
            (1e-3, [-3.0, 7.0, -40.0, -1.2, 0.9, -2.5]),
            (0.05, [0.0, 0.0, 0.5, 1.0, 0.5, 1.0]),
        ] {
            let turns = TimeTurns::new(h);
            let (mut a, mut b) = (LaneState::<Pair>::new(&x0), LaneState::<Sse2>::new(&x0));
            let mut trig_a = (SinCos::of(x0[2]).lanes::<Pair>(), SinCos::of(0.0));
            let mut trig_b = (SinCos::of(x0[2]).lanes::<Sse2>(), SinCos::of(0.0));
            for i in 0..2000 {
                let tau = [5.0 * (i as f64 * 0.01).sin(), -2.0, 1.5 * (i as f64 * 0.003).cos()];
                let sa = step(&portable, &a, trig_a, (h, &turns), &portable.thrust_accel(&tau));
                let sb = step(&sse2, &b, trig_b, (h, &turns), &sse2.thrust_accel(&tau));
                assert_eq!(bits(&sa), bits(&sb), "h = {h}, step {i}");
                (a, trig_a) = (sa.x, (sa.heading, sa.time));
                (b, trig_b) = (sb.x, (sb.heading, sb.time));
            }
        }
    }
}
