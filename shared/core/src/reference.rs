//! Reference trajectories η_d(t) with analytic first and second derivatives.

use std::f64::consts::PI;

use crate::model::Vec3;
use crate::operator::{Route, Waypoint};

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

/// Peak acceleration along a route leg (m/s²): sets the length of the speed ramps.
pub const ROUTE_MAX_ACCEL_M_S2: f64 = 0.1;
/// Turning counts as this much path (m per rad) in a leg's profile, so a short leg with a
/// large heading change still turns slowly (and a leg of length 0 turns in place).
pub const ROUTE_TURN_LENGTH_M_PER_RAD: f64 = 1.0;

/// The quintic smoothstep `10τ³ - 15τ⁴ + 6τ⁵` on `[0, 1]` and its first two derivatives: the
/// speed ramp of a leg, so that speed, acceleration and jerk are continuous (zero acceleration
/// and jerk at both ends of the ramp).
fn smoothstep5(tau: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    (
        10.0 * t3 - 15.0 * t2 * t2 + 6.0 * t3 * t2,
        30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2,
        60.0 * t - 180.0 * t2 + 120.0 * t3,
    )
}

/// `∫₀^τ smoothstep5 = 2.5τ⁴ - 3τ⁵ + τ⁶` (1/2 at τ = 1): the distance covered in a ramp.
fn smoothstep5_integral(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    let t4 = t * t * t * t;
    2.5 * t4 - 3.0 * t4 * t + t4 * t * t
}

/// Wraps an angle to `(-π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    let w = a - std::f64::consts::TAU * (a / std::f64::consts::TAU).round();
    if w <= -PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// One straight leg with its speed profile: the path parameter `p ∈ [0, 1]` runs along a
/// smooth trapezoid (quintic ramps up and down, cruise between), position and heading are
/// linear in `p`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    /// Start pose and end pose (end heading unwrapped to the nearer turn).
    from: Vec3,
    to: Vec3,
    /// When the leg started (plant time, s).
    t0_s: f64,
    /// Profile length: max(distance, |Δψ| · [`ROUTE_TURN_LENGTH_M_PER_RAD`]) (m).
    length_m: f64,
    /// Cruise speed actually reached (m/s, along the profile length).
    speed_m_s: f64,
    /// Duration of each ramp and of the whole leg (s).
    ramp_s: f64,
    total_s: f64,
}

impl Leg {
    fn new(from: Vec3, target: &Waypoint, t0_s: f64) -> Self {
        let to = Vec3::new(
            target.x,
            target.y,
            from[2] + wrap_angle(target.psi - from[2]),
        );
        let distance = (to.xy() - from.xy()).norm();
        let length_m = distance.max((to[2] - from[2]).abs() * ROUTE_TURN_LENGTH_M_PER_RAD);
        // Ramp time for the cruise speed at the acceleration limit (peak of the quintic ramp
        // is 1.875 v / T); if both ramps do not fit, a lower peak speed with no cruise.
        let mut speed = target.speed;
        let mut ramp = 1.875 * speed / ROUTE_MAX_ACCEL_M_S2;
        if speed * ramp > length_m {
            speed = (length_m * ROUTE_MAX_ACCEL_M_S2 / 1.875).sqrt();
            ramp = 1.875 * speed / ROUTE_MAX_ACCEL_M_S2;
        }
        let total_s = if length_m > 0.0 {
            2.0 * ramp + (length_m - speed * ramp) / speed
        } else {
            0.0
        };
        Self {
            from,
            to,
            t0_s,
            length_m,
            speed_m_s: speed,
            ramp_s: ramp,
            total_s,
        }
    }

    /// Path parameter `p` and its first two time derivatives at `t_s`.
    fn profile(&self, t_s: f64) -> (f64, f64, f64) {
        let tau = t_s - self.t0_s;
        if self.length_m <= 0.0 || tau >= self.total_s {
            return (1.0, 0.0, 0.0);
        }
        let (v, tr, l) = (self.speed_m_s, self.ramp_s, self.length_m);
        let (s, ds, dds) = if tau <= 0.0 {
            (0.0, 0.0, 0.0)
        } else if tau < tr {
            let (f, df, _) = smoothstep5(tau / tr);
            (v * tr * smoothstep5_integral(tau / tr), v * f, v * df / tr)
        } else if tau <= self.total_s - tr {
            (v * tr / 2.0 + v * (tau - tr), v, 0.0)
        } else {
            let back = (self.total_s - tau) / tr;
            let (f, df, _) = smoothstep5(back);
            (l - v * tr * smoothstep5_integral(back), v * f, -v * df / tr)
        };
        (s / l, ds / l, dds / l)
    }

