//! Edge extensions and the column-parallel driver shared by the temporal filters.

use ndarray::{Array2, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Result, invalid};
use crate::validate::check_matrix;

/// Checks a frame rate: finite and > 0.
pub(crate) fn check_fps(fps: f64) -> Result<()> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(invalid("fps", format!("must be finite and > 0, got {fps}")));
    }
    Ok(())
}

/// The odd extension of `x` by `n` samples at each end (`scipy.signal.odd_ext`): the signal
/// is continued by its point reflection about each end sample, `2 x[0] - x[n..1]` before and
/// `2 x[N-1] - x[N-2..N-1-n]` after. Needs `n < x.len()`.
///
/// # Example
/// ```
/// let e = gkpca::temporal::padding::odd_ext(&[1.0, 2.0, 4.0], 2).unwrap();
/// assert_eq!(e, vec![-2.0, 0.0, 1.0, 2.0, 4.0, 6.0, 7.0]);
/// ```
pub fn odd_ext(x: &[f64], n: usize) -> Result<Vec<f64>> {
    let len = x.len();
    if n >= len {
        return Err(invalid(
            "x",
            format!("odd extension by {n} samples needs more than {n} frames, got {len}"),
        ));
    }
    let mut out = Vec::with_capacity(len + 2 * n);
    let (first, last) = (x[0], x[len - 1]);
    out.extend((1..=n).rev().map(|i| 2.0 * first - x[i]));
    out.extend_from_slice(x);
    out.extend((1..=n).map(|i| 2.0 * last - x[len - 1 - i]));
    Ok(out)
}

/// The index `i` (any integer) mapped into `0..n` by half-sample symmetric reflection,
/// `d c b a | a b c d | d c b a`, repeated as often as needed (`scipy.ndimage` mode
/// "reflect").
///
/// # Example
/// ```
/// use gkpca::temporal::padding::reflect_index;
/// assert_eq!(reflect_index(-1, 4), 0);
/// assert_eq!(reflect_index(4, 4), 3);
/// assert_eq!(reflect_index(9, 4), 1);
/// ```
pub fn reflect_index(i: i64, n: usize) -> usize {
    let n = n as i64;
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m >= n { period - 1 - m } else { m }) as usize
}

/// Checks `x` (non-empty, finite) and applies `f(column, out)` to every column in parallel,
/// returning the frames × dims result. `f` receives the column as a contiguous slice and
/// writes its result (same length) into `out`.
pub(crate) fn map_columns<F>(
    what: &'static str,
    x: ArrayView2<'_, f64>,
    f: F,
) -> Result<Array2<f64>>
where
    F: Fn(usize, &[f64], &mut [f64]) -> Result<()> + Sync,
{
    check_matrix(what, x)?;
    let (n, d) = x.dim();
    // Columns as contiguous rows of the transpose.
    let xt = x.t().as_standard_layout().into_owned();
    let mut out_t = Array2::<f64>::zeros((d, n));
    out_t
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .zip(xt.axis_iter(Axis(0)).into_par_iter())
        .enumerate()
        .try_for_each(|(j, (mut o, c))| {
            let c = c.as_slice().expect("standard layout row");
            let o = o.as_slice_mut().expect("standard layout row");
            f(j, c, o)
        })?;
    Ok(out_t.t().as_standard_layout().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_ext_too_short_is_an_error() {
        assert!(odd_ext(&[1.0, 2.0], 2).is_err());
        assert!(odd_ext(&[1.0, 2.0, 3.0], 2).is_ok());
    }

    #[test]
    fn reflect_index_covers_long_extensions() {
        let n = 3;
        let got: Vec<usize> = (-7..10).map(|i| reflect_index(i, n)).collect();
        // index -7 .. 9 over a b c: (a | a b c c b a) | a b c | c b a a b c c
        let want = vec![0, 0, 1, 2, 2, 1, 0, 0, 1, 2, 2, 1, 0, 0, 1, 2, 2];
        assert_eq!(got, want);
        assert_eq!(reflect_index(0, 1), 0);
        assert_eq!(reflect_index(-5, 1), 0);
    }
}
