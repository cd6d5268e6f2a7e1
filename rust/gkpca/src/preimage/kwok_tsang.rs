//! The distance-based pre-image of Kwok & Tsang (2004): find the `n_neighbors` basis frames
//! nearest to `PΦ(x)` in feature space (through the [`BasisCoordinates`]), turn their
//! feature-space distances into input-space distances through the inverse of the Gaussian
//! kernel, `d² = -2σ² ln(1 - d̃²/2)`, and place the pre-image by classical multidimensional
//! scaling in the span of the centred neighbours (without the neighbourhood's nearly flat
//! directions, see [`KT_EIG_RTOL`]). Non-iterative. A neighbour whose
//! `d̃² ≥ 2 (1 - KT_LOG_FLOOR)` (the log is undefined or astronomically large) is left out and
//! the pose is flagged; when every neighbour is left out the pre-image is the nearest one.
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
//! use gkpca::preimage::kwok_tsang;
//! use ndarray::array;
//! let x = array![[0.0, 0.0], [1.0, 0.2], [2.0, 0.1], [3.0, 0.0]];
//! let opts = KpcaOptions { n_components: 3, eigen_solver: EigenSolver::Dense };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
//! let o = PreimageOptions { n_neighbors: 3, ..Default::default() }.validate().unwrap();
//! let d = kwok_tsang::denoise(&m, x.view(), &o, None).unwrap();
//! assert!(d.poses.iter().all(|v| v.is_finite()));
//! ```

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView2};

use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::Result;
use crate::kernel::KernelSpec;
use crate::preimage::common::{Denoised, Projector, batches, check_input, feature_distances};
use crate::preimage::coordinates::BasisCoordinates;
use crate::preimage::options::{PreimageOptions, Valid};

/// The Kwok–Tsang guard: a neighbour whose implied kernel value `1 - d̃²/2` is at most this is
/// left out (its input-space distance would be undefined, or larger than `2σ²·27.6`).
pub const KT_LOG_FLOOR: f64 = 1e-12;

/// Relative eigenvalue threshold of the neighbours' Gram matrix in the Kwok–Tsang scaling:
/// directions of the neighbourhood whose eigenvalue is below `KT_EIG_RTOL · λ_max` (spread
/// below about 3 % of the largest) are not used. Kwok & Tsang keep every direction of the
/// centred neighbours (the full rank); the exact pseudo-inverse amplifies the inconsistencies
/// of the estimated distances along nearly flat directions (errors of hundreds of times the
/// pose spread with 80 neighbours on CMU motion), so the numerically flat ones are dropped.
/// The threshold used to be `1e-2` (spread below 10 %), which dropped genuine directions of
/// the neighbourhood and confined the pre-image to a few of them: on CMU walking at noise
/// 0.25 × sd it made the pre-image worse than the noisy input (MSE 0.447 against 0.40, the
/// full rank 0.35 with the same 10 neighbours), and on boxing four times worse.
pub const KT_EIG_RTOL: f64 = 1e-3;

/// The Kwok & Tsang (2004) pre-image of every row of `x` (see the module documentation), with
/// `n_neighbors` and `n_components` of `opts`. `coords` are the basis coordinates with the
/// axes to use (computed when `None`; pass them to avoid recomputing them on every call).
///
/// Diagnostics: 0 iterations, converged, never restarted; flagged where the log guard left a
/// neighbour out; the feature distance of the returned pre-image.
///
/// # Errors
/// The input checks of [`fixed_point::denoise`](super::fixed_point::denoise), and
/// coordinates computed with other axes.
///
/// # Example
/// Poses on a curve, each de-noised from its neighbours on the curve:
/// ```
/// use gkpca::preimage::{BasisCoordinates, kwok_tsang};
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
/// let x = ndarray::Array2::from_shape_fn((20, 2), |(i, j)| {
///     let t = i as f64 * 0.1;
///     if j == 0 { t } else { t.sin() }
/// });
/// let kpca = KpcaOptions { n_components: 8, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.5)?, kpca)?;
/// let o = PreimageOptions { n_neighbors: 5, ..Default::default() }.validate()?;
/// let d = kwok_tsang::denoise(&m, x.view(), &o, Some(&BasisCoordinates::compute(&m, None)?))?;
/// assert!((&d.poses - &x).iter().all(|v| v.abs() < 0.1));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn denoise<P: Projector + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    opts: &Valid<PreimageOptions>,
    coords: Option<&BasisCoordinates>,
) -> Result<Denoised> {
    check_input(model, x)?;
    let coords = BasisCoordinates::for_model(model, coords, opts.n_components)?;
    let k = coords.n_components();
    Ok(batches(x, |xb, sb| {
        let (e, beta) = model.expand_coords(xb, sb, k);
        let (z, flagged) = batch(model, &coords, beta.view(), opts.n_neighbors);
        let fd = feature_distances(model, &z, &e);
        Denoised::non_iterative(z, flagged, fd)
    }))
}

