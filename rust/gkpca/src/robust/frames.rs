//! Along frames: the temporal fill across a gap, runs of missing frames, the offset correction
//! that joins a model fill to the observed motion at both ends of a gap, windows of frames
//! and the robust losses.

use ndarray::{Array1, Array2, ArrayView2};

/// The robust loss of the reweighting.
///
/// # Example
/// ```
/// use gkpca::robust::Loss;
/// assert_eq!(Loss::parse("tukey").unwrap(), Loss::Tukey);
/// assert!((Loss::Huber.weight(0.5, 1.0) - 1.0).abs() < 1e-12);
/// assert_eq!(Loss::Tukey.weight(2.0, 1.0), 0.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Loss {
    /// Huber: weight `min(1, c / u)`; large residuals keep a small weight.
    Huber,
    /// Tukey's biweight: `(1 - (u/c)²)²` below `c`, 0 above (outliers are dropped).
    Tukey,
}

impl Loss {
    /// Parses "huber" or "tukey".
    pub fn parse(name: &str) -> crate::Result<Self> {
        match name {
            "huber" => Ok(Loss::Huber),
            "tukey" => Ok(Loss::Tukey),
            other => Err(crate::error::invalid(
                "loss",
                format!("unknown loss {other:?}; expected \"huber\" or \"tukey\""),
            )),
        }
    }

    /// The IRLS weight of a residual `u` (in noise stds) at threshold `c > 0`, in `[0, 1]`.
    pub fn weight(self, u: f64, c: f64) -> f64 {
        if !u.is_finite() {
            return 0.0;
        }
        let u = u.abs();
        match self {
            Loss::Huber => {
                if u <= c {
                    1.0
                } else {
                    c / u
                }
            }
            Loss::Tukey => {
                if u >= c {
                    0.0
                } else {
                    let r = u / c;
                    (1.0 - r * r) * (1.0 - r * r)
                }
            }
        }
    }
}

/// Runs `[start, end)` of `true` in a column of flags.
pub(crate) fn runs(flags: impl Iterator<Item = bool>) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    let mut n = 0;
    for (i, f) in flags.enumerate() {
        n = i + 1;
        match (f, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, n));
    }
    out
}

/// Linear interpolation along frames across every run of `missing` in each column of `x`,
/// constant beyond the first and last observed frames; a column with nothing observed takes
/// `fallback[j]`.
pub(crate) fn interpolate(
    x: ArrayView2<'_, f64>,
    missing: &Array2<bool>,
    fallback: &[f64],
) -> Array2<f64> {
    let (n, d) = x.dim();
    let mut out = x.to_owned();
    for j in 0..d {
        let col = missing.column(j);
        if col.iter().all(|&m| m) {
            out.column_mut(j).fill(fallback[j]);
            continue;
        }
        for (s, e) in runs(col.iter().copied()) {
            let left = (s > 0).then(|| x[[s - 1, j]]);
            let right = (e < n).then(|| x[[e, j]]);
            for t in s..e {
                out[[t, j]] = ramp(left, right, t - s, e - s).unwrap_or(fallback[j]);
            }
        }
    }
    out
}

/// The mean of `value(t)` over the frames `t` of `frames` where it is `Some`, summed in frame
/// order; `None` when there is none (a gap side's mean offset, [`join_offsets`]).
pub(crate) fn side_mean(
    frames: std::ops::Range<usize>,
    value: impl Fn(usize) -> Option<f64>,
) -> Option<f64> {
    let (mut sum, mut cnt) = (0.0, 0usize);
    for v in frames.filter_map(value) {
        sum += v;
        cnt += 1;
    }
    (cnt > 0).then(|| sum / cnt as f64)
}

/// The value at frame `i` (from 0) of a run of `len` frames, ramped linearly from `before`
/// (the value one frame before the run) to `after` (one frame after):
/// `before + (i + 1) / (len + 1) · (after - before)`; the one side's value when the other is
/// `None`, and `None` without either. The linear fill ([`interpolate`]) and the offset joins
/// ([`join_offsets`], the segment fill) share it.
pub(crate) fn ramp(before: Option<f64>, after: Option<f64>, i: usize, len: usize) -> Option<f64> {
    match (before, after) {
        (Some(p), Some(q)) => {
            let f = (i + 1) as f64 / (len + 1) as f64;
            Some(p + f * (q - p))
        }
        (Some(p), None) => Some(p),
        (None, Some(q)) => Some(q),
        (None, None) => None,
    }
}

