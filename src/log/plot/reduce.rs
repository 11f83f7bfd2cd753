//! A curve reduced to a bounded number of points as its samples stream in: min/max decimation
//! per time bucket. For `n` buckets across the time span, each bucket keeps its first and last
//! point and the points where x and y are least and greatest (for a time series, x is the time:
//! first, min, max, last), in time order. At 4 buckets per pixel or more the line drawn covers
//! the same pixels as the line through every sample: within a bucket it runs from the bucket's
//! least to its greatest value, and its ends join the neighbours as before.
//!
//! A gap (a missing or unplottable value) breaks the line, as in the figure model. A bucket
//! keeps two pieces at most: the points before its first gap, and those after it (later gaps
//! in the same bucket, less than a pixel apart, are joined over); a bucket that ends in a gap
//! ends the line.

/// Continuous pieces of a curve.
pub type Polylines = Vec<Vec<(f64, f64)>>;

/// Values beyond this are not drawn (a diverging run would squash every other curve).
pub const PLOT_LIMIT: f64 = 1e12;

pub fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() < PLOT_LIMIT
}

/// How a curve keeps its points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Keep {
    /// Every point (a series no longer than the bucket count).
    Every,
    /// First, extremes and last of each of `n` equal time buckets across `t0..=t1`.
    Buckets { t0: f64, t1: f64, n: usize },
}

/// The bucket of time `t` (0 for [`Keep::Every`]; a time outside the span, or not finite, goes
/// to the nearest end).
pub fn bucket_index(keep: Keep, t: f64) -> usize {
    let Keep::Buckets { t0, t1, n } = keep else {
        return 0;
    };
    let f = (t - t0) / (t1 - t0) * n as f64;
    if f.is_finite() && f > 0.0 {
        (f as usize).min(n.saturating_sub(1))
    } else if f == f64::INFINITY {
        n.saturating_sub(1)
    } else {
        0
    }
}

/// One point of a bucket with its place in the curve.
type Indexed = (u64, (f64, f64));

/// The points of a piece of a bucket worth keeping.
#[derive(Debug, Clone, Copy)]
struct Extremes {
    first: Indexed,
    last: Indexed,
    lo_x: Indexed,
    hi_x: Indexed,
    lo_y: Indexed,
    hi_y: Indexed,
}

impl Extremes {
    fn new(p: Indexed) -> Self {
        Self {
            first: p,
            last: p,
            lo_x: p,
            hi_x: p,
            lo_y: p,
            hi_y: p,
        }
    }

    fn add(&mut self, p: Indexed) {
        let (_, (x, y)) = p;
        self.last = p;
        if x < self.lo_x.1.0 {
            self.lo_x = p;
        }
        if x > self.hi_x.1.0 {
            self.hi_x = p;
        }
        if y < self.lo_y.1.1 {
            self.lo_y = p;
        }
        if y > self.hi_y.1.1 {
            self.hi_y = p;
        }
    }

