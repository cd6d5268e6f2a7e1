//! What every pre-image shares, written once: the [`Projector`] trait the models implement
//! (in their own files), the fixed batches of poses run in parallel, the input and axis
//! checks, and the feature-space distance `|Φ(z) - PΦ(x)|²`.

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array2, ArrayView1, ArrayView2, s};
use rayon::prelude::*;

use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec, Rows};
use crate::parallel::concat;
use crate::validate::check_features;

/// De-noised poses and per-pose diagnostics.
///
/// # Example
/// ```
/// let d = gkpca::Denoised::exact(ndarray::Array2::zeros((2, 3)));
/// assert_eq!((d.n_iter, d.converged), (vec![0, 0], vec![true, true]));
/// ```
#[derive(Debug, Clone)]
pub struct Denoised {
    /// The pre-images, one row per input pose.
    pub poses: Array2<f64>,
    /// Fixed-point iterations spent on each pose (0 for exact pre-images).
    pub n_iter: Vec<usize>,
    /// Whether the step tolerance was reached (always true for exact pre-images).
    pub converged: Vec<bool>,
    /// Whether the iteration was restarted from the nearest training pose after its
    /// denominator collapsed.
    pub restarted: Vec<bool>,
    /// Whether the pose is flagged: the restart collapsed too, and the best candidate seen
    /// (smallest feature-space distance) was returned; for Kwok–Tsang, a neighbour was left
    /// out by the log guard.
    pub flagged: Vec<bool>,
    /// The final feature-space distance `|Φ(z) - PΦ(x)|²`.
    pub feature_distance: Vec<f64>,
}

impl Denoised {
    /// Poses given exactly (PCA's reconstruction): 0 iterations, converged, nothing
    /// restarted or flagged, feature distance 0.
    pub fn exact(poses: Array2<f64>) -> Denoised {
        let n = poses.nrows();
        Denoised {
            poses,
            n_iter: vec![0; n],
            converged: vec![true; n],
            restarted: vec![false; n],
            flagged: vec![false; n],
            feature_distance: vec![0.0; n],
        }
    }

    /// A non-iterative pre-image: 0 iterations, converged, never restarted; `flagged` and the
    /// feature distances as given.
    pub(crate) fn non_iterative(
        poses: Array2<f64>,
        flagged: Vec<bool>,
        feature_distance: Vec<f64>,
    ) -> Denoised {
        Denoised {
            flagged,
            feature_distance,
            ..Denoised::exact(poses)
        }
    }

    /// Appends the diagnostics of `other` (its poses are not used).
    pub(crate) fn extend_diagnostics(&mut self, other: Denoised) {
        self.n_iter.extend(other.n_iter);
        self.converged.extend(other.converged);
        self.restarted.extend(other.restarted);
        self.flagged.extend(other.flagged);
        self.feature_distance.extend(other.feature_distance);
    }

    /// No pose and room for the diagnostics of `n` (poses `0 × d`).
    pub(crate) fn with_capacity(n: usize, d: usize) -> Denoised {
        Denoised {
            poses: Array2::zeros((0, d)),
            n_iter: Vec::with_capacity(n),
            converged: Vec::with_capacity(n),
            restarted: Vec::with_capacity(n),
            flagged: Vec::with_capacity(n),
            feature_distance: Vec::with_capacity(n),
        }
    }
}

/// A model whose projection of a pose is an expansion `PΦ(x) = Σ_i γ_i Φ(b_i)` over basis
/// images `b_i`, with coordinates β on principal axes that are orthonormal in feature space
/// (`PΦ(x) = μ + Σ_k β_k V_k`, an orthogonal projection onto an affine subspace): what the
/// pre-images need. Implemented by [`KernelPca`](crate::KernelPca) and
/// [`GreedyKpca`](crate::greedy::GreedyKpca) in their own files.
pub trait Projector: Sync {
    /// The kernel.
    fn kernel(&self) -> &KernelSpec;
    /// The basis images the expansion runs over, `M × d` (standard layout).
    fn basis(&self) -> ArrayView2<'_, f64>;
    /// Squared norms of the basis rows.
    fn basis_sq_norms(&self) -> ArrayView1<'_, f64>;
    /// The number of axes available.
    fn max_components(&self) -> usize;
    /// For a standard-layout batch of poses (`b × d`) and their squared norms: the kernel rows
    /// `K(x, B)` (`b × M`), the expansion γ (`b × M`) using `k` axes and `|PΦ(x)|²` per pose,
    /// plus the coordinates β (`b × k`).
    fn expand_coords(
        &self,
        x: ArrayView2<'_, f64>,
        sq: ArrayView1<'_, f64>,
        k: usize,
    ) -> (Expansion, Array2<f64>);
    /// [`Projector::expand_coords`] without the coordinates.
    fn expand(&self, x: ArrayView2<'_, f64>, sq: ArrayView1<'_, f64>, k: usize) -> Expansion {
        self.expand_coords(x, sq, k).0
    }
}

