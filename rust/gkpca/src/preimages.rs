//! More pre-images: the distance-based pre-image of Kwok & Tsang (2004) and the input-space
//! regularised fixed point of Abrahamsen & Hansen (2011); the learned pre-image (Bakır et al.
//! 2004) is in [`crate::preimage_learned`].
//!
//! All of them run over the same [`Projector`] models as [`crate::preimage::denoise`], in the
//! same fixed batches of rows in parallel (so results do not depend on the thread count), and
//! return the same per-pose diagnostics ([`Denoised`]).
//!
//! - [`kwok_tsang`]: find the `n_neighbors` basis frames nearest to `PΦ(x)` in feature space,
//!   turn their feature-space distances into input-space distances through the inverse of the
//!   Gaussian kernel, `d² = -2σ² ln(1 - d̃²/2)`, and place the pre-image by classical
//!   multidimensional scaling in the span of the centred neighbours (without the
//!   neighbourhood's nearly flat directions, see [`KT_EIG_RTOL`]). Non-iterative. A neighbour
//!   whose `d̃² ≥ 2 (1 - KT_LOG_FLOOR)` (the log is undefined or astronomically large) is left
//!   out and the pose is flagged; when every neighbour is left out the pre-image is the nearest
//!   one.
//! - [`fixed_point`]: the fixed-point iteration for the Gaussian kernel minimising
//!   `|Φ(z) - PΦ(x)|² + λ |z - x|²`, i.e.
//!   `z ← (Σ_i γ_i k(z, b_i) b_i + λσ² x) / (Σ_i γ_i k(z, b_i) + λσ²)`, started at the noisy
//!   pose, the nearest basis frame or the Kwok–Tsang pre-image ([`Start`]). With `λ = 0` and
//!   the seed's starts it *is* [`crate::preimage::denoise`] (which it calls); otherwise the same
//!   iteration with the penalty, restart and best-candidate rules runs here.
//!
//! The neighbour search needs the coordinates of the basis frames on the principal axes and
//! their feature-space residuals: [`BasisCoordinates`]. Because the projection is an orthogonal
//! projection onto an affine subspace, `|PΦ(x) - Φ(b_i)|² = |β(x) - β(b_i)|² + |Φ(b_i) -
//! PΦ(b_i)|²`, so a search costs `M·k` per pose instead of `M²`.
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
//! use gkpca::preimages::{self, FixedPointOptions, KwokTsangOptions, Start};
//! use ndarray::Array2;
//! let x = Array2::from_shape_fn((60, 2), |(i, j)| {
//!     let t = i as f64 / 9.0;
//!     if j == 0 { t.cos() } else { t.sin() }
//! });
//! let opts = KpcaOptions { n_components: 6, eigen_solver: EigenSolver::Dense };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
//! let kt = preimages::kwok_tsang(&m, x.view(), &KwokTsangOptions::default(), None).unwrap();
//! let fp = FixedPointOptions { start: Start::KwokTsang, lambda: 1e-3, ..Default::default() };
//! let z = preimages::fixed_point(&m, x.view(), &fp, None).unwrap();
//! assert_eq!(kt.poses.shape(), x.shape());
//! assert!(z.converged.iter().all(|&c| c));
//! ```

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, s};
use rayon::prelude::*;

use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::{GkpcaError, Result, invalid};
use crate::greedy::GreedyKpca;
use crate::kernel::{self, Kernel, KernelSpec, TILE};
use crate::kpca::{KernelPca, concat};
use crate::preimage::{
    self, COLLAPSE_RTOL, Denoised, Expansion, PreimageInit, PreimageOptions, Projector,
    kernel_rows_of, nearest_basis, rms_spread, weighted_sum,
};
use crate::validate::check_features;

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

/// A [`Projector`] that also gives the coordinates β on its principal axes, which are
/// orthonormal in feature space, with `PΦ(x) = μ + Σ_k β_k V_k` an orthogonal projection onto an
/// affine subspace. Implemented by [`KernelPca`] and [`GreedyKpca`].
pub trait Coordinates: Projector {
    /// [`Projector::expand`] of a standard-layout batch, plus its coordinates β (`b × k`).
    fn expand_coords(
        &self,
        x: ArrayView2<'_, f64>,
        sq: ArrayView1<'_, f64>,
        k: usize,
    ) -> (Expansion, Array2<f64>);
}

impl Coordinates for KernelPca {
    fn expand_coords(
        &self,
        x: ArrayView2<'_, f64>,
        sq: ArrayView1<'_, f64>,
        k: usize,
    ) -> (Expansion, Array2<f64>) {
        let rows = kernel::rows(&x, sq.as_slice().expect("contiguous"));
        let p = self.project_kx(self.kernel_rows(rows), k);
        let proj_sq_norm = p
            .beta
            .rows()
            .into_iter()
            .map(|b| self.proj_sq_norm(b))
            .collect();
        (
            Expansion {
                kx: p.kx,
                gamma: p.gamma,
                proj_sq_norm,
            },
            p.beta,
        )
    }
}

