//! Pre-images: from a point projected in feature space back to a pose.
//!
//! The Gaussian kernel uses the fixed-point iteration of Mika et al. (1999),
//! `z ← Σ_i γ_i k(z, x_i) x_i / Σ_i γ_i k(z, x_i)`; the linear kernel has the exact pre-image
//! `z = Σ_i γ_i x_i`. Poses are processed in fixed batches of rows in parallel (rayon); inside a
//! batch the kernel rows and the weighted sums are GEMM work, and converged poses leave the
//! batch. The batch partition does not depend on the thread count, so results do not either.

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array2, ArrayView1, ArrayView2};

use crate::error::{Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec, Rows};
use crate::kpca::KernelPca;
use crate::preimages::BatchOut;

/// A relative collapse threshold: the iteration's denominator `Σ γ_i k(z, x_i)` counts as
/// collapsed when its magnitude falls below this fraction of `Σ |γ_i| k(z, x_i)`.
pub const COLLAPSE_RTOL: f64 = 1e-10;

/// Where the fixed-point iteration starts.
///
/// # Example
/// ```
/// assert_eq!(gkpca::PreimageInit::parse("nearest").unwrap(), gkpca::PreimageInit::Nearest);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PreimageInit {
    /// The noisy pose itself (the default).
    Input,
    /// The training (basis) pose nearest to the noisy pose.
    Nearest,
}

impl PreimageInit {
    /// Parses "input" or "nearest".
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "input" => Ok(PreimageInit::Input),
            "nearest" => Ok(PreimageInit::Nearest),
            other => Err(invalid(
                "init",
                format!("unknown start {other:?}; expected \"input\" or \"nearest\""),
            )),
        }
    }
}

/// Options of the pre-image.
///
/// # Example
/// ```
/// let o = gkpca::PreimageOptions { max_iter: 50, ..Default::default() };
/// assert!(o.validate().is_ok());
/// ```
#[derive(Debug, Clone, Copy)]
pub struct PreimageOptions {
    /// Iteration cap (≥ 1).
    pub max_iter: usize,
    /// Stop when the step `|z_{t+1} - z_t|` is at most `tol · s`, where `s` is the root mean
    /// squared distance of the training poses to their mean (so `tol` is scale-free).
    pub tol: f64,
    /// Start of the iteration.
    pub init: PreimageInit,
    /// Number of principal axes used (`None`: all kept at fit).
    pub n_components: Option<usize>,
}

impl Default for PreimageOptions {
    fn default() -> Self {
        PreimageOptions {
            max_iter: 500,
            tol: 1e-7,
            init: PreimageInit::Input,
            n_components: None,
        }
    }
}

impl PreimageOptions {
    /// Checks `max_iter ≥ 1` and `tol ≥ 0`, finite.
    pub fn validate(&self) -> Result<()> {
        if self.max_iter < 1 {
            return Err(invalid("max_iter", "must be >= 1"));
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(invalid(
                "tol",
                format!("must be finite and >= 0, got {}", self.tol),
            ));
        }
        Ok(())
    }
}

/// De-noised poses and per-pose diagnostics.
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
    /// (smallest feature-space distance) was returned.
    pub flagged: Vec<bool>,
    /// The final feature-space distance `|Φ(z) - PΦ(x)|²`.
    pub feature_distance: Vec<f64>,
}

/// A model whose projection of a pose is an expansion `PΦ(x) = Σ_i γ_i Φ(b_i)` over basis
/// images `b_i`: what the pre-image needs. Implemented by [`KernelPca`]; reduced-set models
/// implement it over their basis frames.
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
    /// `K(x, B)` (`b × M`), the expansion γ (`b × M`) using `k` axes, and `|PΦ(x)|²` per pose.
    fn expand(&self, x: ArrayView2<'_, f64>, sq: ArrayView1<'_, f64>, k: usize) -> Expansion;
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

