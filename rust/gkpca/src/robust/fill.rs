//! Row completers: from a row of values with per-coordinate weights (0: missing) to a complete
//! row, for the Gaussian-kernel models (masked kernel, weighted fixed point) and linear PCA
//! (masked least squares).

use ndarray::{Array1, Array2, ArrayView2, Axis, s};

use crate::error::{GkpcaError, Result};
use crate::greedy::GreedyKpca;
use crate::kernel::{Kernel, KernelSpec};
use crate::kpca::KernelPca;
use crate::pca::Pca;
use crate::preimage::{COLLAPSE_RTOL, Projector};

/// Settings of the kernel models' row completer ([`KernelFill::kpca`], [`KernelFill::greedy`]):
/// the axes used, the fidelity of the observed values and the fixed point's iteration cap and
/// step tolerance. Its defaults are those of the Python binding `_core.fill_gaps`.
///
/// # Example
/// ```
/// use gkpca::robust::FillOptions;
/// let o = FillOptions { max_iter: 50, ..Default::default() };
/// assert!(o.validate().is_ok());
/// assert_eq!(o.lambda, 1.0);
/// assert!(FillOptions { lambda: -1.0, ..o }.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FillOptions {
    /// Principal axes used (`None`: all kept at fit; checked against the model by the
    /// constructors).
    pub n_components: Option<usize>,
    /// Fidelity λ ≥ 0 of the observed values (as [`crate::PreimageOptions::lambda`]).
    pub lambda: f64,
    /// Iteration cap of the fixed point (≥ 1).
    pub max_iter: usize,
    /// Step tolerance (≥ 0), relative to the training poses' spread (as
    /// [`crate::PreimageOptions::tol`]).
    pub tol: f64,
}

impl Default for FillOptions {
    fn default() -> Self {
        FillOptions {
            n_components: None,
            lambda: 1.0,
            max_iter: 200,
            tol: 1e-7,
        }
    }
}

impl FillOptions {
    /// Checks `lambda` finite and ≥ 0, `max_iter ≥ 1` and `tol ≥ 0` (`n_components` needs
    /// the model: the constructors check it).
    ///
    /// # Errors
    /// An `InvalidParameter` naming the first field out of range.
    pub fn validate(&self) -> Result<()> {
        let lambda = self.lambda;
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(crate::error::invalid(
                "lambda",
                format!("must be finite and >= 0, got {lambda}"),
            ));
        }
        crate::PreimageOptions {
            max_iter: self.max_iter,
            tol: self.tol,
            ..Default::default()
        }
        .validate()
        .map(|_| ())
    }
}

/// A model that completes rows (`b × width`) from their values `x`, the weights `kw` of the
/// coordinates in the projection (0: not used) and the fidelity weights `fw` tying the output
/// to `x` (0: free). Implemented by [`KernelFill`] and [`PcaFill`].
pub trait RowFill: Sync {
    /// Values per row (the model's width: frames per window × values per frame).
    fn width(&self) -> usize;
    /// The model's mean row (what a row with nothing observed tends to).
    fn mean_row(&self) -> Array1<f64>;
    /// The model's training rows (the kernel models' basis), if it has them: the
    /// training motion the gap-fill choice ([`super::complete_chosen`]) may stack under a take.
    fn basis_rows(&self) -> Option<ArrayView2<'_, f64>> {
        None
    }
    /// Completes a batch (sequential; [`super::complete`] runs batches in parallel).
    fn fill_rows(
        &self,
        x: ArrayView2<'_, f64>,
        kw: ArrayView2<'_, f64>,
        fw: ArrayView2<'_, f64>,
    ) -> Array2<f64>;
}

/// The masked projection and weighted pre-image of a Gaussian-kernel model.
///
/// The projection of both kernel models is affine in the kernel row `k(x, B)` over the basis
/// `B`: `β = k A + c`, `γ = g₀ + β Aᵀ`. The masked kernel replaces `|x - b_i|²` by
/// `(d / Σ_j w_j) Σ_j w_j (x_j - b_ij)²` (observed coordinates only, scaled to the full
/// width). The pre-image is the fixed point of Mika et al. with a per-coordinate fidelity:
/// `z_j ← (Σ_i γ_i k(z, b_i) b_ij + λσ² w_j x_j) / (Σ_i γ_i k(z, b_i) + λσ² w_j)`.
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
/// use gkpca::robust::{FillOptions, KernelFill, RowFill};
/// use ndarray::{Array2, array};
/// let x = Array2::from_shape_fn((60, 2), |(i, j)| {
///     let t = i as f64 / 9.0;
///     if j == 0 { t.cos() } else { t.sin() }
/// });
/// let opts = KpcaOptions { n_components: 6, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
/// let f = KernelFill::kpca(&m, &FillOptions { tol: 1e-8, ..Default::default() }).unwrap();
/// // cos observed at 1.0: the circle puts sin near 0
/// let z = f.fill_rows(array![[1.0, 0.7]].view(), array![[1.0, 0.0]].view(),
///                     array![[1.0, 0.0]].view());
/// assert!(z[[0, 1]].abs() < 0.3);
/// ```
pub struct KernelFill<'a, P: Projector + ?Sized> {
    model: &'a P,
    sigma: f64,
    a: Array2<f64>,
    c: Array1<f64>,
    g0: Array1<f64>,
    bsq2: Array2<f64>,
    lambda: f64,
    max_iter: usize,
    step_tol: f64,
}

