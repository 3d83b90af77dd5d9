//! Small dense kernels on preallocated column-major slices; none allocates.

/// Relative off-diagonal size below which two columns count as orthogonal.
const ORTHOGONALITY: f64 = 1e-14;
/// Relative off-diagonal size at which the eigen-decomposition of a Gram matrix stops: it only
/// prepares the one-sided sweeps, which then meet [`ORTHOGONALITY`].
const EIGEN_TOLERANCE: f64 = 1e-12;
/// Off-diagonal entries of a Gram matrix below this fraction of its largest diagonal entry are
/// its own rounding (a product of columns carries ~n·ε of their norms): rotating them would
/// only stir noise.
const GRAM_NOISE: f64 = 1e-15;
/// Sweeps after which the Jacobi rotations stop even if not converged.
const MAX_SWEEPS: usize = 40;
/// Levels with at most this many rows keep their column norms on the stack.
const NORM_CACHE: usize = 32;

/// Dot product of two slices over the length of the shorter, in four independent partial sums
/// (the additions of one long sum would each wait for the previous one).
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let mut tail = 0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    let mut s = [0.0f64; 4];
    for (x, y) in ca.zip(cb) {
        s[0] += x[0] * y[0];
        s[1] += x[1] * y[1];
        s[2] += x[2] * y[2];
        s[3] += x[3] * y[3];
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

/// `y += alpha · x`.
#[inline(always)]
pub(crate) fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// The `m × m` identity into `v` (column-major).
fn identity(v: &mut [f64], m: usize) {
    v[..m * m].fill(0.0);
    for i in 0..m {
        v[i * m + i] = 1.0;
    }
}

/// Columns `p` and `q` (each `len` long) of the column-major `x` turned by the rotation
/// (`c`, `s`): `x_p ← c x_p − s x_q`, `x_q ← s x_p + c x_q`.
#[inline(always)]
fn rotate_columns(x: &mut [f64], len: usize, p: usize, q: usize, c: f64, s: f64) {
    let (head, tail) = x.split_at_mut(q * len);
    let xp = &mut head[p * len..p * len + len];
    let xq = &mut tail[..len];
    for (a, b) in xp.iter_mut().zip(xq.iter_mut()) {
        let (x, y) = (*a, *b);
        *a = c * x - s * y;
        *b = s * x + c * y;
    }
}

/// The Jacobi rotation (`t = tan`, `c`, `s`) that zeroes the off-diagonal `gamma` of the
/// symmetric 2 × 2 block `[alpha gamma; gamma beta]`, the smaller of the two angles.
#[inline(always)]
fn jacobi_rotation(alpha: f64, beta: f64, gamma: f64) -> (f64, f64, f64) {
    let zeta = (beta - alpha) / (2.0 * gamma);
    let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
    let c = 1.0 / (1.0 + t * t).sqrt();
    (t, c, c * t)
}

/// One-sided Jacobi SVD (Hestenes) of the column-major `n × m` matrix `g`, in place.
///
/// On return the `m` columns of `g` are mutually orthogonal and `v` (column-major `m × m`)
/// holds the accumulated rotations, so that `g_in · v = g_out`. With `g_in = Ĵᵀ` this is the
/// SVD `Ĵ = Σ_i v_i g_iᵀ`: singular value `σ_i = ‖g_i‖`, joint-space singular vector
/// `g_i / σ_i`, task-space singular vector `v_i`. Returns `false` if the sweeps did not
/// converge (the factors are then still exact, only less orthogonal).
///
/// This is the reference the solver's fast route is tested against; the solver itself uses
/// [`gram_svd`], which gives the same factors from a prepared start.
pub(crate) fn jacobi_svd(g: &mut [f64], n: usize, m: usize, v: &mut [f64]) -> bool {
    identity(v, m);
    one_sided_sweeps(g, n, m, v, 0.0)
}

/// The sweeps of [`jacobi_svd`] from wherever `g` and `v` are (`g_in · v = g` is kept). A
/// pair is left as it is when its columns are orthogonal to [`ORTHOGONALITY`], or when one of
/// them is no longer than `noise` times the longest column: such a column is rounding (its
/// singular value far below any rank tolerance), and turning it against the others changes
/// them by less than their own rounding, but could go on for ever.
fn one_sided_sweeps(g: &mut [f64], n: usize, m: usize, v: &mut [f64], noise: f64) -> bool {
    // squared column norms, refreshed every sweep and updated exactly by each rotation
    let mut norms = [0.0f64; NORM_CACHE];
    let cached = m <= NORM_CACHE;
    let longest = (0..m).map(|i| dot(&g[i * n..(i + 1) * n], &g[i * n..(i + 1) * n])).fold(0.0, f64::max);
    let floor = noise * noise * longest;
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
                let (gp, gq) = (&g[p * n..p * n + n], &g[q * n..q * n + n]);
                let (alpha, beta) = if cached { (norms[p], norms[q]) } else { (dot(gp, gp), dot(gq, gq)) };
                if alpha.min(beta) <= floor {
                    continue;
                }
                let gamma = dot(gp, gq);
                if gamma == 0.0 || gamma.abs() <= ORTHOGONALITY * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let (t, c, s) = jacobi_rotation(alpha, beta, gamma);
                rotate_columns(g, n, p, q, c, s);
                if cached {
                    norms[p] = alpha - t * gamma;
                    norms[q] = beta + t * gamma;
                }
                rotate_columns(v, m, p, q, c, s);
            }
        }
        if !rotated {
            return true;
        }
    }
    false
}