    fn sample(&self, t_s: f64) -> ReferenceSample {
        let (p, dp, ddp) = self.profile(t_s);
        let delta = self.to - self.from;
        ReferenceSample {
            eta_d: self.from + p * delta,
            eta_d_dot: dp * delta,
            eta_d_ddot: ddp * delta,
        }
    }

    /// Signed distance of `eta`'s position from the leg's line (m, positive to the left).
    fn cross_track_m(&self, eta: &Vec3) -> f64 {
        let d = self.to.xy() - self.from.xy();
        let r = eta.xy() - self.from.xy();
        let len = d.norm();
        if len < 1e-9 {
            r.norm()
        } else {
            (d.x * r.y - d.y * r.x) / len
        }
    }
}

/// How far a route has got.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RouteProgress {
    /// The leg being flown (0-based; equal to `legs` when done).
    pub leg: usize,
    /// Legs in the route.
    pub legs: usize,
    /// Fraction of the current leg's path the reference has covered (1 when done).
    pub fraction: f64,
    /// Every waypoint reached.
    pub done: bool,
    /// Signed distance of the vessel from the current leg's line (m, positive to the left);
    /// from the last leg's line when done.
    pub cross_track_m: f64,
}

/// A waypoint route being flown: straight legs from the pose where it started through each
/// waypoint. The reference moves along the current leg on its speed profile and waits at the
/// leg's end; the leg completes when the reference is there *and* the vessel is within the
/// arrival radius of it, and the next leg starts from there at that moment. After the last
/// waypoint the reference holds it. Pure: no allocation, state advanced only by
/// [`RouteFollower::advance`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteFollower {
    route: Route,
    leg_index: usize,
    leg: Leg,
    done: bool,
}

impl RouteFollower {
    /// Starts `route` from the pose `start` at plant time `t0_s`.
    pub fn new(route: &Route, start: Vec3, t0_s: f64) -> Self {
        Self {
            route: *route,
            leg_index: 0,
            leg: Leg::new(start, &route.points()[0], t0_s),
            done: false,
        }
    }

    /// The route flown.
    pub fn route(&self) -> &Route {
        &self.route
    }

    /// Completes legs whose end the reference and the vessel (pose `eta`) have reached by `t_s`.
    pub fn advance(&mut self, t_s: f64, eta: &Vec3) {
        let r = self.route.arrival_radius_m;
        while !self.done
            && t_s >= self.leg.t0_s + self.leg.total_s
            && (eta.xy() - self.leg.to.xy()).norm() <= r
        {
            if self.leg_index + 1 == self.route.points().len() {
                self.done = true;
            } else {
                self.leg_index += 1;
                let next = &self.route.points()[self.leg_index];
                self.leg = Leg::new(self.leg.to, next, t_s);
            }
        }
    }

    /// Moves the profile `delay_s` later (the route paused, as in a hold).
    pub fn delay(&mut self, delay_s: f64) {
        self.leg.t0_s += delay_s;
    }

    /// Progress with the vessel at pose `eta` at plant time `t_s`.
    pub fn progress(&self, t_s: f64, eta: &Vec3) -> RouteProgress {
        let legs = self.route.points().len();
        RouteProgress {
            leg: if self.done { legs } else { self.leg_index },
            legs,
            fraction: if self.done {
                1.0
            } else {
                self.leg.profile(t_s).0
            },
            done: self.done,
            cross_track_m: self.leg.cross_track_m(eta),
        }
    }
}

