//! Linear PCA, the baseline de-noiser: centre, keep the top-k axes of the covariance, project,
//! reconstruct.

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};

use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::{Result, invalid};
use crate::validate::{check_features, check_matrix};

/// A fitted linear PCA model.
///
/// # Example
/// ```
/// use gkpca::Pca;
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1], [3.0, 2.9]];
/// let p = Pca::fit(x.view(), 1).unwrap();
/// let z = p.denoise(x.view()).unwrap();
/// assert_eq!(z.shape(), x.shape());
/// ```
#[derive(Debug, Clone)]
pub struct Pca {
    mean: Array1<f64>,
    components: Array2<f64>,
    explained_variance: Array1<f64>,
}

impl Pca {
    /// Fits PCA with `n_components` axes (1 ≤ k ≤ min(N, d)) on the rows of `x`.
    ///
    /// The axes are the top eigenvectors of the `d × d` covariance (divided by `N - 1`, or by 1
    /// when N = 1), each with its largest-magnitude entry positive. With fewer poses than
    /// features (N < d, e.g. long temporal windows) they come from the `N × N` Gram matrix
    /// of the centred poses instead (the same axes, `v = Xcᵀ u / |Xcᵀ u|`), so the memory is
    /// `N²`, not `d²`. Axes without variance (below `1e-10` of the largest, as in kernel PCA)
    /// are not kept, so the model may have fewer than `n_components` axes.
    ///
    /// # Errors
    /// `n_components` out of range; data without variance (constant rows, or a single row);
    /// a `min(N, d)²` matrix that does not fit in the memory available ([`crate::memory`]).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// assert!(gkpca::Pca::fit(array![[1.0, 2.0]].view(), 3).is_err());
    /// // constant data have no principal axis
    /// assert!(gkpca::Pca::fit(array![[1.0, 2.0], [1.0, 2.0]].view(), 1).is_err());
    /// ```
    pub fn fit(x: ArrayView2<'_, f64>, n_components: usize) -> Result<Self> {
        check_matrix("x", x)?;
        let (n, d) = x.dim();
        let kmax = n.min(d);
        if n_components < 1 || n_components > kmax {
            return Err(invalid(
                "n_components",
                format!(
                    "must be in 1..={kmax} (min of poses {n} and features {d}), got {n_components}"
                ),
            ));
        }
        let gram = n < d;
        let m = kmax;
        crate::memory::check(
            "x",
            &format!(
                "PCA of {n} poses of {d} values (the {m} x {m} {} and its eigen-solve)",
                if gram { "Gram matrix" } else { "covariance" }
            ),
            crate::memory::f64s(m, m, 3.0),
            "use fewer poses, a shorter window or fewer values per pose",
        )?;
        let mean = x.mean_axis(Axis(0)).expect("non-empty");
        let xc = &x - &mean;
        let denom = if n > 1 { (n - 1) as f64 } else { 1.0 };
        let (vals, components) = if gram {
            let g = xc.dot(&xc.t()) / denom;
            let g = (&g + &g.t()) * 0.5;
            let (vals, u) = top_eigenpairs(g.view(), n_components, EigenSolver::Dense)?;
            // v_j = Xcᵀ u_j, normalised; sign: largest-magnitude entry positive
            let mut c = u.t().dot(&xc);
            for mut row in c.rows_mut() {
                let norm = row.dot(&row).sqrt();
                let big = row
                    .iter()
                    .cloned()
                    .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
                let s = if big < 0.0 { -1.0 } else { 1.0 };
                if norm > 0.0 {
                    row.mapv_inplace(|v| s * v / norm);
                }
            }
            (vals, c)
        } else {
            let cov = xc.t().dot(&xc) / denom;
            let cov = (&cov + &cov.t()) * 0.5;
            let (vals, vecs) = top_eigenpairs(cov.view(), n_components, EigenSolver::Dense)?;
            (vals, vecs.t().to_owned())
        };
        let lmax = vals.iter().cloned().fold(0.0f64, f64::max);
        let keep = vals
            .iter()
            .take_while(|&&v| v > crate::kpca::EIGEN_RTOL * lmax && v > 0.0)
            .count();
        if keep == 0 {
            return Err(invalid(
                "x",
                format!(
                    "PCA keeps no axis: the {n} poses have no variance (a single pose, or every \
                     pose the same)"
                ),
            ));
        }
        Ok(Pca {
            mean,
            components: components.slice(ndarray::s![..keep, ..]).to_owned(),
            explained_variance: vals.slice(ndarray::s![..keep]).mapv(|v| v.max(0.0)),
        })
    }

    /// Rebuilds a model from its arrays (mean `d`, components `k × d`, variances `k`).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::from_parts(array![0.0, 0.0], array![[1.0, 0.0]], array![2.0]).unwrap();
    /// assert_eq!(p.n_components(), 1);
    /// ```
    pub fn from_parts(
        mean: Array1<f64>,
        components: Array2<f64>,
        explained_variance: Array1<f64>,
    ) -> Result<Self> {
        check_matrix("components", components.view())?;
        if components.ncols() != mean.len() || explained_variance.len() != components.nrows() {
            return Err(crate::GkpcaError::ShapeMismatch {
                what: "pca model",
                expected: format!(
                    "mean (d,), components (k, d), variances (k,) with d = {}",
                    mean.len()
                ),
                got: format!(
                    "components {:?}, variances {:?}",
                    components.shape(),
                    explained_variance.shape()
                ),
            });
        }
        if !mean
            .iter()
            .chain(explained_variance.iter())
            .all(|v| v.is_finite())
        {
            return Err(crate::GkpcaError::Format(
                "PCA arrays hold non-finite values".into(),
            ));
        }
        Ok(Pca {
            mean,
            components,
            explained_variance,
        })
    }

    /// The training mean.
    pub fn mean(&self) -> ArrayView1<'_, f64> {
        self.mean.view()
    }
    /// The principal axes, `k × d`, orthonormal rows.
    pub fn components(&self) -> ArrayView2<'_, f64> {
        self.components.view()
    }
    /// The variance along each axis.
    pub fn explained_variance(&self) -> ArrayView1<'_, f64> {
        self.explained_variance.view()
    }
    /// Number of axes.
    pub fn n_components(&self) -> usize {
        self.components.nrows()
    }

    /// Coordinates `(x - mean) Cᵀ` on the axes.
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [2.0, 0.0]];
    /// let p = gkpca::Pca::fit(x.view(), 1).unwrap();
    /// let t = p.transform(x.view()).unwrap();
    /// assert!((t[[0, 0]].abs() - 1.0).abs() < 1e-12);
    /// ```
    pub fn transform(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        check_features("x", x, self.mean.len())?;
        Ok((&x - &self.mean).dot(&self.components.t()))
    }

    /// Reconstruction `mean + (x - mean) Cᵀ C`.
    pub fn denoise(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        let t = self.transform(x)?;
        Ok(t.dot(&self.components) + &self.mean)
    }
}
