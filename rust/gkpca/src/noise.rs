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
//! **The motion's own high frequencies** ([`floor_ratio`], [`estimate_excess_noise`]).
//! Clean capture is not free of high frequencies: the shared CMU clips carry 0.3–0.6 % of
//! their std, and a walk at 30 fps leaks real motion into `Δ⁴x`. When the added noise is
//! that small, the raw estimate counts this content as noise and a smoother then removes
//! real motion. Clean motion of the same kind (the training motion) tells how much of it to
//! expect: per coordinate, the ratio `ρⱼ` of its estimate at one frame step to its estimate
//! at two frame steps ([`coarse_noise`]), where white noise reads the same and motion reads
//! far more. For a new take with estimates `s` (one step) and `c` (two steps), its own
//! motion at two steps is `√max(c² − s², 0)`, the high frequencies that such motion carries
//! `ρ · √max(c² − s², 0)`, and the noise the rest: `√max(s² − (ρ · √max(c² − s², 0))², 0)`.
//! A take as clean as the training motion reads about 0: nothing to remove.
//!
//! Measured accuracy on the shared CMU and Bandai-Namco clips: `docs/temporal.md`.

use ndarray::{Array1, ArrayView1, ArrayView2, Zip};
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

/// The noise std of every coordinate at two frame steps: [`estimate_noise`] of the even
/// frames and of the odd frames, combined by root mean square (at least 16 frames). White
/// noise reads the same as [`estimate_noise`]; smooth motion reads up to 16 times more.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// // uniform pseudo-random noise (a linear congruential generator): the same at both steps
/// let mut state = 99u64;
/// let x = Array2::from_shape_fn((4000, 2), |_| {
///     state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
///     (state >> 11) as f64 / (1u64 << 53) as f64
/// });
/// let one = gkpca::noise::estimate_noise(x.view(), 120.0)?;
/// let two = gkpca::noise::coarse_noise(x.view(), 120.0)?;
/// assert!((two[0] / one[0] - 1.0).abs() < 0.1, "{one} {two}");
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn coarse_noise(x: ArrayView2<'_, f64>, fps: f64) -> Result<Array1<f64>> {
    let min_frames = 2 * (DIFF_ORDER + 4);
    if x.nrows() < min_frames {
        return Err(invalid(
            "X",
            format!(
                "estimating the noise at two frame steps needs at least {min_frames} frames, \
                 got {}",
                x.nrows()
            ),
        ));
    }
    let even = estimate_noise(x.slice(ndarray::s![0..;2, ..]), fps)?;
    let odd = estimate_noise(x.slice(ndarray::s![1..;2, ..]), fps)?;
    Ok(Zip::from(&even)
        .and(&odd)
        .map_collect(|a, b| (0.5 * (a * a + b * b)).sqrt()))
}

/// Per coordinate, how much high-frequency content clean motion of this kind carries for
/// its content at two frame steps: [`estimate_noise`] over [`coarse_noise`] of the clean
/// motion `clean` (0 where the coarse estimate is 0). Pass it to
/// [`estimate_excess_noise`]; module docs.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let clean = Array2::from_shape_fn((200, 2), |(i, j)| (i as f64 * 0.05 * (1 + j) as f64).sin());
/// let rho = gkpca::noise::floor_ratio(clean.view(), 120.0)?;
/// assert!(rho.iter().all(|r| (0.0..=1.0).contains(r)));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn floor_ratio(clean: ArrayView2<'_, f64>, fps: f64) -> Result<Array1<f64>> {
    let one = estimate_noise(clean, fps)?;
    let two = coarse_noise(clean, fps)?;
    Ok(Zip::from(&one)
        .and(&two)
        .map_collect(|s, c| if *c > 0.0 { (s / c).min(1.0) } else { 0.0 }))
}

/// The noise std of every coordinate of `x` beyond the high-frequency content that clean
/// motion of the same kind carries: `ratio` from [`floor_ratio`] of clean motion (one value
/// per coordinate, finite, in [0, 1]); module docs. A zero `ratio` gives [`estimate_noise`].
///
/// # Example
/// ```
/// use ndarray::{Array1, Array2};
/// let clean = Array2::from_shape_fn((300, 3), |(i, j)| (i as f64 * 0.4).sin() * (1 + j) as f64);
/// let rho = gkpca::noise::floor_ratio(clean.view(), 120.0)?;
/// let plain = gkpca::noise::estimate_noise(clean.view(), 120.0)?;
/// // the clean motion itself holds little noise beyond its own kind's
/// let s = gkpca::noise::estimate_excess_noise(clean.view(), 120.0, rho.view())?;
/// assert!(s.iter().zip(plain.iter()).all(|(e, p)| *e < 0.2 * p), "{s} {plain}");
/// // a zero ratio: the plain estimate
/// let zero = Array1::zeros(3);
/// let same = gkpca::noise::estimate_excess_noise(clean.view(), 120.0, zero.view())?;
/// assert_eq!(same, plain);
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn estimate_excess_noise(
    x: ArrayView2<'_, f64>,
    fps: f64,
    ratio: ArrayView1<'_, f64>,
) -> Result<Array1<f64>> {
    Ok(noise_and_excess(x, fps, ratio)?.1)
}

/// `ratio` holds one value in [0, 1] per coordinate of `x`.
fn check_ratio(x: ArrayView2<'_, f64>, ratio: ArrayView1<'_, f64>) -> Result<()> {
    if ratio.len() != x.ncols() {
        return Err(invalid(
            "ratio",
            format!(
                "has {} values for a motion of {} coordinates",
                ratio.len(),
                x.ncols()
            ),
        ));
    }
    if let Some(j) = ratio.iter().position(|r| !(0.0..=1.0).contains(r)) {
        return Err(invalid(
            "ratio",
            format!("value {j} is {}, expected a number in [0, 1]", ratio[j]),
        ));
    }
    Ok(())
}

