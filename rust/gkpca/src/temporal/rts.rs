//! A Rauch–Tung–Striebel smoother: per coordinate, a constant-velocity Kalman filter forward
//! and the RTS pass backward.
//!
//! **Model.** State `[position, velocity]`, `F = [[1, dt], [0, 1]]`, measurement `H = [1, 0]`
//! with variance `r = noise_std²`, and a continuous white-noise acceleration of spectral
//! density `q = process_std²`, discretised exactly: `Q = q [[dt³/3, dt²/2], [dt²/2, dt]]`.
//! Why constant velocity rather than constant acceleration: the smoother of this model is the
//! cubic smoothing spline (Wahba, 1978), the classical smoother of biomechanics (Woltring's
//! GCVSPL), and its steady-state response is `1 / (1 + (f / f_c)⁴)` with
//! `(2π f_c)⁴ = q / (r dt)`, the same shape as a zero-lag order-2 Butterworth
//! (`|H|² = 1 / (1 + (f / f_c)⁴)`); a constant-acceleration model (a quintic spline) is
//! steeper but rings more at the ends and needs a third state to settle.
//!
//! **Defaults.** `noise_std` not given: [`crate::noise::estimate_noise`] per coordinate.
//! `process_std` not given: `q = r dt (2π f_c)⁴` with `f_c` Winter's cutoff for order 2
//! (one per motion), so that the smoother has the pass band of the Butterworth filter that
//! Winter's analysis picks. A coordinate with `r = 0` (no noise) passes unchanged.
//!
//! **Start.** `x₀ = [y₀, 0]`, `P₀ = diag(κ, κ / dt²)` with `κ = 10⁶ (var(y) + r)`: a prior
//! flat at the data's scale.

use std::f64::consts::TAU;

use ndarray::{Array2, ArrayView2};

use super::padding::{check_fps, map_columns};
use crate::error::{GkpcaError, Result, invalid};
use crate::validate::check_matrix;

/// Settings of [`rts_smooth`]; `None` takes the documented default.
///
/// # Example
/// ```
/// let o = gkpca::temporal::RtsOptions { noise_std: Some(vec![0.1]), ..Default::default() };
/// assert!(o.process_std.is_none());
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RtsOptions {
    /// Measurement noise std: one value for every coordinate or one per coordinate.
    pub noise_std: Option<Vec<f64>>,
    /// Square root of the acceleration noise's spectral density (units / s^1.5): one value or
    /// one per coordinate.
    pub process_std: Option<Vec<f64>>,
    /// The cutoff (Hz) of the default process noise rule (default: Winter's cutoff).
    pub cutoff: Option<f64>,
}

/// Broadcasts a per-coordinate parameter to `d` values, checking its length and values.
fn per_coordinate(name: &'static str, v: &[f64], d: usize) -> Result<Vec<f64>> {
    if v.len() != 1 && v.len() != d {
        return Err(GkpcaError::ShapeMismatch {
            what: name,
            expected: format!("1 value or one per coordinate ({d})"),
            got: format!("{} values", v.len()),
        });
    }
    if let Some((i, x)) = v
        .iter()
        .enumerate()
        .find(|(_, x)| !(x.is_finite() && **x >= 0.0))
    {
        return Err(invalid(
            name,
            format!("must be finite and >= 0, got {x} at index {i}"),
        ));
    }
    Ok(if v.len() == 1 {
        vec![v[0]; d]
    } else {
        v.to_vec()
    })
}