/// The input-space squared distance implied by a feature-space one, `None` where the kernel's
/// inverse is undefined (the guard).
fn input_sq_distance(kern: &KernelSpec, fd: f64) -> Option<f64> {
    match *kern {
        KernelSpec::Gaussian { sigma } => {
            let u = 1.0 - 0.5 * fd;
            (u > KT_LOG_FLOOR).then(|| (-2.0 * sigma * sigma * u.ln()).max(0.0))
        }
        KernelSpec::Linear => Some(fd),
        // rejected by check_input
        KernelSpec::Polynomial { .. } => None,
    }
}

/// Kwok–Tsang pre-images of one batch from its coordinates β (`b × k`).
pub(crate) fn batch<P: Projector + ?Sized>(
    model: &P,
    coords: &BasisCoordinates,
    beta: ArrayView2<'_, f64>,
    n_neighbors: usize,
) -> (Array2<f64>, Vec<bool>) {
    let basis = model.basis();
    let kern = model.kernel();
    let (b, k) = beta.dim();
    let m = coords.beta.nrows();
    let d = basis.ncols();
    // |β - β_i|² = |β|² + |β_i|² - 2 β·β_i, as one GEMM
    let mut dist = Array2::<f64>::zeros((b, m));
    if k > 0 && b > 0 && m > 0 {
        let beta = beta.as_standard_layout();
        let dst = MatMut::from_row_major_slice_mut(dist.as_slice_mut().expect("contiguous"), b, m);
        let a = MatRef::from_row_major_slice(beta.as_slice().expect("contiguous"), b, k);
        let c =
            MatRef::from_row_major_slice(coords.beta.as_slice().expect("standard layout"), m, k);
        matmul(dst, Accum::Replace, a, c.transpose(), -2.0, Par::Seq);
    }
    let nn = n_neighbors.min(m);
    let mut poses = Array2::<f64>::zeros((b, d));
    let mut flagged = vec![false; b];
    let mut order: Vec<usize> = Vec::with_capacity(m);
    for (r, flag) in flagged.iter_mut().enumerate() {
        let bsq: f64 = beta.row(r).dot(&beta.row(r));
        let mut row = dist.row_mut(r);
        for (i, v) in row.iter_mut().enumerate() {
            *v = (*v + bsq + coords.beta_sq[i]).max(0.0) + coords.residual[i];
        }
        let row = row.view();
        order.clear();
        order.extend(0..m);
        let cmp = |&i: &usize, &j: &usize| row[i].total_cmp(&row[j]).then(i.cmp(&j));
        if nn < m {
            order.select_nth_unstable_by(nn - 1, cmp);
            order.truncate(nn);
        }
        order.sort_unstable_by(cmp);
        let mut idx = Vec::with_capacity(nn);
        let mut d2 = Vec::with_capacity(nn);
        for &i in &order {
            match input_sq_distance(kern, row[i]) {
                Some(v) => {
                    idx.push(i);
                    d2.push(v);
                }
                None => *flag = true,
            }
        }
        let z = if idx.is_empty() {
            basis.row(order[0]).to_owned()
        } else {
            mds_point(basis, &idx, &d2, KT_EIG_RTOL)
        };
        poses.row_mut(r).assign(&z);
    }
    (poses, flagged)
}