/// The Gram matrix `a = gᵀ g` (column-major `m × m`, both triangles) of the `n × m` matrix `g`.
pub(crate) fn gram(g: &[f64], n: usize, m: usize, a: &mut [f64]) {
    for i in 0..m {
        for j in 0..=i {
            let x = dot(&g[i * n..(i + 1) * n], &g[j * n..(j + 1) * n]);
            a[j * m + i] = x;
            a[i * m + j] = x;
        }
    }
}

/// Eigen-decomposition of the symmetric `m × m` matrix `a` (column-major, both triangles) by
/// cyclic Jacobi rotations: `v` (`m × m`) gets the eigenvectors as columns and `a` becomes
/// `vᵀ a v`, diagonal up to [`EIGEN_TOLERANCE`] (relative) or the rounding of a Gram matrix
/// ([`GRAM_NOISE`], absolute). Each rotation costs O(m).
pub(crate) fn symmetric_eigen(a: &mut [f64], m: usize, v: &mut [f64]) {
    identity(v, m);
    let largest = (0..m).map(|i| a[i * m + i].abs()).fold(0.0, f64::max);
    let floor = GRAM_NOISE * largest;
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..m {
            for q in p + 1..m {
                let (app, aqq, apq) = (a[p * m + p], a[q * m + q], a[q * m + p]);
                if apq.abs() <= EIGEN_TOLERANCE * (app * aqq).abs().sqrt() + floor {
                    continue;
                }
                rotated = true;
                let (t, c, s) = jacobi_rotation(app, aqq, apq);
                // a ← Rᵀ a R: columns p, q, then rows p, q; the 2 × 2 block exactly
                rotate_columns(a, m, p, q, c, s);
                for k in 0..m {
                    let (x, y) = (a[k * m + p], a[k * m + q]);
                    a[k * m + p] = c * x - s * y;
                    a[k * m + q] = s * x + c * y;
                }
                a[p * m + p] = app - t * apq;
                a[q * m + q] = aqq + t * apq;
                a[q * m + p] = 0.0;
                a[p * m + q] = 0.0;
                rotate_columns(v, m, p, q, c, s);
            }
        }
        if !rotated {
            return;
        }
    }
}

