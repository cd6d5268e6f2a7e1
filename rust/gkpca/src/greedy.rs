//! Reduced-set kernel PCA (GKPCA): principal axes expressed over M selected basis frames, so
//! projecting and de-noising a pose costs M kernel evaluations instead of N.
//!
//! Two ways to get the axes from a [selection](crate::select::select) `J`:
//!
//! - [`Basis::Subset`]: kernel PCA trained on the selected frames alone (the seed: "a reduced
//!   kernel matrix K_J").
//! - [`Basis::Nystrom`]: the principal axes of **all** N frames projected onto the span of the
//!   selected images (Franc's `greedykpca`). With the pivoted Cholesky factor `G` (N × M,
//!   `G_i` the coordinates of `PΦ(x_i)` in an orthonormal basis `e = L⁻¹ Φ(X_J)` of the span,
//!   `L = G_J` lower triangular), the mean `μ = (1/N) Σ_i G_i` is the projection of the mean of
//!   all N feature vectors, the axes are the eigenvectors `V` of `(G - 1μᵀ)ᵀ(G - 1μᵀ)`, and
//!   they are expressed over the basis frames as `L⁻ᵀ V`. This is exact kernel PCA of the
//!   Nyström kernel `K_XJ K_J⁻¹ K_JX`.
//!
//! Both become one representation, [`GreedyKpca`]: a projected point is
//! `PΦ(x) = Σ_s γ_s Φ(b_s)` with `β = Aᵀ k_B(x) - o` and `γ = c + A β`, where `A` (M × k)
//! expresses the axes, `c` (M) the mean, and `o = Aᵀ K_B c` (the axes' dot products with the
//! mean). It implements [`Projector`], so [`denoise`](crate::preimage::denoise) works unchanged.

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis, s};
use rayon::prelude::*;

use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec, Rows, TILE};
use crate::kpca::{EIGEN_RTOL, KernelPca, KpcaOptions, mul_seq};
use crate::parallel::concat;
use crate::preimage::{Expansion, feature_residual, resolve_k};
use crate::select::{SelectOptions, Selected, StopReason, select};
use crate::validate::{check_features, check_matrix};

/// How the principal axes are obtained from the selected frames.
///
/// # Example
/// ```
/// use gkpca::greedy::Basis;
/// assert_eq!(Basis::parse("nystrom").unwrap(), Basis::Nystrom);
/// assert!(Basis::parse("full").is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Basis {
    /// Kernel PCA of the selected frames alone.
    Subset,
    /// Kernel PCA of all frames, projected onto the span of the selected images.
    Nystrom,
}

impl Basis {
    /// Parses "subset" or "nystrom".
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "subset" => Ok(Basis::Subset),
            "nystrom" => Ok(Basis::Nystrom),
            other => Err(invalid(
                "basis",
                format!("unknown basis {other:?}; expected \"subset\" or \"nystrom\""),
            )),
        }
    }

    /// The name [`Basis::parse`] accepts.
    pub fn name(&self) -> &'static str {
        match self {
            Basis::Subset => "subset",
            Basis::Nystrom => "nystrom",
        }
    }
}

/// Options of [`GreedyKpca::fit`].
///
/// # Example
/// ```
/// use gkpca::greedy::{Basis, GreedyOptions};
/// let o = GreedyOptions { n_components: 8, basis: Basis::Nystrom, ..Default::default() };
/// assert_eq!(o.select.fraction, Some(0.3));
/// ```
#[derive(Debug, Clone, Copy)]
pub struct GreedyOptions {
    /// Number of principal axes k (1 ≤ k ≤ M).
    pub n_components: usize,
    /// Subset or Nyström axes.
    pub basis: Basis,
    /// The selection.
    pub select: SelectOptions,
    /// Eigensolver of the M × M problem.
    pub eigen_solver: EigenSolver,
}

impl Default for GreedyOptions {
    /// [`DEFAULT_COMPONENTS`](crate::kpca::DEFAULT_COMPONENTS) axes (Python's default too),
    /// subset basis, the default selection (greedy, 30%), automatic eigensolver.
    fn default() -> Self {
        GreedyOptions {
            n_components: crate::kpca::DEFAULT_COMPONENTS,
            basis: Basis::Subset,
            select: SelectOptions::default(),
            eigen_solver: EigenSolver::Auto,
        }
    }
}

