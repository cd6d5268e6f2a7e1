//! Temporal windows: a model fitted on runs of `w` consecutive frames de-noises every such
//! run of a motion and averages each frame's copies ([`denoise_windowed`]), Python's
//! `gkpca._windows` through `_core` (the engine owns the windowing; Python checks arguments
//! only).

use ndarray::{Array2, ArrayView2};

use crate::error::{GkpcaError, Result};
use crate::preimage::Denoised;

/// Windows de-noised per call of the sample de-noiser in [`denoise_windowed`] (Python's
/// `gkpca._windows.WINDOW_CHUNK`; a multiple of the engine's batch of 128 rows).
pub const WINDOW_CHUNK: usize = 4096;

/// De-noises the motion `x` (`n × d`) window by window: the `n - w + 1` runs of `w`
/// consecutive frames, each flattened frame by frame into `w·d` values, are passed to
/// `denoise_rows` in chunks of at most `chunk` windows, and every output frame is the mean
/// of its de-noised copies, summed in window order — Python's
/// `gkpca._windows.denoise_windowed`, bit for bit. With `w = 1` it is `denoise_rows(x)`.
/// The diagnostics are those of every window, in order.
///
/// # Errors
/// `window` or `chunk` 0, fewer frames than `window`, or an error of `denoise_rows`.
///
/// # Example
/// ```
/// use gkpca::model::denoise_windowed;
/// use gkpca::Denoised;
/// use ndarray::array;
/// let x = array![[0.0, 1.0], [2.0, 3.0], [4.0, 5.0], [6.0, 7.0]];
/// let same = |w: ndarray::ArrayView2<'_, f64>| -> gkpca::Result<Denoised> {
///     let n = w.nrows();
///     Ok(Denoised { poses: w.to_owned(), n_iter: vec![0; n], converged: vec![true; n],
///         restarted: vec![false; n], flagged: vec![false; n], feature_distance: vec![0.0; n] })
/// };
/// let z = denoise_windowed(x.view(), 3, 1, same).unwrap();
/// assert_eq!(z.poses, x); // an undisturbed motion comes back exactly
/// assert_eq!(z.n_iter.len(), 2); // one diagnostic per window
/// ```
pub fn denoise_windowed<F>(
    x: ArrayView2<'_, f64>,
    window: usize,
    chunk: usize,
    mut denoise_rows: F,
) -> Result<Denoised>
where
    F: FnMut(ArrayView2<'_, f64>) -> Result<Denoised>,
{
    let (n, d) = x.dim();
    check_window(n, window)?;
    if chunk == 0 {
        return Err(GkpcaError::InvalidParameter {
            name: "chunk",
            reason: "must be >= 1, got 0".into(),
        });
    }
    if window == 1 {
        return denoise_rows(x);
    }
    let n_windows = n - window + 1;
    let mut out = Array2::<f64>::zeros((n, d));
    let mut diag = Denoised::with_capacity(n_windows, d);
    let mut s0 = 0;
    while s0 < n_windows {
        let s1 = n_windows.min(s0 + chunk);
        let m = s1 - s0;
        let w = stack_windows(x.slice(ndarray::s![s0..s1 + window - 1, ..]), window)?;
        let z = denoise_rows(w.view())?;
        if z.poses.dim() != (m, window * d) {
            return Err(GkpcaError::ShapeMismatch {
                what: "de-noised windows",
                expected: format!("({m}, {})", window * d),
                got: format!("{:?}", z.poses.shape()),
            });
        }
        // offsets from the last to the first: every frame sums its windows in window order
        for j in (0..window).rev() {
            let mut dst = out.slice_mut(ndarray::s![s0 + j..s1 + j, ..]);
            dst += &z.poses.slice(ndarray::s![.., j * d..(j + 1) * d]);
        }
        diag.extend_diagnostics(z);
        s0 = s1;
    }
    for (mut row, count) in out.rows_mut().into_iter().zip(window_counts(n, window)?) {
        row.mapv_inplace(|v| v / count);
    }
    diag.poses = out;
    Ok(diag)
}

/// The `n - w + 1` windows of `w` consecutive frames of `x` (`n × d`), one per row (`w·d`
/// values, frame by frame).
///
/// # Errors
/// `window` 0 or more than the frames of `x`.
///
/// # Example
/// ```
/// use ndarray::array;
/// let w = gkpca::model::stack_windows(array![[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]].view(), 2);
/// assert_eq!(w.unwrap(), array![[0.0, 1.0, 2.0, 3.0], [2.0, 3.0, 4.0, 5.0]]);
/// ```
pub fn stack_windows(x: ArrayView2<'_, f64>, window: usize) -> Result<Array2<f64>> {
    let (n, d) = x.dim();
    check_window(n, window)?;
    let m = n - window + 1;
    let mut w = Array2::<f64>::zeros((m, window * d));
    for i in 0..m {
        let mut row = w.row_mut(i);
        for j in 0..window {
            row.slice_mut(ndarray::s![j * d..(j + 1) * d])
                .assign(&x.row(i + j));
        }
    }
    Ok(w)
}

/// How many of the `n - w + 1` windows of `w` frames contain each of the `n` frames.
///
/// # Errors
/// `window` 0 or more than `n`.
///
/// # Example
/// ```
/// assert_eq!(gkpca::model::window_counts(5, 3).unwrap(), vec![1.0, 2.0, 3.0, 2.0, 1.0]);
/// ```
pub fn window_counts(n: usize, window: usize) -> Result<Vec<f64>> {
    check_window(n, window)?;
    let last = n - window;
    Ok((0..n)
        .map(|t| (t.min(last) - t.saturating_sub(window - 1) + 1) as f64)
        .collect())
}

fn check_window(n: usize, window: usize) -> Result<()> {
    if window == 0 {
        return Err(GkpcaError::InvalidParameter {
            name: "window",
            reason: "must be >= 1, got 0".into(),
        });
    }
    if n < window {
        return Err(GkpcaError::InvalidParameter {
            name: "window",
            reason: format!(
                "x has {n} frames, fewer than window={window}; a motion needs at least window \
                 frames"
            ),
        });
    }
    Ok(())
}