/// [`estimate_noise`] of `x` and [`estimate_excess_noise`] beyond `ratio`, in that order,
/// from one pass of the plain estimate (a caller that reports both pays for it once).
///
/// # Errors
/// As [`estimate_excess_noise`].
///
/// # Example
/// ```
/// use ndarray::{Array1, Array2};
/// let x = Array2::from_shape_fn((300, 2), |(i, j)| (i as f64 * 0.3).sin() * (1 + j) as f64);
/// let rho = Array1::from_elem(2, 0.5);
/// let (plain, excess) = gkpca::noise::noise_and_excess(x.view(), 120.0, rho.view())?;
/// assert_eq!(plain, gkpca::noise::estimate_noise(x.view(), 120.0)?);
/// assert!(excess.iter().zip(&plain).all(|(e, p)| e <= p));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn noise_and_excess(
    x: ArrayView2<'_, f64>,
    fps: f64,
    ratio: ArrayView1<'_, f64>,
) -> Result<(Array1<f64>, Array1<f64>)> {
    check_ratio(x, ratio)?;
    let one = estimate_noise(x, fps)?;
    if ratio.iter().all(|r| *r == 0.0) {
        return Ok((one.clone(), one));
    }
    let two = coarse_noise(x, fps)?;
    let excess = Zip::from(&one)
        .and(&two)
        .and(&ratio)
        .map_collect(|s, c, r| {
            let motion = (c * c - s * s).max(0.0).sqrt();
            let floor = r * motion;
            (s * s - floor * floor).max(0.0).sqrt()
        });
    Ok((one, excess))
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

    /// White noise plus a smooth motion, deterministic (a linear congruential generator).
    fn noisy(n: usize, d: usize, std: f64, seed: u64) -> Array2<f64> {
        let mut state = seed;
        let mut gauss = move || {
            // sum of 12 uniforms minus 6: mean 0, variance 1
            (0..12)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (state >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        Array2::from_shape_fn((n, d), |(i, j)| {
            (i as f64 * 0.02 * (1 + j) as f64).sin() + std * gauss()
        })
    }

    #[test]
    fn coarse_estimate_of_white_noise_matches_the_fine_one() {
        let x = noisy(2000, 8, 0.1, 7);
        let one = estimate_noise(x.view(), 120.0).unwrap();
        let two = coarse_noise(x.view(), 120.0).unwrap();
        for (a, b) in one.iter().zip(two.iter()) {
            assert!((b / a - 1.0).abs() < 0.1, "{one} {two}");
        }
        assert!(coarse_noise(x.slice(ndarray::s![..15, ..]), 120.0).is_err());
    }

    /// Fast motion (7–11 Hz at 120 fps) that leaks into the 4th difference: a sum of six
    /// sines of incommensurate frequencies (close to Gaussian), amplitude `amp` each.
    fn fast_motion(n: usize, d: usize, amp: f64, phase: f64) -> Array2<f64> {
        Array2::from_shape_fn((n, d), |(i, j)| {
            (0..6)
                .map(|k| {
                    let w = 0.4 + 0.037 * k as f64 * std::f64::consts::SQRT_2;
                    amp * (w * i as f64 + phase * (k + 1) as f64 + j as f64).sin()
                })
                .sum()
        })
    }

    #[test]
    fn excess_noise_takes_out_the_clean_motions_own_high_frequencies() {
        // clean motion whose fast part reads about 0.02 as noise; a take of the same kind
        // moving 1.5 times as fast, plus white noise of std 0.03: the plain estimate reads
        // the motion too, the excess estimate the 0.03 only
        let clean = noisy(4000, 6, 0.0, 1) + fast_motion(4000, 6, 1.6, 0.0);
        let rho = floor_ratio(clean.view(), 120.0).unwrap();
        let take = noisy(4000, 6, 0.03, 2) + fast_motion(4000, 6, 2.4, 1.0);
        let plain = estimate_noise(take.view(), 120.0).unwrap();
        let excess = estimate_excess_noise(take.view(), 120.0, rho.view()).unwrap();
        for (p, e) in plain.iter().zip(excess.iter()) {
            assert!(*p > 0.036, "plain {plain}");
            assert!(
                (e / 0.03 - 1.0).abs() < 0.2,
                "excess {excess} plain {plain} rho {rho}"
            );
        }
        // the clean motion itself reads a small fraction of its plain estimate (sampling)
        let own = estimate_excess_noise(clean.view(), 120.0, rho.view()).unwrap();
        let own_plain = estimate_noise(clean.view(), 120.0).unwrap();
        for (o, p) in own.iter().zip(own_plain.iter()) {
            assert!(*o < 0.2 * p, "{own} {own_plain}");
        }
    }

    #[test]
    fn excess_noise_checks_its_ratio() {
        let x = noisy(100, 3, 0.1, 4);
        let short = Array1::zeros(2);
        assert!(estimate_excess_noise(x.view(), 120.0, short.view()).is_err());
        let bad = Array1::from(vec![0.1, f64::NAN, 0.2]);
        assert!(estimate_excess_noise(x.view(), 120.0, bad.view()).is_err());
        let big = Array1::from(vec![0.1, 1.5, 0.2]);
        assert!(estimate_excess_noise(x.view(), 120.0, big.view()).is_err());
    }
}
