//! The learned pre-image (Bakır, Weston & Schölkopf 2004): kernel ridge regression from the
//! coordinates β on the principal axes back to poses, learned on the model's basis frames (the
//! N training poses for kernel PCA, the M basis frames for greedy kernel PCA).
//!
//! With the basis frames `b_i`, their coordinates `β_i` and mean `b̄`, the regression
//!
//! `z(β) = b̄ + Σ_i w_i κ(β, β_i)`, `(K_β + α I) W = B - 1 b̄ᵀ`, `κ(u, v) = exp(-|u - v|² / (2s²))`
//!
//! regresses the *centred* poses, so that a point far from every training coordinate maps to
//! the mean pose rather than to the origin (scikit-learn's `inverse_transform` regresses the raw
//! poses with the KPCA kernel's own width). Its width `s` and ridge `α` are its own parameters;
//! `s` defaults to [`SIGMA_FACTOR`] times the median distance between the training
//! coordinates, `α` to `1e-4`.
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
//! use gkpca::preimage::learned::{LearnedOptions, LearnedPreimage};
//! use ndarray::Array2;
//! let x = Array2::from_shape_fn((80, 2), |(i, j)| {
//!     let t = i as f64 / 12.0;
//!     if j == 0 { t.cos() } else { t.sin() }
//! });
//! let opts = KpcaOptions { n_components: 8, eigen_solver: EigenSolver::Dense };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.7).unwrap(), opts).unwrap();
//! let o = LearnedOptions { alpha: 1e-6, ..Default::default() }.validate().unwrap();
//! let l = LearnedPreimage::fit(&m, &o).unwrap();
//! let d = l.denoise(&m, x.view()).unwrap();
//! let err = (&d.poses - &x).mapv(f64::abs).fold(0.0f64, |a, &b| a.max(b));
//! assert!(err < 1e-2);
//! ```

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};

use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, KernelSpec, Rows};
use crate::preimage::common::{Denoised, Projector, batches, check_input, feature_distances};
use crate::preimage::coordinates::BasisCoordinates;
use crate::preimage::options::Valid;
use crate::validate::check_matrix;

/// Rows sampled (evenly spaced) to estimate the median distance between coordinates.
pub const MEDIAN_SAMPLE: usize = 2000;

/// The default width `s` is this many times the median distance between the training
/// coordinates (on CMU walking and boxing the best widths are 1–16 times the median).
pub const SIGMA_FACTOR: f64 = 2.0;

/// Options of [`LearnedPreimage::fit`].
///
/// # Example
/// ```
/// let o = gkpca::preimage::learned::LearnedOptions { alpha: 0.0, ..Default::default() };
/// assert!(o.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnedOptions {
    /// Width `s` of the regression's Gaussian kernel on the coordinates (`None`:
    /// [`SIGMA_FACTOR`] times the median distance between the training coordinates).
    pub sigma: Option<f64>,
    /// Ridge α > 0.
    pub alpha: f64,
    /// Axes used (`None`: all kept at fit).
    pub n_components: Option<usize>,
}

impl Default for LearnedOptions {
    fn default() -> Self {
        LearnedOptions {
            sigma: None,
            alpha: 1e-4,
            n_components: None,
        }
    }
}

impl LearnedOptions {
    /// Checks `sigma > 0` (if given) and `alpha > 0`, finite.
    ///
    /// # Errors
    /// An `InvalidParameter` naming `preimage_sigma` or `preimage_alpha`.
    pub fn validate(&self) -> Result<Valid<LearnedOptions>> {
        if let Some(s) = self.sigma {
            KernelSpec::gaussian(s).map_err(|_| {
                invalid("preimage_sigma", format!("must be finite and > 0, got {s}"))
            })?;
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(invalid(
                "preimage_alpha",
                format!("must be finite and > 0, got {}", self.alpha),
            ));
        }
        Ok(Valid::checked(*self))
    }
}

/// A fitted learned pre-image (see the module documentation).
#[derive(Debug, Clone)]
pub struct LearnedPreimage {
    beta: Array2<f64>,
    beta_sq: Array1<f64>,
    coef: Array2<f64>,
    mean: Array1<f64>,
    kernel: KernelSpec,
    alpha: f64,
}

