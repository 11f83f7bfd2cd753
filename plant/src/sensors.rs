//! The plant's simulated sensors (`[sensors]`, docs/estimation.md): position, heading and
//! body velocity, each `truth + bias + N(0, std²)` per component, sampled on the plant ticks at
//! the channel's rate and held in between. Seeded: one seed, one sequence of measurements.
//! Pure: no I/O, no clock, no allocation in a sample.

use asv_shared::config::SensorsConfig;
use asv_shared::messages::{MEAS_ALL, MEAS_HEADING, MEAS_POSITION, MEAS_VELOCITY};
use asv_shared::model::Vec3;

/// A small seeded generator: xoshiro256++ (Blackman and Vigna) seeded through splitmix64,
/// with normal deviates by the Box–Muller transform. Deterministic on every platform.
#[derive(Debug, Clone, PartialEq)]
pub struct Rng {
    s: [u64; 4],
    /// The second deviate of the last Box–Muller pair, not yet handed out.
    spare: Option<f64>,
}

/// One step of splitmix64 (the recommended seeder of the xoshiro family).
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Rng {
    /// The generator of `seed` (any value, 0 included).
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        Self {
            s: std::array::from_fn(|_| splitmix64(&mut sm)),
            spare: None,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in (0, 1]: the top 53 bits, shifted off zero (a logarithm's argument).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal deviate (Box–Muller, both values of each pair used).
    pub fn normal(&mut self) -> f64 {
        if let Some(x) = self.spare.take() {
            return x;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let radius = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(radius * s);
        radius * c
    }
}

/// What the sensors report at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// `[x m, y m, psi rad]`.
    pub eta: Vec3,
    /// `[u m/s, v m/s, r rad/s]`.
    pub nu: Vec3,
    /// The channels sampled at this tick (`MEAS_*` bits).
    pub fresh: u32,
}

/// The component ranges `[x, y, psi, u, v, r]` of each channel and its `meas_fresh` bit.
const CHANNELS: [(std::ops::Range<usize>, u32); 3] = [
    (0..2, MEAS_POSITION),
    (2..3, MEAS_HEADING),
    (3..6, MEAS_VELOCITY),
];

/// The sensor suite of one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensors {
    enabled: bool,
    std: [f64; 6],
    bias: [f64; 6],
    /// Samples per tick of each channel (rate / tick rate, in (0, 1]).
    per_tick: [f64; 3],
    rng: Rng,
    held: [f64; 6],
    fresh: u32,
}

impl Sensors {
    /// The sensors of `cfg` on a plant ticking at `tick_hz` (validated configs). Nothing is
    /// held until the first [`Sensors::sample`].
    pub fn new(cfg: &SensorsConfig, tick_hz: f64) -> Self {
        let (p, h, v) = (&cfg.position, &cfg.heading, &cfg.velocity);
        Self {
            enabled: cfg.enabled,
            std: cfg.std6(),
            bias: [
                p.bias[0], p.bias[1], h.bias[0], v.bias[0], v.bias[1], v.bias[2],
            ],
            per_tick: [
                p.rate_hz(tick_hz) / tick_hz,
                h.rate_hz(tick_hz) / tick_hz,
                v.rate_hz(tick_hz) / tick_hz,
            ],
            rng: Rng::new(cfg.seed),
            held: [0.0; 6],
            fresh: 0,
        }
    }

    /// Whether the sensor model is on (off: the measurement is the truth).
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Whether a channel sampling `per_tick` times a tick takes a sample at tick `k`: at tick 0,
    /// and whenever `k · per_tick` passes a whole number.
    fn due(per_tick: f64, k: u64) -> bool {
        // A tolerance far below one sample, so 20 × (5 Hz / 100 Hz) counts as 1.
        let count = |k: u64| (k as f64 * per_tick + 1e-9).floor();
        k == 0 || count(k) != count(k - 1)
    }

    /// Samples the channels due at tick `k` from the true state `(eta, nu)` (call once per
    /// tick, in tick order). Off: the truth, every channel fresh.
    pub fn sample(&mut self, k: u64, eta: &Vec3, nu: &Vec3) -> Measurement {
        let truth = [eta[0], eta[1], eta[2], nu[0], nu[1], nu[2]];
        if !self.enabled {
            self.held = truth;
            self.fresh = MEAS_ALL;
        } else {
            self.fresh = 0;
            for ((range, bit), &per_tick) in CHANNELS.into_iter().zip(&self.per_tick) {
                if !Self::due(per_tick, k) {
                    continue;
                }
                self.fresh |= bit;
                for i in range {
                    self.held[i] = truth[i] + self.bias[i] + self.std[i] * self.rng.normal();
                }
            }
        }
        self.last()
    }

    /// The measurement of the last sample (zero before the first).
    pub fn last(&self) -> Measurement {
        let h = &self.held;
        Measurement {
            eta: Vec3::new(h[0], h[1], h[2]),
            nu: Vec3::new(h[3], h[4], h[5]),
            fresh: self.fresh,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asv_shared::config::SensorChannel;

    #[test]
    fn the_generator_is_deterministic_and_seeds_differ() {
        let draw = |seed| {
            let mut r = Rng::new(seed);
            std::array::from_fn::<u64, 8, _>(|_| r.next_u64())
        };
        assert_eq!(draw(7), draw(7));
        assert_ne!(draw(7), draw(8));
        // Seed 0 is not degenerate (splitmix64 never yields an all-zero xoshiro state).
        assert!(draw(0).iter().any(|&x| x != 0));
    }

    #[test]
    fn uniform_and_normal_have_their_moments() {
        const N: usize = 200_000;
        let mut r = Rng::new(42);
        let (mut sum, mut sum_sq, mut min) = (0.0, 0.0, f64::MAX);
        for _ in 0..N {
            let u = r.uniform();
            assert!(u > 0.0 && u <= 1.0);
            min = min.min(u);
            sum += u;
            sum_sq += u * u;
        }
        let mean = sum / N as f64;
        // Uniform(0, 1): mean 1/2, variance 1/12; the bounds are ~5 standard errors.
        assert!(
            (mean - 0.5).abs() < 5.0 * (1.0 / 12.0 / N as f64).sqrt(),
            "{mean}"
        );
        assert!((sum_sq / N as f64 - mean * mean - 1.0 / 12.0).abs() < 2e-3);
        assert!(min < 1e-4);

        let (mut sum, mut sum_sq, mut beyond_2) = (0.0, 0.0, 0usize);
        for _ in 0..N {
            let x = r.normal();
            sum += x;
            sum_sq += x * x;
            beyond_2 += usize::from(x.abs() > 2.0);
        }
        let mean = sum / N as f64;
        let std = (sum_sq / N as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 5.0 / (N as f64).sqrt(), "mean {mean}");
        // The standard error of a sample std is about 1 / sqrt(2N).
        assert!(
            (std - 1.0).abs() < 5.0 / (2.0 * N as f64).sqrt(),
            "std {std}"
        );
        // P(|x| > 2) = 4.55 % for a normal distribution (a uniform or triangular one differs).
        let tail = beyond_2 as f64 / N as f64;
        assert!((tail - 0.0455).abs() < 0.003, "tail {tail}");
    }

    fn noisy() -> SensorsConfig {
        SensorsConfig {
            enabled: true,
            seed: 3,
            position: SensorChannel {
                std: [0.5, 0.25],
                bias: [1.0, -2.0],
                rate_hz: Some(5.0),
            },
            heading: SensorChannel {
                std: [0.01],
                bias: [0.0],
                rate_hz: Some(50.0),
            },
            velocity: SensorChannel {
                std: [0.0, 0.0, 0.0],
                bias: [0.0, 0.0, 0.5],
                rate_hz: None,
            },
        }
    }

    #[test]
    fn channels_sample_at_their_rate_and_hold_between() {
        let mut s = Sensors::new(&noisy(), 100.0);
        let (eta, nu) = (Vec3::new(3.0, 4.0, 0.5), Vec3::new(0.1, 0.2, 0.3));
        let mut position_ticks = Vec::new();
        let mut heading_samples = 0;
        let mut previous = s.sample(0, &eta, &nu);
        assert_eq!(previous.fresh, MEAS_ALL);
        for k in 1..100 {
            let m = s.sample(k, &eta, &nu);
            if m.fresh & MEAS_POSITION != 0 {
                position_ticks.push(k);
            } else {
                assert_eq!([m.eta[0], m.eta[1]], [previous.eta[0], previous.eta[1]]);
            }
            heading_samples += usize::from(m.fresh & MEAS_HEADING != 0);
            // Velocity every tick, noise-free: truth plus bias exactly.
            assert!(m.fresh & MEAS_VELOCITY != 0);
            assert_eq!(m.nu, Vec3::new(0.1, 0.2, 0.8));
            previous = m;
        }
        assert_eq!(position_ticks, [20, 40, 60, 80]);
        assert_eq!(heading_samples, 49);
    }

    #[test]
    fn noise_has_the_configured_bias_and_std() {
        let mut s = Sensors::new(&noisy(), 5.0); // position fresh every tick
        let (eta, nu) = (Vec3::new(3.0, 4.0, 0.5), Vec3::zeros());
        const N: u64 = 50_000;
        let (mut sum, mut sum_sq) = ([0.0; 2], [0.0; 2]);
        for k in 0..N {
            let m = s.sample(k, &eta, &nu);
            assert!(m.fresh & MEAS_POSITION != 0);
            for i in 0..2 {
                let e = m.eta[i] - eta[i];
                sum[i] += e;
                sum_sq[i] += e * e;
            }
        }
        for (i, (bias, std)) in [(1.0, 0.5), (-2.0, 0.25)].into_iter().enumerate() {
            let mean = sum[i] / N as f64;
            let sd = (sum_sq[i] / N as f64 - mean * mean).sqrt();
            assert!(
                (mean - bias).abs() < 5.0 * std / (N as f64).sqrt(),
                "{i}: {mean}"
            );
            assert!((sd - std).abs() < 0.02 * std, "{i}: {sd}");
        }
    }

    #[test]
    fn off_is_the_truth_every_tick_and_one_seed_one_run() {
        let mut off = Sensors::new(&SensorsConfig::default(), 100.0);
        let (eta, nu) = (Vec3::new(1.0, 2.0, 3.0), Vec3::new(4.0, 5.0, 6.0));
        assert!(!off.enabled());
        for k in 0..5 {
            assert_eq!(
                off.sample(k, &eta, &nu),
                Measurement {
                    eta,
                    nu,
                    fresh: MEAS_ALL
                }
            );
        }
        let run = |seed| {
            let mut s = Sensors::new(&SensorsConfig { seed, ..noisy() }, 100.0);
            (0..50).map(|k| s.sample(k, &eta, &nu)).collect::<Vec<_>>()
        };
        assert_eq!(run(9), run(9));
        assert_ne!(run(9), run(10));
    }
}