/// The factors of [`jacobi_svd`] (`g_in · v = g_out`, the columns of `g_out` orthogonal to
/// [`ORTHOGONALITY`]) from a prepared start: the eigenvectors `V` of the Gram matrix
/// `a = gᵀ g` (given, destroyed) take `g` to `g V`, whose columns are orthogonal but for the
/// rounding of the Gram matrix, and the one-sided sweeps finish from there, usually in one
/// sweep with rotations and one without.
///
/// The Gram matrix alone cannot make the rank decision: its rounding, ~ε‖g‖², is the square
/// of a singular value ~1e-8‖g‖, the size of the rank tolerance. The norms of the columns of
/// `g V` can: a null direction found to ~ε‖g‖²/gap in `V` gives a column of norm ~ε‖g‖³/gap,
/// and the sweeps bring the columns to the same orthogonality as [`jacobi_svd`]. The cost is
/// the eigen-decomposition's O(m) per rotation on the m × m Gram matrix instead of O(n) on
/// the n × m matrix for most of the rotations. `scratch` holds `n · m` values.
pub(crate) fn gram_svd(g: &mut [f64], n: usize, m: usize, a: &mut [f64], v: &mut [f64], scratch: &mut [f64]) -> bool {
    symmetric_eigen(a, m, v);
    // g ← g V
    let h = &mut scratch[..n * m];
    h.fill(0.0);
    for (j, hj) in h.chunks_exact_mut(n).enumerate() {
        for k in 0..m {
            let c = v[j * m + k];
            if c != 0.0 {
                axpy(c, &g[k * n..(k + 1) * n], hj);
            }
        }
    }
    g[..n * m].copy_from_slice(h);
    one_sided_sweeps(g, n, m, v, GRAM_NOISE)
}