/// The output of [`Projector::expand`].
#[derive(Debug, Clone)]
pub struct Expansion {
    /// `K(x, B)`, `b × M`.
    pub kx: Array2<f64>,
    /// γ, `b × M`.
    pub gamma: Array2<f64>,
    /// `|PΦ(x)|²` per pose.
    pub proj_sq_norm: Vec<f64>,
}

/// The feature-space residual `|Φ(z) - PΦ(x)|² = k(z,z) - 2 Σ_i γ_i k(z, b_i) + |PΦ(x)|²`
/// from `k(z,z)`, the kernel row `k(z, B)`, the expansion γ and `|PΦ(x)|²`, clamped at 0.
pub(crate) fn feature_residual(
    kzz: f64,
    kz: ArrayView1<'_, f64>,
    gamma: ArrayView1<'_, f64>,
    proj_sq_norm: f64,
) -> f64 {
    (kzz - 2.0 * kz.dot(&gamma) + proj_sq_norm).max(0.0)
}

/// [`feature_residual`] of every row of `z` against the expansion `e` of the same rows' poses.
pub(crate) fn feature_distances<P: Projector + ?Sized>(
    model: &P,
    z: &Array2<f64>,
    e: &Expansion,
) -> Vec<f64> {
    let kz = kernel_rows_of(model, z);
    let kern = model.kernel();
    kz.rows()
        .into_iter()
        .zip(e.gamma.rows())
        .zip(z.rows())
        .zip(&e.proj_sq_norm)
        .map(|(((kr, g), zr), &psq)| {
            let zz = kern.self_eval(zr.as_slice().expect("contiguous"));
            feature_residual(zz, kr, g, psq)
        })
        .collect()
}

/// `K(z, B)` for the rows of `z` (standard layout), sequential.
pub(crate) fn kernel_rows_of<P: Projector + ?Sized>(model: &P, z: &Array2<f64>) -> Array2<f64> {
    let basis = model.basis();
    let zsq = kernel::row_sq_norms(z.view());
    let a = Rows {
        data: z.as_slice().expect("contiguous"),
        n: z.nrows(),
        d: z.ncols(),
        sq: zsq.as_slice().expect("contiguous"),
    };
    let b = Rows {
        data: basis.as_slice().expect("standard layout"),
        n: basis.nrows(),
        d: basis.ncols(),
        sq: model.basis_sq_norms().to_slice().expect("contiguous"),
    };
    let mut out = Array2::<f64>::zeros((a.n, b.n));
    kernel::block_seq(
        model.kernel(),
        a,
        b,
        out.as_slice_mut().expect("contiguous"),
    );
    out
}

/// Root mean squared distance of the rows to their mean (1 when it is 0).
pub(crate) fn rms_spread(b: ArrayView2<'_, f64>) -> f64 {
    let mean = b.mean_axis(ndarray::Axis(0)).expect("non-empty");
    let ss: f64 = b
        .rows()
        .into_iter()
        .map(|r| {
            r.iter()
                .zip(mean.iter())
                .map(|(a, m)| (a - m) * (a - m))
                .sum::<f64>()
        })
        .sum();
    let s = (ss / b.nrows() as f64).sqrt();
    if s > 0.0 && s.is_finite() { s } else { 1.0 }
}