fn gaussian_sigma(kernel: &KernelSpec) -> Result<f64> {
    match *kernel {
        KernelSpec::Gaussian { sigma } => Ok(sigma),
        other => Err(GkpcaError::Unsupported {
            operation: "filling missing values (the masked pre-image)",
            kernel: other.name(),
        }),
    }
}

/// The axes to use: all (`None`) or `k ≤ max_components`.
fn resolve_k<P: Projector + ?Sized>(model: &P, k: Option<usize>) -> Result<usize> {
    let max = model.max_components();
    match k {
        None => Ok(max),
        Some(k) if k <= max => Ok(k),
        Some(k) => Err(crate::error::invalid(
            "n_components",
            format!("at most {max} axes were kept at fit, got {k}"),
        )),
    }
}

/// The checks both kernel constructors share: the Gaussian kernel's `sigma`, the options and
/// the axes `k` to use.
fn checked<P: Projector + ?Sized>(model: &P, opts: &FillOptions) -> Result<(f64, usize)> {
    let sigma = gaussian_sigma(model.kernel())?;
    opts.validate()?;
    Ok((sigma, resolve_k(model, opts.n_components)?))
}

/// Root mean squared distance of the rows to their mean (1 when it is 0): the scale of the
/// step tolerance, as in the pre-images.
fn rms_spread(b: ArrayView2<'_, f64>) -> f64 {
    let mean = b.mean_axis(Axis(0)).expect("non-empty");
    let ss: f64 = b
        .rows()
        .into_iter()
        .map(|r| (&r - &mean).mapv(|v| v * v).sum())
        .sum();
    let s = (ss / b.nrows() as f64).sqrt();
    if s > 0.0 && s.is_finite() { s } else { 1.0 }
}

impl<'a> KernelFill<'a, KernelPca> {
    /// The completer of a kernel PCA model with the settings `opts` (its first
    /// `opts.n_components` axes, `None`: all).
    ///
    /// # Errors
    /// A kernel other than the Gaussian, `n_components` above the axes kept, invalid options.
    pub fn kpca(model: &'a KernelPca, opts: &FillOptions) -> Result<Self> {
        let (sigma, k) = checked(model, opts)?;
        let n = model.x_train().nrows();
        let alpha = model.alpha().slice(s![.., ..k]).to_owned();
        let s = alpha.sum_axis(Axis(0));
        let cm = model.col_mean().dot(&alpha);
        let a = &alpha - &(s.clone().insert_axis(Axis(0)) / n as f64);
        let c = &s * model.k_mean() - &cm;
        let g0 = Array1::from_elem(n, 1.0 / n as f64);
        Ok(Self::assemble(model, sigma, a, c, g0, opts))
    }
}

impl<'a> KernelFill<'a, GreedyKpca> {
    /// The completer of a greedy KPCA model (see [`KernelFill::kpca`]).
    ///
    /// # Errors
    /// As [`KernelFill::kpca`].
    pub fn greedy(model: &'a GreedyKpca, opts: &FillOptions) -> Result<Self> {
        let (sigma, k) = checked(model, opts)?;
        let a = model.alpha().slice(s![.., ..k]).to_owned();
        // β = k(x, B) A - o: the offset o from the first basis frame's own projection
        let b0 = model.basis().slice(s![0..1, ..]).to_owned();
        let beta0 = model.transform_k(b0.view(), Some(k))?;
        let k0 = plain_kernel_rows(model, &b0);
        let c = &beta0.row(0) - &k0.row(0).dot(&a);
        let g0 = model.mean_coef().to_owned();
        Ok(Self::assemble(model, sigma, a, c, g0, opts))
    }
}