impl Coordinates for GreedyKpca {
    fn expand_coords(
        &self,
        x: ArrayView2<'_, f64>,
        sq: ArrayView1<'_, f64>,
        k: usize,
    ) -> (Expansion, Array2<f64>) {
        self.expand_beta(x, sq, k)
    }
}

/// The number of axes to use: all (`None`) or `k ≤ max_components`.
pub(crate) fn resolve_k<P: Projector + ?Sized>(model: &P, k: Option<usize>) -> Result<usize> {
    match k {
        None => Ok(model.max_components()),
        Some(k) if k <= model.max_components() => Ok(k),
        Some(k) => Err(invalid(
            "n_components",
            format!(
                "at most {} axes were kept at fit, got {k}",
                model.max_components()
            ),
        )),
    }
}

/// Coordinates β of the basis frames on the first `k` axes and their feature-space residuals
/// `|Φ(b_i) - PΦ(b_i)|²`: what the Kwok–Tsang neighbour search and the learned pre-image need.
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
/// use gkpca::preimages::BasisCoordinates;
/// use ndarray::array;
/// let x = array![[0.0], [1.0], [3.0], [4.0]];
/// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.5).unwrap(), opts).unwrap();
/// let c = BasisCoordinates::compute(&m, None).unwrap();
/// assert_eq!(c.beta().shape(), &[4, 2]);
/// assert!(c.residual().iter().all(|&r| r >= 0.0));
/// ```
#[derive(Debug, Clone)]
pub struct BasisCoordinates {
    pub(crate) beta: Array2<f64>,
    pub(crate) beta_sq: Array1<f64>,
    pub(crate) residual: Array1<f64>,
}

impl BasisCoordinates {
    /// Projects the model's own basis frames with `n_components` axes (`None`: all), in
    /// parallel batches.
    ///
    /// # Errors
    /// `n_components` above the axes kept, or a polynomial kernel.
    pub fn compute<P: Coordinates + ?Sized>(
        model: &P,
        n_components: Option<usize>,
    ) -> Result<Self> {
        let k = resolve_k(model, n_components)?;
        let basis = model.basis();
        let kern = *model.kernel();
        let sq = model.basis_sq_norms();
        let m = basis.nrows();
        let parts: Vec<(Array2<f64>, Vec<f64>)> = (0..m.div_ceil(TILE))
            .into_par_iter()
            .map(|t| {
                let (r0, r1) = (t * TILE, ((t + 1) * TILE).min(m));
                let xb = basis.slice(s![r0..r1, ..]);
                let (e, beta) = model.expand_coords(xb, sq.slice(s![r0..r1]), k);
                let res =
                    e.kx.rows()
                        .into_iter()
                        .zip(e.gamma.rows())
                        .zip(&e.proj_sq_norm)
                        .zip(xb.rows())
                        .map(|(((kr, g), &psq), xr)| {
                            let kxx = kern.self_eval(xr.as_slice().expect("standard layout"));
                            (kxx - 2.0 * kr.dot(&g) + psq).max(0.0)
                        })
                        .collect();
                (beta, res)
            })
            .collect();
        let beta = concat(parts.iter().map(|p| p.0.view()), k);
        let residual: Array1<f64> = parts.into_iter().flat_map(|p| p.1).collect();
        Ok(Self::assemble(beta, residual))
    }

    fn assemble(beta: Array2<f64>, residual: Array1<f64>) -> Self {
        let beta_sq = kernel::row_sq_norms(beta.view());
        BasisCoordinates {
            beta,
            beta_sq,
            residual,
        }
    }

    /// β of the basis frames, `M × k`.
    pub fn beta(&self) -> ArrayView2<'_, f64> {
        self.beta.view()
    }
    /// `|Φ(b_i) - PΦ(b_i)|²` per basis frame.
    pub fn residual(&self) -> ArrayView1<'_, f64> {
        self.residual.view()
    }
    /// The number of axes `k` the coordinates use.
    pub fn n_components(&self) -> usize {
        self.beta.ncols()
    }

    fn check_for<P: Projector + ?Sized>(&self, model: &P) -> Result<()> {
        if self.beta.nrows() != model.basis().nrows()
            || self.n_components() > model.max_components()
        {
            return Err(GkpcaError::ShapeMismatch {
                what: "basis coordinates",
                expected: format!(
                    "({}, k ≤ {}), computed from this model",
                    model.basis().nrows(),
                    model.max_components()
                ),
                got: format!("{:?}", self.beta.shape()),
            });
        }
        Ok(())
    }
}