/// The smoothed positions of one coordinate.
fn smooth_column(y: &[f64], dt: f64, r: f64, q: f64, out: &mut [f64]) -> Result<()> {
    let n = y.len();
    if r == 0.0 || n < 2 {
        out.copy_from_slice(y);
        return Ok(());
    }
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let kappa = 1e6 * (var + r);
    let (q00, q01, q11) = (q * dt * dt * dt / 3.0, q * dt * dt / 2.0, q * dt);
    // Forward: predicted (xp, Pp) and filtered (xf, Pf); P as (p00, p01, p11).
    let mut xp = vec![[0.0; 2]; n];
    let mut pp = vec![[0.0; 3]; n];
    let mut xf = vec![[0.0; 2]; n];
    let mut pf = vec![[0.0; 3]; n];
    for t in 0..n {
        let (x, p) = if t == 0 {
            ([y[0], 0.0], [kappa, 0.0, kappa / (dt * dt)])
        } else {
            let [a, b] = xf[t - 1];
            let [p00, p01, p11] = pf[t - 1];
            (
                [a + dt * b, b],
                [
                    p00 + 2.0 * dt * p01 + dt * dt * p11 + q00,
                    p01 + dt * p11 + q01,
                    p11 + q11,
                ],
            )
        };
        xp[t] = x;
        pp[t] = p;
        let s = p[0] + r;
        let (k0, k1) = (p[0] / s, p[1] / s);
        let innov = y[t] - x[0];
        xf[t] = [x[0] + k0 * innov, x[1] + k1 * innov];
        // P - K Kᵀ S in the forms that avoid cancellation.
        pf[t] = [p[0] * r / s, p[1] * r / s, p[2] - p[1] * p[1] / s];
    }
    // Backward (RTS) pass for the means.
    let mut xs = xf[n - 1];
    out[n - 1] = xs[0];
    for t in (0..n - 1).rev() {
        let [a, b, c] = pf[t];
        // Pf Fᵀ
        let m = [[a + b * dt, b], [b + c * dt, c]];
        let [p, qq, s] = pp[t + 1];
        let det = p * s - qq * qq;
        if !(det.is_finite() && det > 0.0) {
            return Err(GkpcaError::Numerical {
                stage: "RTS smoother",
                reason: format!("singular predicted covariance at frame {}", t + 1),
            });
        }
        let inv = [[s / det, -qq / det], [-qq / det, p / det]];
        let g = [
            [
                m[0][0] * inv[0][0] + m[0][1] * inv[1][0],
                m[0][0] * inv[0][1] + m[0][1] * inv[1][1],
            ],
            [
                m[1][0] * inv[0][0] + m[1][1] * inv[1][0],
                m[1][0] * inv[0][1] + m[1][1] * inv[1][1],
            ],
        ];
        let dx = [xs[0] - xp[t + 1][0], xs[1] - xp[t + 1][1]];
        xs = [
            xf[t][0] + g[0][0] * dx[0] + g[0][1] * dx[1],
            xf[t][1] + g[1][0] * dx[0] + g[1][1] * dx[1],
        ];
        out[t] = xs[0];
    }
    Ok(())
}

/// The RTS smoother (constant-velocity Kalman filter forward, RTS backward) of every column of
/// `x` (frames × dims) at `fps`; see the module docs for the model and the defaults.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// // A straight line passes unchanged (it is the model's noise-free motion).
/// let x = Array2::from_shape_fn((50, 2), |(i, j)| 0.5 * i as f64 - j as f64);
/// let opts = gkpca::temporal::RtsOptions {
///     noise_std: Some(vec![0.1]),
///     process_std: Some(vec![1.0]),
///     cutoff: None,
/// };
/// let y = gkpca::temporal::rts_smooth(x.view(), 120.0, &opts)?;
/// assert!((&y - &x).iter().all(|d| d.abs() < 1e-6));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn rts_smooth(x: ArrayView2<'_, f64>, fps: f64, opts: &RtsOptions) -> Result<Array2<f64>> {
    check_fps(fps)?;
    check_matrix("X", x)?;
    let d = x.ncols();
    let dt = 1.0 / fps;
    let r: Vec<f64> = match &opts.noise_std {
        Some(v) => per_coordinate("noise_std", v, d)?,
        None => crate::noise::estimate_noise(x, fps)?.to_vec(),
    }
    .into_iter()
    .map(|s| s * s)
    .collect();
    let q: Vec<f64> = match &opts.process_std {
        Some(v) => per_coordinate("process_std", v, d)?
            .into_iter()
            .map(|s| s * s)
            .collect(),
        None => {
            let fc = match opts.cutoff {
                Some(fc) => {
                    if !(fc.is_finite() && fc > 0.0 && fc < fps / 2.0) {
                        return Err(invalid(
                            "cutoff",
                            format!("must be in (0, fps/2 = {}) Hz, got {fc}", fps / 2.0),
                        ));
                    }
                    fc
                }
                None => super::winter::winter_cutoff(x, fps, 2)?,
            };
            let w4 = (TAU * fc).powi(4);
            r.iter().map(|&rj| rj * dt * w4).collect()
        }
    };
    map_columns("X", x, |j, c, o| smooth_column(c, dt, r[j], q[j], o))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_noise_passes_unchanged() {
        let x = Array2::from_shape_fn((20, 1), |(i, _)| (i as f64).sin());
        let o = RtsOptions {
            noise_std: Some(vec![0.0]),
            process_std: Some(vec![1.0]),
            cutoff: None,
        };
        assert_eq!(rts_smooth(x.view(), 30.0, &o).unwrap(), x);
    }

    #[test]
    fn wrong_parameter_lengths_are_errors() {
        let x = Array2::<f64>::zeros((20, 3));
        let o = RtsOptions {
            noise_std: Some(vec![0.1, 0.2]),
            ..Default::default()
        };
        assert!(rts_smooth(x.view(), 30.0, &o).is_err());
        let o = RtsOptions {
            noise_std: Some(vec![-0.1]),
            process_std: Some(vec![1.0]),
            cutoff: None,
        };
        assert!(rts_smooth(x.view(), 30.0, &o).is_err());
    }
}
