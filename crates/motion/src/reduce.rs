//! Data reduction of sampled joint curves (paper sec. 4.2): the fewest keys within an angular
//! tolerance, then a smooth re-sampling through them, so that a corrected motion can be edited
//! with curve tools and played back.
//!
//! Two steps per curve:
//! 1. [`fewest_linear_keys`]: the smallest set of samples (first and last included) whose
//!    piecewise-linear interpolation stays within `tolerance` of every sample — an exact
//!    shortest path over the samples, each candidate segment checked in O(1) by the cone of
//!    slopes that keeps the samples it spans within tolerance (O(n²) per curve).
//! 2. [`reduce`]: the same keys joined by a C¹ cubic Hermite curve (tangents by the
//!    non-uniform three-point difference at each key, one-sided at the ends); wherever a sample
//!    leaves the tolerance, the worst sample of that segment becomes a key, until none does.
//!    Then each key the smooth curve can do without (still within tolerance everywhere) is
//!    dropped, in time order. The smooth curve re-sampled at the original times is within
//!    tolerance of every sample, checked on the result.

/// The result of reducing one curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Reduction {
    /// Sample indices kept as keys of the smooth curve, increasing, first and last included.
    pub keys: Vec<usize>,
    /// Keys of the fewest-key piecewise-linear curve (step 1).
    pub linear_keys: usize,
    /// The smooth curve re-sampled at every original time.
    pub resampled: Vec<f64>,
    /// Largest |resampled − original| over the samples.
    pub max_error: f64,
}

/// The fewest samples whose linear interpolation is within `tolerance` of every sample of
/// `(time, y)`. `time` strictly increasing; returns sample indices, first and last included.
///
/// ```
/// use aplomb_motion::reduce::fewest_linear_keys;
/// let t: Vec<f64> = (0..11).map(|i| i as f64).collect();
/// let y: Vec<f64> = t.iter().map(|&x| (x - 5.0f64).abs()).collect(); // a V
/// assert_eq!(fewest_linear_keys(&t, &y, 1e-9), vec![0, 5, 10]);
/// ```
pub fn fewest_linear_keys(time: &[f64], y: &[f64], tolerance: f64) -> Vec<usize> {
    let n = y.len();
    assert_eq!(time.len(), n, "one time per sample");
    if n <= 2 {
        return (0..n).collect();
    }
    let mut cost = vec![usize::MAX; n];
    let mut from = vec![0; n];
    cost[0] = 0;
    for i in 0..n - 1 {
        if cost[i] == usize::MAX {
            continue;
        }
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for j in i + 1..n {
            let dt = time[j] - time[i];
            let slope = (y[j] - y[i]) / dt;
            // segment i→j keeps i+1..j−1 within tolerance
            if slope >= lo && slope <= hi && cost[i] + 1 < cost[j] {
                cost[j] = cost[i] + 1;
                from[j] = i;
            }
            // sample j constrains the longer segments
            lo = lo.max((y[j] - tolerance - y[i]) / dt);
            hi = hi.min((y[j] + tolerance - y[i]) / dt);
            if lo > hi {
                break;
            }
        }
    }
    let mut keys = vec![n - 1];
    while *keys.last().expect("non-empty") != 0 {
        let k = from[*keys.last().expect("non-empty")];
        keys.push(k);
    }
    keys.reverse();
    keys
}