/// Options of [`kwok_tsang`].
///
/// # Example
/// ```
/// let o = gkpca::preimages::KwokTsangOptions { n_neighbors: 5, ..Default::default() };
/// assert!(o.validate().is_ok());
/// ```
#[derive(Debug, Clone, Copy)]
pub struct KwokTsangOptions {
    /// Neighbours used (≥ 1; at most the number of basis frames are used).
    pub n_neighbors: usize,
    /// Axes used (`None`: all kept at fit).
    pub n_components: Option<usize>,
}

impl Default for KwokTsangOptions {
    fn default() -> Self {
        KwokTsangOptions {
            n_neighbors: 10,
            n_components: None,
        }
    }
}

impl KwokTsangOptions {
    /// Checks `n_neighbors ≥ 1`.
    pub fn validate(&self) -> Result<()> {
        if self.n_neighbors < 1 {
            return Err(invalid("n_neighbors", "must be >= 1, got 0"));
        }
        Ok(())
    }
}

/// Where the regularised fixed point starts.
///
/// # Example
/// ```
/// use gkpca::preimages::Start;
/// assert_eq!(Start::parse("kwok-tsang").unwrap(), Start::KwokTsang);
/// assert!(Start::parse("random").is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// The noisy pose.
    Input,
    /// The nearest basis frame (in input space).
    Nearest,
    /// The Kwok–Tsang pre-image.
    KwokTsang,
}

impl Start {
    /// Parses "input", "nearest" or "kwok-tsang".
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "input" => Ok(Start::Input),
            "nearest" => Ok(Start::Nearest),
            "kwok-tsang" => Ok(Start::KwokTsang),
            other => Err(invalid(
                "init",
                format!(
                    "unknown start {other:?}; expected \"input\", \"nearest\" or \"kwok-tsang\""
                ),
            )),
        }
    }
}

/// Options of the regularised [`fixed_point`].
///
/// # Example
/// ```
/// let o = gkpca::preimages::FixedPointOptions { lambda: -1.0, ..Default::default() };
/// assert!(o.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy)]
pub struct FixedPointOptions {
    /// Iteration cap (≥ 1).
    pub max_iter: usize,
    /// Step tolerance relative to the RMS spread of the basis frames (as in
    /// [`PreimageOptions::tol`]).
    pub tol: f64,
    /// Start of the iteration.
    pub start: Start,
    /// Weight λ ≥ 0 of the penalty `λ |z - x|²` (in the units of `1 / |x|²`; the update weighs
    /// the noisy pose by `λσ²` against `Σ γ_i k(z, b_i)`).
    pub lambda: f64,
    /// Neighbours of the Kwok–Tsang start.
    pub n_neighbors: usize,
    /// Axes used (`None`: all kept at fit).
    pub n_components: Option<usize>,
}

impl Default for FixedPointOptions {
    fn default() -> Self {
        let p = PreimageOptions::default();
        FixedPointOptions {
            max_iter: p.max_iter,
            tol: p.tol,
            start: Start::Input,
            lambda: 0.0,
            n_neighbors: KwokTsangOptions::default().n_neighbors,
            n_components: p.n_components,
        }
    }
}

impl FixedPointOptions {
    /// Checks `max_iter ≥ 1`, `tol ≥ 0`, `λ ≥ 0` (finite) and `n_neighbors ≥ 1`.
    pub fn validate(&self) -> Result<()> {
        self.seed_options(PreimageInit::Input).validate()?;
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(invalid(
                "lambda",
                format!("must be finite and >= 0, got {}", self.lambda),
            ));
        }
        KwokTsangOptions {
            n_neighbors: self.n_neighbors,
            n_components: None,
        }
        .validate()
    }

    fn seed_options(&self, init: PreimageInit) -> PreimageOptions {
        PreimageOptions {
            max_iter: self.max_iter,
            tol: self.tol,
            init,
            n_components: self.n_components,
        }
    }
}

/// Per-batch output, merged into a [`Denoised`] by [`assemble`].
pub(crate) struct BatchOut {
    pub poses: Array2<f64>,
    pub n_iter: Vec<usize>,
    pub converged: Vec<bool>,
    pub restarted: Vec<bool>,
    pub flagged: Vec<bool>,
    pub feature_distance: Vec<f64>,
}

impl BatchOut {
    /// A non-iterative batch: 0 iterations, converged, never restarted.
    pub(crate) fn exact(
        poses: Array2<f64>,
        flagged: Vec<bool>,
        feature_distance: Vec<f64>,
    ) -> Self {
        let b = poses.nrows();
        BatchOut {
            poses,
            n_iter: vec![0; b],
            converged: vec![true; b],
            restarted: vec![false; b],
            flagged,
            feature_distance,
        }
    }
}

