//! Input checks shared by every entry point: shapes, emptiness and finiteness.

use ndarray::ArrayView2;

use crate::error::{GkpcaError, Result};

/// Checks that `x` has at least one row and one column and holds only finite values.
///
/// The error names the array, and for a non-finite value its row and column.
///
/// # Example
/// ```
/// use ndarray::array;
/// let x = array![[1.0, f64::NAN]];
/// let err = gkpca::validate::check_matrix("x", x.view()).unwrap_err();
/// assert!(err.to_string().contains("row 0, column 1"));
/// ```
pub fn check_matrix(what: &'static str, x: ArrayView2<'_, f64>) -> Result<()> {
    if x.nrows() == 0 {
        return Err(GkpcaError::Empty {
            what,
            reason: "at least one row (pose) is required".into(),
        });
    }
    if x.ncols() == 0 {
        return Err(GkpcaError::Empty {
            what,
            reason: "at least one column (feature) is required".into(),
        });
    }
    for (row, r) in x.rows().into_iter().enumerate() {
        if let Some((col, &value)) = r.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(GkpcaError::NonFinite {
                what,
                row,
                col,
                value,
            });
        }
    }
    Ok(())
}

/// Checks `x` like [`check_matrix`] and that it has `n_features` columns.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let x = Array2::<f64>::zeros((3, 4));
/// assert!(gkpca::validate::check_features("x", x.view(), 5).is_err());
/// assert!(gkpca::validate::check_features("x", x.view(), 4).is_ok());
/// ```
pub fn check_features(what: &'static str, x: ArrayView2<'_, f64>, n_features: usize) -> Result<()> {
    if x.ncols() != n_features {
        return Err(GkpcaError::ShapeMismatch {
            what,
            expected: format!("(n, {n_features}), the feature count seen in fit"),
            got: format!("({}, {})", x.nrows(), x.ncols()),
        });
    }
    check_matrix(what, x)
}

/// Checks that the squared norms of `x`'s rows are finite (they overflow for values beyond
/// about 1e154), so that kernel distances are defined.
///
/// # Example
/// ```
/// use ndarray::array;
/// assert!(gkpca::validate::check_sq_norms("x", array![1.0, 4.0].view()).is_ok());
/// assert!(gkpca::validate::check_sq_norms("x", array![1.0, f64::INFINITY].view()).is_err());
/// ```
pub fn check_sq_norms(what: &'static str, sq: ndarray::ArrayView1<'_, f64>) -> Result<()> {
    match sq.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(crate::GkpcaError::InvalidParameter {
            name: what,
            reason: format!(
                "row {i} is too large: its squared norm overflows (values beyond about 1e154); \
                 rescale the data"
            ),
        }),
    }
}
