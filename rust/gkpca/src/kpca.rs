//! Kernel PCA: fit on training poses, project new poses onto the principal axes, and express the
//! projected point as an expansion over the training images (the input of the pre-image).

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::{Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec, Rows};
use crate::parallel::concat;
use crate::preimage::{Expansion, resolve_k};
use crate::validate::{check_features, check_matrix};

/// Relative threshold below which an eigenvalue of the centred kernel matrix counts as zero.
pub const EIGEN_RTOL: f64 = 1e-10;

/// Principal axes kept when none are asked for (Python's `n_components=None`):
/// [`default_components`] of the most there can be.
pub const DEFAULT_COMPONENTS: usize = 32;

/// The default number of axes for a model with at most `max` of them:
/// `min(DEFAULT_COMPONENTS, max)`, at least 1.
///
/// # Example
/// ```
/// assert_eq!(gkpca::kpca::default_components(10), 10);
/// assert_eq!(gkpca::kpca::default_components(1000), gkpca::kpca::DEFAULT_COMPONENTS);
/// ```
pub fn default_components(max: usize) -> usize {
    DEFAULT_COMPONENTS.min(max).max(1)
}

/// Options of [`KernelPca::fit`].
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KpcaOptions};
/// let o = KpcaOptions { n_components: 8, eigen_solver: EigenSolver::Dense };
/// assert_eq!(o.n_components, 8);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct KpcaOptions {
    /// Number of principal axes k (1 ≤ k ≤ N).
    pub n_components: usize,
    /// Eigensolver choice.
    pub eigen_solver: EigenSolver,
}

/// A fitted kernel PCA model.
///
/// The centred kernel matrix `K̃ = K - 1mᵀ - m1ᵀ + k̄` (m: column means of K, k̄: their mean) is
/// formed in place, without N×N centring matrices. Its top-k eigenvectors `v_k` with positive
/// eigenvalues `λ_k` give `α_k = v_k / √λ_k`, so every feature-space axis
/// `V_k = Σ_i α_ik Φ̃(x_i)` has unit norm (the seed's eq. 3).
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((30, 3), |(i, j)| ((i * 7 + j * 3) % 11) as f64 / 5.0);
/// let opts = KpcaOptions { n_components: 4, eigen_solver: EigenSolver::Auto };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// let beta = m.transform(x.view()).unwrap();
/// assert_eq!(beta.shape(), &[30, 4]);
/// ```
#[derive(Debug, Clone)]
pub struct KernelPca {
    pub(crate) kernel: KernelSpec,
    pub(crate) x: Array2<f64>,
    pub(crate) sq: Array1<f64>,
    pub(crate) alpha: Array2<f64>,
    pub(crate) eigenvalues: Array1<f64>,
    pub(crate) col_mean: Array1<f64>,
    pub(crate) k_mean: f64,
    /// `s_k = Σ_i α_ik`.
    pub(crate) alpha_sum: Array1<f64>,
    /// `c_k = Σ_i m_i α_ik`.
    pub(crate) alpha_m: Array1<f64>,
}

/// Row-major views of one batch's projection: β (b×k) and γ (b×N).
#[derive(Debug, Clone)]
pub struct Projection {
    /// Coordinates on the principal axes, `b × k`.
    pub beta: Array2<f64>,
    /// Expansion coefficients over the training images, `b × N`.
    pub gamma: Array2<f64>,
    /// The kernel rows `K(x_new, X)`, `b × N`.
    pub kx: Array2<f64>,
}

