//! Order statistics of a timing quantity, in microseconds: one type for `asv log stats`, the
//! `asv run` summary, `asv bench loop` and the loop analysis. Exact (nearest rank) from a
//! slice of samples, or within 3 significant digits from a histogram of nanosecond samples
//! when a log holds too many to keep.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Order statistics of one quantity (µs). All zero for no samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles of `xs` (µs; reordered). All zero for no samples.
    pub fn of(xs: &mut [f64]) -> Self {
        if xs.is_empty() {
            return Self::default();
        }
        xs.sort_by(f64::total_cmp);
        let n = xs.len();
        let rank = |q: f64| xs[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Self {
            count: n as u64,
            p50: rank(0.5),
            p90: rank(0.9),
            p99: rank(0.99),
            p999: rank(0.999),
            max: xs[n - 1],
            mean: xs.iter().sum::<f64>() / n as f64,
        }
    }
}

/// Collects nanosecond samples up to an hour (longer ones count as an hour) in constant
/// memory; reports microseconds with 3 significant digits.
pub(crate) struct NsHistogram {
    h: Option<Histogram<u64>>,
}

impl NsHistogram {
    pub(crate) fn new() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, 3_600_000_000_000, 3).ok(),
        }
    }

    pub(crate) fn record(&mut self, ns: u64) {
        if let Some(h) = &mut self.h {
            h.saturating_record(ns);
        }
    }

    /// The percentiles of the samples recorded, `None` without any.
    pub(crate) fn percentiles(&self) -> Option<Percentiles> {
        let h = self.h.as_ref().filter(|h| !h.is_empty())?;
        let us = |ns: u64| ns as f64 / 1e3;
        Some(Percentiles {
            count: h.len(),
            p50: us(h.value_at_quantile(0.5)),
            p90: us(h.value_at_quantile(0.9)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
            mean: h.mean() / 1e3,
        })
    }
}

/// Distinct values counted at most; past this, values are rounded down to 8 fewer significant
/// bits (first 44 of the 52, then 36, ...) until they fit again.
pub const DISTINCT_MAX: usize = 1 << 16;

/// Order statistics of non-negative values in memory bounded by [`DISTINCT_MAX`]: each
/// distinct value with its count. Exact (the same figures as [`Percentiles::of`] on all the
/// values) while at most `DISTINCT_MAX` distinct values were added — a log's time steps and
/// solver iteration counts take a handful.
#[derive(Debug, Clone, Default)]
pub(crate) struct ValueCounts {
    /// By the value's bits (ordered like the value for non-negative floats).
    counts: std::collections::BTreeMap<u64, u64>,
    n: u64,
    /// Low mantissa bits cleared from every value.
    rounded_bits: u32,
}

impl ValueCounts {
    /// Adds `x` (NaN and negative values are ignored).
    pub(crate) fn add(&mut self, x: f64) {
        if x.is_nan() || x.is_sign_negative() {
            return;
        }
        let mask = !0u64 << self.rounded_bits;
        *self.counts.entry(x.to_bits() & mask).or_insert(0) += 1;
        self.n += 1;
        while self.counts.len() > DISTINCT_MAX && self.rounded_bits < 52 {
            self.rounded_bits = (self.rounded_bits + 8).min(52);
            let mask = !0u64 << self.rounded_bits;
            let mut coarse = std::collections::BTreeMap::new();
            for (k, c) in std::mem::take(&mut self.counts) {
                *coarse.entry(k & mask).or_insert(0) += c;
            }
            self.counts = coarse;
        }
    }

    /// The value at position `k` (from 0) in ascending order.
    fn nth(&self, k: u64) -> Option<f64> {
        let mut seen = 0;
        for (&bits, &c) in &self.counts {
            seen += c;
            if k < seen {
                return Some(f64::from_bits(bits));
            }
        }
        None
    }

    /// The median (the upper one of an even count), `None` without values.
    pub(crate) fn median(&self) -> Option<f64> {
        (self.n > 0).then(|| self.nth(self.n / 2)).flatten()
    }

    /// The nearest-rank percentiles, as [`Percentiles::of`] (the mean summed in ascending
    /// order, as there).
    pub(crate) fn percentiles(&self) -> Percentiles {
        let n = self.n;
        if n == 0 {
            return Percentiles::default();
        }
        let rank = |q: f64| {
            let r = ((q * n as f64).ceil() as u64).clamp(1, n) - 1;
            self.nth(r).unwrap_or(0.0)
        };
        let mut sum = std::iter::empty::<f64>().sum::<f64>();
        for (&bits, &c) in &self.counts {
            let x = f64::from_bits(bits);
            for _ in 0..c {
                sum += x;
            }
        }
        Percentiles {
            count: n,
            p50: rank(0.5),
            p90: rank(0.9),
            p99: rank(0.99),
            p999: rank(0.999),
            max: rank(1.0),
            mean: sum / n as f64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_nearest_rank() {
        let mut xs: Vec<f64> = (1..=1000).map(f64::from).collect();
        let p = Percentiles::of(&mut xs);
        assert_eq!(
            (p.count, p.p50, p.p90, p.p99, p.p999, p.max, p.mean),
            (1000, 500.0, 900.0, 990.0, 999.0, 1000.0, 500.5)
        );
        assert_eq!(Percentiles::of(&mut []), Percentiles::default());
    }

    #[test]
    fn histogram_agrees_with_the_exact_percentiles_to_three_digits() {
        let mut h = NsHistogram::new();
        assert_eq!(h.percentiles(), None);
        let mut exact: Vec<f64> = Vec::new();
        for k in 1..=10_000u64 {
            let ns = 1_000 + (k * 7_919) % 100_000;
            h.record(ns);
            exact.push(ns as f64 / 1e3);
        }
        let (a, b) = (
            h.percentiles().expect("samples"),
            Percentiles::of(&mut exact),
        );
        assert_eq!(a.count, b.count);
        for (x, y) in [
            (a.p50, b.p50),
            (a.p90, b.p90),
            (a.p99, b.p99),
            (a.p999, b.p999),
            (a.max, b.max),
            (a.mean, b.mean),
        ] {
            assert!((x - y).abs() <= 1e-3 * y, "{x} vs {y}");
        }
    }
    #[test]
    fn value_counts_agree_with_the_exact_percentiles() {
        let mut counts = ValueCounts::default();
        let mut xs = Vec::new();
        for k in 0..10_000u64 {
            let x = ((k * 7_919) % 37) as f64 * 0.25 + 1.0;
            counts.add(x);
            xs.push(x);
        }
        let mut sorted = xs.clone();
        sorted.sort_by(f64::total_cmp);
        assert_eq!(counts.median(), Some(sorted[sorted.len() / 2]));
        assert_eq!(counts.percentiles(), Percentiles::of(&mut xs));
        assert_eq!(ValueCounts::default().percentiles(), Percentiles::default());
        // Past the distinct bound the values are rounded, the count kept.
        let mut many = ValueCounts::default();
        for k in 0..(DISTINCT_MAX as u64 + 10) {
            many.add(1.0 + k as f64 * 1e-9);
        }
        assert!(many.counts.len() <= DISTINCT_MAX);
        assert_eq!(many.percentiles().count, DISTINCT_MAX as u64 + 10);
        assert!((many.median().unwrap_or(0.0) - 1.0).abs() < 1e-4);
    }
}