impl Projector for KernelPca {
    fn kernel(&self) -> &KernelSpec {
        &self.kernel
    }
    fn basis(&self) -> ArrayView2<'_, f64> {
        self.x.view()
    }
    fn basis_sq_norms(&self) -> ArrayView1<'_, f64> {
        self.sq.view()
    }
    fn max_components(&self) -> usize {
        self.n_components()
    }
    fn expand(&self, x: ArrayView2<'_, f64>, sq: ArrayView1<'_, f64>, k: usize) -> Expansion {
        // The expansion together with the coordinates β; β is dropped here.
        crate::preimages::Coordinates::expand_coords(self, x, sq, k).0
    }
}

/// De-noises every row of `x`: projection onto the model's principal axes, then the pre-image.
///
/// # Errors
/// Feature count unlike fit's, non-finite input, invalid options, or a kernel without a
/// pre-image (polynomial).
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 0.2], [2.0, 0.1], [3.0, 0.0]];
/// let opts = KpcaOptions { n_components: 3, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// let d = gkpca::preimage::denoise(&m, x.view(), &PreimageOptions::default()).unwrap();
/// assert!(d.poses.iter().all(|v| v.is_finite()));
/// ```
pub fn denoise<P: Projector + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    opts: &PreimageOptions,
) -> Result<Denoised> {
    opts.validate()?;
    crate::preimages::check_input(model, x)?;
    let k = crate::preimages::resolve_k(model, opts.n_components)?;
    let kern = *model.kernel();
    let basis = model.basis();
    let x = x.as_standard_layout();
    let scale = rms_spread(basis);
    Ok(crate::preimages::batches(x.view(), |xb, sb| {
        let e = model.expand(xb, sb, k);
        match kern {
            KernelSpec::Linear => exact_linear(model, e),
            _ => fixed_point(model, xb, e, opts, scale),
        }
    }))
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

fn exact_linear<P: Projector + ?Sized>(model: &P, e: Expansion) -> BatchOut {
    let z = weighted_sum(&e.gamma, model.basis());
    let b = z.nrows();
    let fd = feature_distances(model, &z, &e);
    BatchOut {
        poses: z,
        n_iter: vec![0; b],
        converged: vec![true; b],
        restarted: vec![false; b],
        flagged: vec![false; b],
        feature_distance: fd,
    }
}

/// `|Φ(z) - PΦ(x)|² = k(z,z) - 2 Σ_i γ_i k(z, b_i) + |PΦ(x)|²`, clamped at 0.
fn feature_distances<P: Projector + ?Sized>(model: &P, z: &Array2<f64>, e: &Expansion) -> Vec<f64> {
    let kz = kernel_rows_of(model, z);
    let kern = model.kernel();
    kz.rows()
        .into_iter()
        .zip(e.gamma.rows())
        .zip(z.rows())
        .zip(&e.proj_sq_norm)
        .map(|(((kr, g), zr), &psq)| {
            let zz = kern.self_eval(zr.as_slice().expect("contiguous"));
            (zz - 2.0 * kr.dot(&g) + psq).max(0.0)
        })
        .collect()
}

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

/// The seed's iteration: the regularised loop of [`crate::preimages`] with `λ = 0`.
fn fixed_point<P: Projector + ?Sized>(
    model: &P,
    xb: ArrayView2<'_, f64>,
    e: Expansion,
    opts: &PreimageOptions,
    scale: f64,
) -> BatchOut {
    let fp = crate::preimages::FixedPointOptions {
        max_iter: opts.max_iter,
        tol: opts.tol,
        start: match opts.init {
            PreimageInit::Input => crate::preimages::Start::Input,
            PreimageInit::Nearest => crate::preimages::Start::Nearest,
        },
        lambda: 0.0,
        n_components: opts.n_components,
        ..Default::default()
    };
    crate::preimages::iterate(model, xb, e, None, &fp, scale)
}