pub(crate) fn assemble(parts: Vec<BatchOut>, d: usize) -> Denoised {
    let poses = concat(parts.iter().map(|p| p.poses.view()), d);
    let n = poses.nrows();
    let mut out = Denoised {
        poses,
        n_iter: Vec::with_capacity(n),
        converged: Vec::with_capacity(n),
        restarted: Vec::with_capacity(n),
        flagged: Vec::with_capacity(n),
        feature_distance: Vec::with_capacity(n),
    };
    for p in parts {
        out.n_iter.extend(p.n_iter);
        out.converged.extend(p.converged);
        out.restarted.extend(p.restarted);
        out.flagged.extend(p.flagged);
        out.feature_distance.extend(p.feature_distance);
    }
    out
}

/// Poses per pre-image batch: each batch is one task, its kernel rows GEMM-shaped.
const POSE_BATCH: usize = 128;

/// Runs `f` on every fixed batch of [`POSE_BATCH`] rows of `x` (standard layout) in parallel;
/// batches do not depend on the thread count.
pub(crate) fn batches<F>(x: ArrayView2<'_, f64>, f: F) -> Denoised
where
    F: Fn(ArrayView2<'_, f64>, ArrayView1<'_, f64>) -> BatchOut + Sync,
{
    let sq = kernel::row_sq_norms(x);
    let n = x.nrows();
    let parts: Vec<BatchOut> = (0..n.div_ceil(POSE_BATCH))
        .into_par_iter()
        .map(|t| {
            let (r0, r1) = (t * POSE_BATCH, ((t + 1) * POSE_BATCH).min(n));
            f(x.slice(s![r0..r1, ..]), sq.slice(s![r0..r1]))
        })
        .collect();
    assemble(parts, x.ncols())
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

/// `|Φ(z) - PΦ(x)|² = k(z,z) - 2 Σ_i γ_i k(z, b_i) + |PΦ(x)|²` per row, clamped at 0.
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
            (zz - 2.0 * kr.dot(&g) + psq).max(0.0)
        })
        .collect()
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
fn kwok_tsang_batch<P: Projector + ?Sized>(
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

/// The Kwok & Tsang (2004) pre-image of every row of `x` (see the module documentation).
/// `coords` are the basis coordinates with the axes to use (computed when `None`; pass them to
/// avoid recomputing them on every call).
///
/// Diagnostics: 0 iterations, converged, never restarted; flagged where the log guard left a
/// neighbour out; the feature distance of the returned pre-image.
///
/// # Errors
/// Feature count unlike fit's, non-finite input, `n_neighbors = 0`, too many axes, coordinates
/// of another model, or a polynomial kernel.
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
/// use gkpca::preimages::{kwok_tsang, KwokTsangOptions};
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 0.2], [2.0, 0.1], [3.0, 0.0]];
/// let opts = KpcaOptions { n_components: 3, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// let d = kwok_tsang(&m, x.view(), &KwokTsangOptions { n_neighbors: 3, n_components: None }, None)
///     .unwrap();
/// assert!(d.poses.iter().all(|v| v.is_finite()));
/// ```
pub fn kwok_tsang<P: Coordinates + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    opts: &KwokTsangOptions,
    coords: Option<&BasisCoordinates>,
) -> Result<Denoised> {
    opts.validate()?;
    check_input(model, x)?;
    let owned;
    let coords = match coords {
        Some(c) => {
            c.check_for(model)?;
            if opts.n_components.is_some_and(|k| k != c.n_components()) {
                return Err(invalid(
                    "n_components",
                    format!(
                        "the basis coordinates use {} axes, got {:?}",
                        c.n_components(),
                        opts.n_components
                    ),
                ));
            }
            c
        }
        None => {
            owned = BasisCoordinates::compute(model, opts.n_components)?;
            &owned
        }
    };
    let k = coords.n_components();
    let x = x.as_standard_layout();
    Ok(batches(x.view(), |xb, sb| {
        let (e, beta) = model.expand_coords(xb, sb, k);
        let (z, flagged) = kwok_tsang_batch(model, coords, beta.view(), opts.n_neighbors);
        let fd = feature_distances(model, &z, &e);
        BatchOut::exact(z, flagged, fd)
    }))
}