impl KernelPca {
    /// Fits kernel PCA on the rows of `x` (N poses × d values).
    ///
    /// Eigenvalues at or below `EIGEN_RTOL · max(λ_max, max_ij |K_ij|)` are dropped (the second
    /// term for rounding noise when every pose is alike), so the model may keep fewer than
    /// `n_components` axes ([`KernelPca::n_components`] tells).
    ///
    /// # Errors
    /// Empty or non-finite `x`, `n_components` outside `1..=N`, an invalid kernel.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
    /// use ndarray::array;
    /// let x = array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]];
    /// let opts = KpcaOptions { n_components: 5, eigen_solver: EigenSolver::Auto };
    /// assert!(KernelPca::fit(x.view(), KernelSpec::Linear, opts).is_err());
    /// ```
    pub fn fit(x: ArrayView2<'_, f64>, kernel: KernelSpec, opts: KpcaOptions) -> Result<Self> {
        check_matrix("x", x)?;
        let kernel = kernel.validated()?;
        let n = x.nrows();
        if opts.n_components < 1 || opts.n_components > n {
            return Err(invalid(
                "n_components",
                format!(
                    "must be in 1..={n} (the number of training poses), got {}",
                    opts.n_components
                ),
            ));
        }
        let dense = opts.eigen_solver.resolve(n, opts.n_components) == EigenSolver::Dense;
        crate::memory::check(
            "x",
            &format!(
                "kernel PCA of {n} training poses (the {n} x {n} kernel matrix, its tiles{})",
                if dense {
                    " and the dense eigen-solve"
                } else {
                    ""
                }
            ),
            crate::memory::f64s(n, n, if dense { 3.5 } else { 1.5 }),
            crate::memory::KPCA_HINT,
        )?;
        let x = x.as_standard_layout().into_owned();
        let sq = kernel::row_sq_norms(x.view());
        crate::validate::check_sq_norms("x", sq.view())?;
        let xv = x.view();
        let mut k = kernel::gram_rows(
            &kernel,
            kernel::rows(&xv, sq.as_slice().expect("contiguous")),
        );
        // Scale of the uncentred kernel matrix: rounding in K and in the centring perturbs the
        // eigenvalues by about N·ε·max|K|, so when every eigenvalue is that small (e.g. identical
        // poses) they are all noise and must not be kept relative to λ_max alone.
        let k_scale = k
            .as_slice_memory_order()
            .expect("contiguous")
            .par_chunks(1 << 16)
            .map(|c| c.iter().fold(0.0f64, |a, &v| a.max(v.abs())))
            .reduce(|| 0.0, f64::max);
        let (col_mean, k_mean) = center_in_place(&mut k);
        let (vals, vecs) = top_eigenpairs(k.view(), opts.n_components, opts.eigen_solver)?;
        drop(k);
        let lmax = vals.iter().cloned().fold(0.0f64, f64::max);
        let floor = EIGEN_RTOL * lmax.max(k_scale);
        let keep = vals.iter().take_while(|&&l| l > floor && l > 0.0).count();
        // No axis kept: a documented result when every training sample is the same (the
        // projection is that sample), an error otherwise: one sample (nothing to learn, e.g.
        // a window as long as the motion) or distinct samples whose kernel matrix is constant
        // (distances that underflow, or a width far from the data's scale).
        let first = x.row(0);
        if keep == 0 && (n == 1 || x.rows().into_iter().any(|r| r != first)) {
            return Err(no_component(n));
        }
        let eigenvalues = vals.slice(ndarray::s![..keep]).to_owned();
        let mut alpha = vecs.slice(ndarray::s![.., ..keep]).to_owned();
        for (mut col, &l) in alpha.columns_mut().into_iter().zip(eigenvalues.iter()) {
            col.mapv_inplace(|v| v / l.sqrt());
        }
        let model = Self::assemble(kernel, x, sq, alpha, eigenvalues, col_mean, k_mean);
        Ok(model)
    }