/// `K(z, B)` of a complete batch `z` with the model's kernel.
fn plain_kernel_rows<P: Projector + ?Sized>(model: &P, z: &Array2<f64>) -> Array2<f64> {
    let basis = model.basis();
    let bsq = model.basis_sq_norms();
    let bsq = bsq.as_slice().expect("contiguous");
    let mut dots = z.dot(&basis.t());
    for (mut row, zr) in dots.rows_mut().into_iter().zip(z.rows()) {
        let zsq = zr.dot(&zr);
        model
            .kernel()
            .eval_dots(row.as_slice_mut().expect("contiguous"), zsq, bsq);
    }
    dots
}

impl<'a, P: Projector + ?Sized> KernelFill<'a, P> {
    fn assemble(
        model: &'a P,
        sigma: f64,
        a: Array2<f64>,
        c: Array1<f64>,
        g0: Array1<f64>,
        opts: &FillOptions,
    ) -> Self {
        let basis = model.basis();
        let bsq2 = basis.mapv(|v| v * v);
        let step_tol = opts.tol * rms_spread(basis);
        KernelFill {
            model,
            sigma,
            a,
            c,
            g0,
            bsq2,
            lambda: opts.lambda,
            max_iter: opts.max_iter,
            step_tol,
        }
    }

    /// The masked kernel rows `k_w(x, B)` of a batch (`b × M`).
    fn masked_kernel_rows(&self, x: ArrayView2<'_, f64>, kw: ArrayView2<'_, f64>) -> Array2<f64> {
        let basis = self.model.basis();
        let d = x.ncols() as f64;
        let wx = &x * &kw;
        let mut dots = wx.dot(&basis.t());
        let e = kw.dot(&self.bsq2.t());
        for (r, mut row) in dots.rows_mut().into_iter().enumerate() {
            let sw: f64 = kw.row(r).sum();
            let f = if sw > 0.0 { d / sw } else { 0.0 };
            let a: f64 = wx.row(r).dot(&x.row(r)) * f;
            let er: Vec<f64> = e.row(r).iter().map(|v| v * f).collect();
            row.mapv_inplace(|v| v * f);
            self.model
                .kernel()
                .eval_dots(row.as_slice_mut().expect("contiguous"), a, &er);
        }
        dots
    }
}

impl<P: Projector + ?Sized> RowFill for KernelFill<'_, P> {
    fn width(&self) -> usize {
        self.model.basis().ncols()
    }

    fn basis_rows(&self) -> Option<ArrayView2<'_, f64>> {
        Some(self.model.basis())
    }

    fn mean_row(&self) -> Array1<f64> {
        self.model
            .basis()
            .mean_axis(Axis(0))
            .expect("non-empty basis")
    }

    fn fill_rows(
        &self,
        x: ArrayView2<'_, f64>,
        kw: ArrayView2<'_, f64>,
        fw: ArrayView2<'_, f64>,
    ) -> Array2<f64> {
        let basis = self.model.basis();
        let bsq = self.model.basis_sq_norms();
        let bsq = bsq.as_slice().expect("contiguous");
        let (b, d) = x.dim();
        let kx = self.masked_kernel_rows(x, kw);
        let mut beta = kx.dot(&self.a);
        beta += &self.c;
        let mut gamma = beta.dot(&self.a.t());
        gamma += &self.g0;
        let cw = fw.mapv(|w| self.lambda * self.sigma * self.sigma * w);
        let mut z = x.to_owned();
        let mut restarted = vec![false; b];
        let mut active: Vec<usize> = (0..b).collect();
        for _ in 0..self.max_iter {
            if active.is_empty() {
                break;
            }
            let za = z.select(Axis(0), &active);
            let mut w = za.dot(&basis.t());
            for (r, mut row) in w.rows_mut().into_iter().enumerate() {
                let zsq = za.row(r).dot(&za.row(r));
                self.model
                    .kernel()
                    .eval_dots(row.as_slice_mut().expect("contiguous"), zsq, bsq);
                row *= &gamma.row(active[r]);
            }
            let num = w.dot(&basis);
            let mut still = Vec::with_capacity(active.len());
            for (r, &i) in active.iter().enumerate() {
                let den: f64 = w.row(r).sum();
                let den_abs: f64 = w.row(r).iter().map(|v| v.abs()).sum();
                let mut znew = z.row(i).to_owned();
                let mut collapsed = false;
                for j in 0..d {
                    let cj = cw[[i, j]];
                    let t = den + cj;
                    if t.is_finite() && t.abs() > COLLAPSE_RTOL * (den_abs + cj) && t.abs() > 0.0 {
                        znew[j] = (num[[r, j]] + cj * x[[i, j]]) / t;
                    } else {
                        collapsed = true;
                    }
                }
                if collapsed {
                    if !restarted[i] {
                        // restart from the basis frame nearest in the masked kernel
                        restarted[i] = true;
                        let best = kx
                            .row(i)
                            .iter()
                            .enumerate()
                            .fold(
                                (f64::NEG_INFINITY, 0),
                                |acc, (k, &v)| {
                                    if v > acc.0 { (v, k) } else { acc }
                                },
                            )
                            .1;
                        let mut zr = basis.row(best).to_owned();
                        for j in 0..d {
                            if fw[[i, j]] > 0.0 {
                                zr[j] = x[[i, j]];
                            }
                        }
                        z.row_mut(i).assign(&zr);
                        still.push(i);
                    }
                    continue;
                }
                let step = (&znew - &z.row(i)).mapv(|v| v * v).sum().sqrt();
                z.row_mut(i).assign(&znew);
                if step > self.step_tol {
                    still.push(i);
                }
            }
            active = still;
        }
        z
    }
}