impl LearnedPreimage {
    /// Learns the regression on the basis frames of `model` (`n_components` axes).
    ///
    /// # Errors
    /// Invalid options, too many axes, a polynomial kernel, or a regression matrix that is not
    /// positive definite (raise `alpha`).
    pub fn fit<P: Projector + ?Sized>(model: &P, opts: &Valid<LearnedOptions>) -> Result<Self> {
        Self::fit_coords(model, None, opts)
    }

    /// [`LearnedPreimage::fit`] from basis coordinates computed before (`None`: computed
    /// here).
    ///
    /// # Errors
    /// As [`LearnedPreimage::fit`]; coordinates of another model or with other axes than
    /// `opts.n_components`.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
    /// use gkpca::preimage::{BasisCoordinates, learned::{LearnedOptions, LearnedPreimage}};
    /// use ndarray::array;
    /// let x = array![[0.0], [1.0], [3.0], [4.0]];
    /// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
    /// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.5).unwrap(), opts).unwrap();
    /// let c = BasisCoordinates::compute(&m, None).unwrap();
    /// let o = LearnedOptions::default().validate().unwrap();
    /// let l = LearnedPreimage::fit_coords(&m, Some(&c), &o).unwrap();
    /// assert_eq!(l.n_components(), 2);
    /// ```
    pub fn fit_coords<P: Projector + ?Sized>(
        model: &P,
        coords: Option<&BasisCoordinates>,
        opts: &Valid<LearnedOptions>,
    ) -> Result<Self> {
        let basis = model.basis();
        let nb = basis.nrows();
        crate::memory::check(
            "preimage",
            &format!("the learned pre-image of {nb} basis poses (its {nb} x {nb} regression)"),
            crate::memory::f64s(nb, nb, 2.5),
            crate::memory::KPCA_HINT,
        )?;
        let coords = BasisCoordinates::for_model(model, coords, opts.n_components)?;
        let beta = coords.beta.clone();
        let sigma = match opts.sigma {
            Some(s) => s,
            None => SIGMA_FACTOR * median_distance(beta.view()),
        };
        let kern = KernelSpec::gaussian(sigma)?;
        let n = beta.nrows();
        let d = basis.ncols();
        let mean = basis.mean_axis(Axis(0)).expect("non-empty basis");
        let beta_sq = kernel::row_sq_norms(beta.view());
        let mut k = kernel::gram_rows(&kern, rows_of(&beta, &beta_sq));
        for i in 0..n {
            k[[i, i]] += opts.alpha;
        }
        // the right-hand side B - 1 b̄ᵀ, column-major for faer (n × d)
        let mut rhs = faer::Mat::<f64>::from_fn(n, d, |i, j| basis[[i, j]] - mean[j]);
        {
            // symmetric: the row-major buffer is the column-major matrix
            let l = faer::Mat::<f64>::from_fn(n, n, |i, j| k[[i, j]]);
            drop(k);
            if !crate::spd::solve_in_place(l, &mut rhs) {
                return Err(GkpcaError::Numerical {
                    stage: "learned pre-image",
                    reason: format!(
                        "the regression matrix K + alpha I is not positive definite \
                         (alpha = {}); raise preimage_alpha",
                        opts.alpha
                    ),
                });
            }
        }
        let coef = Array2::from_shape_fn((n, d), |(i, j)| rhs[(i, j)]);
        if !coef.iter().all(|v| v.is_finite()) {
            return Err(GkpcaError::Numerical {
                stage: "learned pre-image",
                reason: "the regression coefficients are not finite; raise preimage_alpha".into(),
            });
        }
        Ok(LearnedPreimage {
            beta,
            beta_sq,
            coef,
            mean,
            kernel: kern,
            alpha: opts.alpha,
        })
    }