    /// Rebuilds a model from its parts (as stored in a model file), checking their consistency.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
    /// use ndarray::array;
    /// let x = array![[0.0], [1.0], [3.0]];
    /// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
    /// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// let r = KernelPca::from_parts(*m.kernel(), m.x_train().to_owned(), m.alpha().to_owned(),
    ///     m.eigenvalues().to_owned(), m.col_mean().to_owned(), m.k_mean()).unwrap();
    /// assert_eq!(r.alpha(), m.alpha());
    /// ```
    pub fn from_parts(
        kernel: KernelSpec,
        x: Array2<f64>,
        alpha: Array2<f64>,
        eigenvalues: Array1<f64>,
        col_mean: Array1<f64>,
        k_mean: f64,
    ) -> Result<Self> {
        let kernel = kernel.validated()?;
        check_matrix("x_train", x.view())?;
        let n = x.nrows();
        let shape_err =
            |what: &'static str, expected: String, got: String| crate::GkpcaError::ShapeMismatch {
                what,
                expected,
                got,
            };
        if alpha.nrows() != n {
            return Err(shape_err(
                "alpha",
                format!("({n}, k)"),
                format!("{:?}", alpha.shape()),
            ));
        }
        if eigenvalues.len() != alpha.ncols() {
            return Err(shape_err(
                "eigenvalues",
                format!("({},)", alpha.ncols()),
                format!("{:?}", eigenvalues.shape()),
            ));
        }
        if col_mean.len() != n {
            return Err(shape_err(
                "col_mean",
                format!("({n},)"),
                format!("{:?}", col_mean.shape()),
            ));
        }
        let all_finite = alpha
            .iter()
            .chain(eigenvalues.iter())
            .chain(col_mean.iter())
            .all(|v| v.is_finite());
        if !all_finite || !k_mean.is_finite() {
            return Err(crate::GkpcaError::Format(
                "model arrays hold non-finite values".into(),
            ));
        }
        let x = x.as_standard_layout().into_owned();
        let sq = kernel::row_sq_norms(x.view());
        let model = Self::assemble(kernel, x, sq, alpha, eigenvalues, col_mean, k_mean);
        Ok(model)
    }

    /// Completes a model from its stored parts with the derived sums `s = Σ_i α_i` and
    /// `c = αᵀ m`.
    fn assemble(
        kernel: KernelSpec,
        x: Array2<f64>,
        sq: Array1<f64>,
        alpha: Array2<f64>,
        eigenvalues: Array1<f64>,
        col_mean: Array1<f64>,
        k_mean: f64,
    ) -> Self {
        let alpha_sum = alpha.sum_axis(Axis(0));
        let alpha_m = alpha.t().dot(&col_mean);
        KernelPca {
            kernel,
            x,
            sq,
            alpha,
            eigenvalues,
            col_mean,
            k_mean,
            alpha_sum,
            alpha_m,
        }
    }

    /// The kernel.
    pub fn kernel(&self) -> &KernelSpec {
        &self.kernel
    }
    /// The training poses, N × d.
    pub fn x_train(&self) -> ArrayView2<'_, f64> {
        self.x.view()
    }
    /// α, N × k: column k expresses axis k over the centred training images.
    pub fn alpha(&self) -> ArrayView2<'_, f64> {
        self.alpha.view()
    }
    /// Eigenvalues of the centred kernel matrix K̃ (not divided by N), descending.
    pub fn eigenvalues(&self) -> ndarray::ArrayView1<'_, f64> {
        self.eigenvalues.view()
    }
    /// Column means m of the uncentred training kernel matrix.
    pub fn col_mean(&self) -> ndarray::ArrayView1<'_, f64> {
        self.col_mean.view()
    }
    /// Mean k̄ of the uncentred training kernel matrix.
    pub fn k_mean(&self) -> f64 {
        self.k_mean
    }
    /// Number of axes kept.
    pub fn n_components(&self) -> usize {
        self.alpha.ncols()
    }
    /// Number of values per pose.
    pub fn n_features(&self) -> usize {
        self.x.ncols()
    }

    pub(crate) fn train_rows(&self) -> Rows<'_> {
        Rows {
            data: self.x.as_slice().expect("standard layout"),
            n: self.x.nrows(),
            d: self.x.ncols(),
            sq: self.sq.as_slice().expect("contiguous"),
        }
    }

    /// Projects a batch whose kernel rows `kx = K(x_new, X)` are given, using the first
    /// `k ≤ n_components` axes (sequential).
    pub(crate) fn project_kx(&self, kx: Array2<f64>, k: usize) -> Projection {
        let b = kx.nrows();
        let n = self.x.nrows();
        let alpha = self.alpha.slice(ndarray::s![.., ..k]);
        let alpha = alpha.as_standard_layout();
        let a_ref = MatRef::from_row_major_slice(alpha.as_slice().expect("contiguous"), n, k);
        let kx_ref = MatRef::from_row_major_slice(kx.as_slice().expect("contiguous"), b, n);
        let mut beta = mul_seq(kx_ref, a_ref);
        let s = self.alpha_sum.slice(ndarray::s![..k]);
        let c = self.alpha_m.slice(ndarray::s![..k]);
        for (mut row, kr) in beta.rows_mut().into_iter().zip(kx.rows()) {
            let r = kr.sum() / n as f64;
            for ((v, &sk), &ck) in row.iter_mut().zip(s.iter()).zip(c.iter()) {
                *v += -r * sk - ck + self.k_mean * sk;
            }
        }
        // γ = β αᵀ + (1 - β·s)/N
        let beta_ref = MatRef::from_row_major_slice(beta.as_slice().expect("contiguous"), b, k);
        let mut gamma = mul_seq(beta_ref, a_ref.transpose());
        for (mut g, br) in gamma.rows_mut().into_iter().zip(beta.rows()) {
            let shift = (1.0 - br.dot(&s)) / n as f64;
            g.mapv_inplace(|v| v + shift);
        }
        Projection { beta, gamma, kx }
    }

    /// Kernel rows of a (standard-layout) batch against the training poses.
    pub(crate) fn kernel_rows(&self, z: Rows<'_>) -> Array2<f64> {
        let n = self.x.nrows();
        let mut out = Array2::<f64>::zeros((z.n, n));
        kernel::block_seq(
            &self.kernel,
            z,
            self.train_rows(),
            out.as_slice_mut().expect("contiguous"),
        );
        out
    }

    /// Projects every row of `x` in parallel batches; `k` axes.
    pub(crate) fn project_batches(
        &self,
        x: ArrayView2<'_, f64>,
        k: usize,
    ) -> Result<Vec<Projection>> {
        check_features("x", x, self.n_features())?;
        let x = x.as_standard_layout();
        let sq = kernel::row_sq_norms(x.view());
        let all = kernel::rows(&x, sq.as_slice().expect("contiguous"));
        let nb = all.n.div_ceil(kernel::TILE);
        Ok((0..nb)
            .into_par_iter()
            .map(|t| {
                let sub = all.sub(t * kernel::TILE, ((t + 1) * kernel::TILE).min(all.n));
                self.project_kx(self.kernel_rows(sub), k)
            })
            .collect())
    }

    /// Coordinates β of each row of `x` on the first `k` principal axes (the seed's eq. 4);
    /// `k = None` uses every kept axis.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
    /// use ndarray::array;
    /// let x = array![[0.0], [1.0], [3.0], [4.0]];
    /// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
    /// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.5).unwrap(), opts).unwrap();
    /// assert_eq!(m.transform(x.view()).unwrap().ncols(), 2);
    /// ```
    pub fn transform(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        self.transform_k(x, None)
    }

    /// [`KernelPca::transform`] with the first `k` axes.
    pub fn transform_k(&self, x: ArrayView2<'_, f64>, k: Option<usize>) -> Result<Array2<f64>> {
        let k = resolve_k(self, k)?;
        let parts = self.project_batches(x, k)?;
        Ok(concat(parts.iter().map(|p| p.beta.view()), k))
    }

    /// The expansion γ (rows of `b × N`) of the projection `PΦ(x) = Σ_i γ_i Φ(x_i)`, centring
    /// term included: `γ_i = Σ_k β_k α_ik + (1 - Σ_j Σ_k β_k α_jk)/N`.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
    /// use ndarray::array;
    /// let x = array![[0.0], [1.0], [3.0]];
    /// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
    /// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// let g = m.gamma(x.view(), None).unwrap();
    /// assert_eq!(g.shape(), &[3, 3]);
    /// ```
    pub fn gamma(&self, x: ArrayView2<'_, f64>, k: Option<usize>) -> Result<Array2<f64>> {
        let k = resolve_k(self, k)?;
        let n = self.x.nrows();
        let parts = self.project_batches(x, k)?;
        Ok(concat(parts.iter().map(|p| p.gamma.view()), n))
    }

    /// `|PΦ(x)|²` for one projected point, from β alone:
    /// `|β|² + 2 Σ_k β_k (c_k - k̄ s_k) + k̄`.
    pub(crate) fn proj_sq_norm(&self, beta: ndarray::ArrayView1<'_, f64>) -> f64 {
        let k = beta.len();
        let mut v = self.k_mean;
        for j in 0..k {
            v += beta[j] * beta[j]
                + 2.0 * beta[j] * (self.alpha_m[j] - self.k_mean * self.alpha_sum[j]);
        }
        v
    }

    /// The feature-space reconstruction error `|Φ(x) - PΦ(x)|² = |Φ̃(x)|² - |β|²` of every row
    /// of `x` with the first `k` axes (clamped at 0).
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
    /// use ndarray::array;
    /// let x = array![[0.0], [1.0], [3.0]];
    /// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
    /// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// let e = m.feature_space_error(x.view(), None).unwrap();
    /// assert!(e.iter().all(|&v| v.abs() < 1e-9));
    /// ```
    pub fn feature_space_error(
        &self,
        x: ArrayView2<'_, f64>,
        k: Option<usize>,
    ) -> Result<Array1<f64>> {
        let k = resolve_k(self, k)?;
        let n = self.x.nrows() as f64;
        let parts = self.project_batches(x, k)?;
        let xs = x.as_standard_layout();
        let mut out = Vec::with_capacity(x.nrows());
        let mut row = 0;
        for p in &parts {
            for (b, kr) in p.beta.rows().into_iter().zip(p.kx.rows()) {
                let kxx = self
                    .kernel
                    .self_eval(xs.row(row).as_slice().expect("contiguous"));
                let centred = kxx - 2.0 * kr.sum() / n + self.k_mean;
                out.push((centred - b.dot(&b)).max(0.0));
                row += 1;
            }
        }
        Ok(Array1::from(out))
    }
}