/// `missing` widened by `margin` frames on both sides of each run, per column.
pub(crate) fn dilate(missing: &Array2<bool>, margin: usize) -> Array2<bool> {
    let (n, d) = missing.dim();
    let mut out = missing.clone();
    if margin == 0 {
        return out;
    }
    for j in 0..d {
        for (s, e) in runs(missing.column(j).iter().copied()) {
            for t in s.saturating_sub(margin)..(e + margin).min(n) {
                out[[t, j]] = true;
            }
        }
    }
    out
}

/// Joins a model fill `z` to the observed motion `x`: for every run of `est` in a column (the
/// coordinates estimated by the model), the offsets `x - z` on its observed frames (`!missing`)
/// before and after the gap are averaged per side and ramped linearly across the run, then
/// added to `z` on the `missing` frames. Runs with no observed frame keep `z`.
pub(crate) fn join_offsets(
    x: ArrayView2<'_, f64>,
    z: &Array2<f64>,
    missing: &Array2<bool>,
    est: &Array2<bool>,
) -> Array2<f64> {
    let (_, d) = x.dim();
    let mut out = z.clone();
    for j in 0..d {
        for (s, e) in runs(est.column(j).iter().copied()) {
            let mut first_miss = None;
            let mut last_miss = None;
            for t in s..e {
                if missing[[t, j]] {
                    first_miss.get_or_insert(t);
                    last_miss = Some(t);
                }
            }
            let (Some(a), Some(b)) = (first_miss, last_miss) else {
                continue;
            };
            let offset = |t: usize| (!missing[[t, j]]).then(|| x[[t, j]] - z[[t, j]]);
            let before = side_mean(s..a, offset);
            let after = side_mean(b + 1..e, offset);
            for t in a..=b {
                if missing[[t, j]] {
                    out[[t, j]] += ramp(before, after, t - a, b + 1 - a).unwrap_or(0.0);
                }
            }
        }
    }
    out
}

/// `x` with the estimate `z` on the masked values, joined at the gaps' ends
/// ([`join_offsets`] over `margin` observed frames on each side, at least 1).
pub(crate) fn joined(
    x: ArrayView2<'_, f64>,
    z: &Array2<f64>,
    mask: &Array2<bool>,
    margin: usize,
) -> Array2<f64> {
    let est = dilate(mask, margin.max(1));
    let j = join_offsets(x, z, mask, &est);
    let mut out = x.to_owned();
    for ((t, c), v) in out.indexed_iter_mut() {
        if mask[[t, c]] {
            *v = j[[t, c]];
        }
    }
    out
}

/// The median of `|e| / sqrt(Σ σ²)` for Gaussian noise `e` on a joint of 3 values
/// (`sqrt(median χ²₃ / 3)`).
pub(crate) const MEDIAN_RADIUS: f64 = 0.888;

/// The number of leading eigenvalues (sorted, non-negative) that reach `share` of their sum.
pub(crate) fn rank_for(vals: &Array1<f64>, share: f64) -> usize {
    let tot: f64 = vals.iter().map(|v| v.max(0.0)).sum();
    if tot <= 0.0 {
        return 1;
    }
    let mut acc = 0.0;
    for (i, v) in vals.iter().enumerate() {
        acc += v.max(0.0);
        if acc / tot >= share {
            return i + 1;
        }
    }
    vals.len()
}

/// The median of `v` (reordered), the mean of the middle two for an even count.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    let m = v.len();
    if m % 2 == 1 {
        v[m / 2]
    } else {
        0.5 * (v[m / 2 - 1] + v[m / 2])
    }
}

/// `sqrt(Σ σ_j²)` over `cols`, at least a tiny positive floor (a division guard).
pub(crate) fn group_radius(noise: &[f64], cols: std::ops::Range<usize>) -> f64 {
    let r = cols.map(|j| noise[j] * noise[j]).sum::<f64>().sqrt();
    if r.is_finite() && r > 1e-300 {
        r
    } else {
        1e-300
    }
}