/// What the selection recorded: frame indices (into the training set) in selection order and
/// the residual curves.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectionRecord {
    /// Indices of the basis frames in the training set, in selection order.
    pub indices: Vec<usize>,
    /// Mean residual ε_MS after each step.
    pub residual_mean: Vec<f64>,
    /// Largest residual after each step.
    pub residual_max: Vec<f64>,
    /// Why selection stopped.
    pub stop: StopReason,
}

impl From<&Selected> for SelectionRecord {
    fn from(s: &Selected) -> Self {
        SelectionRecord {
            indices: s.indices.clone(),
            residual_mean: s.residual_mean.clone(),
            residual_max: s.residual_max.clone(),
            stop: s.stop,
        }
    }
}

/// A fitted reduced-set kernel PCA model over M basis frames.
///
/// # Example
/// ```
/// use gkpca::greedy::{Basis, GreedyKpca, GreedyOptions};
/// use gkpca::{KernelSpec, PreimageOptions};
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((60, 2), |(i, j)| {
///     let t = i as f64 / 9.0;
///     if j == 0 { t.cos() } else { t.sin() }
/// });
/// let opts = GreedyOptions { n_components: 4, basis: Basis::Nystrom, ..Default::default() };
/// let m = GreedyKpca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
/// assert_eq!(m.n_basis(), 18); // 30% of 60 frames
/// let o = PreimageOptions::default().validate().unwrap();
/// let out = gkpca::preimage::fixed_point::denoise(&m, x.view(), &o, None).unwrap();
/// assert_eq!(out.poses.shape(), x.shape());
/// ```
#[derive(Debug, Clone)]
pub struct GreedyKpca {
    kernel: KernelSpec,
    basis_kind: Basis,
    basis: Array2<f64>,
    sq: Array1<f64>,
    alpha: Array2<f64>,
    eigenvalues: Array1<f64>,
    mean_coef: Array1<f64>,
    offset: Array1<f64>,
    mean_sq_norm: f64,
    record: Option<SelectionRecord>,
}

impl GreedyKpca {
    /// Selects basis frames among the rows of `x` (N poses × d values) and fits the axes.
    ///
    /// # Errors
    /// Empty or non-finite `x`, invalid kernel or selection options, `n_components` outside
    /// `1..=M` (M: the number of selected frames), no frame with a positive `k(x, x)`.
    ///
    /// # Example
    /// ```
    /// use gkpca::greedy::{GreedyKpca, GreedyOptions};
    /// use gkpca::KernelSpec;
    /// use ndarray::Array2;
    /// let x = Array2::from_shape_fn((20, 2), |(i, j)| (i * (j + 1)) as f64 / 10.0);
    /// let opts = GreedyOptions { n_components: 7, ..Default::default() }; // M = 6
    /// let err = GreedyKpca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap_err();
    /// assert!(err.to_string().contains("n_components"));
    /// ```
    pub fn fit(x: ArrayView2<'_, f64>, kernel: KernelSpec, opts: GreedyOptions) -> Result<Self> {
        check_matrix("x", x)?;
        if opts.n_components < 1 {
            return Err(invalid("n_components", "must be >= 1"));
        }
        crate::validate::check_sq_norms("x", kernel::row_sq_norms(x).view())?;
        let sel = select(x, &kernel, &opts.select)?;
        Self::from_selection(
            x,
            kernel,
            sel,
            opts.basis,
            opts.n_components,
            opts.eigen_solver,
        )
    }

    /// Fits the axes from a selection made by [`select`] on the same `x` and kernel (the factor
    /// is consumed by the Nyström basis).
    ///
    /// # Errors
    /// As [`GreedyKpca::fit`], plus a selection that does not match `x`.
    pub fn from_selection(
        x: ArrayView2<'_, f64>,
        kernel: KernelSpec,
        sel: Selected,
        basis: Basis,
        n_components: usize,
        eigen_solver: EigenSolver,
    ) -> Result<Self> {
        check_matrix("x", x)?;
        let kernel = kernel.validated()?;
        let n = x.nrows();
        let m = sel.indices.len();
        if m == 0 {
            return Err(GkpcaError::Numerical {
                stage: "greedy kernel PCA",
                reason: "no frame was selected: every k(x, x) is 0".into(),
            });
        }
        if sel.factor.nrows() != n || sel.factor.ncols() != m || sel.indices.iter().any(|&i| i >= n)
        {
            return Err(GkpcaError::ShapeMismatch {
                what: "selection",
                expected: format!("a selection over the {n} rows of x"),
                got: format!(
                    "indices {:?}.., factor {:?}",
                    &sel.indices[..m.min(4)],
                    sel.factor.shape()
                ),
            });
        }
        check_components(n_components, m)?;
        let record = SelectionRecord::from(&sel);
        let xb = x.select(Axis(0), &sel.indices);
        let axes = match basis {
            Basis::Subset => {
                drop(sel);
                subset_axes(xb.view(), kernel, n_components, eigen_solver)?
            }
            Basis::Nystrom => nystrom_axes(sel, n_components, eigen_solver)?,
        };
        Self::assemble(kernel, basis, xb, axes, Some(record))
    }

    /// Fits the axes of the subset basis from the selected frames alone (`xb`: the M frames
    /// in selection order), as [`GreedyKpca::from_selection`] does with [`Basis::Subset`]; for
    /// a selection made elsewhere (the distributed [`shard`](crate::select::shard)s), where
    /// the full training set is not in this process.
    ///
    /// # Errors
    /// As [`GreedyKpca::from_selection`]; a record whose length is not M.
    ///
    /// # Example
    /// ```
    /// use gkpca::greedy::{Basis, GreedyKpca, GreedyOptions, SelectionRecord};
    /// use gkpca::{EigenSolver, KernelSpec};
    /// use ndarray::{Array2, Axis};
    /// let x = Array2::from_shape_fn((30, 2), |(i, j)| ((i * 5 + j) % 9) as f64 / 4.0);
    /// let k = KernelSpec::gaussian(1.0).unwrap();
    /// let opts = GreedyOptions { n_components: 3, ..Default::default() };
    /// let m = GreedyKpca::fit(x.view(), k, opts).unwrap();
    /// let rec = m.selection().cloned().unwrap();
    /// let xb = x.select(Axis(0), &rec.indices);
    /// let r = GreedyKpca::from_subset(xb.view(), k, rec, 3, EigenSolver::Auto).unwrap();
    /// assert_eq!(r.alpha(), m.alpha());
    /// ```
    pub fn from_subset(
        xb: ArrayView2<'_, f64>,
        kernel: KernelSpec,
        record: SelectionRecord,
        n_components: usize,
        eigen_solver: EigenSolver,
    ) -> Result<Self> {
        check_matrix("x_basis", xb)?;
        let kernel = kernel.validated()?;
        let m = xb.nrows();
        if record.indices.len() != m
            || record.residual_mean.len() != m
            || record.residual_max.len() != m
        {
            return Err(GkpcaError::ShapeMismatch {
                what: "selection record",
                expected: format!("{m} indices and residuals (one per basis frame)"),
                got: format!(
                    "{} indices, {} and {} residuals",
                    record.indices.len(),
                    record.residual_mean.len(),
                    record.residual_max.len()
                ),
            });
        }
        check_components(n_components, m)?;
        let xb = xb.to_owned();
        let axes = subset_axes(xb.view(), kernel, n_components, eigen_solver)?;
        Self::assemble(kernel, Basis::Subset, xb, axes, Some(record))
    }

    /// Rebuilds a model from its parts (as stored in a model file), checking their consistency.
    /// `basis` holds the M basis frames (M × d), `alpha` the axes over them (M × k),
    /// `mean_coef` the mean's expansion (M); the offsets are recomputed from `K_B`.
    ///
    /// # Example
    /// ```
    /// use gkpca::greedy::{GreedyKpca, GreedyOptions};
    /// use gkpca::KernelSpec;
    /// use ndarray::Array2;
    /// let x = Array2::from_shape_fn((30, 2), |(i, j)| ((i * 5 + j) % 9) as f64 / 4.0);
    /// let opts = GreedyOptions { n_components: 3, ..Default::default() };
    /// let m = GreedyKpca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// let r = GreedyKpca::from_parts(*m.kernel(), m.basis_kind(), m.basis_x().to_owned(),
    ///     m.alpha().to_owned(), m.eigenvalues().to_owned(), m.mean_coef().to_owned(),
    ///     m.selection().cloned()).unwrap();
    /// assert_eq!(r.gamma(x.view(), None).unwrap(), m.gamma(x.view(), None).unwrap());
    /// ```
    pub fn from_parts(
        kernel: KernelSpec,
        basis_kind: Basis,
        basis: Array2<f64>,
        alpha: Array2<f64>,
        eigenvalues: Array1<f64>,
        mean_coef: Array1<f64>,
        record: Option<SelectionRecord>,
    ) -> Result<Self> {
        let kernel = kernel.validated()?;
        check_matrix("basis", basis.view())?;
        let m = basis.nrows();
        let shape =
            |what: &'static str, expected: String, got: &[usize]| GkpcaError::ShapeMismatch {
                what,
                expected,
                got: format!("{got:?}"),
            };
        if alpha.nrows() != m || alpha.ncols() == 0 {
            return Err(shape(
                "alpha",
                format!("({m}, k) with k >= 1"),
                alpha.shape(),
            ));
        }
        if eigenvalues.len() != alpha.ncols() {
            return Err(shape(
                "eigenvalues",
                format!("({},)", alpha.ncols()),
                eigenvalues.shape(),
            ));
        }
        if mean_coef.len() != m {
            return Err(shape("mean_coef", format!("({m},)"), mean_coef.shape()));
        }
        if let Some(r) = &record
            && (r.indices.len() != m || r.residual_mean.len() != m || r.residual_max.len() != m)
        {
            return Err(GkpcaError::Format(format!(
                "selection record of {} / {} / {} entries for {m} basis frames",
                r.indices.len(),
                r.residual_mean.len(),
                r.residual_max.len()
            )));
        }
        let finite = alpha
            .iter()
            .chain(eigenvalues.iter())
            .chain(mean_coef.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(GkpcaError::Format(
                "model arrays hold non-finite values".into(),
            ));
        }
        let axes = Axes {
            alpha,
            eigenvalues,
            mean_coef,
        };
        Self::assemble(kernel, basis_kind, basis, axes, record)
    }

    /// Completes a model from its basis and axes with the offsets `o = Aᵀ K_B c` and
    /// `|μ|² = cᵀ K_B c`.
    fn assemble(
        kernel: KernelSpec,
        basis_kind: Basis,
        basis: Array2<f64>,
        axes: Axes,
        record: Option<SelectionRecord>,
    ) -> Result<Self> {
        let Axes {
            alpha,
            eigenvalues,
            mean_coef,
        } = axes;
        let basis = basis.as_standard_layout().into_owned();
        let sq = kernel::row_sq_norms(basis.view());
        let kb = kernel::gram_rows(
            &kernel,
            kernel::rows(&basis, sq.as_slice().expect("contiguous")),
        );
        let kc = kb.dot(&mean_coef);
        let offset = alpha.t().dot(&kc);
        let mean_sq_norm = mean_coef.dot(&kc);
        Ok(GreedyKpca {
            kernel,
            basis_kind,
            basis,
            sq,
            alpha: alpha.as_standard_layout().into_owned(),
            eigenvalues,
            mean_coef,
            offset,
            mean_sq_norm,
            record,
        })
    }

    /// The kernel.
    pub fn kernel(&self) -> &KernelSpec {
        &self.kernel
    }
    /// Subset or Nyström axes.
    pub fn basis_kind(&self) -> Basis {
        self.basis_kind
    }
    /// The M basis frames (M × d), in selection order.
    pub fn basis_x(&self) -> ArrayView2<'_, f64> {
        self.basis.view()
    }
    /// `A`, M × k: column k expresses axis k over the basis images.
    pub fn alpha(&self) -> ArrayView2<'_, f64> {
        self.alpha.view()
    }
    /// Eigenvalues of the axes, descending: of the centred `K_J` (subset) or of the centred
    /// N × N Nyström kernel (nystrom); not divided by the number of frames.
    pub fn eigenvalues(&self) -> ArrayView1<'_, f64> {
        self.eigenvalues.view()
    }
    /// `c`, the expansion of the mean over the basis images (M).
    pub fn mean_coef(&self) -> ArrayView1<'_, f64> {
        self.mean_coef.view()
    }
    /// The selection that produced the basis, if known.
    pub fn selection(&self) -> Option<&SelectionRecord> {
        self.record.as_ref()
    }
    /// Number of axes kept.
    pub fn n_components(&self) -> usize {
        self.alpha.ncols()
    }
    /// Number of basis frames M.
    pub fn n_basis(&self) -> usize {
        self.basis.nrows()
    }
    /// Number of values per pose.
    pub fn n_features(&self) -> usize {
        self.basis.ncols()
    }

    /// Expansions of every row of `x` in parallel batches, with `k` axes.
    fn expand_all(
        &self,
        x: ArrayView2<'_, f64>,
        k: usize,
    ) -> Result<Vec<(Expansion, Array2<f64>)>> {
        check_features("x", x, self.n_features())?;
        let x = x.as_standard_layout();
        let sq = kernel::row_sq_norms(x.view());
        let nb = x.nrows().div_ceil(TILE);
        Ok((0..nb)
            .into_par_iter()
            .map(|t| {
                let (r0, r1) = (t * TILE, ((t + 1) * TILE).min(x.nrows()));
                let xb = x.slice(s![r0..r1, ..]);
                let sqb = sq.slice(s![r0..r1]);
                let (e, beta) =
                    self.expand_beta(kernel::rows(&xb, sqb.as_slice().expect("contiguous")), k);
                (e, beta)
            })
            .collect())
    }

    /// The expansion of the poses `a` (standard layout) with `k` axes, and their coordinates.
    pub(crate) fn expand_beta(&self, a: Rows<'_>, k: usize) -> (Expansion, Array2<f64>) {
        let b = a.n;
        let m = self.n_basis();
        let brows = kernel::rows(&self.basis, self.sq.as_slice().expect("contiguous"));
        let mut kx = Array2::<f64>::zeros((b, m));
        kernel::block_seq(
            &self.kernel,
            a,
            brows,
            kx.as_slice_mut().expect("contiguous"),
        );
        let alpha = self.alpha.slice(s![.., ..k]);
        let alpha = alpha.as_standard_layout();
        let a_ref = MatRef::from_row_major_slice(alpha.as_slice().expect("contiguous"), m, k);
        // β = kx A - o
        let kx_ref = MatRef::from_row_major_slice(kx.as_slice().expect("contiguous"), b, m);
        let mut beta = mul_seq(kx_ref, a_ref);
        let off = self.offset.slice(s![..k]);
        for mut row in beta.rows_mut() {
            row -= &off;
        }
        // γ = c + β Aᵀ
        let beta_ref = MatRef::from_row_major_slice(beta.as_slice().expect("contiguous"), b, k);
        let mut gamma = mul_seq(beta_ref, a_ref.transpose());
        for mut row in gamma.rows_mut() {
            row += &self.mean_coef;
        }
        // |PΦ(x)|² = |μ|² + 2 o·β + |β|²
        let proj_sq_norm = beta
            .rows()
            .into_iter()
            .map(|br| self.mean_sq_norm + 2.0 * br.dot(&off) + br.dot(&br))
            .collect();
        (
            Expansion {
                kx,
                gamma,
                proj_sq_norm,
            },
            beta,
        )
    }

    /// Coordinates β of each row of `x` on the principal axes.
    ///
    /// # Example
    /// ```
    /// use gkpca::greedy::{GreedyKpca, GreedyOptions};
    /// use gkpca::KernelSpec;
    /// use ndarray::Array2;
    /// let x = Array2::from_shape_fn((40, 3), |(i, j)| ((i * 3 + j * 7) % 13) as f64 / 6.0);
    /// let opts = GreedyOptions { n_components: 5, ..Default::default() };
    /// let m = GreedyKpca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// assert_eq!(m.transform(x.view()).unwrap().shape(), &[40, 5]);
    /// ```
    pub fn transform(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        self.transform_k(x, None)
    }

    /// [`GreedyKpca::transform`] with the first `k` axes (`None`: all kept).
    pub fn transform_k(&self, x: ArrayView2<'_, f64>, k: Option<usize>) -> Result<Array2<f64>> {
        let k = resolve_k(self, k)?;
        let parts = self.expand_all(x, k)?;
        Ok(concat(parts.iter().map(|p| p.1.view()), k))
    }

    /// The expansion γ (`b × M`, over the basis frames in selection order) of each projected
    /// point `PΦ(x) = Σ_s γ_s Φ(b_s)`, with the first `k` axes.
    pub fn gamma(&self, x: ArrayView2<'_, f64>, k: Option<usize>) -> Result<Array2<f64>> {
        let k = resolve_k(self, k)?;
        let parts = self.expand_all(x, k)?;
        Ok(concat(
            parts.iter().map(|p| p.0.gamma.view()),
            self.n_basis(),
        ))
    }

    /// The feature-space reconstruction error `|Φ(x) - PΦ(x)|²` of each row (clamped at 0).
    ///
    /// # Example
    /// ```
    /// use gkpca::greedy::{GreedyKpca, GreedyOptions};
    /// use gkpca::KernelSpec;
    /// use ndarray::Array2;
    /// let x = Array2::from_shape_fn((40, 2), |(i, j)| ((i * 3 + j * 7) % 13) as f64 / 6.0);
    /// let opts = GreedyOptions { n_components: 3, ..Default::default() };
    /// let m = GreedyKpca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// assert!(m.feature_space_error(x.view(), None).unwrap().iter().all(|&e| e >= 0.0));
    /// ```
    pub fn feature_space_error(
        &self,
        x: ArrayView2<'_, f64>,
        k: Option<usize>,
    ) -> Result<Array1<f64>> {
        let parts = self.expand_all(x, resolve_k(self, k)?)?;
        let xs = x.as_standard_layout();
        let mut out = Vec::with_capacity(x.nrows());
        for (e, _) in &parts {
            for ((kr, g), &psq) in
                e.kx.rows()
                    .into_iter()
                    .zip(e.gamma.rows())
                    .zip(&e.proj_sq_norm)
            {
                let kxx = self
                    .kernel
                    .self_eval(xs.row(out.len()).as_slice().expect("contiguous"));
                out.push(feature_residual(kxx, kr, g, psq));
            }
        }
        Ok(Array1::from(out))
    }
}