/// Implements [`Projector`] for a model with the fields `kernel`, `sq` (the squared norms of
/// the basis rows) and the basis `$basis`, and an inherent `$expand(rows, k)` that returns
/// the expansion of the poses `rows` with `k` axes and their coordinates.
macro_rules! impl_projector {
    ($model:ty, $basis:ident, $expand:ident) => {
        impl $crate::preimage::Projector for $model {
            fn kernel(&self) -> &$crate::kernel::KernelSpec {
                &self.kernel
            }
            fn basis(&self) -> ndarray::ArrayView2<'_, f64> {
                self.$basis.view()
            }
            fn basis_sq_norms(&self) -> ndarray::ArrayView1<'_, f64> {
                self.sq.view()
            }
            fn max_components(&self) -> usize {
                self.n_components()
            }
            fn expand_coords(
                &self,
                x: ndarray::ArrayView2<'_, f64>,
                sq: ndarray::ArrayView1<'_, f64>,
                k: usize,
            ) -> ($crate::preimage::Expansion, ndarray::Array2<f64>) {
                let rows = $crate::kernel::rows(&x, sq.as_slice().expect("contiguous"));
                self.$expand(rows, k)
            }
        }
    };
}
pub(crate) use impl_projector;

// The pre-images run over the training images: `PΦ(x) = Σ_i γ_i Φ(x_i)`.
impl_projector!(KernelPca, x, expand_rows);

