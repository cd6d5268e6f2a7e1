//! Gaussian smoothing, as `scipy.ndimage.gaussian_filter1d(x, sigma, axis=0)`: mode
//! "reflect" (`d c b a | a b c d | d c b a`, repeated for kernels longer than the signal),
//! `truncate = 4.0`, so the kernel radius is `int(4 sigma + 0.5)` and its weights
//! `exp(-i² / 2 sigma²)` normalised to sum 1.

use ndarray::{Array2, ArrayView2};

use super::padding::{map_columns, reflect_index};
use crate::error::{Result, invalid};

/// The largest kernel radius accepted (frames), to keep a typo from allocating gigabytes.
pub const MAX_RADIUS: usize = 1 << 20;

/// The normalised Gaussian weights for offsets `-radius..=radius` (scipy's
/// `_gaussian_kernel1d` with order 0).
///
/// # Example
/// ```
/// let w = gkpca::temporal::gaussian::kernel(1.0)?;
/// assert_eq!(w.len(), 9); // radius int(4 * 1 + 0.5) = 4
/// assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn kernel(sigma: f64) -> Result<Vec<f64>> {
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(invalid(
            "sigma",
            format!("must be finite and > 0 (frames), got {sigma}"),
        ));
    }
    let r = (4.0 * sigma + 0.5).floor();
    if r > MAX_RADIUS as f64 {
        return Err(invalid(
            "sigma",
            format!("gives a kernel radius of {r} frames, above the limit {MAX_RADIUS}"),
        ));
    }
    let radius = r as i64;
    let c = -0.5 / (sigma * sigma);
    let mut w: Vec<f64> = (-radius..=radius)
        .map(|i| {
            let x = i as f64;
            (c * x * x).exp()
        })
        .collect();
    let s: f64 = w.iter().sum();
    for v in w.iter_mut() {
        *v /= s;
    }
    Ok(w)
}

/// Gaussian smoothing of every column of `x` (frames × dims) with standard deviation `sigma`
/// in frames; equal to `scipy.ndimage.gaussian_filter1d(x, sigma, axis=0)`.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let x = Array2::from_elem((5, 2), 3.0);
/// let y = gkpca::temporal::gaussian(x.view(), 2.0)?;
/// assert!(y.iter().all(|v| (v - 3.0).abs() < 1e-14));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn gaussian(x: ArrayView2<'_, f64>, sigma: f64) -> Result<Array2<f64>> {
    let w = kernel(sigma)?;
    let radius = (w.len() / 2) as i64;
    let n = x.nrows();
    map_columns("X", x, |_, c, o| {
        for (i, oi) in o.iter_mut().enumerate() {
            let i = i as i64;
            let mut acc = 0.0;
            if i >= radius && i + radius < n as i64 {
                let start = (i - radius) as usize;
                for (wk, v) in w.iter().zip(&c[start..start + w.len()]) {
                    acc += wk * v;
                }
            } else {
                for (k, wk) in w.iter().enumerate() {
                    acc += wk * c[reflect_index(i - radius + k as i64, n)];
                }
            }
            *oi = acc;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_sigma_is_an_error() {
        assert!(kernel(0.0).is_err());
        assert!(kernel(-1.0).is_err());
        assert!(kernel(f64::INFINITY).is_err());
        assert!(kernel(1e9).is_err());
    }

    #[test]
    fn kernel_is_symmetric() {
        let w = kernel(2.3).unwrap();
        for (a, b) in w.iter().zip(w.iter().rev()) {
            assert_eq!(a, b);
        }
    }
}