impl Trajectory for RouteFollower {
    fn sample(&self, t_s: f64) -> ReferenceSample {
        if self.done {
            return StationKeeping { eta_d: self.leg.to }.sample(t_s);
        }
        self.leg.sample(t_s)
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

    fn square(speed: f64) -> Route {
        let w = |x, y, psi| Waypoint { x, y, psi, speed };
        let h = std::f64::consts::FRAC_PI_2;
        Route::new(
            &[
                w(5.0, 0.0, 0.0),
                w(5.0, 5.0, h),
                w(0.0, 5.0, PI),
                w(0.0, 0.0, -h),
            ],
            0.2,
        )
        .expect("valid route")
    }

    #[test]
    fn leg_profile_is_smooth_and_ends_at_the_waypoint() {
        let f = RouteFollower::new(&square(0.3), Vec3::zeros(), 2.0);
        let leg = f.leg;
        // Ramps at the acceleration limit: T = 1.875 v / a, cruise in between.
        assert!((leg.ramp_s - 1.875 * 0.3 / ROUTE_MAX_ACCEL_M_S2).abs() < 1e-12);
        let h = 1e-5;
        let mut peak_accel: f64 = 0.0;
        let mut prev: Option<ReferenceSample> = None;
        for k in 0..4000 {
            let t = 2.0 + f64::from(k) * 0.01;
            let (a, b, m) = (f.sample(t - h), f.sample(t + h), f.sample(t));
            let d = (b.eta_d - a.eta_d) / (2.0 * h);
            let dd = (b.eta_d_dot - a.eta_d_dot) / (2.0 * h);
            assert!((d - m.eta_d_dot).norm() < 1e-6, "velocity at t={t}");
            assert!((dd - m.eta_d_ddot).norm() < 1e-5, "acceleration at t={t}");
            // Continuous acceleration: no step between samples 10 ms apart.
            if let Some(p) = prev {
                assert!(
                    (m.eta_d_ddot - p.eta_d_ddot).norm() < 1e-3,
                    "a step at t={t}"
                );
            }
            peak_accel = peak_accel.max(m.eta_d_ddot[0].abs());
            assert!(m.eta_d_dot[0] <= 0.3 + 1e-12 && m.eta_d_dot[0] >= -1e-12);
            prev = Some(m);
        }
        assert!(
            (peak_accel - ROUTE_MAX_ACCEL_M_S2).abs() < 1e-3,
            "{peak_accel}"
        );
        let end = f.sample(2.0 + leg.total_s + 1.0);
        assert_eq!(end.eta_d, Vec3::new(5.0, 0.0, 0.0));
        assert_eq!(end.eta_d_dot, Vec3::zeros());
        // Cruise at the leg speed halfway.
        let mid = f.sample(2.0 + leg.total_s / 2.0);
        assert!((mid.eta_d_dot[0] - 0.3).abs() < 1e-12);
        assert!((mid.eta_d[0] - 2.5).abs() < 1e-9);
    }

    #[test]
    fn a_short_leg_peaks_below_its_speed() {
        let w = Waypoint {
            x: 0.1,
            y: 0.0,
            psi: 0.0,
            speed: 1.0,
        };
        let f = RouteFollower::new(&Route::new(&[w], 0.05).expect("route"), Vec3::zeros(), 0.0);
        let peak = f.sample(f.leg.total_s / 2.0);
        assert!(peak.eta_d_dot[0] < 1.0 && peak.eta_d_dot[0] > 0.0);
        assert!((peak.eta_d[0] - 0.05).abs() < 1e-9);
    }

    #[test]
    fn legs_complete_only_when_the_vessel_is_within_the_radius() {
        let mut f = RouteFollower::new(&square(0.5), Vec3::zeros(), 0.0);
        let t_end = f.leg.total_s;
        // The reference is at the corner but the vessel is 0.3 m short: the leg waits.
        f.advance(t_end + 5.0, &Vec3::new(4.7, 0.0, 0.0));
        assert_eq!(f.progress(t_end + 5.0, &Vec3::zeros()).leg, 0);
        assert_eq!(f.sample(t_end + 5.0).eta_d, Vec3::new(5.0, 0.0, 0.0));
        // The vessel within the radius before the reference got there: still the first leg.
        let mut g = f;
        g.advance(t_end - 1.0, &Vec3::new(5.0, 0.0, 0.0));
        assert_eq!(g.progress(t_end - 1.0, &Vec3::zeros()).leg, 0);
        // Both there: the second leg starts from the corner at that time, heading turning.
        f.advance(t_end + 6.0, &Vec3::new(4.9, 0.1, 0.0));
        let p = f.progress(t_end + 6.0, &Vec3::new(5.0, 1.0, 0.0));
        assert_eq!((p.leg, p.legs, p.done), (1, 4, false));
        assert!(p.fraction.abs() < 1e-12);
        // Cross-track: 0.2 m to the right of the northbound leg is negative.
        let p = f.progress(t_end + 6.0, &Vec3::new(5.2, 1.0, 0.0));
        assert!((p.cross_track_m + 0.2).abs() < 1e-12);
        let later = f.sample(t_end + 6.0 + f.leg.total_s);
        assert!((later.eta_d - Vec3::new(5.0, 5.0, std::f64::consts::FRAC_PI_2)).norm() < 1e-12);
        // Fly the rest with the vessel exactly on the reference.
        let mut t = t_end + 6.0;
        while !f.progress(t, &Vec3::zeros()).done && t < 1000.0 {
            t += 0.01;
            let eta = f.sample(t).eta_d;
            f.advance(t, &eta);
        }
        let p = f.progress(t, &Vec3::zeros());
        assert!(p.done && p.leg == 4 && p.fraction == 1.0);
        // The last leg turns the short way, from π to 3π/2 (= -π/2 unwrapped).
        assert!((f.sample(t).eta_d - Vec3::new(0.0, 0.0, 1.5 * PI)).norm() < 1e-12);
    }

    #[test]
    fn delay_pauses_the_profile() {
        let mut f = RouteFollower::new(&square(0.5), Vec3::zeros(), 0.0);
        let before = f.sample(3.0);
        f.delay(10.0);
        assert_eq!(f.sample(13.0), before);
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