    /// Rebuilds a learned pre-image from its parts (as stored in a model file).
    ///
    /// # Example
    /// ```
    /// use gkpca::preimage::learned::LearnedPreimage;
    /// use ndarray::array;
    /// let l = LearnedPreimage::from_parts(array![[0.0], [1.0]], array![[1.0, 0.0], [0.0, 1.0]],
    ///     array![0.5, 0.5], 1.0, 1e-3).unwrap();
    /// assert_eq!(l.n_components(), 1);
    /// assert!(LearnedPreimage::from_parts(array![[0.0]], array![[1.0, 0.0], [0.0, 1.0]],
    ///     array![0.5, 0.5], 1.0, 1e-3).is_err());
    /// ```
    pub fn from_parts(
        beta: Array2<f64>,
        coef: Array2<f64>,
        mean: Array1<f64>,
        sigma: f64,
        alpha: f64,
    ) -> Result<Self> {
        check_matrix("preimage_beta", beta.view())?;
        check_matrix("preimage_coef", coef.view())?;
        let kernel = KernelSpec::gaussian(sigma)?;
        LearnedOptions {
            sigma: Some(sigma),
            alpha,
            n_components: None,
        }
        .validate()?;
        if coef.nrows() != beta.nrows() || mean.len() != coef.ncols() {
            return Err(GkpcaError::ShapeMismatch {
                what: "learned pre-image",
                expected: format!(
                    "coef ({}, d) and mean (d,) with d = coef's columns",
                    beta.nrows()
                ),
                got: format!("coef {:?}, mean {:?}", coef.shape(), mean.shape()),
            });
        }
        if !mean.iter().all(|v| v.is_finite()) {
            return Err(GkpcaError::Format(
                "learned pre-image mean is not finite".into(),
            ));
        }
        let beta = beta.as_standard_layout().into_owned();
        let coef = coef.as_standard_layout().into_owned();
        let beta_sq = kernel::row_sq_norms(beta.view());
        Ok(LearnedPreimage {
            beta,
            beta_sq,
            coef,
            mean,
            kernel,
            alpha,
        })
    }

    /// The training coordinates β, `N × k`.
    pub fn beta(&self) -> ArrayView2<'_, f64> {
        self.beta.view()
    }
    /// The dual coefficients W, `N × d`.
    pub fn coef(&self) -> ArrayView2<'_, f64> {
        self.coef.view()
    }
    /// The mean pose `b̄` added back.
    pub fn mean(&self) -> ArrayView1<'_, f64> {
        self.mean.view()
    }
    /// The regression's kernel width `s`.
    pub fn sigma(&self) -> f64 {
        match self.kernel {
            KernelSpec::Gaussian { sigma } => sigma,
            _ => unreachable!("the learned pre-image's kernel is Gaussian"),
        }
    }
    /// The ridge α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    /// The number of axes `k`.
    pub fn n_components(&self) -> usize {
        self.beta.ncols()
    }

    /// `z = b̄ + K(β, β_train) W` for coordinates `beta` (`b × k`), sequential.
    ///
    /// # Errors
    /// `beta` without [`LearnedPreimage::n_components`] columns, or with non-finite values.
    ///
    /// # Example
    /// ```
    /// use gkpca::preimage::learned::LearnedPreimage;
    /// use ndarray::array;
    /// let l = LearnedPreimage::from_parts(
    ///     array![[0.0], [1.0]], array![[1.0, 0.0], [0.0, 1.0]], array![0.0, 0.0], 1.0, 1e-3,
    /// )
    /// .unwrap();
    /// assert_eq!(l.predict(array![[0.5]].view()).unwrap().shape(), &[1, 2]);
    /// assert!(l.predict(array![[0.5, 0.5]].view()).is_err());
    /// ```
    pub fn predict(&self, beta: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        if beta.ncols() != self.n_components() {
            return Err(GkpcaError::ShapeMismatch {
                what: "beta",
                expected: format!("(n, {})", self.n_components()),
                got: format!("{:?}", beta.shape()),
            });
        }
        check_matrix("beta", beta)?;
        Ok(self.predict_unchecked(beta))
    }

    /// [`LearnedPreimage::predict`] for coordinates known to have the right width and finite
    /// values (the model's own projections).
    fn predict_unchecked(&self, beta: ArrayView2<'_, f64>) -> Array2<f64> {
        let beta = beta.as_standard_layout();
        let bsq = kernel::row_sq_norms(beta.view());
        let n = self.beta.nrows();
        let b = beta.nrows();
        let d = self.coef.ncols();
        let mut kb = Array2::<f64>::zeros((b, n));
        kernel::block_seq(
            &self.kernel,
            rows_of(&beta, &bsq),
            rows_of(&self.beta, &self.beta_sq),
            kb.as_slice_mut().expect("contiguous"),
        );
        let mut z = Array2::from_shape_fn((b, d), |(_, j)| self.mean[j]);
        if b > 0 && n > 0 {
            let dst = MatMut::from_row_major_slice_mut(z.as_slice_mut().expect("contiguous"), b, d);
            let kr = MatRef::from_row_major_slice(kb.as_slice().expect("contiguous"), b, n);
            let w = MatRef::from_row_major_slice(self.coef.as_slice().expect("contiguous"), n, d);
            matmul(dst, Accum::Add, kr, w, 1.0, Par::Seq);
        }
        z
    }

    /// De-noises every row of `x`: projection on the first `k` axes of `model`, then the
    /// regression, in parallel batches.
    ///
    /// Diagnostics: 0 iterations, converged, never restarted or flagged; the feature distance
    /// `|Φ(z) - PΦ(x)|²` of the returned pose.
    ///
    /// # Errors
    /// Feature count unlike fit's, non-finite input, a model with fewer axes or another pose
    /// size than the regression was learned with, or a polynomial kernel.
    pub fn denoise<P: Projector + ?Sized>(
        &self,
        model: &P,
        x: ArrayView2<'_, f64>,
    ) -> Result<Denoised> {
        check_input(model, x)?;
        let k = self.n_components();
        if k > model.max_components() || self.mean.len() != model.basis().ncols() {
            return Err(GkpcaError::ShapeMismatch {
                what: "learned pre-image",
                expected: format!(
                    "at most {} axes and {} values per pose (this model)",
                    model.max_components(),
                    model.basis().ncols()
                ),
                got: format!("{k} axes, {} values", self.mean.len()),
            });
        }
        Ok(batches(x, |xb, sb| {
            let (e, beta) = model.expand_coords(xb, sb, k);
            let z = self.predict_unchecked(beta.view());
            let fd = feature_distances(model, &z, &e);
            Denoised::non_iterative(z, vec![false; xb.nrows()], fd)
        }))
    }
}