/// The `n - w + 1` windows of `w` frames of `x`, frame by frame (as the Python windows).
pub(crate) fn stack<T: Copy + Default>(x: &Array2<T>, w: usize) -> Array2<T> {
    let (n, d) = x.dim();
    let m = n + 1 - w;
    let mut out = Array2::<T>::from_elem((m, w * d), T::default());
    for r in 0..m {
        for s in 0..w {
            for j in 0..d {
                out[[r, s * d + j]] = x[[r + s, j]];
            }
        }
    }
    out
}

/// Each frame the mean of its copies in the windows `z` (`(n - w + 1) × w·d`), summed in
/// window order.
pub(crate) fn fold(z: &Array2<f64>, n: usize, d: usize, w: usize) -> Array2<f64> {
    let mut out = Array2::<f64>::zeros((n, d));
    let mut cnt = vec![0.0f64; n];
    for r in 0..z.nrows() {
        for s in 0..w {
            cnt[r + s] += 1.0;
            for j in 0..d {
                out[[r + s, j]] += z[[r, s * d + j]];
            }
        }
    }
    for (t, c) in cnt.iter().enumerate() {
        if *c > 0.0 {
            out.row_mut(t).mapv_inplace(|v| v / c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn runs_find_every_run_including_the_ends() {
        let f = [true, false, true, true, false, true];
        assert_eq!(runs(f.iter().copied()), vec![(0, 1), (2, 4), (5, 6)]);
    }

    #[test]
    fn interpolation_is_linear_inside_and_constant_at_the_ends() {
        let x = array![[f64::NAN], [1.0], [f64::NAN], [f64::NAN], [4.0], [f64::NAN]];
        let m = x.mapv(|v| v.is_nan());
        let y = interpolate(x.view(), &m, &[0.0]);
        let want = [1.0, 1.0, 2.0, 3.0, 4.0, 4.0];
        for (a, b) in y.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{y:?}");
        }
    }

    #[test]
    fn offsets_join_the_fill_to_both_ends_of_a_gap() {
        // the fill is the truth shifted by 1 before and by 3 after: the join removes both
        let x = array![[0.0], [0.0], [f64::NAN], [f64::NAN], [0.0], [0.0]];
        let z = array![[1.0], [1.0], [2.0], [2.0], [3.0], [3.0]];
        let miss = x.mapv(|v| v.is_nan());
        let est = dilate(&miss, 2);
        let j = join_offsets(x.view(), &z, &miss, &est);
        assert!((j[[2, 0]] - (2.0 - (1.0 + 2.0 / 3.0))).abs() < 1e-12);
        assert!((j[[3, 0]] - (2.0 - (1.0 + 4.0 / 3.0))).abs() < 1e-12);
    }

    #[test]
    fn ramp_is_the_line_between_the_sides_or_the_one_side() {
        // the line through (-1, 2) and (len, -4): frame i of a run of 5 at 2 - (i + 1)
        for i in 0..5 {
            let want = 2.0 - (i + 1) as f64;
            assert!((ramp(Some(2.0), Some(-4.0), i, 5).unwrap() - want).abs() < 1e-12);
            assert_eq!(ramp(Some(2.0), None, i, 5), Some(2.0));
            assert_eq!(ramp(None, Some(-4.0), i, 5), Some(-4.0));
            assert_eq!(ramp(None, None, i, 5), None);
        }
        let v = [1.0, f64::NAN, 4.0, 7.0];
        let obs = |t: usize| (!v[t].is_nan()).then_some(v[t]);
        assert_eq!(side_mean(0..4, obs), Some(4.0));
        assert_eq!(side_mean(1..2, obs), None);
    }

    #[test]
    fn stack_and_fold_are_inverse_on_consistent_windows() {
        let x = Array2::from_shape_fn((7, 2), |(i, j)| (i * 3 + j) as f64);
        let w = stack(&x, 3);
        assert_eq!(w.dim(), (5, 6));
        assert_eq!(fold(&w, 7, 2, 3), x);
    }
}