crate::kpca::impl_projector!(GreedyKpca, basis, expand_beta);

/// The axes over the basis images: `A` (M × k), their eigenvalues and the mean's expansion `c`.
struct Axes {
    alpha: Array2<f64>,
    eigenvalues: Array1<f64>,
    mean_coef: Array1<f64>,
}

/// `n_components` in `1..=m`, the number of selected basis frames.
fn check_components(n_components: usize, m: usize) -> Result<()> {
    if n_components < 1 || n_components > m {
        return Err(invalid(
            "n_components",
            format!("must be in 1..={m} (the number of selected basis frames), got {n_components}"),
        ));
    }
    Ok(())
}

/// Kernel PCA of the basis frames alone, rewritten as `β = Aᵀ k - o`, `γ = c + A β`:
/// `A = α - 1 sᵀ / M` (s: column sums of α) and `c = 1/M`.
fn subset_axes(
    xb: ArrayView2<'_, f64>,
    kernel: KernelSpec,
    n_components: usize,
    eigen_solver: EigenSolver,
) -> Result<Axes> {
    let m = xb.nrows();
    let kp = KernelPca::fit(
        xb,
        kernel,
        KpcaOptions {
            n_components,
            eigen_solver,
        },
    )?;
    if kp.n_components() == 0 {
        return Err(degenerate());
    }
    let mut alpha = kp.alpha().to_owned();
    for mut col in alpha.columns_mut() {
        let s = col.sum() / m as f64;
        col -= s;
    }
    Ok(Axes {
        alpha,
        eigenvalues: kp.eigenvalues().to_owned(),
        mean_coef: Array1::from_elem(m, 1.0 / m as f64),
    })
}

