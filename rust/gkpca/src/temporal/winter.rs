//! The cutoff of a zero-lag Butterworth low-pass by Winter's residual analysis (D. A. Winter,
//! *Biomechanics and Motor Control of Human Movement*, 4th ed., 2009, §3.4.4.3).
//!
//! For cutoffs `f` on a grid up to 0.95 × Nyquist, the motion is filtered and the residual
//! `R(f)` = RMS of (raw − filtered) is computed. Where the filter passes the signal and only
//! removes noise (high `f`), `R(f)` falls on a straight line towards Nyquist; that line, fitted
//! by least squares to the grid points in `[fit_from, 0.95] × Nyquist`, meets `f = 0` at the
//! intercept `a`, an estimate of the noise's RMS. The cutoff is the lowest `f` where the
//! residual curve comes down to `a` (linear interpolation between grid points): below it the
//! filter would remove signal as well as noise.
//!
//! **Pooling over coordinates** (one cutoff per motion): the residual is pooled over every
//! coordinate, `R(f)² = mean over frames and coordinates of (raw − filtered)²`, so the curve
//! is that of the pose-space mean squared error that the rest of gkpca measures, and the
//! coordinates weigh in by their variance (large, informative motions count most; constant
//! coordinates do not count). When the curve never reaches `a` below the fit region, the
//! cutoff is the fit region's lower end.

use ndarray::ArrayView2;
use rayon::prelude::*;

use super::butterworth::{ZeroLag, padlen};
use super::padding::check_fps;
use crate::error::{Result, invalid};
use crate::validate::check_matrix;

/// Settings of the residual analysis.
///
/// # Example
/// ```
/// let opts = gkpca::temporal::WinterOptions::default();
/// assert_eq!(opts.order, 2);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WinterOptions {
    /// Order of the Butterworth filter (its forward-backward response has twice the order).
    pub order: usize,
    /// Number of grid cutoffs, evenly spaced in `(0, 0.95] × Nyquist`.
    pub n_grid: usize,
    /// Lower end of the line fit, as a fraction of Nyquist (the upper end is 0.95).
    pub fit_from: f64,
}

impl Default for WinterOptions {
    fn default() -> Self {
        WinterOptions {
            order: 2,
            n_grid: 100,
            fit_from: 0.5,
        }
    }
}

/// The result of the residual analysis: the cutoff and the curve it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct WinterAnalysis {
    /// The chosen cutoff, Hz.
    pub cutoff: f64,
    /// The grid of cutoffs, Hz.
    pub grid: Vec<f64>,
    /// The pooled residual RMS at each grid cutoff.
    pub residual: Vec<f64>,
    /// Intercept of the noise line at 0 Hz (an estimate of the noise RMS).
    pub intercept: f64,
    /// Slope of the noise line (per Hz).
    pub slope: f64,
}

/// Runs Winter's residual analysis on `x` (frames × dims) at `fps`; see the module docs.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let fps = 120.0;
/// // A 2 Hz movement plus deterministic "noise" alternating at the Nyquist rate.
/// let x = Array2::from_shape_fn((480, 2), |(i, j)| {
///     let t = i as f64 / fps;
///     (std::f64::consts::TAU * 2.0 * t + j as f64).sin() + 0.01 * (-1f64).powi(i as i32)
/// });
/// let a = gkpca::temporal::winter::winter_analysis(x.view(), fps, &Default::default())?;
/// assert!(a.cutoff > 2.0 && a.cutoff < 30.0, "{}", a.cutoff);
/// assert_eq!(a.grid.len(), a.residual.len());
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn winter_analysis(
    x: ArrayView2<'_, f64>,
    fps: f64,
    opts: &WinterOptions,
) -> Result<WinterAnalysis> {
    check_fps(fps)?;
    check_matrix("X", x)?;
    if opts.n_grid < 4 {
        return Err(invalid(
            "n_grid",
            format!("must be at least 4, got {}", opts.n_grid),
        ));
    }
    if !(opts.fit_from.is_finite() && opts.fit_from > 0.0 && opts.fit_from < 0.9) {
        return Err(invalid(
            "fit_from",
            format!("must be in (0, 0.9), got {}", opts.fit_from),
        ));
    }
    let nyquist = fps / 2.0;
    let top = 0.95 * nyquist;
    let step = top / opts.n_grid as f64;
    let grid: Vec<f64> = (1..=opts.n_grid).map(|k| step * k as f64).collect();
    // Checks the order and the frame count once, with the filter's own messages.
    let probe = ZeroLag::new(opts.order, grid[0], fps)?;
    let edge = padlen(&probe.sos);
    let (n, d) = x.dim();
    if n <= edge {
        return Err(invalid(
            "X",
            format!(
                "Winter's residual analysis filters with padlen {edge} and needs more than \
                 {edge} frames, got {n}"
            ),
        ));
    }
    let xt = x.t().as_standard_layout().into_owned();
    let residual: Vec<f64> = grid
        .par_iter()
        .map(|&fc| -> Result<f64> {
            let f = ZeroLag::new(opts.order, fc, fps)?;
            let mut out = vec![0.0; n];
            let mut ss = 0.0;
            for c in xt.rows() {
                let c = c.as_slice().expect("standard layout row");
                f.apply(c, &mut out)?;
                ss += c
                    .iter()
                    .zip(&out)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>();
            }
            Ok((ss / (n * d) as f64).sqrt())
        })
        .collect::<Result<_>>()?;
    // Least-squares line over the noise-dominated part of the curve.
    let lo = opts.fit_from * nyquist;
    let pts: Vec<(f64, f64)> = grid
        .iter()
        .zip(&residual)
        .filter(|(f, _)| **f >= lo - 1e-12 * nyquist)
        .map(|(&f, &r)| (f, r))
        .collect();
    let m = pts.len() as f64;
    let fx = pts.iter().map(|p| p.0).sum::<f64>() / m;
    let ry = pts.iter().map(|p| p.1).sum::<f64>() / m;
    let sxx: f64 = pts.iter().map(|p| (p.0 - fx) * (p.0 - fx)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - fx) * (p.1 - ry)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let intercept = ry - slope * fx;
    let first_fit = grid
        .iter()
        .position(|&f| f >= lo - 1e-12 * nyquist)
        .unwrap_or(0);
    let cutoff = if residual[0] <= intercept {
        grid[0]
    } else {
        (1..=first_fit)
            .find(|&k| residual[k] <= intercept)
            .map(|k| {
                let (r0, r1) = (residual[k - 1], residual[k]);
                let t = if r0 > r1 {
                    (r0 - intercept) / (r0 - r1)
                } else {
                    1.0
                };
                grid[k - 1] + t.clamp(0.0, 1.0) * step
            })
            .unwrap_or(grid[first_fit])
    };
    Ok(WinterAnalysis {
        cutoff,
        grid,
        residual,
        intercept,
        slope,
    })
}

/// The cutoff (Hz) of Winter's residual analysis with the default grid for a Butterworth
/// filter of `order`; see [`winter_analysis`].
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((240, 1), |(i, _)| (i as f64 / 20.0).sin());
/// let fc = gkpca::temporal::winter_cutoff(x.view(), 120.0, 2)?;
/// assert!(fc > 0.0 && fc < 60.0);
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn winter_cutoff(x: ArrayView2<'_, f64>, fps: f64, order: usize) -> Result<f64> {
    let opts = WinterOptions {
        order,
        ..WinterOptions::default()
    };
    Ok(winter_analysis(x, fps, &opts)?.cutoff)
}
