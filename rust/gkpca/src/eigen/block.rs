//! Thick-restart block Krylov (block Lanczos with full reorthogonalisation) for the largest
//! eigenpairs of a dense symmetric matrix.
//!
//! Every product with the matrix is one GEMM over a block of `b` vectors, so the matrix is read
//! once per block instead of once per vector as in single-vector Lanczos; on a 4840 × 4840
//! kernel matrix this is several times faster. Each cycle grows an orthonormal Krylov basis `V`
//! (with `W = A V`) to `s` columns, takes Rayleigh–Ritz pairs from `Vᵀ W`, stops when the `k`
//! leading residuals `‖A u − θ u‖` are at most `TOL · |θ₁|`, and otherwise keeps the `s − b`
//! leading Ritz vectors (their products come free as `W Y`) and continues from the residuals of
//! the unconverged ones. Every reduction runs over fixed row chunks summed in a fixed order, so
//! results do not depend on the thread count.

use faer::{Accum, Mat, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2};
use rayon::prelude::*;

/// Residual tolerance relative to the largest Ritz value.
const TOL: f64 = 1e-10;
/// Restart cycles before giving up (the caller then falls back to the dense solver).
const MAX_CYCLES: usize = 60;
/// Rows per task in the row-parallel products and reductions.
const ROWS: usize = 128;

/// A deterministic xorshift stream of values in [-0.5, 0.5).
pub(super) struct Stream(u64);

impl Stream {
    pub(super) fn new() -> Self {
        Stream(0x9E37_79B9_7F4A_7C15)
    }
    pub(super) fn next(&mut self) -> f64 {
        let s = &mut self.0;
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        (*s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

/// `a · b`, in parallel over fixed blocks of rows of `a`, each one sequential GEMM.
pub(super) fn mul_rows(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let n = a.nrows();
    let c = b.ncols();
    let blocks: Vec<Mat<f64>> = (0..n.div_ceil(ROWS))
        .into_par_iter()
        .map(|i| {
            let r0 = i * ROWS;
            let r1 = (r0 + ROWS).min(n);
            let mut o = Mat::<f64>::zeros(r1 - r0, c);
            matmul(
                o.as_mut(),
                Accum::Replace,
                a.subrows(r0, r1 - r0),
                b,
                1.0,
                Par::Seq,
            );
            o
        })
        .collect();
    let mut out = Mat::<f64>::zeros(n, c);
    for (i, o) in blocks.iter().enumerate() {
        out.as_mut().subrows_mut(i * ROWS, o.nrows()).copy_from(o);
    }
    out
}

/// `aᵀ · b`: partial products over fixed row chunks in parallel, summed in chunk order.
fn tmul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let n = a.nrows();
    const CHUNK: usize = 4 * ROWS;
    let parts: Vec<Mat<f64>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|i| {
            let r0 = i * CHUNK;
            let r1 = (r0 + CHUNK).min(n);
            let mut o = Mat::<f64>::zeros(a.ncols(), b.ncols());
            matmul(
                o.as_mut(),
                Accum::Replace,
                a.subrows(r0, r1 - r0).transpose(),
                b.subrows(r0, r1 - r0),
                1.0,
                Par::Seq,
            );
            o
        })
        .collect();
    let mut out = Mat::<f64>::zeros(a.ncols(), b.ncols());
    for p in &parts {
        out += p;
    }
    out
}

/// Dot product with eight independent partial sums (vectorises; fixed summation order).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, ra) = a.as_chunks::<8>();
    let (cb, rb) = b.as_chunks::<8>();
    for (x, y) in ca.iter().zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f64>() + tail
}

/// Makes the columns of `x` orthonormal and orthogonal to the orthonormal columns of `v`.
///
/// Two rounds, each a block classical Gram–Schmidt against `v` followed by modified
/// Gram–Schmidt inside the block ("twice is enough"): the second round removes what dividing by
/// a small norm in the first amplified. A column that (nearly) vanishes in the first round is
/// replaced by a fresh pseudo-random one. `None` when no direction is left (the basis already
/// spans the whole space) or the second round still loses a column.
fn orthonormalize(mut x: Mat<f64>, v: MatRef<'_, f64>, rng: &mut Stream) -> Option<Mat<f64>> {
    let n = x.nrows();
    if v.ncols() + x.ncols() > n {
        return None;
    }
    let project = |x: &mut Mat<f64>| {
        if v.ncols() > 0 {
            let c = tmul(v, x.as_ref());
            let vc = mul_rows(v, c.as_ref());
            *x -= &vc;
        }
    };
    for round in 0..2 {
        project(&mut x);
        if round == 0 {
            project(&mut x);
        }
        for j in 0..x.ncols() {
            for attempt in 0..4 {
                let before = x.col(j).norm_l2();
                for _ in 0..2 {
                    let (done, mut rest) = x.as_mut().split_at_col_mut(j);
                    let done = faer::reborrow::IntoConst::into_const(done);
                    let xs = rest.as_mut().col_mut(0);
                    let xs = xs.try_as_col_major_mut().expect("column").as_slice_mut();
                    for i in 0..j {
                        let q = done.col(i);
                        let qs = q.try_as_col_major().expect("column").as_slice();
                        let c = dot(qs, xs);
                        xs.iter_mut().zip(qs).for_each(|(x, q)| *x -= c * q);
                    }
                }
                let after = x.col(j).norm_l2();
                let kept = if round == 0 { 1e-10 } else { 0.5 };
                if after > kept * before && after > f64::MIN_POSITIVE.sqrt() {
                    let inv = 1.0 / after;
                    x.as_mut().col_mut(j).iter_mut().for_each(|e| *e *= inv);
                    break;
                }
                if round == 1 || attempt == 3 {
                    return None;
                }
                // A fresh direction, orthogonalised against `v` (the block's earlier columns
                // are handled by the next pass of this loop).
                let mut r = Mat::<f64>::from_fn(n, 1, |_, _| rng.next());
                project(&mut r);
                project(&mut r);
                x.as_mut().col_mut(j).copy_from(r.col(0));
            }
        }
    }
    Some(x)
}