fn degenerate() -> GkpcaError {
    GkpcaError::InvalidParameter {
        name: "x",
        reason: "greedy kernel PCA keeps no component: the centred kernel matrix of the basis \
                 has no positive eigenvalue (a one-frame basis: all frames alike, or a kernel \
                 width far from the data's scale)"
            .into(),
    }
}

/// Rows per sequential block of the M × M covariance.
const COV_TILE: usize = 128;

/// Nyström axes from the pivoted Cholesky factor (see the module documentation).
fn nystrom_axes(sel: Selected, n_components: usize, eigen_solver: EigenSolver) -> Result<Axes> {
    let Selected {
        indices, factor, ..
    } = sel;
    let (n, m) = factor.dim();
    crate::memory::check(
        "n_basis",
        &format!("the Nystrom covariance of {m} basis frames ({m} x {m}, with its tiles)"),
        crate::memory::f64s(m, m, 1.5),
        "choose a smaller basis (n_basis or fraction)",
    )?;
    let l = factor.select(Axis(0), &indices);
    let mut g = factor.reversed_axes(); // M × N, standard layout: row s = column s of G
    debug_assert!(g.is_standard_layout());
    let mu: Array1<f64> = g
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .map(|mut col| {
            let mean = col.sum() / n as f64;
            col -= mean;
            mean
        })
        .collect::<Vec<_>>()
        .into();
    let cov = covariance(g.as_slice().expect("contiguous"), n, m);
    drop(g);
    let (vals, vecs) = top_eigenpairs(cov.view(), n_components, eigen_solver)?;
    let lmax = vals.iter().cloned().fold(0.0f64, f64::max);
    let keep = vals
        .iter()
        .take_while(|&&v| v > EIGEN_RTOL * lmax && v > 0.0)
        .count();
    if keep == 0 {
        return Err(degenerate());
    }
    let v = vecs.slice(s![.., ..keep]).to_owned();
    let alpha = solve_upper_lt(&l, v);
    let mean_coef = solve_upper_lt(&l, mu.insert_axis(Axis(1))).remove_axis(Axis(1));
    Ok(Axes {
        alpha,
        eigenvalues: vals.slice(s![..keep]).to_owned(),
        mean_coef,
    })
}