/// The fixed-point pre-image with the input-space penalty `λ |z - x|²` (Abrahamsen & Hansen
/// 2011) and a choice of start (see the module documentation). `coords` serve the Kwok–Tsang
/// start (computed when `None`).
///
/// With `λ = 0` and start `Input` or `Nearest` this calls [`crate::preimage::denoise`]: the
/// seed's iteration. For the linear kernel the pre-image is exact:
/// `z = (Σ γ_i b_i + λ x) / (1 + λ)`.
///
/// Diagnostics as in [`crate::preimage::denoise`]; with `λ > 0` the denominator cannot collapse
/// and the best candidate tracked is the one of least penalised objective.
///
/// # Errors
/// As [`crate::preimage::denoise`], plus a negative or non-finite `λ` and `n_neighbors = 0`.
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
/// use gkpca::preimages::{fixed_point, FixedPointOptions};
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 0.2], [2.0, 0.1], [3.0, 0.0]];
/// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// // a huge penalty keeps the pre-image at the noisy pose
/// let o = FixedPointOptions { lambda: 1e12, ..Default::default() };
/// let d = fixed_point(&m, x.view(), &o, None).unwrap();
/// assert!((&d.poses - &x).iter().all(|v| v.abs() < 1e-9));
/// ```
pub fn fixed_point<P: Coordinates + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    opts: &FixedPointOptions,
    coords: Option<&BasisCoordinates>,
) -> Result<Denoised> {
    opts.validate()?;
    if opts.lambda == 0.0 {
        match opts.start {
            Start::Input => {
                return preimage::denoise(model, x, &opts.seed_options(PreimageInit::Input));
            }
            Start::Nearest => {
                return preimage::denoise(model, x, &opts.seed_options(PreimageInit::Nearest));
            }
            Start::KwokTsang => {}
        }
    }
    regularised(model, x, opts, coords)
}

/// The regularised iteration itself (also for `λ = 0`, where it repeats the seed's).
pub(crate) fn regularised<P: Coordinates + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    opts: &FixedPointOptions,
    coords: Option<&BasisCoordinates>,
) -> Result<Denoised> {
    opts.validate()?;
    check_input(model, x)?;
    let k = resolve_k(model, opts.n_components)?;
    let owned;
    let coords = match (opts.start, coords) {
        (Start::KwokTsang, Some(c)) => {
            c.check_for(model)?;
            Some(c)
        }
        (Start::KwokTsang, None) => {
            owned = BasisCoordinates::compute(model, Some(k))?;
            Some(&owned)
        }
        _ => None,
    };
    let scale = rms_spread(model.basis());
    let x = x.as_standard_layout();
    let kern = *model.kernel();
    Ok(batches(x.view(), |xb, sb| {
        let e = model.expand(xb, sb, k);
        let z0 = coords.map(|c| {
            let (_, beta) = model.expand_coords(xb, sb, c.n_components());
            kwok_tsang_batch(model, c, beta.view(), opts.n_neighbors).0
        });
        match kern {
            KernelSpec::Linear => linear_batch(model, xb, e, opts.lambda),
            _ => iterate(model, xb, e, z0, opts, scale),
        }
    }))
}

fn linear_batch<P: Projector + ?Sized>(
    model: &P,
    xb: ArrayView2<'_, f64>,
    e: Expansion,
    lambda: f64,
) -> BatchOut {
    let mut z = weighted_sum(&e.gamma, model.basis());
    if lambda > 0.0 {
        z.scaled_add(lambda, &xb);
        z.mapv_inplace(|v| v / (1.0 + lambda));
    }
    let fd = feature_distances(model, &z, &e);
    BatchOut::exact(z, vec![false; xb.nrows()], fd)
}

struct PoseState {
    z: Array1<f64>,
    best_z: Option<(f64, Array1<f64>)>,
    iters: usize,
    restarted: bool,
    flagged: bool,
    converged: bool,
}

/// Basis rows per tile of the fused fixed-point sums: a tile of the basis and of the kernel
/// rows stay in cache between the two GEMMs that use them.
const SUM_TILE: usize = 512;

/// The fixed point's sums for a batch `z` (poses `active` of the expansion `gamma`):
/// `num = Σ_j w_j b_j`, `den = Σ_j w_j` and `Σ_j |w_j|` with `w_j = γ_j k(z, b_j)`.
struct KernelSums {
    num: Array2<f64>,
    den: Vec<f64>,
    den_abs: Vec<f64>,
}