impl KernelPca {
    /// The expansion over the training images of the poses `rows` with `k` axes, and their
    /// coordinates.
    fn expand_rows(&self, rows: Rows<'_>, k: usize) -> (Expansion, Array2<f64>) {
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

/// `l · r` (sequential) as a new standard-layout matrix; zeros when the inner dimension is 0.
pub(crate) fn mul_seq(l: MatRef<'_, f64>, r: MatRef<'_, f64>) -> Array2<f64> {
    let (rows, cols) = (l.nrows(), r.ncols());
    let mut out = Array2::<f64>::zeros((rows, cols));
    if l.ncols() > 0 && rows > 0 && cols > 0 {
        let dst =
            MatMut::from_row_major_slice_mut(out.as_slice_mut().expect("contiguous"), rows, cols);
        matmul(dst, Accum::Replace, l, r, 1.0, Par::Seq);
    }
    out
}

/// Centres a symmetric kernel matrix in place; returns its column means and overall mean.
pub(crate) fn center_in_place(k: &mut Array2<f64>) -> (Array1<f64>, f64) {
    let n = k.nrows();
    let m: Array1<f64> = k
        .axis_iter(Axis(0))
        .into_par_iter()
        .map(|r| r.sum() / n as f64)
        .collect::<Vec<_>>()
        .into();
    let mean = m.sum() / n as f64;
    k.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(i, mut row)| {
            let mi = m[i];
            for (v, &mj) in row.iter_mut().zip(m.iter()) {
                *v += mean - mi - mj;
            }
        });
    (m, mean)
}

/// The error of a fit that keeps no axis.
pub(crate) fn no_component(n: usize) -> crate::GkpcaError {
    invalid(
        "x",
        format!(
            "kernel PCA keeps no component: the centred kernel matrix of the {n} training \
             sample(s) has no eigenvalue above rounding (one sample, e.g. a window as long as the \
             motion; or distinct samples with equal kernel values: a kernel width far from the \
             data's scale, or values so small that their distances underflow)"
        ),
    )
}