/// `C = Gc Gcᵀ` for the centred factor stored as `m` rows of length `n` (row-major), in
/// deterministic sequential tiles computed in parallel.
fn covariance(gc: &[f64], n: usize, m: usize) -> Array2<f64> {
    let g = MatRef::from_row_major_slice(gc, m, n);
    let nt = m.div_ceil(COV_TILE);
    let pairs: Vec<(usize, usize)> = (0..nt).flat_map(|a| (0..=a).map(move |b| (a, b))).collect();
    let tiles: Vec<Vec<f64>> = pairs
        .par_iter()
        .map(|&(a, b)| {
            let (a0, a1) = (a * COV_TILE, ((a + 1) * COV_TILE).min(m));
            let (b0, b1) = (b * COV_TILE, ((b + 1) * COV_TILE).min(m));
            let mut out = vec![0.0; (a1 - a0) * (b1 - b0)];
            let dst = MatMut::from_row_major_slice_mut(&mut out, a1 - a0, b1 - b0);
            matmul(
                dst,
                Accum::Replace,
                g.subrows(a0, a1 - a0),
                g.subrows(b0, b1 - b0).transpose(),
                1.0,
                Par::Seq,
            );
            out
        })
        .collect();
    let mut c = Array2::<f64>::zeros((m, m));
    for (&(a, b), t) in pairs.iter().zip(&tiles) {
        let (a0, a1) = (a * COV_TILE, ((a + 1) * COV_TILE).min(m));
        let (b0, b1) = (b * COV_TILE, ((b + 1) * COV_TILE).min(m));
        let w = b1 - b0;
        for i in a0..a1 {
            for j in b0..b1 {
                let v = t[(i - a0) * w + (j - b0)];
                c[[i, j]] = v;
                c[[j, i]] = v;
            }
        }
    }
    // Exact symmetry on diagonal tiles: keep the lower triangle.
    for i in 0..m {
        for j in 0..i {
            c[[j, i]] = c[[i, j]];
        }
    }
    c
}

/// Solves `Lᵀ X = B` for lower-triangular `L` (M × M) by back substitution.
fn solve_upper_lt(l: &Array2<f64>, mut b: Array2<f64>) -> Array2<f64> {
    let m = l.nrows();
    for s in (0..m).rev() {
        for r in s + 1..m {
            let f = l[[r, s]];
            if f != 0.0 {
                let (top, bottom) = b.view_mut().split_at(Axis(0), r);
                let mut row_s = top.slice_move(s![s, ..]);
                row_s.scaled_add(-f, &bottom.slice(s![0, ..]));
            }
        }
        let d = l[[s, s]];
        b.row_mut(s).mapv_inplace(|v| v / d);
    }
    b
}