/// [`KernelSums`] over tiles of [`SUM_TILE`] basis rows: per tile one GEMM for the dot
/// products, the kernel map and the weights, one GEMM accumulating into `num`, so the kernel
/// rows are never materialised in full (sequential; batches run in parallel).
fn weighted_kernel_sums<P: Projector + ?Sized>(
    model: &P,
    z: &Array2<f64>,
    gamma: &Array2<f64>,
    active: &[usize],
) -> KernelSums {
    let basis = model.basis();
    let bsq = model.basis_sq_norms();
    let bsq = bsq.to_slice().expect("contiguous");
    let bdata = basis.as_slice().expect("standard layout");
    let (a, d) = z.dim();
    let m = basis.nrows();
    let zsq = kernel::row_sq_norms(z.view());
    let zm = MatRef::from_row_major_slice(z.as_slice().expect("contiguous"), a, d);
    let mut num = Array2::<f64>::zeros((a, d));
    let mut den = vec![0.0; a];
    let mut den_abs = vec![0.0; a];
    let mut tile = vec![0.0; a * SUM_TILE.min(m)];
    for c0 in (0..m).step_by(SUM_TILE) {
        let t = SUM_TILE.min(m - c0);
        let bt = MatRef::from_row_major_slice(&bdata[c0 * d..(c0 + t) * d], t, d);
        let w = &mut tile[..a * t];
        matmul(
            MatMut::from_row_major_slice_mut(w, a, t),
            Accum::Replace,
            zm,
            bt.transpose(),
            1.0,
            Par::Seq,
        );
        for (r, row) in w.chunks_exact_mut(t).enumerate() {
            model.kernel().eval_dots(row, zsq[r], &bsq[c0..c0 + t]);
            let g = gamma.slice(s![active[r], c0..c0 + t]);
            let (mut s, mut s_abs) = (den[r], den_abs[r]);
            for (v, &gi) in row.iter_mut().zip(g) {
                *v *= gi;
                s += *v;
                s_abs += v.abs();
            }
            den[r] = s;
            den_abs[r] = s_abs;
        }
        matmul(
            MatMut::from_row_major_slice_mut(num.as_slice_mut().expect("contiguous"), a, d),
            Accum::Add,
            MatRef::from_row_major_slice(w, a, t),
            bt,
            1.0,
            Par::Seq,
        );
    }
    KernelSums { num, den, den_abs }
}