/// Masked least squares on the principal axes of linear PCA: the coordinates minimise
/// `Σ_j w_j (x_j - μ_j - Σ_k c_k v_kj)²` (plus a tiny ridge), the row is `μ + Σ_k c_k v_k`.
///
/// # Example
/// ```
/// use gkpca::Pca;
/// use gkpca::robust::{PcaFill, RowFill};
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 2.0], [2.0, 4.0], [3.0, 6.1]];
/// let p = Pca::fit(x.view(), 1).unwrap();
/// let f = PcaFill::new(&p, None).unwrap();
/// let z = f.fill_rows(array![[2.0, 0.0]].view(), array![[1.0, 0.0]].view(),
///                     array![[1.0, 0.0]].view());
/// assert!((z[[0, 1]] - 4.0).abs() < 0.1);
/// ```
pub struct PcaFill<'a> {
    model: &'a Pca,
    k: usize,
}

impl<'a> PcaFill<'a> {
    /// The completer with the first `k` axes (`None`: all).
    ///
    /// # Errors
    /// `k` above the axes kept.
    pub fn new(model: &'a Pca, k: Option<usize>) -> Result<Self> {
        let kmax = model.n_components();
        let k = match k {
            None => kmax,
            Some(k) if k <= kmax => k,
            Some(k) => {
                return Err(crate::error::invalid(
                    "n_components",
                    format!("at most {kmax} axes were kept at fit, got {k}"),
                ));
            }
        };
        Ok(PcaFill { model, k })
    }
}

/// Solves the symmetric positive definite `a y = b` by Cholesky; `None` when not positive.
pub(super) fn cholesky_solve(mut a: Array2<f64>, mut b: Array1<f64>) -> Option<Array1<f64>> {
    let n = b.len();
    for j in 0..n {
        let mut s = a[[j, j]];
        for k in 0..j {
            s -= a[[j, k]] * a[[j, k]];
        }
        if !(s > 0.0 && s.is_finite()) {
            return None;
        }
        let l = s.sqrt();
        a[[j, j]] = l;
        for i in j + 1..n {
            let mut t = a[[i, j]];
            for k in 0..j {
                t -= a[[i, k]] * a[[j, k]];
            }
            a[[i, j]] = t / l;
        }
    }
    for i in 0..n {
        let mut t = b[i];
        for k in 0..i {
            t -= a[[i, k]] * b[k];
        }
        b[i] = t / a[[i, i]];
    }
    for i in (0..n).rev() {
        let mut t = b[i];
        for k in i + 1..n {
            t -= a[[k, i]] * b[k];
        }
        b[i] = t / a[[i, i]];
    }
    Some(b)
}

impl RowFill for PcaFill<'_> {
    fn width(&self) -> usize {
        self.model.mean().len()
    }

    fn mean_row(&self) -> Array1<f64> {
        self.model.mean().to_owned()
    }

    fn fill_rows(
        &self,
        x: ArrayView2<'_, f64>,
        kw: ArrayView2<'_, f64>,
        _fw: ArrayView2<'_, f64>,
    ) -> Array2<f64> {
        let v = self.model.components().slice(s![..self.k, ..]).to_owned();
        let mu = self.model.mean();
        let mut out = Array2::<f64>::zeros(x.dim());
        for (i, mut o) in out.rows_mut().into_iter().enumerate() {
            let w = kw.row(i);
            let r = (&x.row(i) - &mu) * w;
            let vw = &v * &w.insert_axis(Axis(0));
            let mut g = vw.dot(&v.t());
            let tr = g.diag().sum();
            let ridge = 1e-9 * tr.max(1e-300);
            for j in 0..self.k {
                g[[j, j]] += ridge;
            }
            let rhs = v.dot(&r);
            let c = cholesky_solve(g, rhs).unwrap_or_else(|| Array1::zeros(self.k));
            o.assign(&(&mu + &c.dot(&v)));
        }
        out
    }
}
