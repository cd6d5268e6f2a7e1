//! Savitzky–Golay smoothing, as `scipy.signal.savgol_filter(x, window_length, polyorder,
//! axis=0)` with its default `mode="interp"`.
//!
//! Every frame at least `window_length // 2` frames from both ends gets the value at the
//! window's centre of the least-squares polynomial of degree `polyorder` fitted to the
//! `window_length` frames around it (a fixed convolution). The first and last
//! `window_length // 2` frames get the values of the polynomial fitted to the first, or last,
//! `window_length` frames (scipy's `_fit_edges_polyfit`): no padding.
//!
//! The weights are rows of the window's hat matrix `Q Qᵀ`, with `Q` an orthonormal basis
//! (modified Gram–Schmidt, applied twice) of the polynomials on the window's positions scaled
//! to `[-1, 1]`: well conditioned for any practical window and order.

use ndarray::{Array2, ArrayView2};

use super::padding::map_columns;
use crate::error::{Result, invalid};

/// The hat matrix (W × W, row-major) of the least-squares polynomial fit of degree `p` on
/// `w` equally spaced positions.
fn hat_matrix(w: usize, p: usize) -> Vec<f64> {
    let h = (w / 2).max(1) as f64;
    let c = (w - 1) as f64 / 2.0;
    let t: Vec<f64> = (0..w).map(|i| (i as f64 - c) / h).collect();
    let m = p + 1;
    // Columns of Q, each of length w.
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(m);
    for j in 0..m {
        let mut v: Vec<f64> = t.iter().map(|&ti| ti.powi(j as i32)).collect();
        for _ in 0..2 {
            for qk in &q {
                let d: f64 = qk.iter().zip(&v).map(|(a, b)| a * b).sum();
                for (vi, qi) in v.iter_mut().zip(qk) {
                    *vi -= d * qi;
                }
            }
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        for vi in v.iter_mut() {
            *vi /= norm;
        }
        q.push(v);
    }
    let mut hat = vec![0.0; w * w];
    for i in 0..w {
        for k in 0..w {
            hat[i * w + k] = q.iter().map(|col| col[i] * col[k]).sum();
        }
    }
    hat
}

/// Checks the window and order against scipy's rules (odd windows only).
fn check(window_length: usize, polyorder: usize, n_frames: usize) -> Result<()> {
    if window_length == 0 || window_length.is_multiple_of(2) {
        return Err(invalid(
            "window_length",
            format!("must be a positive odd integer, got {window_length}"),
        ));
    }
    if polyorder >= window_length {
        return Err(invalid(
            "polyorder",
            format!("must be less than window_length ({window_length}), got {polyorder}"),
        ));
    }
    if window_length > n_frames {
        return Err(invalid(
            "window_length",
            format!(
                "must not exceed the number of frames ({n_frames}) in mode \"interp\", got \
                 {window_length}"
            ),
        ));
    }
    Ok(())
}

/// Savitzky–Golay smoothing of every column of `x` (frames × dims) with an odd
/// `window_length` and a polynomial of degree `polyorder < window_length`; equal to
/// `scipy.signal.savgol_filter(x, window_length, polyorder, axis=0)` (mode "interp").
///
/// Polynomials of degree up to `polyorder` pass unchanged (up to rounding).
///
/// # Example
/// ```
/// use ndarray::Array2;
/// // A cubic passes a cubic Savitzky–Golay filter unchanged, edges included.
/// let x = Array2::from_shape_fn((30, 1), |(i, _)| {
///     let t = i as f64 / 10.0;
///     1.0 - t + 0.5 * t * t * t
/// });
/// let y = gkpca::temporal::savgol(x.view(), 9, 3)?;
/// assert!((&y - &x).iter().all(|d| d.abs() < 1e-10));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn savgol(
    x: ArrayView2<'_, f64>,
    window_length: usize,
    polyorder: usize,
) -> Result<Array2<f64>> {
    crate::validate::check_matrix("X", x)?;
    let n = x.nrows();
    check(window_length, polyorder, n)?;
    let w = window_length;
    let half = w / 2;
    let hat = hat_matrix(w, polyorder);
    let centre = &hat[half * w..(half + 1) * w];
    map_columns("X", x, |_, c, o| {
        for (i, oi) in o.iter_mut().enumerate().take(n - half).skip(half) {
            *oi = centre
                .iter()
                .zip(&c[i - half..i - half + w])
                .map(|(a, b)| a * b)
                .sum();
        }
        for j in 0..half {
            let row = &hat[j * w..(j + 1) * w];
            o[j] = row.iter().zip(&c[..w]).map(|(a, b)| a * b).sum();
            let r = w - half + j;
            let row = &hat[r * w..(r + 1) * w];
            o[n - half + j] = row.iter().zip(&c[n - w..]).map(|(a, b)| a * b).sum();
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classic_five_point_quadratic_weights() {
        // The textbook 5-point quadratic smoother: (-3, 12, 17, 12, -3) / 35.
        let hat = hat_matrix(5, 2);
        let want = [-3.0, 12.0, 17.0, 12.0, -3.0].map(|v| v / 35.0);
        for (g, w) in hat[10..15].iter().zip(want) {
            assert!((g - w).abs() < 1e-15, "{g} vs {w}");
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        let x = Array2::<f64>::zeros((10, 2));
        assert!(savgol(x.view(), 4, 2).is_err());
        assert!(savgol(x.view(), 5, 5).is_err());
        assert!(savgol(x.view(), 11, 3).is_err());
        assert!(savgol(x.view(), 1, 0).is_ok());
    }
}
