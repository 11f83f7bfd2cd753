//! A curve reduced to a bounded number of points as its samples stream in: min/max decimation
//! per time bucket ([`Reducer`]; the x–y path has its own, [`PathReducer`]). For `n` buckets
//! across the time span, each bucket keeps its first and last point and the points where x and
//! y are least and greatest (for a time series, x is the time: first, min, max, last), in time
//! order. At 4 buckets per pixel or more the line drawn covers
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

/// Points an x–y path keeps at most (16 B each); past this it is thinned coarser.
pub const PATH_POINTS_MAX: usize = 1 << 16;

/// An x–y path being reduced. Time buckets do not suit a path: where the vessel moves fast a
/// bucket spans many pixels, and its few points would cut the corners. Instead a point is
/// kept only where it is more than `eps` (in x or y) from the point kept before it: at first
/// every point (`eps` none: a short path is drawn sample by sample); when more than
/// [`PATH_POINTS_MAX`] are kept, `eps` is doubled (from 2⁻¹⁶ of the path's extent) and the
/// points kept so far thinned again, until half of them or fewer remain. The line drawn is
/// within `eps` of every sample, and a spike further out than that survives; a line left
/// with one point (between two gaps) is dropped, as it draws nothing.
#[derive(Debug, Clone, Default)]
pub struct PathReducer {
    out: Polylines,
    line: Vec<(f64, f64)>,
    kept: usize,
    eps: Option<f64>,
    /// The extent of the points so far: least and greatest x and y.
    extent: Option<[f64; 4]>,
}

fn far(a: (f64, f64), b: (f64, f64), eps: f64) -> bool {
    (a.0 - b.0).abs() > eps || (a.1 - b.1).abs() > eps
}

/// `line` with the points within `eps` of the one kept before them left out.
fn thin(line: &mut Vec<(f64, f64)>, eps: f64) {
    let mut last: Option<(f64, f64)> = None;
    line.retain(|&p| {
        let keep = last.is_none_or(|l| far(p, l, eps));
        if keep {
            last = Some(p);
        }
        keep
    });
}

impl PathReducer {
    pub fn new() -> Self {
        Self::default()
    }

    fn break_line(&mut self) {
        if self.line.len() > 1 || (self.eps.is_none() && !self.line.is_empty()) {
            self.out.push(std::mem::take(&mut self.line));
        } else {
            self.kept -= self.line.len();
            self.line.clear();
        }
    }

    /// The next point of the path; `None` (or an unplottable value) is a gap.
    pub fn push(&mut self, point: Option<(f64, f64)>) {
        let Some(p) = point.filter(|&(x, y)| plottable(x) && plottable(y)) else {
            self.break_line();
            return;
        };
        let e = self.extent.get_or_insert([p.0, p.0, p.1, p.1]);
        *e = [e[0].min(p.0), e[1].max(p.0), e[2].min(p.1), e[3].max(p.1)];
        if let (Some(eps), Some(&last)) = (self.eps, self.line.last())
            && !far(p, last, eps)
        {
            return;
        }
        self.line.push(p);
        self.kept += 1;
        if self.kept > PATH_POINTS_MAX {
            self.coarser();
        }
    }

    /// Doubles `eps` and thins what is kept until half the budget or less is used.
    fn coarser(&mut self) {
        let [x0, x1, y0, y1] = self.extent.unwrap_or_default();
        let floor = ((x1 - x0).max(y1 - y0) / 65_536.0).max(1e-300);
        while self.kept > PATH_POINTS_MAX / 2 {
            let eps = self.eps.map_or(floor, |e| (2.0 * e).max(floor));
            self.eps = Some(eps);
            for l in &mut self.out {
                thin(l, eps);
            }
            self.out.retain(|l| l.len() > 1);
            thin(&mut self.line, eps);
            self.kept = self.out.iter().map(Vec::len).sum::<usize>() + self.line.len();
        }
    }

    /// The path's continuous pieces.
    pub fn finish(mut self) -> Polylines {
        if !self.line.is_empty() {
            self.out.push(std::mem::take(&mut self.line));
        }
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
    fn a_path_is_drawn_within_eps_of_every_sample_in_bounded_points() {
        // A fast approach (500 samples across the panel), then 10^6 samples wandering over
        // a small circle many times, with a one-sample spike and gaps.
        let mut r = PathReducer::new();
        let mut samples = Vec::new();
        for i in 0..500 {
            let s = i as f64 / 500.0;
            samples.push(Some((s, s * s)));
        }
        for i in 0..1_000_000 {
            let a = i as f64 * 0.01;
            let p = (1.0 + 0.01 * a.cos(), 1.0 + 0.01 * a.sin());
            samples.push(match i {
                777_777 => Some((1.5, 0.2)),
                _ if i % 100_003 == 0 => None,
                _ => Some(p),
            });
        }
        for &p in &samples {
            r.push(p);
        }
        let eps = r.eps.expect("thinned");
        let lines = r.finish();
        let kept: Vec<(f64, f64)> = lines.concat();
        assert!(kept.len() <= PATH_POINTS_MAX, "{} points", kept.len());
        assert!(kept.contains(&(1.5, 0.2)), "the spike is kept");
        // Every approach sample is kept (they are further apart than eps).
        assert!(eps < 0.002, "eps {eps}");
        for p in samples.iter().take(500).flatten().skip(1) {
            assert!(kept.iter().any(|k| !far(*k, *p, eps)), "{p:?} is drawn");
        }
        assert_eq!(lines.len(), 10 + 1, "a line per gap");
    }

    #[test]
    fn a_short_path_keeps_every_point() {
        let mut r = PathReducer::new();
        let pts = [
            Some((0.0, 0.0)),
            Some((0.0, 0.0)),
            None,
            Some((1.0, 2.0)),
            None,
        ];
        pts.iter().for_each(|&p| r.push(p));
        assert_eq!(
            r.finish(),
            vec![vec![(0.0, 0.0), (0.0, 0.0)], vec![(1.0, 2.0)]]
        );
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