/// Cholesky factorisation `a = L Lᵀ` of the symmetric `m × m` matrix `a` (column-major; the
/// lower triangle is read and overwritten by `L`). Returns `false`, leaving `a` partly
/// overwritten, when a pivot is not positive (`a` not positive definite to rounding).
pub(crate) fn cholesky(a: &mut [f64], m: usize) -> bool {
    for j in 0..m {
        let mut d = a[j * m + j];
        for k in 0..j {
            d -= a[k * m + j] * a[k * m + j];
        }
        if d <= 0.0 {
            return false;
        }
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
    true
}

/// `L⁻¹` (lower triangle, column-major `m × m`) of the Cholesky factor `l` into `linv`;
/// returns `‖L⁻¹‖_F²`.
pub(crate) fn lower_inverse(l: &[f64], m: usize, linv: &mut [f64]) -> f64 {
    let mut frobenius = 0.0;
    for c in 0..m {
        linv[c * m..c * m + c].fill(0.0);
        for i in c..m {
            let mut s = if i == c { 1.0 } else { 0.0 };
            for k in c..i {
                s -= l[k * m + i] * linv[c * m + k];
            }
            let x = s / l[i * m + i];
            linv[c * m + i] = x;
            frobenius += x * x;
        }
    }
    frobenius
}

/// `x ← (L Lᵀ)⁻¹ x` for the Cholesky factor `l` (`m × m`, lower triangle).
pub(crate) fn cholesky_solve(l: &[f64], m: usize, x: &mut [f64]) {
    for i in 0..m {
        let mut s = x[i];
        for k in 0..i {
            s -= l[k * m + i] * x[k];
        }
        x[i] = s / l[i * m + i];
    }
    for i in (0..m).rev() {
        let mut s = x[i];
        for k in i + 1..m {
            s -= l[i * m + k] * x[k];
        }
        x[i] = s / l[i * m + i];
    }
}

/// Determinant of the symmetric positive semi-definite `m × m` matrix `a` (column-major),
/// by Cholesky in place; 0 when a pivot is not positive.
pub(crate) fn spd_determinant(a: &mut [f64], m: usize) -> f64 {
    if !cholesky(a, m) {
        return 0.0;
    }
    (0..m).map(|j| a[j * m + j] * a[j * m + j]).product()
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

    /// A deterministic `n × m` matrix whose columns `dependent` are combinations of the
    /// others (rank m − |dependent|), with the columns in `zero` exactly zero.
    fn test_matrix(seed: u64, n: usize, m: usize, dependent: &[usize], zero: &[usize]) -> Vec<f64> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut g: Vec<f64> = (0..n * m).map(|_| next()).collect();
        for &c in dependent {
            let (a, b) = (next(), next());
            for i in 0..n {
                g[c * n + i] = a * g[((c + 1) % m) * n + i] + b * g[((c + 2) % m) * n + i];
            }
        }
        for &c in zero {
            g[c * n..(c + 1) * n].fill(0.0);
        }
        g
    }

    /// Sorted singular values and the projector `Σ_{σ > τ} ũ ũᵀ` (n × n) of a factored `g`.
    fn spectrum(g: &[f64], n: usize, m: usize, tau: f64) -> (Vec<f64>, Vec<f64>, usize) {
        let mut sigma: Vec<f64> = (0..m).map(|i| dot(&g[i * n..(i + 1) * n], &g[i * n..(i + 1) * n]).sqrt()).collect();
        let mut proj = vec![0.0; n * n];
        let mut rank = 0;
        for i in 0..m {
            if sigma[i] > tau {
                rank += 1;
                let u: Vec<f64> = g[i * n..(i + 1) * n].iter().map(|x| x / sigma[i]).collect();
                for c in 0..n {
                    axpy(u[c], &u, &mut proj[c * n..(c + 1) * n]);
                }
            }
        }
        sigma.sort_by(f64::total_cmp);
        (sigma, proj, rank)
    }

    #[test]
    fn the_gram_prepared_svd_gives_the_factors_of_the_plain_one() {
        let tau = 1e-8;
        let cases: [(usize, usize, &[usize], &[usize]); 8] = [
            (20, 6, &[], &[]),
            (20, 6, &[2], &[]),
            (20, 12, &[1, 5], &[]),
            (20, 12, &[], &[3, 4, 9]),
            (8, 12, &[], &[]),
            (5, 4, &[0], &[3]),
            (20, 6, &[], &[0, 1, 2, 3, 4, 5]),
            (3, 3, &[], &[]),
        ];
        for (seed, &(n, m, dependent, zero)) in cases.iter().enumerate() {
            let g0 = test_matrix(seed as u64 + 1, n, m, dependent, zero);
            let (mut plain, mut prepared) = (g0.clone(), g0.clone());
            let (mut v_plain, mut v_prepared) = (vec![0.0; m * m], vec![0.0; m * m]);
            // the plain sweeps do not always converge (a wide matrix's null columns keep
            // turning their rounding); the factors are exact either way
            jacobi_svd(&mut plain, n, m, &mut v_plain);
            let mut a = vec![0.0; m * m];
            gram(&g0, n, m, &mut a);
            let mut scratch = vec![0.0; n * m];
            assert!(gram_svd(&mut prepared, n, m, &mut a, &mut v_prepared, &mut scratch));
            // g0 · v = g, v orthogonal, the columns of g orthogonal
            for c in 0..m {
                for i in 0..n {
                    let x: f64 = (0..m).map(|k| g0[k * n + i] * v_prepared[c * m + k]).sum();
                    assert!((x - prepared[c * n + i]).abs() < 1e-13, "case {seed}: g0 v ≠ g");
                }
                for d in 0..m {
                    let vv = dot(&v_prepared[c * m..(c + 1) * m], &v_prepared[d * m..(d + 1) * m]);
                    assert!((vv - if c == d { 1.0 } else { 0.0 }).abs() < 1e-14, "case {seed}: v not orthogonal");
                }
            }
            let ((s1, p1, r1), (s2, p2, r2)) = (spectrum(&plain, n, m, tau), spectrum(&prepared, n, m, tau));
            let expected_rank = m.min(n) - dependent.len() - zero.len().min(m.min(n));
            assert_eq!((r1, r2), (expected_rank, expected_rank), "case {seed}: ranks {r1} {r2} σ {s1:?} {s2:?}");
            for (a, b) in s1.iter().zip(&s2) {
                assert!((a - b).abs() < 1e-13, "case {seed}: σ {s1:?} against {s2:?}");
            }
            // a third algorithm: nalgebra's bidiagonalising SVD of the same matrix
            let mut s3: Vec<f64> =
                nalgebra::DMatrix::from_column_slice(n, m, &g0).singular_values().iter().copied().collect();
            s3.extend(std::iter::repeat_n(0.0, m - s3.len()));
            s3.sort_by(f64::total_cmp);
            for (a, b) in s2.iter().zip(&s3) {
                assert!((a - b).abs() < 1e-13, "case {seed}: σ {s2:?} against nalgebra's {s3:?}");
            }
            let pdiff = p1.iter().zip(&p2).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(pdiff < 1e-13, "case {seed}: projectors differ by {pdiff:e}");
        }
    }

    /// An `n × m` matrix with the singular values `sigma` (m of them) and random singular
    /// vectors: `Σ_i σ_i u_i v_iᵀ` with orthonormal `u_i` (n-long) and `v_i`.
    fn with_singular_values(seed: u64, n: usize, sigma: &[f64]) -> Vec<f64> {
        let m = sigma.len();
        let orthonormal = |len: usize, count: usize, seed: u64| {
            let mut q = test_matrix(seed, len, count, &[], &[]);
            for i in 0..count {
                for _ in 0..2 {
                    for j in 0..i {
                        let c = dot(&q[i * len..(i + 1) * len], &q[j * len..(j + 1) * len]);
                        let (head, tail) = q.split_at_mut(i * len);
                        axpy(-c, &head[j * len..(j + 1) * len], &mut tail[..len]);
                    }
                }
                let norm = dot(&q[i * len..(i + 1) * len], &q[i * len..(i + 1) * len]).sqrt();
                q[i * len..(i + 1) * len].iter_mut().for_each(|x| *x /= norm);
            }
            q
        };
        let (u, v) = (orthonormal(n, m, seed), orthonormal(m, m, seed + 7));
        let mut g = vec![0.0; n * m];
        for (i, &s) in sigma.iter().enumerate() {
            for c in 0..m {
                axpy(s * v[i * m + c], &u[i * n..(i + 1) * n], &mut g[c * n..(c + 1) * n]);
            }
        }
        g
    }

    #[test]
    fn the_gram_prepared_svd_separates_singular_values_the_gram_matrix_cannot() {
        // σ² of the two smallest, 9e-16 and 0, are both within the Gram matrix's rounding
        // (~1e-16 ‖g‖²): the eigenvectors mix them, the one-sided sweeps tell them apart
        let tau = 1e-8;
        for (seed, sigma) in [[1.0, 0.5, 3e-8, 0.0], [2.0, 3e-8, 1e-9, 0.7], [1.0, 2e-8, 5e-9, 0.0]].iter().enumerate()
        {
            let (n, m) = (20, sigma.len());
            let g0 = with_singular_values(seed as u64 + 40, n, sigma);
            let (mut plain, mut prepared) = (g0.clone(), g0.clone());
            let (mut v_plain, mut v_prepared) = (vec![0.0; m * m], vec![0.0; m * m]);
            jacobi_svd(&mut plain, n, m, &mut v_plain);
            let mut a = vec![0.0; m * m];
            gram(&g0, n, m, &mut a);
            let mut scratch = vec![0.0; n * m];
            assert!(gram_svd(&mut prepared, n, m, &mut a, &mut v_prepared, &mut scratch));
            let expected_rank = sigma.iter().filter(|&&s| s > tau).count();
            let ((s1, p1, r1), (s2, p2, r2)) = (spectrum(&plain, n, m, tau), spectrum(&prepared, n, m, tau));
            assert_eq!((r1, r2), (expected_rank, expected_rank), "σ {sigma:?}: found {s1:?} and {s2:?}");
            let mut want = sigma.to_vec();
            want.sort_by(f64::total_cmp);
            for ((a, b), w) in s1.iter().zip(&s2).zip(&want) {
                assert!((a - w).abs() < 1e-15 && (b - w).abs() < 1e-15, "σ {sigma:?}: {s1:?} and {s2:?}");
            }
            let pdiff = p1.iter().zip(&p2).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(pdiff < 1e-7, "σ {sigma:?}: projectors differ by {pdiff:e}");
        }
    }

    #[test]
    fn a_cholesky_solve_inverts_its_matrix() {
        let a0 = vec![4.0, 2.0, 0.4, 2.0, 3.0, 0.5, 0.4, 0.5, 2.0];
        let mut l = a0.clone();
        assert!(cholesky(&mut l, 3));
        let mut x = vec![1.0, -2.0, 0.5];
        cholesky_solve(&l, 3, &mut x);
        for i in 0..3 {
            let back: f64 = (0..3).map(|k| a0[k * 3 + i] * x[k]).sum();
            assert!((back - [1.0, -2.0, 0.5][i]).abs() < 1e-14);
        }
        let mut linv = vec![0.0; 9];
        let frobenius = lower_inverse(&l, 3, &mut linv);
        // ‖L⁻¹‖_F² = tr(A⁻¹)
        let trace: f64 = (0..3)
            .map(|i| {
                let mut e = vec![0.0; 3];
                e[i] = 1.0;
                cholesky_solve(&l, 3, &mut e);
                e[i]
            })
            .sum();
        assert!((frobenius - trace).abs() < 1e-14);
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