pub(crate) fn iterate<P: Projector + ?Sized>(
    model: &P,
    xb: ArrayView2<'_, f64>,
    e: Expansion,
    z0: Option<Array2<f64>>,
    opts: &FixedPointOptions,
    scale: f64,
) -> BatchOut {
    let basis = model.basis();
    let b = xb.nrows();
    let d = xb.ncols();
    let sigma = match model.kernel() {
        KernelSpec::Gaussian { sigma } => *sigma,
        _ => 1.0,
    };
    let lambda = opts.lambda;
    // λ |z - x|² against |Φ(z) - PΦ(x)|²: the update weighs x by c = λσ²
    let c = lambda * sigma * sigma;
    let mut states: Vec<PoseState> = (0..b)
        .map(|i| {
            let z = match (&z0, opts.start) {
                (Some(z0), _) => z0.row(i).to_owned(),
                (None, Start::Nearest) => basis.row(nearest_basis(basis, xb.row(i))).to_owned(),
                (None, _) => xb.row(i).to_owned(),
            };
            PoseState {
                z,
                best_z: None,
                iters: 0,
                restarted: false,
                flagged: false,
                converged: false,
            }
        })
        .collect();
    let mut active: Vec<usize> = (0..b).collect();
    let step_tol = opts.tol * scale;
    for _ in 0..opts.max_iter {
        if active.is_empty() {
            break;
        }
        let mut z = Array2::<f64>::zeros((active.len(), d));
        for (r, &i) in active.iter().enumerate() {
            z.row_mut(r).assign(&states[i].z);
        }
        let sums = weighted_kernel_sums(model, &z, &e.gamma, &active);
        let num = sums.num;
        let den = sums.den;
        let collapsed: Vec<bool> = den
            .iter()
            .zip(&sums.den_abs)
            .map(|(&s, &s_abs)| {
                if c > 0.0 {
                    let (t, t_abs) = (s + c, s_abs + c);
                    !(t.is_finite() && t.abs() > COLLAPSE_RTOL * t_abs)
                } else {
                    !(s.is_finite() && s.abs() > COLLAPSE_RTOL * s_abs && s_abs > f64::MIN_POSITIVE)
                }
            })
            .collect();
        let mut still = Vec::with_capacity(active.len());
        for (r, &i) in active.iter().enumerate() {
            let st = &mut states[i];
            st.iters += 1;
            if collapsed[r] {
                if !st.restarted {
                    st.restarted = true;
                    st.z = basis.row(nearest_basis(basis, xb.row(i))).to_owned();
                    still.push(i);
                } else {
                    st.flagged = true;
                    if let Some((_, bz)) = st.best_z.take() {
                        st.z = bz;
                    }
                }
                continue;
            }
            // Σ γ_i k(z, b_i) - (λ/2)|z - x|² is maximal where the penalised objective is
            // minimal.
            let score = if c > 0.0 {
                let pen: f64 =
                    st.z.iter()
                        .zip(xb.row(i).iter())
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                den[r] - 0.5 * lambda * pen
            } else {
                den[r]
            };
            if st.best_z.as_ref().is_none_or(|(bd, _)| score > *bd) {
                st.best_z = Some((score, st.z.clone()));
            }
            let znew = if c > 0.0 {
                let t = den[r] + c;
                let xr = xb.row(i);
                let mut zn = num.row(r).to_owned();
                zn.scaled_add(c, &xr);
                zn.mapv_inplace(|v| v / t);
                zn
            } else {
                num.row(r).mapv(|v| v / den[r])
            };
            let step = znew
                .iter()
                .zip(st.z.iter())
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            st.z = znew;
            if step <= step_tol {
                st.converged = true;
            } else {
                still.push(i);
            }
        }
        active = still;
    }
    let mut poses = Array2::<f64>::zeros((b, d));
    for (i, st) in states.iter().enumerate() {
        poses.row_mut(i).assign(&st.z);
    }
    let fd = feature_distances(model, &poses, &e);
    BatchOut {
        poses,
        n_iter: states.iter().map(|s| s.iters).collect(),
        converged: states.iter().map(|s| s.converged).collect(),
        restarted: states.iter().map(|s| s.restarted).collect(),
        flagged: states.iter().map(|s| s.flagged).collect(),
        feature_distance: fd,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::greedy::GreedyOptions;
    use crate::kpca::KpcaOptions;

    fn spiral(n: usize, noise: f64) -> Array2<f64> {
        Array2::from_shape_fn((n, 3), |(i, j)| {
            let t = i as f64 / 7.0;
            let jitter = noise * (((i * 31 + j * 17) % 23) as f64 / 11.0 - 1.0);
            jitter
                + match j {
                    0 => t.cos() * (1.0 + 0.1 * t),
                    1 => t.sin() * (1.0 + 0.1 * t),
                    _ => 0.2 * t,
                }
        })
    }

    fn kpca(x: &Array2<f64>, k: usize, sigma: f64) -> KernelPca {
        let opts = KpcaOptions {
            n_components: k,
            eigen_solver: EigenSolver::Dense,
        };
        KernelPca::fit(x.view(), KernelSpec::gaussian(sigma).unwrap(), opts).unwrap()
    }

    fn same_bits(a: &Denoised, b: &Denoised) {
        assert!(
            a.poses
                .iter()
                .zip(b.poses.iter())
                .all(|(u, v)| u.to_bits() == v.to_bits())
        );
        assert_eq!(a.n_iter, b.n_iter);
        assert_eq!(a.converged, b.converged);
        assert_eq!(a.restarted, b.restarted);
        assert_eq!(a.flagged, b.flagged);
        assert!(
            a.feature_distance
                .iter()
                .zip(&b.feature_distance)
                .all(|(u, v)| u.to_bits() == v.to_bits())
        );
    }

    /// Mika et al.'s fixed point written out plainly from the model's expansion γ: an oracle
    /// independent of the engine's batched GEMM iteration (same start, step rule and cap).
    fn oracle_fixed_point(
        m: &KernelPca,
        noisy: &Array2<f64>,
        sigma: f64,
        max_iter: usize,
    ) -> Array2<f64> {
        let b = m.basis();
        let sq: Array1<f64> = noisy.rows().into_iter().map(|r| r.dot(&r)).collect();
        let e = m.expand(noisy.view(), sq.view(), m.n_components());
        let scale = preimage::rms_spread(b);
        let tol = PreimageOptions::default().tol * scale;
        let mut out = noisy.clone();
        for (p, mut z) in out.rows_mut().into_iter().enumerate() {
            for _ in 0..max_iter {
                let (mut num, mut den) = (Array1::<f64>::zeros(b.ncols()), 0.0);
                for (i, bi) in b.rows().into_iter().enumerate() {
                    let d2 = (&z - &bi).mapv(|v| v * v).sum();
                    let w = e.gamma[[p, i]] * (-d2 / (2.0 * sigma * sigma)).exp();
                    num.scaled_add(w, &bi);
                    den += w;
                }
                let next = num / den;
                let step = (&next - &z).mapv(|v| v * v).sum().sqrt();
                z.assign(&next);
                if step <= tol {
                    break;
                }
            }
        }
        out
    }

    #[test]
    fn fixed_point_matches_a_plain_oracle() {
        let x = spiral(150, 0.0);
        let noisy = spiral(150, 0.15);
        let m = kpca(&x, 12, 0.9);
        let want = oracle_fixed_point(&m, &noisy, 0.9, 60);
        let o = FixedPointOptions {
            max_iter: 60,
            ..Default::default()
        };
        let seed =
            preimage::denoise(&m, noisy.view(), &o.seed_options(PreimageInit::Input)).unwrap();
        let ours = regularised(&m, noisy.view(), &o, None).unwrap();
        let tol = 1e-5 * preimage::rms_spread(m.basis());
        for got in [&seed.poses, &ours.poses] {
            let err = (got - &want).mapv(f64::abs).fold(0.0f64, |a, &v| a.max(v));
            assert!(
                err <= tol,
                "fixed point differs from the oracle by {err} (tol {tol})"
            );
        }
        // The iteration moved the poses: the oracle is not the identity.
        let moved = (&want - &noisy)
            .mapv(f64::abs)
            .fold(0.0f64, |a, &v| a.max(v));
        assert!(moved > 100.0 * tol, "oracle barely moved ({moved})");
    }

    #[test]
    fn lambda_zero_is_the_seed_bitwise() {
        let x = spiral(150, 0.0);
        let noisy = spiral(150, 0.15);
        let m = kpca(&x, 12, 0.9);
        for (start, init) in [
            (Start::Input, PreimageInit::Input),
            (Start::Nearest, PreimageInit::Nearest),
        ] {
            let o = FixedPointOptions {
                start,
                max_iter: 60,
                ..Default::default()
            };
            let seed = preimage::denoise(&m, noisy.view(), &o.seed_options(init)).unwrap();
            let ours = regularised(&m, noisy.view(), &o, None).unwrap();
            same_bits(&seed, &ours);
        }
        let g = GreedyKpca::fit(
            x.view(),
            KernelSpec::gaussian(0.9).unwrap(),
            GreedyOptions {
                n_components: 8,
                ..Default::default()
            },
        )
        .unwrap();
        let o = FixedPointOptions::default();
        let seed =
            preimage::denoise(&g, noisy.view(), &o.seed_options(PreimageInit::Input)).unwrap();
        same_bits(&seed, &regularised(&g, noisy.view(), &o, None).unwrap());
    }

    #[test]
    fn huge_lambda_returns_the_input_and_moderate_lambda_interpolates() {
        let x = spiral(120, 0.0);
        let noisy = spiral(120, 0.2);
        let m = kpca(&x, 10, 1.0);
        let o = FixedPointOptions {
            lambda: 1e14,
            ..Default::default()
        };
        let d = fixed_point(&m, noisy.view(), &o, None).unwrap();
        assert!((&d.poses - &noisy).iter().all(|v| v.abs() < 1e-9));
        let plain = fixed_point(&m, noisy.view(), &FixedPointOptions::default(), None).unwrap();
        let mid = fixed_point(
            &m,
            noisy.view(),
            &FixedPointOptions {
                lambda: 0.5,
                ..Default::default()
            },
            None,
        )
        .unwrap();
        let dist = |a: &Array2<f64>| (a - &noisy).mapv(|v| v * v).sum();
        assert!(dist(&mid.poses) < dist(&plain.poses));
        assert!(mid.converged.iter().all(|&c| c));
    }

    #[test]
    fn a_training_pose_is_its_own_kwok_tsang_preimage() {
        // with every axis, PΦ(b_i) = Φ(b_i): feature distances to b_i vanish and the scaling
        // reproduces the distances of b_i to its (well-spread) neighbours exactly
        let x = Array2::from_shape_fn((40, 3), |(i, j)| {
            (((i * 7919 + j * 104_729) % 1000) as f64 / 500.0 - 1.0) * 2.0
        });
        let m = kpca(&x, 39, 3.0);
        let kt = kwok_tsang(
            &m,
            x.view(),
            &KwokTsangOptions {
                n_neighbors: 4,
                n_components: None,
            },
            None,
        )
        .unwrap();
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
    fn kwok_tsang_start_and_guard() {
        let x = spiral(100, 0.0);
        let noisy = spiral(100, 0.2);
        let m = kpca(&x, 10, 0.8);
        let c = BasisCoordinates::compute(&m, None).unwrap();
        let o = FixedPointOptions {
            start: Start::KwokTsang,
            ..Default::default()
        };
        let a = fixed_point(&m, noisy.view(), &o, Some(&c)).unwrap();
        let b = fixed_point(&m, noisy.view(), &o, None).unwrap();
        same_bits(&a, &b);
        assert!(a.poses.iter().all(|v| v.is_finite()));
        // the guard: feature distances ≥ 2 have no input distance
        let g = KernelSpec::gaussian(1.0).unwrap();
        assert_eq!(input_sq_distance(&g, 2.5), None);
        assert_eq!(input_sq_distance(&g, 2.0), None);
        assert!(input_sq_distance(&g, 1.0).unwrap() > 0.0);
    }

    #[test]
    fn bad_options_are_input_errors() {
        let x = spiral(30, 0.0);
        let m = kpca(&x, 5, 1.0);
        let o = FixedPointOptions {
            lambda: f64::NAN,
            ..Default::default()
        };
        let e = fixed_point(&m, x.view(), &o, None).unwrap_err();
        assert!(e.is_input_error() && e.to_string().contains("lambda"));
        let e = kwok_tsang(
            &m,
            x.view(),
            &KwokTsangOptions {
                n_neighbors: 0,
                n_components: None,
            },
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("n_neighbors"));
        let other = BasisCoordinates::compute(&kpca(&spiral(20, 0.0), 5, 1.0), None).unwrap();
        assert!(kwok_tsang(&m, x.view(), &KwokTsangOptions::default(), Some(&other)).is_err());
    }
}