/// `out = w · B` (row-major `b × d`), sequential GEMM.
pub(crate) fn weighted_sum(w: &Array2<f64>, basis: ArrayView2<'_, f64>) -> Array2<f64> {
    let (b, m) = w.dim();
    let d = basis.ncols();
    let mut out = Array2::<f64>::zeros((b, d));
    if b > 0 && m > 0 {
        let dst = MatMut::from_row_major_slice_mut(out.as_slice_mut().expect("contiguous"), b, d);
        let wr = MatRef::from_row_major_slice(w.as_slice().expect("contiguous"), b, m);
        let br = MatRef::from_row_major_slice(basis.as_slice().expect("standard layout"), m, d);
        matmul(dst, Accum::Replace, wr, br, 1.0, Par::Seq);
    }
    out
}

/// Index of the basis row nearest to `x` in Euclidean distance (lowest index on ties).
pub(crate) fn nearest_basis(basis: ArrayView2<'_, f64>, x: ArrayView1<'_, f64>) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (i, r) in basis.rows().into_iter().enumerate() {
        let d: f64 = r.iter().zip(x.iter()).map(|(a, b)| (a - b) * (a - b)).sum();
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

/// The number of axes to use: all (`None`) or `k ≤ max_components` (the one axis check of
/// every pre-image).
pub(crate) fn resolve_k<P: Projector + ?Sized>(model: &P, k: Option<usize>) -> Result<usize> {
    let max = model.max_components();
    match k {
        None => Ok(max),
        Some(k) if k <= max => Ok(k),
        Some(k) => Err(axes_error(max, k)),
    }
}

/// The error of asking for `got` axes where at most `max` are there.
pub(crate) fn axes_error(max: usize, got: usize) -> GkpcaError {
    invalid(
        "n_components",
        format!("at most {max} axes were kept at fit, got {got}"),
    )
}

/// Common checks of every pre-image: feature count, finiteness, a kernel with a pre-image.
pub(crate) fn check_input<P: Projector + ?Sized>(model: &P, x: ArrayView2<'_, f64>) -> Result<()> {
    check_features("x", x, model.basis().ncols())?;
    let kern = *model.kernel();
    if matches!(kern, KernelSpec::Polynomial { .. }) {
        return Err(GkpcaError::Unsupported {
            operation: "the pre-image (denoise)",
            kernel: kern.name(),
        });
    }
    Ok(())
}

/// The parts of [`batches`]' output, in order, as one.
fn assemble(parts: Vec<Denoised>, d: usize) -> Denoised {
    let poses = concat(parts.iter().map(|p| p.poses.view()), d);
    let mut out = Denoised::with_capacity(poses.nrows(), d);
    out.poses = poses;
    for p in parts {
        out.extend_diagnostics(p);
    }
    out
}

/// Poses per pre-image batch: each batch is one task, its kernel rows GEMM-shaped.
const POSE_BATCH: usize = 128;

/// Runs `f` on every fixed batch of [`POSE_BATCH`] rows of `x` in parallel; batches do not
/// depend on the thread count.
pub(crate) fn batches<F>(x: ArrayView2<'_, f64>, f: F) -> Denoised
where
    F: Fn(ArrayView2<'_, f64>, ArrayView1<'_, f64>) -> Denoised + Sync,
{
    batches_at(x, |_, xb, sb| f(xb, sb))
}

/// [`batches`], also passing each batch's rows of `x` (for per-row inputs beside `x`).
pub(crate) fn batches_at<F>(x: ArrayView2<'_, f64>, f: F) -> Denoised
where
    F: Fn(std::ops::Range<usize>, ArrayView2<'_, f64>, ArrayView1<'_, f64>) -> Denoised + Sync,
{
    let x = x.as_standard_layout();
    let x = x.view();
    let sq = kernel::row_sq_norms(x);
    let n = x.nrows();
    let parts: Vec<Denoised> = (0..n.div_ceil(POSE_BATCH))
        .into_par_iter()
        .map(|t| {
            let (r0, r1) = (t * POSE_BATCH, ((t + 1) * POSE_BATCH).min(n));
            f(r0..r1, x.slice(s![r0..r1, ..]), sq.slice(s![r0..r1]))
        })
        .collect();
    assemble(parts, x.ncols())
}