/// Evaluates the C¹ cubic Hermite curve through `(key_time, key_value)` at `times`.
pub fn hermite(key_time: &[f64], key_value: &[f64], times: &[f64]) -> Vec<f64> {
    let m = key_time.len();
    assert!(m >= 1 && key_value.len() == m, "keys and values of the same non-zero length");
    if m == 1 {
        return vec![key_value[0]; times.len()];
    }
    let slope = |a: usize, b: usize| (key_value[b] - key_value[a]) / (key_time[b] - key_time[a]);
    let tangent: Vec<f64> = (0..m)
        .map(|k| {
            if k == 0 {
                slope(0, 1)
            } else if k == m - 1 {
                slope(m - 2, m - 1)
            } else {
                // derivative at key k of the parabola through keys k−1, k, k+1
                let (h0, h1) = (key_time[k] - key_time[k - 1], key_time[k + 1] - key_time[k]);
                (h1 * slope(k - 1, k) + h0 * slope(k, k + 1)) / (h0 + h1)
            }
        })
        .collect();
    times
        .iter()
        .map(|&t| {
            let s = key_time.partition_point(|&x| x <= t).clamp(1, m - 1);
            let (a, b) = (s - 1, s);
            let h = key_time[b] - key_time[a];
            let u = ((t - key_time[a]) / h).clamp(0.0, 1.0);
            let (u2, u3) = (u * u, u * u * u);
            (2.0 * u3 - 3.0 * u2 + 1.0) * key_value[a]
                + (u3 - 2.0 * u2 + u) * h * tangent[a]
                + (-2.0 * u3 + 3.0 * u2) * key_value[b]
                + (u3 - u2) * h * tangent[b]
        })
        .collect()
}

/// Reduces one sampled curve to keys within `tolerance` (rad) and re-samples it smoothly.
///
/// ```
/// use aplomb_motion::reduce::reduce;
/// let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect();
/// let y: Vec<f64> = t.iter().map(|&x| (3.0 * x).sin()).collect();
/// let r = reduce(&t, &y, 1e-3);
/// assert!(r.max_error <= 1e-3);
/// // a smooth curve needs fewer keys than the fewest linear ones, and far fewer than samples
/// assert!(r.keys.len() < r.linear_keys && r.linear_keys < 200 / 2, "{} {}", r.keys.len(), r.linear_keys);
/// ```
pub fn reduce(time: &[f64], y: &[f64], tolerance: f64) -> Reduction {
    let linear = fewest_linear_keys(time, y, tolerance);
    let mut keys = linear.clone();
    let smooth = |keys: &[usize]| {
        let kt: Vec<f64> = keys.iter().map(|&k| time[k]).collect();
        let kv: Vec<f64> = keys.iter().map(|&k| y[k]).collect();
        hermite(&kt, &kv, time)
    };
    let within = |r: &[f64]| r.iter().zip(y).all(|(a, b)| (a - b).abs() <= tolerance);
    // where the smooth curve leaves the tolerance, the worst sample of the segment becomes a key
    let mut resampled = smooth(&keys);
    loop {
        let mut added = Vec::new();
        for w in keys.windows(2) {
            let worst = (w[0] + 1..w[1])
                .map(|i| (i, (resampled[i] - y[i]).abs()))
                .filter(|&(_, e)| e > tolerance)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, _)) = worst {
                added.push(i);
            }
        }
        if added.is_empty() {
            break;
        }
        keys.extend(added);
        keys.sort_unstable();
        resampled = smooth(&keys);
    }
    // the smooth curve needs fewer keys than the linear one: drop each key it can do without
    let mut k = 1;
    while k + 1 < keys.len() {
        let mut fewer = keys.clone();
        fewer.remove(k);
        let r = smooth(&fewer);
        if within(&r) {
            keys = fewer;
            resampled = r;
        } else {
            k += 1;
        }
    }
    let max_error = resampled.iter().zip(y).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    Reduction { keys, linear_keys: linear.len(), resampled, max_error }
}

/// Reduces every joint curve of `motion` within `tolerance` (rad); returns the smoothly
/// re-sampled motion (same times and root path) and each joint's reduction.
pub fn reduce_motion(motion: &crate::Motion, tolerance: f64) -> (crate::Motion, Vec<Reduction>) {
    let reductions: Vec<Reduction> =
        (0..motion.joints.len()).map(|j| reduce(&motion.time, &motion.curve(j), tolerance)).collect();
    let mut out = motion.clone();
    for (k, row) in out.angles.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = reductions[j].resampled[k];
        }
    }
    (out, reductions)
}