/// Eigenvalues descending and eigenvectors (columns) of the small symmetric matrix `h`.
fn small_evd(h: MatRef<'_, f64>) -> Option<(Vec<f64>, Mat<f64>)> {
    let s = h.nrows();
    let (vals, vecs) = super::dense(h, s).ok()?;
    Some((
        vals.to_vec(),
        Mat::<f64>::from_fn(s, s, |r, c| vecs[[r, c]]),
    ))
}

fn set_cols(dst: MatMut<'_, f64>, at: usize, src: MatRef<'_, f64>) {
    dst.subcols_mut(at, src.ncols()).copy_from(src);
}

/// The `k` largest eigenpairs of the symmetric `m` (values descending), or `None` when the
/// problem is too small for a block basis or the iteration does not converge.
pub(super) fn block_krylov(m: MatRef<'_, f64>, k: usize) -> Option<(Array1<f64>, Array2<f64>)> {
    let n = m.nrows();
    let b = k.clamp(16, 64);
    let s = (6 * b).max(2 * k + 2 * b);
    if s > n / 2 {
        return None;
    }
    let mut rng = Stream::new();
    let mut v = Mat::<f64>::zeros(n, s);
    let mut w = Mat::<f64>::zeros(n, s);
    let mut used = 0;
    let mut next = Mat::<f64>::from_fn(n, b, |_, _| rng.next());
    let keep = s - b;
    let mut products = 0usize;
    let started = std::time::Instant::now();
    for cycle in 0..MAX_CYCLES {
        while used < s {
            let want = b.min(s - used);
            let x = next.subcols(0, want.min(next.ncols())).to_owned();
            let q = orthonormalize(x, v.subcols(0, used), &mut rng)?;
            let kq = mul_rows(m, q.as_ref());
            products += q.ncols();
            set_cols(v.as_mut(), used, q.as_ref());
            set_cols(w.as_mut(), used, kq.as_ref());
            used += q.ncols();
            next = kq;
        }
        let mut h = tmul(v.as_ref(), w.as_ref());
        for i in 0..s {
            for j in 0..i {
                let a = 0.5 * (h[(i, j)] + h[(j, i)]);
                h[(i, j)] = a;
                h[(j, i)] = a;
            }
        }
        let (theta, y) = small_evd(h.as_ref())?;
        if theta.iter().any(|t| !t.is_finite()) {
            return None;
        }
        // The k wanted Ritz pairs first: on the last cycle nothing else is needed.
        let u = mul_rows(v.as_ref(), y.subcols(0, k));
        let ku = mul_rows(w.as_ref(), y.subcols(0, k));
        let scale = theta[0].abs().max(theta[s - 1].abs());
        let residual = |j: usize, r: usize| ku[(r, j)] - theta[j] * u[(r, j)];
        let open: Vec<usize> = (0..k)
            .filter(|&j| (0..n).map(|r| residual(j, r).powi(2)).sum::<f64>().sqrt() > TOL * scale)
            .collect();
        log::debug!(
            "block krylov: n={n} k={k} b={b} s={s} cycle={cycle} products={products} open={} \
             elapsed={:?}",
            open.len(),
            started.elapsed()
        );
        if open.is_empty() || scale == 0.0 {
            let vals = Array1::from_iter(theta[..k].iter().copied());
            let vecs = Array2::from_shape_fn((n, k), |(r, c)| u[(r, c)]);
            return Some((vals, vecs));
        }
        // Thick restart: keep the leading Ritz vectors, continue from the residuals of the
        // unconverged pairs (then of the next ones).
        let rest = mul_rows(v.as_ref(), y.subcols(k, keep - k));
        let ku_rest = mul_rows(w.as_ref(), y.subcols(k, keep - k));
        let cont: Vec<usize> = open.iter().copied().chain(k..keep).take(b).collect();
        next = Mat::<f64>::from_fn(n, cont.len(), |r, c| {
            let j = cont[c];
            if j < k {
                residual(j, r)
            } else {
                ku_rest[(r, j - k)] - theta[j] * rest[(r, j - k)]
            }
        });
        set_cols(v.as_mut(), k, rest.as_ref());
        set_cols(w.as_mut(), k, ku_rest.as_ref());
        set_cols(v.as_mut(), 0, u.as_ref());
        set_cols(w.as_mut(), 0, ku.as_ref());
        used = keep;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::{EigenSolver, top_eigenpairs};
    use ndarray::Array2;
    use proptest::prelude::*;

    /// `Q diag(vals) Qᵀ` for a pseudo-random orthogonal `Q` (Householder reflections).
    fn with_spectrum(vals: &[f64], seed: u64) -> Array2<f64> {
        let n = vals.len();
        let mut rng = Stream(seed.max(1));
        let mut q = Array2::<f64>::eye(n);
        for _ in 0..3 {
            let h: Vec<f64> = (0..n).map(|_| rng.next()).collect();
            let hh: f64 = h.iter().map(|v| v * v).sum();
            // q <- (I - 2 h hᵀ / hᵀh) q
            for c in 0..n {
                let d: f64 = (0..n).map(|r| h[r] * q[[r, c]]).sum::<f64>() * 2.0 / hh;
                for r in 0..n {
                    q[[r, c]] -= d * h[r];
                }
            }
        }
        let mut a = Array2::<f64>::zeros((n, n));
        for i in 0..n {
            for j in 0..n {
                a[[i, j]] = (0..n).map(|l| q[[i, l]] * vals[l] * q[[j, l]]).sum();
            }
        }
        // Exactly symmetric.
        let t = a.t().to_owned();
        (a + t) * 0.5
    }

    fn view(a: &Array2<f64>) -> MatRef<'_, f64> {
        let n = a.nrows();
        MatRef::from_column_major_slice(a.as_slice().unwrap(), n, n)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 32, rng_seed: proptest::test_runner::RngSeed::Fixed(0xb10c), ..ProptestConfig::default() })]

        /// Against the dense solver on matrices with a known spectrum: decaying, clustered
        /// (repeated values) and rank-deficient (zeros beyond the rank). With a relative gap of
        /// at least 3% between successive distinct values it must converge; with smaller gaps it
        /// may give up, and `top_eigenpairs` then falls back to the dense solver.
        #[test]
        fn matches_dense(n in 280usize..420, k in 1usize..24, rate in 0.85f64..0.999,
                         repeat in 1usize..4, rank in 2usize..200, seed in 1u64..1000) {
            let vals: Vec<f64> = (0..n)
                .map(|i| if i < rank { 10.0 * rate.powi((i / repeat) as i32) } else { 0.0 })
                .collect();
            let a = with_spectrum(&vals, seed);
            let (want, _) = top_eigenpairs(a.view(), k, EigenSolver::Dense).unwrap();
            let (via, _) = top_eigenpairs(a.view(), k, EigenSolver::Block).unwrap();
            for j in 0..k {
                prop_assert!((via[j] - want[j]).abs() <= 1e-9 * want[0]);
            }
            let got = block_krylov(view(&a), k);
            prop_assert!(got.is_some() || rate > 0.97, "no convergence with rate {rate}");
            if let Some((got, vecs)) = got {
                for j in 0..k {
                    prop_assert!((got[j] - want[j]).abs() <= 1e-9 * want[0], "{j}: {} vs {}", got[j], want[j]);
                    // A true eigenpair: residual and unit norm.
                    let v = vecs.column(j);
                    let av = a.dot(&v);
                    let r = (&av - &(&v * got[j])).mapv(|e| e * e).sum().sqrt();
                    prop_assert!(r <= 1e-9 * want[0], "residual {r}");
                    prop_assert!((v.dot(&v) - 1.0).abs() < 1e-10);
                }
                // Orthonormal columns.
                let g = vecs.t().dot(&vecs) - Array2::<f64>::eye(k);
                prop_assert!(g.iter().all(|e| e.abs() < 1e-10));
            }
        }
    }

    #[test]
    fn zero_matrix_and_thread_count() {
        let z = Array2::<f64>::zeros((300, 300));
        let (vals, vecs) = block_krylov(view(&z), 5).expect("converges");
        assert!(vals.iter().all(|&v| v == 0.0));
        assert!(vecs.iter().all(|v| v.is_finite()));
        let vals: Vec<f64> = (0..500).map(|i| 0.97f64.powi(i)).collect();
        let a = with_spectrum(&vals, 7);
        let run = |t| crate::parallel::with_threads(Some(t), || block_krylov(view(&a), 12));
        let (one, two) = (run(1).unwrap().unwrap(), run(2).unwrap().unwrap());
        assert_eq!(one.0, two.0);
        assert_eq!(one.1, two.1);
    }

    #[test]
    fn too_small_for_a_block_basis() {
        let a = Array2::<f64>::eye(100);
        assert!(block_krylov(view(&a), 10).is_none());
    }
}