fn rows_of<'a, S: ndarray::Data<Elem = f64>>(
    x: &'a ndarray::ArrayBase<S, ndarray::Ix2>,
    sq: &'a Array1<f64>,
) -> Rows<'a> {
    Rows {
        data: x.as_slice().expect("standard layout"),
        n: x.nrows(),
        d: x.ncols(),
        sq: sq.as_slice().expect("contiguous"),
    }
}

/// The median Euclidean distance between distinct rows (over at most [`MEDIAN_SAMPLE`] evenly
/// spaced rows); 1 when every row is alike.
///
/// # Example
/// ```
/// use ndarray::array;
/// assert_eq!(gkpca::preimage::learned::median_distance(array![[0.0], [1.0], [3.0]].view()), 2.0);
/// ```
pub fn median_distance(x: ArrayView2<'_, f64>) -> f64 {
    let n = x.nrows();
    let idx: Vec<usize> = if n > MEDIAN_SAMPLE {
        (0..MEDIAN_SAMPLE)
            .map(|i| ((i as f64) * (n - 1) as f64 / (MEDIAN_SAMPLE - 1) as f64) as usize)
            .collect()
    } else {
        (0..n).collect()
    };
    let mut d: Vec<f64> = Vec::with_capacity(idx.len() * idx.len().saturating_sub(1) / 2);
    for (a, &i) in idx.iter().enumerate() {
        for &j in &idx[a + 1..] {
            let s: f64 = x
                .row(i)
                .iter()
                .zip(x.row(j).iter())
                .map(|(u, v)| (u - v) * (u - v))
                .sum();
            d.push(s.sqrt());
        }
    }
    if d.is_empty() {
        return 1.0;
    }
    let m = d.len();
    d.sort_unstable_by(f64::total_cmp);
    let med = if m % 2 == 1 {
        d[m / 2]
    } else {
        0.5 * (d[m / 2 - 1] + d[m / 2])
    };
    if med > 0.0 && med.is_finite() {
        med
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EigenSolver;
    use crate::greedy::{GreedyKpca, GreedyOptions};
    use crate::kpca::{KernelPca, KpcaOptions};

    fn wave(n: usize) -> Array2<f64> {
        Array2::from_shape_fn((n, 4), |(i, j)| {
            let t = i as f64 / 8.0;
            (t + j as f64).sin() + 0.3 * j as f64
        })
    }

    #[test]
    fn closed_form_on_the_training_coordinates() {
        let x = wave(50);
        let m = KernelPca::fit(
            x.view(),
            KernelSpec::gaussian(1.2).unwrap(),
            KpcaOptions {
                n_components: 6,
                eigen_solver: EigenSolver::Dense,
            },
        )
        .unwrap();
        let opts = LearnedOptions {
            sigma: Some(0.4),
            alpha: 0.1,
            n_components: None,
        };
        let l = LearnedPreimage::fit(&m, &opts.validate().unwrap()).unwrap();
        // (K + αI) W = X - x̄ holds
        let kern = KernelSpec::gaussian(0.4).unwrap();
        let k = kernel::kernel_block(&kern, l.beta(), l.beta()).unwrap();
        let lhs = k.dot(&l.coef) + &(&l.coef * 0.1);
        let rhs = &x - &x.mean_axis(Axis(0)).unwrap();
        let err = (&lhs - &rhs).mapv(f64::abs).fold(0.0f64, |a, &b| a.max(b));
        assert!(err < 1e-9, "{err}");
        // the training coordinates are the model's transform
        let t = m.transform(x.view()).unwrap();
        assert!((&t - &l.beta).iter().all(|v| v.abs() < 1e-12));
        // far-away coordinates map to the mean pose
        let far = Array2::from_elem((1, 6), 1e3);
        let z = l.predict(far.view()).unwrap();
        assert!((&z.row(0) - &l.mean).iter().all(|v| v.abs() < 1e-12));
        // round trip through the parts
        let r = LearnedPreimage::from_parts(
            l.beta.clone(),
            l.coef.clone(),
            l.mean.clone(),
            l.sigma(),
            l.alpha(),
        )
        .unwrap();
        let a = l.denoise(&m, x.view()).unwrap();
        let b = r.denoise(&m, x.view()).unwrap();
        assert_eq!(a.poses, b.poses);
    }

    #[test]
    fn greedy_learns_on_its_basis_frames() {
        let x = wave(120);
        let g = GreedyKpca::fit(
            x.view(),
            KernelSpec::gaussian(1.0).unwrap(),
            GreedyOptions {
                n_components: 6,
                ..Default::default()
            },
        )
        .unwrap();
        let l = LearnedPreimage::fit(&g, &LearnedOptions::default().validate().unwrap()).unwrap();
        assert_eq!(l.beta().nrows(), g.n_basis());
        let d = l.denoise(&g, x.view()).unwrap();
        assert!(d.poses.iter().all(|v| v.is_finite()));
        assert!(d.converged.iter().all(|&c| c));
    }

    #[test]
    fn bad_options() {
        let x = wave(20);
        let m = KernelPca::fit(
            x.view(),
            KernelSpec::gaussian(1.0).unwrap(),
            KpcaOptions {
                n_components: 3,
                eigen_solver: EigenSolver::Dense,
            },
        )
        .unwrap();
        for o in [
            LearnedOptions {
                alpha: -1.0,
                ..Default::default()
            },
            LearnedOptions {
                sigma: Some(0.0),
                ..Default::default()
            },
        ] {
            let e = o.validate().unwrap_err();
            assert!(e.is_input_error(), "{e}");
            assert!(e.to_string().contains("preimage_"), "{e}");
        }
        let l = LearnedPreimage::fit(&m, &LearnedOptions::default().validate().unwrap()).unwrap();
        let other = KernelPca::fit(
            wave(20).slice(ndarray::s![.., ..2]),
            KernelSpec::gaussian(1.0).unwrap(),
            KpcaOptions {
                n_components: 3,
                eigen_solver: EigenSolver::Dense,
            },
        )
        .unwrap();
        let x2 = wave(5).slice(ndarray::s![.., ..2]).to_owned();
        assert!(l.denoise(&other, x2.view()).is_err());
    }
}