    /// The kept points, each once, in curve order.
    fn points(&self) -> impl Iterator<Item = (f64, f64)> {
        let mut all = [
            self.first, self.lo_x, self.hi_x, self.lo_y, self.hi_y, self.last,
        ];
        all.sort_by_key(|p| p.0);
        let mut prev = None;
        all.into_iter().filter_map(move |(i, p)| {
            let new = prev != Some(i);
            prev = Some(i);
            new.then_some(p)
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    index: usize,
    before_gap: Option<Extremes>,
    gap: bool,
    after_gap: Option<Extremes>,
    ends_in_gap: bool,
}

/// A curve being reduced: points (or gaps) in, polylines out.
#[derive(Debug, Clone)]
pub struct Reducer {
    keep: Keep,
    out: Polylines,
    line: Vec<(f64, f64)>,
    bucket: Option<Bucket>,
    count: u64,
}

impl Reducer {
    pub fn new(keep: Keep) -> Self {
        Self {
            keep,
            out: Vec::new(),
            line: Vec::new(),
            bucket: None,
            count: 0,
        }
    }

    fn break_line(&mut self) {
        if !self.line.is_empty() {
            self.out.push(std::mem::take(&mut self.line));
        }
    }

    /// The bucket of time `t` (never before the current one: a curve's points stay in the
    /// order they came, whatever their stamps).
    fn bucket_of(&self, t: f64) -> usize {
        bucket_index(self.keep, t).max(self.bucket.map_or(0, |b| b.index))
    }

    fn flush(&mut self) {
        let Some(b) = self.bucket.take() else {
            return;
        };
        if let Some(e) = b.before_gap {
            self.line.extend(e.points());
        }
        if b.gap {
            self.break_line();
        }
        if let Some(e) = b.after_gap {
            self.line.extend(e.points());
        }
        if b.ends_in_gap {
            self.break_line();
        }
    }

    /// The next point of the curve, at time `t`; `None` (or an unplottable value) is a gap.
    pub fn push(&mut self, t: f64, point: Option<(f64, f64)>) {
        let point = point.filter(|&(x, y)| plottable(x) && plottable(y));
        if self.keep == Keep::Every {
            match point {
                Some(p) => self.line.push(p),
                None => self.break_line(),
            }
            return;
        }
        let k = self.bucket_of(t);
        if self.bucket.is_some_and(|b| b.index != k) {
            self.flush();
        }
        let b = self.bucket.get_or_insert(Bucket {
            index: k,
            before_gap: None,
            gap: false,
            after_gap: None,
            ends_in_gap: false,
        });
        match point {
            Some(p) => {
                let piece = if b.gap {
                    &mut b.after_gap
                } else {
                    &mut b.before_gap
                };
                match piece {
                    Some(e) => e.add((self.count, p)),
                    None => *piece = Some(Extremes::new((self.count, p))),
                }
                b.ends_in_gap = false;
            }
            None => {
                b.gap = true;
                b.ends_in_gap = true;
            }
        }
        self.count += 1;
    }

    /// The curve's continuous pieces.
    pub fn finish(mut self) -> Polylines {
        self.flush();
        self.break_line();
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buckets(n: usize, len: usize) -> Keep {
        Keep::Buckets {
            t0: 0.0,
            t1: (len - 1) as f64,
            n,
        }
    }

    #[test]
    fn every_point_is_kept_with_its_gaps() {
        let mut r = Reducer::new(Keep::Every);
        for (t, p) in [
            (0.0, Some((0.0, 1.0))),
            (1.0, Some((1.0, 2.0))),
            (2.0, None),
            (3.0, Some((2.0, f64::NAN))),
            (4.0, Some((3.0, 1.0))),
        ] {
            r.push(t, p);
        }
        assert_eq!(
            r.finish(),
            vec![vec![(0.0, 1.0), (1.0, 2.0)], vec![(3.0, 1.0)]]
        );
    }

    #[test]
    fn a_one_sample_spike_survives_and_the_points_are_bounded() {
        let len = 1_000_000usize;
        let n = 4800;
        let spike = 654_321usize;
        let dip = 12_345usize;
        let mut r = Reducer::new(buckets(n, len));
        for i in 0..len {
            let t = i as f64;
            let y = match i {
                _ if i == spike => 7.5,
                _ if i == dip => -3.0,
                _ => (t * 1e-4).sin() * 0.01,
            };
            r.push(t, Some((t, y)));
        }
        let lines = r.finish();
        assert_eq!(lines.len(), 1, "no gap, one line");
        let line = &lines[0];
        assert!(line.len() <= 4 * n, "{} points", line.len());
        assert!(line.contains(&(spike as f64, 7.5)), "the spike is kept");
        assert!(line.contains(&(dip as f64, -3.0)), "the dip is kept");
        assert!(line.windows(2).all(|w| w[0].0 < w[1].0), "in time order");
        assert_eq!(line.first(), Some(&(0.0, 0.0)));
        assert_eq!(line.last().map(|p| p.0), Some((len - 1) as f64));
    }

    #[test]
    fn each_bucket_keeps_its_first_extremes_and_last() {
        // A pseudo-random walk: every bucket's least and greatest values are in the output.
        let len = 100_000usize;
        let n = 100;
        let mut y = 0.0f64;
        let mut state = 12_345u64;
        let mut samples = Vec::with_capacity(len);
        for i in 0..len {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            y += ((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5;
            samples.push((i as f64, y));
        }
        let keep = buckets(n, len);
        let mut r = Reducer::new(keep);
        for &(t, y) in &samples {
            r.push(t, Some((t, y)));
        }
        let line = r.finish().concat();
        let mut by_bucket: Vec<Vec<(f64, f64)>> = vec![Vec::new(); n];
        let probe = Reducer::new(keep);
        for &(t, y) in &samples {
            by_bucket[probe.bucket_of(t)].push((t, y));
        }
        for b in &by_bucket {
            let lo = b.iter().copied().min_by(|p, q| p.1.total_cmp(&q.1));
            let hi = b.iter().copied().max_by(|p, q| p.1.total_cmp(&q.1));
            for p in [b.first().copied(), lo, hi, b.last().copied()] {
                let p = p.expect("a sample in each bucket");
                assert!(line.contains(&p), "{p:?} missing");
            }
        }
        assert!(line.len() <= 4 * n);
    }

    #[test]
    fn a_path_keeps_its_extremes_in_both_coordinates() {
        // A circle traced 3 times: each bucket's x and y extremes, at most 6 points a bucket.
        let len = 30_000usize;
        let n = 30;
        let mut r = Reducer::new(buckets(n, len));
        for i in 0..len {
            let a = i as f64 / len as f64 * 6.0 * std::f64::consts::PI;
            r.push(i as f64, Some((a.cos(), a.sin())));
        }
        let line = r.finish().concat();
        assert!(line.len() <= 6 * n);
        let max_x = line.iter().map(|p| p.0).fold(f64::MIN, f64::max);
        let min_y = line.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert!(max_x > 1.0 - 1e-6 && min_y < -1.0 + 1e-6);
    }

    #[test]
    fn gaps_break_the_reduced_line() {
        // 10 buckets of 100 samples; samples 300..500 missing, one NaN at 750.
        let len = 1000usize;
        let mut r = Reducer::new(buckets(10, len));
        for i in 0..len {
            let t = i as f64;
            let p = match i {
                300..500 => None,
                750 => Some((t, f64::NAN)),
                _ => Some((t, 1.0)),
            };
            r.push(t, p);
        }
        let lines = r.finish();
        assert_eq!(lines.len(), 3, "{lines:?}");
        assert_eq!(lines[0].last().map(|p| p.0), Some(299.0));
        assert_eq!(lines[1].first().map(|p| p.0), Some(500.0));
        assert_eq!(lines[1].last().map(|p| p.0), Some(749.0));
        assert_eq!(lines[2].first().map(|p| p.0), Some(751.0));
    }
}
