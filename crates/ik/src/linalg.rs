//! Small dense kernels on preallocated column-major slices; none allocates.

/// Relative off-diagonal size below which two columns count as orthogonal.
const ORTHOGONALITY: f64 = 1e-14;
/// Sweeps after which the Jacobi rotations stop even if not converged.
const MAX_SWEEPS: usize = 40;
/// Levels with at most this many rows keep their column norms on the stack.
const NORM_CACHE: usize = 32;

/// Dot product of two equally long slices.
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `y += alpha · x`.
#[inline(always)]
pub(crate) fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// One-sided Jacobi SVD (Hestenes) of the column-major `n × m` matrix `g`, in place.
///
/// On return the `m` columns of `g` are mutually orthogonal and `v` (column-major `m × m`)
/// holds the accumulated rotations, so that `g_in · v = g_out`. With `g_in = Ĵᵀ` this is the
/// SVD `Ĵ = Σ_i v_i g_iᵀ`: singular value `σ_i = ‖g_i‖`, joint-space singular vector
/// `g_i / σ_i`, task-space singular vector `v_i`. Returns `false` if the sweeps did not
/// converge (the factors are then still exact, only less orthogonal).
pub(crate) fn jacobi_svd(g: &mut [f64], n: usize, m: usize, v: &mut [f64]) -> bool {
    v[..m * m].fill(0.0);
    for i in 0..m {
        v[i * m + i] = 1.0;
    }
    // squared column norms, refreshed every sweep and updated exactly by each rotation
    let mut norms = [0.0f64; NORM_CACHE];
    let cached = m <= NORM_CACHE;
    for _ in 0..MAX_SWEEPS {
        if cached {
            for (i, slot) in norms.iter_mut().enumerate().take(m) {
                let gi = &g[i * n..(i + 1) * n];
                *slot = dot(gi, gi);
            }
        }
        let mut rotated = false;
        for p in 0..m {
            for q in p + 1..m {
                let (head, tail) = g.split_at_mut(q * n);
                let gp = &mut head[p * n..p * n + n];
                let gq = &mut tail[..n];
                let (alpha, beta) = if cached { (norms[p], norms[q]) } else { (dot(gp, gp), dot(gq, gq)) };
                let gamma = dot(gp, gq);
                if gamma == 0.0 || gamma.abs() <= ORTHOGONALITY * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                // rotation that zeroes the pair's inner product
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                for (a, b) in gp.iter_mut().zip(gq.iter_mut()) {
                    let (x, y) = (*a, *b);
                    *a = c * x - s * y;
                    *b = s * x + c * y;
                }
                if cached {
                    norms[p] = alpha - t * gamma;
                    norms[q] = beta + t * gamma;
                }
                let (vhead, vtail) = v.split_at_mut(q * m);
                let vp = &mut vhead[p * m..p * m + m];
                let vq = &mut vtail[..m];
                for (a, b) in vp.iter_mut().zip(vq.iter_mut()) {
                    let (x, y) = (*a, *b);
                    *a = c * x - s * y;
                    *b = s * x + c * y;
                }
            }
        }
        if !rotated {
            return true;
        }
    }
    false
}

/// Determinant of the symmetric positive semi-definite `m × m` matrix `a` (column-major),
/// by Cholesky in place; 0 when a pivot is not positive.
pub(crate) fn spd_determinant(a: &mut [f64], m: usize) -> f64 {
    let mut det = 1.0;
    for j in 0..m {
        let mut d = a[j * m + j];
        for k in 0..j {
            d -= a[k * m + j] * a[k * m + j];
        }
        if d <= 0.0 {
            return 0.0;
        }
        det *= d;
        let l = d.sqrt();
        a[j * m + j] = l;
        for i in j + 1..m {
            let mut s = a[j * m + i];
            for k in 0..j {
                s -= a[k * m + i] * a[k * m + j];
            }
            a[j * m + i] = s / l;
        }
    }
    det
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_svd_reconstructs_and_orthogonalises() {
        // a 5 × 3 matrix with a known rank-2 structure plus a third independent column
        let (n, m) = (5, 3);
        let g0: Vec<f64> = (0..n * m).map(|k| ((k * 7 + 3) % 11) as f64 - 5.0 + 0.1 * k as f64).collect();
        let mut g = g0.clone();
        let mut v = vec![0.0; m * m];
        assert!(jacobi_svd(&mut g, n, m, &mut v));
        for p in 0..m {
            for q in p + 1..m {
                let gp = &g[p * n..p * n + n];
                let gq = &g[q * n..q * n + n];
                assert!(dot(gp, gq).abs() < 1e-12 * (dot(gp, gp) * dot(gq, gq)).sqrt());
            }
        }
        // g0 = g · vᵀ
        for i in 0..n {
            for c in 0..m {
                let rebuilt: f64 = (0..m).map(|k| g[k * n + i] * v[k * m + c]).sum();
                assert!((rebuilt - g0[c * n + i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn determinant_matches_expansion() {
        let mut a = vec![4.0, 2.0, 0.4, 2.0, 3.0, 0.5, 0.4, 0.5, 2.0];
        let expected = 4.0 * (3.0 * 2.0 - 0.25) - 2.0 * (2.0 * 2.0 - 0.5 * 0.4) + 0.4 * (2.0 * 0.5 - 3.0 * 0.4);
        assert!((spd_determinant(&mut a, 3) - expected).abs() < 1e-12);
        let mut singular = vec![1.0, 1.0, 1.0, 1.0];
        assert_eq!(spd_determinant(&mut singular, 2), 0.0);
    }
}