/// The point whose squared distances to the rows `idx` of `basis` are `d2`, by classical
/// scaling in the span of the centred rows: `z = x̄ - ½ X_cᵀ G⁺ (d² - diag G)`, `G = X_c X_cᵀ`,
/// `G⁺` keeping the eigenvalues above `rtol · λ_max`.
fn mds_point(basis: ArrayView2<'_, f64>, idx: &[usize], d2: &[f64], rtol: f64) -> Array1<f64> {
    let n = idx.len();
    let d = basis.ncols();
    let mut xc = Array2::<f64>::zeros((n, d));
    for (r, &i) in idx.iter().enumerate() {
        xc.row_mut(r).assign(&basis.row(i));
    }
    let mean = xc.mean_axis(ndarray::Axis(0)).expect("non-empty");
    for mut r in xc.rows_mut() {
        r -= &mean;
    }
    if n == 1 {
        return mean;
    }
    let g = xc.dot(&xc.t());
    let delta: Array1<f64> = (0..n).map(|j| d2[j] - g[[j, j]]).collect();
    let (vals, vecs) = match top_eigenpairs(g.view(), n, EigenSolver::Dense) {
        Ok(p) => p,
        Err(_) => return mean,
    };
    let lmax = vals.iter().cloned().fold(0.0f64, f64::max);
    let mut y = Array1::<f64>::zeros(n);
    for (l, &lam) in vals.iter().enumerate() {
        if lam > rtol * lmax && lam > 0.0 {
            let v = vecs.column(l);
            let c = v.dot(&delta) / lam;
            y.scaled_add(c, &v);
        }
    }
    let mut z = mean;
    z.scaled_add(-0.5, &xc.t().dot(&y));
    z
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::EigenSolver;
    use crate::kpca::{KernelPca, KpcaOptions};

    #[test]
    fn a_training_pose_is_its_own_kwok_tsang_preimage() {
        // with every axis, PΦ(b_i) = Φ(b_i): feature distances to b_i vanish and the scaling
        // reproduces the distances of b_i to its (well-spread) neighbours exactly
        let x = Array2::from_shape_fn((40, 3), |(i, j)| {
            (((i * 7919 + j * 104_729) % 1000) as f64 / 500.0 - 1.0) * 2.0
        });
        let opts = KpcaOptions {
            n_components: 39,
            eigen_solver: EigenSolver::Dense,
        };
        let m = KernelPca::fit(x.view(), KernelSpec::gaussian(3.0).unwrap(), opts).unwrap();
        let o = PreimageOptions {
            n_neighbors: 4,
            ..Default::default()
        };
        let kt = denoise(&m, x.view(), &o.validate().unwrap(), None).unwrap();
        let err = (&kt.poses - &x)
            .mapv(f64::abs)
            .fold(0.0f64, |a, &b| a.max(b));
        assert!(err < 1e-4, "max error {err}");
        assert!(kt.flagged.iter().all(|&f| !f));
    }

    #[test]
    fn mds_recovers_a_point_in_the_span() {
        let b = ndarray::array![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [1.0, 1.0, 0.0]
        ];
        let z = ndarray::array![0.3, 0.7, 0.0];
        let d2: Vec<f64> = b
            .rows()
            .into_iter()
            .map(|r| (&r - &z).mapv(|v| v * v).sum())
            .collect();
        let got = mds_point(b.view(), &[0, 1, 2, 3], &d2, 1e-10);
        assert!((&got - &z).iter().all(|v| v.abs() < 1e-12), "{got}");
    }

    #[test]
    fn the_log_guard_leaves_out_distances_without_an_inverse() {
        let g = KernelSpec::gaussian(1.0).unwrap();
        assert_eq!(input_sq_distance(&g, 2.5), None);
        assert_eq!(input_sq_distance(&g, 2.0), None);
        assert!(input_sq_distance(&g, 1.0).unwrap() > 0.0);
    }
}
