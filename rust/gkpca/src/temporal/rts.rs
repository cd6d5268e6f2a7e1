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
//! Winter's analysis picks. A coordinate with `r = 0` (no noise) passes unchanged, and so
//! does a flat (constant) coordinate, which is its own smoothed value.
//!
//! **Start.** The exact diffuse start (a prior of unbounded variance, Durbin & Koopman,
//! *Time Series Analysis by State Space Methods*, ch. 5): after frames 0 and 1 the state is
//! the line through them, `x₁ = [y₁, (y₁ − y₀) / dt]`, with covariance
//! `r [[1, 1/dt], [1/dt, (2 + q dt³ / (3r)) / dt²]]`; frame 0's smoothed value is the limit
//! of the RTS step. The filter runs with covariances in units of `r`, so its conditioning
//! depends only on `q / r`, not on how small the noise is against the motion (a prior of
//! large but finite variance `κ` loses every digit of the covariance once `κ / r` passes
//! `1 / ε`, as it does on a column whose noise is rounding error: a spline-filled gap, a
//! joint held still).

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

/// The smoothed positions of one coordinate (module docs: model, exact diffuse start).
///
/// The covariances are carried in units of `r` (`P / r`, `q / r`): the gains depend only
/// on `q / r`, so a coordinate whose noise is at rounding level (`r` 10⁻³⁰ of its
/// variance, as the 4th difference of a spline-filled or piecewise-cubic column reads) is
/// smoothed as well conditioned as a noisy one.
fn smooth_column(y: &[f64], dt: f64, r: f64, q: f64, out: &mut [f64]) -> Result<()> {
    let n = y.len();
    let qn = q / r;
    // No noise, too short to smooth, a flat column (its own smoothed value), or process
    // noise beyond the range of f64 relative to the noise (the smoother follows the data).
    if r == 0.0 || n < 2 || y.iter().all(|v| *v == y[0]) || !qn.is_finite() {
        out.copy_from_slice(y);
        return Ok(());
    }
    let (q00, q01, q11) = (qn * dt * dt * dt / 3.0, qn * dt * dt / 2.0, qn * dt);
    // Variance (in units of r) of y₀ given the state at frame 1: r + the process noise of
    // one step seen through [1, -dt].
    let e = 1.0 + q00;
    // Forward: predicted (xp, Pp) and filtered (xf, Pf); P as (p00, p01, p11). Frames 0 and
    // 1 give the exact diffuse start (the limit of a prior of infinite variance): the line
    // through y₀ and y₁, with its covariance.
    let mut xp = vec![[0.0; 2]; n];
    let mut pp = vec![[0.0; 3]; n];
    let mut xf = vec![[0.0; 2]; n];
    let mut pf = vec![[0.0; 3]; n];
    xf[1] = [y[1], (y[1] - y[0]) / dt];
    pf[1] = [1.0, 1.0 / dt, (1.0 + e) / (dt * dt)];
    for t in 2..n {
        let [a, b] = xf[t - 1];
        let [p00, p01, p11] = pf[t - 1];
        let x = [a + dt * b, b];
        let p = [
            p00 + 2.0 * dt * p01 + dt * dt * p11 + q00,
            p01 + dt * p11 + q01,
            p11 + q11,
        ];
        xp[t] = x;
        pp[t] = p;
        let s = p[0] + 1.0;
        let (k0, k1) = (p[0] / s, p[1] / s);
        let innov = y[t] - x[0];
        xf[t] = [x[0] + k0 * innov, x[1] + k1 * innov];
        // P - K Kᵀ S in the forms that avoid cancellation.
        pf[t] = [p[0] / s, p[1] / s, p[2] - p[1] * p[1] / s];
    }
    // Backward (RTS) pass for the means, down to frame 1.
    let mut xs = xf[n - 1];
    out[n - 1] = xs[0];
    for t in (1..n - 1).rev() {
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
    // Frame 0 under the diffuse prior: y₀ and the smoothed state at frame 1 carried back one
    // step, weighted by their variances (1 and e - 1 in units of r): the limit of the RTS
    // step as the prior's variance grows without bound.
    out[0] = y[0] + (xs[0] - dt * xs[1] - y[0]) / e;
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
    use proptest::prelude::*;

    /// A column of one of four kinds at `scale` about `offset`: 0 constant; 1 held constant
    /// over long runs (the first and last thirds) joined by a cubic ramp, as a spline fill
    /// with the nearest value held outside the observed frames; 2 a cubic polynomial (its
    /// 4th difference, hence its noise estimate, is rounding error); 3 a sine plus a
    /// deterministic rough walk.
    fn column(kind: u8, n: usize, scale: f64, offset: f64, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut walk = 0.0;
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64;
                let v = match kind {
                    0 => 0.7,
                    1 => {
                        let u = ((t - 1.0 / 3.0) * 3.0).clamp(0.0, 1.0);
                        0.3 + 1.7 * u * u * (3.0 - 2.0 * u)
                    }
                    2 => 0.2 - 1.3 * t + 2.1 * t * t - 0.9 * t * t * t,
                    _ => {
                        s = s
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        walk += ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1;
                        walk + (9.0 * t).sin()
                    }
                };
                offset + scale * v
            })
            .collect()
    }

    fn take(kinds: &[u8], n: usize, scale: f64, offset: f64, seed: u64) -> Array2<f64> {
        let cols: Vec<Vec<f64>> = kinds
            .iter()
            .enumerate()
            .map(|(j, &k)| column(k, n, scale, offset, seed + j as u64))
            .collect();
        Array2::from_shape_fn((n, kinds.len()), |(i, j)| cols[j][i])
    }

    fn opts(noise: Option<f64>, process: Option<f64>, cutoff: Option<f64>) -> RtsOptions {
        RtsOptions {
            noise_std: noise.map(|v| vec![v]),
            process_std: process.map(|v| vec![v]),
            cutoff,
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 64,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x5157),
            ..ProptestConfig::default()
        })]

        /// Takes with constant columns, columns held over long runs, polynomial columns
        /// (noise estimate at rounding level) and all-constant takes: the default options
        /// and a noise std down to 10⁻¹⁵ of the scale give finite output, never move a
        /// constant column, and a noise std far below the process noise follows the input.
        #[test]
        fn flat_and_noise_free_columns_smooth_without_failure(
            kinds in prop::collection::vec(0u8..4, 1..6),
            all_constant in any::<bool>(),
            n in 12usize..240,
            scale_exp in -6i32..7,
            offset in -1e3f64..1e3,
            noise_exp in -15i32..0,
            mode in 0u8..3,
            seed in 0u64..1000,
        ) {
            let kinds: Vec<u8> = if all_constant { vec![0; kinds.len()] } else { kinds };
            let scale = 10f64.powi(scale_exp);
            let x = take(&kinds, n, scale, offset, seed);
            let noise = scale * 10f64.powi(noise_exp);
            let o = match mode {
                0 => RtsOptions::default(),
                1 => opts(Some(noise), None, Some(6.0)),
                _ => opts(Some(noise), Some(scale), None),
            };
            let y = rts_smooth(x.view(), 120.0, &o);
            prop_assert!(y.is_ok(), "{:?}", y.err());
            let y = y.unwrap();
            prop_assert!(y.iter().all(|v| v.is_finite()));
            for (j, &k) in kinds.iter().enumerate() {
                if k == 0 {
                    prop_assert_eq!(y.column(j), x.column(j));
                }
            }
            if mode == 2 && noise_exp <= -8 {
                // q / r ≥ 10¹⁶ s⁻³: the process noise dwarfs the measurement noise
                let tol = 1e-6 * (scale + offset.abs());
                prop_assert!((&y - &x).iter().all(|d| d.abs() <= tol));
            }
        }

        /// With the process noise from a cutoff (`q = r dt (2π f_c)⁴`), the smoother depends
        /// only on `q / r`: a noise std of 10⁻¹⁵ of the scale smooths exactly as one of 1.
        #[test]
        fn the_smoother_does_not_depend_on_the_noise_scale(
            kinds in prop::collection::vec(1u8..4, 1..4),
            n in 12usize..240,
            noise_exp in -15i32..0,
            cutoff in 0.5f64..20.0,
            seed in 0u64..1000,
        ) {
            let x = take(&kinds, n, 1.0, 0.0, seed);
            let tiny = rts_smooth(x.view(), 120.0, &opts(Some(10f64.powi(noise_exp)), None, Some(cutoff)));
            prop_assert!(tiny.is_ok(), "{:?}", tiny.err());
            let unit = rts_smooth(x.view(), 120.0, &opts(Some(1.0), None, Some(cutoff))).unwrap();
            let d = (&tiny.unwrap() - &unit).iter().fold(0.0f64, |m, v| m.max(v.abs()));
            prop_assert!(d < 1e-9, "max difference {d}");
        }
    }

    #[test]
    fn a_spline_filled_column_with_rounding_level_noise_is_smoothed() {
        // The gaps evaluation's failing input, reduced: a cubic polynomial over most of the
        // take (a spline through few observed frames) next to noisy columns; its noise
        // estimate is rounding error (~1e-15 of its range).
        let x = take(&[2, 3, 3, 3, 3, 3], 213, 10.0, -35.0, 7);
        let r = crate::noise::estimate_noise(x.view(), 30.0).unwrap();
        assert!(r[0] > 0.0 && r[0] < 1e-12, "{r}");
        let y = rts_smooth(x.view(), 30.0, &RtsOptions::default()).unwrap();
        assert!(y.iter().all(|v| v.is_finite()));
        // a cubic is smoothed to within the smoother's end effects, never beyond its range
        let (lo, hi) = x
            .column(0)
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        assert!(
            y.column(0)
                .iter()
                .all(|v| *v >= lo - 1e-9 && *v <= hi + 1e-9)
        );
    }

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
