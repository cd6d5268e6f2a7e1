//! The per-coordinate noise level of a motion, from its high-frequency content.
//!
//! **Raw estimate per coordinate.** The 4th temporal difference `Δ⁴x` removes every cubic
//! trend and passes white noise with the gain `√C(8, 4) = √70`; smooth motion sampled at 30
//! to 120 fps leaves little in it. The noise std is the Gaussian-consistent median absolute
//! deviation of `Δ⁴x`, divided by `√70`. The median makes it robust to the few frames where
//! fast movement (a heel strike, a punch) leaks through the difference.
//!
//! **Pooling.** A robust scale of a few hundred frames is noisy: on a 135-frame clip the raw
//! estimates of coordinates that carry the same noise spread over ±35 %. So the raw
//! estimates are shrunk, on a log scale, toward their median, as much as their sampling
//! spread explains their spread (empirical Bayes): with `lⱼ = ln ŝⱼ`, `m = median(l)`, the
//! robust spread `S² = (1.4826 · MAD(l))²` and the sampling variance `v = 2.55 / (n − 4)`
//! of `ln ŝ` for white noise (measured by simulation; `n` frames), the weight is
//! `w = τ² / (τ² + v)` with `τ² = max(0, S² − v)` and the estimate `exp(m + w (lⱼ − m))`.
//! Equal noise on every coordinate gives `w ≈ 0` (every coordinate gets the common level,
//! within a few per cent); genuinely different levels give `w → 1` (each its own). The
//! shift is limited to `3 √v` (limited translation, Efron & Morris 1972): a coordinate whose
//! raw estimate is far from the others (ten times less noise, or only rounding error) is not
//! pulled to their level, it moves by at most `exp(3 √v)` (≈ 1.3 for 400 frames).
//! Coordinates with a raw estimate of 0 (constant or polynomial of degree ≤ 3) stay 0 and do
//! not take part; with fewer than 5 other coordinates the raw estimates are returned.
//!
//! Measured accuracy on the shared CMU and Bandai-Namco clips: `docs/temporal.md`.

use ndarray::{Array1, ArrayView2};
use rayon::prelude::*;

use crate::error::{Result, invalid};
use crate::temporal::padding::check_fps;
use crate::validate::check_matrix;

/// Order of the temporal difference.
pub const DIFF_ORDER: usize = 4;

/// `n · var(ln ŝ)` of the raw estimate for white Gaussian noise (simulation, 4000 columns at
/// n = 100, 400 and 2000 frames: 2.65, 2.49, 2.55).
pub const LOG_VAR_FACTOR: f64 = 2.55;

/// Limited translation: the pooling moves a log estimate by at most this many sampling
/// standard deviations `√v` (Efron & Morris, 1972).
pub const MAX_SHIFT_SD: f64 = 3.0;

/// Fewest coordinates with a positive raw estimate for the pooling step.
pub const MIN_POOLED: usize = 5;

/// Scale factor of the median absolute deviation for a Gaussian (1 / Φ⁻¹(3/4)).
const MAD_GAUSS: f64 = 1.482_602_218_505_602;

/// C(2m, m) for the difference order m: the white-noise variance gain of `Δᵐ`.
fn diff_gain(m: usize) -> f64 {
    (0..m).fold(1.0, |acc, i| acc * (2 * m - i) as f64 / (i + 1) as f64)
}

/// The median of `v` (reorders it); `v` must not be empty.
fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let mid = n / 2;
    let (lower, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    let m = *m;
    if !n.is_multiple_of(2) {
        m
    } else {
        let lo = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + m)
    }
}

/// The Gaussian-consistent MAD of `v` (reorders it).
fn mad(v: &mut [f64]) -> f64 {
    let med = median(v);
    for x in v.iter_mut() {
        *x = (*x - med).abs();
    }
    MAD_GAUSS * median(v)
}

