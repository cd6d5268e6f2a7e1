//! The coordinates β of a model's basis frames on its principal axes and their feature-space
//! residuals ([`BasisCoordinates`]): what the Kwok–Tsang neighbour search (and start) and the
//! learned pre-image need. Because the projection is an orthogonal projection onto an affine
//! subspace, `|PΦ(x) - Φ(b_i)|² = |β(x) - β(b_i)|² + |Φ(b_i) - PΦ(b_i)|²`, so a neighbour
//! search costs `M·k` per pose instead of `M²`.

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, s};
use rayon::prelude::*;

use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, Kernel, TILE};
use crate::parallel::concat;
use crate::preimage::common::{Projector, feature_residual, resolve_k};

/// Coordinates β of the basis frames on the first `k` axes and their feature-space residuals
/// `|Φ(b_i) - PΦ(b_i)|²` (see the module documentation).
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
/// use gkpca::preimage::BasisCoordinates;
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
    pub fn compute<P: Projector + ?Sized>(model: &P, n_components: Option<usize>) -> Result<Self> {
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
                            feature_residual(kxx, kr, g, psq)
                        })
                        .collect();
                (beta, res)
            })
            .collect();
        let beta = concat(parts.iter().map(|p| p.0.view()), k);
        let residual: Array1<f64> = parts.into_iter().flat_map(|p| p.1).collect();
        let beta_sq = kernel::row_sq_norms(beta.view());
        Ok(BasisCoordinates {
            beta,
            beta_sq,
            residual,
        })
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

    /// `given` when it was computed from `model` with `n_components` axes (when given), or
    /// coordinates computed now: the one way every pre-image gets its coordinates.
    ///
    /// # Errors
    /// Coordinates of another model or with another number of axes; as
    /// [`BasisCoordinates::compute`].
    pub(crate) fn for_model<'a, P: Projector + ?Sized>(
        model: &P,
        given: Option<&'a BasisCoordinates>,
        n_components: Option<usize>,
    ) -> Result<std::borrow::Cow<'a, BasisCoordinates>> {
        let Some(c) = given else {
            return Ok(std::borrow::Cow::Owned(Self::compute(model, n_components)?));
        };
        if c.beta.nrows() != model.basis().nrows() || c.n_components() > model.max_components() {
            return Err(GkpcaError::ShapeMismatch {
                what: "basis coordinates",
                expected: format!(
                    "({}, k ≤ {}), computed from this model",
                    model.basis().nrows(),
                    model.max_components()
                ),
                got: format!("{:?}", c.beta.shape()),
            });
        }
        if n_components.is_some_and(|k| k != c.n_components()) {
            return Err(invalid(
                "n_components",
                format!(
                    "the basis coordinates use {} axes, got {n_components:?}",
                    c.n_components()
                ),
            ));
        }
        Ok(std::borrow::Cow::Borrowed(c))
    }
}
