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
}