/// The raw noise std of one signal: MAD of its `DIFF_ORDER`-th difference over `√70`.
fn raw_column(c: &[f64]) -> f64 {
    let mut d = c.to_vec();
    for _ in 0..DIFF_ORDER {
        for i in 0..d.len() - 1 {
            d[i] = d[i + 1] - d[i];
        }
        d.pop();
    }
    mad(&mut d) / diff_gain(DIFF_ORDER).sqrt()
}

/// The raw (unpooled) per-coordinate estimates of [`estimate_noise`].
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((50, 2), |(i, j)| (i * i * i) as f64 - 3.0 * i as f64 + j as f64);
/// let s = gkpca::noise::raw_noise(x.view())?;
/// assert_eq!(s.to_vec(), vec![0.0, 0.0]); // polynomials of degree <= 3 carry no noise
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn raw_noise(x: ArrayView2<'_, f64>) -> Result<Array1<f64>> {
    check_matrix("X", x)?;
    let min_frames = DIFF_ORDER + 4;
    if x.nrows() < min_frames {
        return Err(invalid(
            "X",
            format!(
                "estimating the noise needs at least {min_frames} frames, got {}",
                x.nrows()
            ),
        ));
    }
    let xt = x.t().as_standard_layout().into_owned();
    let cols: Vec<f64> = xt
        .axis_iter(ndarray::Axis(0))
        .into_par_iter()
        .map(|c| raw_column(c.as_slice().expect("standard layout row")))
        .collect();
    Ok(Array1::from(cols))
}

/// The noise std of every coordinate of the motion `x` (frames × dims, at least 8 frames):
/// the raw high-frequency estimates pooled by empirical Bayes shrinkage (module docs).
/// `fps` is checked but does not enter the estimate: the differences work in frames.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// // A smooth motion plus uniform pseudo-random noise of std 0.05 (a linear congruential
/// // generator, to stay deterministic without a dependency).
/// let mut state = 12345u64;
/// let x = Array2::from_shape_fn((400, 6), |(i, j)| {
///     state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
///     let u = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5; // uniform, std 1/√12
///     let t = i as f64 / 120.0;
///     (t * (1.0 + j as f64)).sin() + 0.05 * 12f64.sqrt() * u
/// });
/// let s = gkpca::noise::estimate_noise(x.view(), 120.0)?;
/// assert!(s.iter().all(|v| (v / 0.05 - 1.0).abs() < 0.2), "{s}");
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn estimate_noise(x: ArrayView2<'_, f64>, fps: f64) -> Result<Array1<f64>> {
    check_fps(fps)?;
    let raw = raw_noise(x)?;
    let n = (x.nrows() - DIFF_ORDER) as f64;
    let mut logs: Vec<f64> = raw.iter().filter(|s| **s > 0.0).map(|s| s.ln()).collect();
    if logs.len() < MIN_POOLED {
        return Ok(raw);
    }
    let m = median(&mut logs.clone());
    let spread = mad(&mut logs).powi(2);
    let v = LOG_VAR_FACTOR / n;
    let tau2 = (spread - v).max(0.0);
    let w = tau2 / (tau2 + v);
    let limit = MAX_SHIFT_SD * v.sqrt();
    Ok(raw.mapv(|s| {
        if s > 0.0 {
            let l = s.ln();
            let shift = ((m + w * (l - m)) - l).clamp(-limit, limit);
            (l + shift).exp()
        } else {
            0.0
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn gain_of_the_fourth_difference() {
        assert_eq!(diff_gain(4), 70.0);
        assert_eq!(diff_gain(1), 2.0);
    }

    #[test]
    fn median_of_even_and_odd_lengths() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    #[test]
    fn too_few_frames_and_bad_fps_are_errors() {
        let x = Array2::<f64>::zeros((7, 3));
        assert!(estimate_noise(x.view(), 120.0).is_err());
        let x = Array2::<f64>::zeros((8, 3));
        assert!(estimate_noise(x.view(), 120.0).is_ok());
        assert!(estimate_noise(x.view(), 0.0).is_err());
    }
}
