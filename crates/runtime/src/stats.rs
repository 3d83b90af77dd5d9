//! Time statistics of a loop in fixed memory, and percentiles of a sample.

/// Durations from 100 ns to 100 s in logarithmic bins 1 % wide: percentiles of a whole run,
/// however long, in 16 KiB taken once. The maximum (and the count) are exact; a percentile is
/// the upper edge of its bin, so it is at most 1 % above the true value (values below 100 ns
/// count in the first bin, above 100 s in the last).
#[derive(Clone, Debug)]
pub struct TimeHistogram {
    bins: Box<[u64; BINS]>,
    count: u64,
    max: f64,
}

const LOWEST: f64 = 1e-7;
const RATIO: f64 = 1.01;
const BINS: usize = 2084; // ln(1e9) / ln(1.01), rounded up

impl Default for TimeHistogram {
    fn default() -> Self {
        Self { bins: Box::new([0; BINS]), count: 0, max: 0.0 }
    }
}

impl TimeHistogram {
    /// Counts one duration, s (non-finite or negative values count as 0).
    pub fn record(&mut self, seconds: f64) {
        let x = if seconds.is_finite() && seconds > 0.0 { seconds } else { 0.0 };
        let bin = if x <= LOWEST { 0 } else { (((x / LOWEST).ln() / RATIO.ln()).ceil() as usize).min(BINS - 1) };
        self.bins[bin] += 1;
        self.count += 1;
        self.max = self.max.max(x);
    }

    /// Durations counted.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The duration below which a fraction `p` of the counted ones lie, s (0 when empty).
    pub fn quantile(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count as f64 - 1.0) * p.clamp(0.0, 1.0)).round() as u64;
        let mut seen = 0;
        for (k, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen > rank {
                let edge = if k == 0 { LOWEST } else { LOWEST * RATIO.powi(k as i32) };
                return edge.min(self.max);
            }
        }
        self.max
    }

    /// p50, p99 and the maximum, s.
    pub fn summary(&self) -> [f64; 3] {
        [self.quantile(0.5), self.quantile(0.99), self.max]
    }
}

/// p50, p99 and the maximum of the finite `samples` (NaN when there is none: a tick without
/// a target has a NaN error, and no sample is no figure, not a zero).
pub fn percentiles(samples: &[f64]) -> [f64; 3] {
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return [f64::NAN; 3];
    }
    v.sort_by(f64::total_cmp);
    let pick = |p: f64| v[(((v.len() - 1) as f64 * p).round() as usize).min(v.len() - 1)];
    [pick(0.5), pick(0.99), v[v.len() - 1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histogram_agrees_with_the_sorted_sample_within_one_percent() {
        // a skewed sample: most ticks fast, a tail of slow ones
        let sample: Vec<f64> = (0..100_000)
            .map(|k| {
                let u = ((k * 7919) % 100_000) as f64 / 100_000.0;
                if u < 0.98 {
                    30e-6 + 20e-6 * u
                } else {
                    1e-3 + 0.1 * (u - 0.98)
                }
            })
            .collect();
        let mut h = TimeHistogram::default();
        sample.iter().for_each(|&x| h.record(x));
        let exact = percentiles(&sample);
        let approx = h.summary();
        for (a, e) in approx.iter().zip(&exact) {
            assert!((a - e).abs() <= 0.0101 * e, "{approx:?} vs {exact:?}");
        }
        assert_eq!(approx[2], exact[2], "the maximum is exact");
        assert_eq!(h.count(), 100_000);
        assert_eq!(TimeHistogram::default().summary(), [0.0; 3]);
        assert!(percentiles(&[f64::NAN]).iter().all(|x| x.is_nan()));
    }
}
