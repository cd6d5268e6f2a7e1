//! Multichannel Wiener smoothing with a motion's own dynamics.
//!
//! A [`WienerSmoother`] holds a clean motion's mean pose and the lagged covariances of its
//! centred poses, `R(τ) = Σ_t c_t c_{t+τ}ᵀ / N` for `τ = 0..=max_lag` (the biased estimate, so
//! every block-Toeplitz matrix built from it is positive semi-definite). Given the noise std
//! of every coordinate, [`WienerSmoother::smooth`] replaces each frame by the linear
//! minimum-mean-square-error estimate of the clean pose from the `2 h + 1` noisy frames
//! around it (`h` = the half window): `ŷ_t = μ + Σ_w G_wᵀ (x_{t+w-h} - μ)`, where `G` solves
//! `(Σ + N) G = Σ_{·,h}` with `Σ` the window's block-Toeplitz covariance and `N` the noise's
//! (diagonal). Unlike a per-coordinate low-pass, the filter uses how the joints move
//! together, learned from the training motion. Frames outside the take are mirrored
//! ([`crate::temporal::padding::reflect_index`]).
//!
//! The filter is linear in the input, so its divergence (for SURE) is exact by a probe.
//!
//! # Example
//! ```
//! use gkpca::temporal::wiener::WienerSmoother;
//! use ndarray::{Array1, Array2};
//! let clean = Array2::from_shape_fn((400, 3), |(t, j)| ((t as f64) / 9.0 + j as f64).sin());
//! let w = WienerSmoother::fit(clean.view(), 6)?;
//! // a fixed high-frequency disturbance of RMS about 0.12
//! let noise = Array2::from_shape_fn((400, 3), |(t, j)| 0.17 * ((t * 7 + j * 13) as f64).sin());
//! let noisy = &clean + &noise;
//! let z = w.smooth(noisy.view(), Array1::from_elem(3, 0.12).view(), 3)?;
//! let err = |a: &Array2<f64>| (a - &clean).mapv(|v| v * v).sum();
//! assert!(err(&z) < 0.5 * err(&noisy));
//! # Ok::<(), gkpca::GkpcaError>(())
//! ```

use ndarray::{Array1, Array2, Array3, ArrayView1, ArrayView2, ArrayView3, Axis, s};

use crate::error::{GkpcaError, Result, invalid};
use crate::temporal::padding::reflect_index;
use crate::validate::{check_features, check_matrix};

/// The ridge added to the window's covariance, relative to its mean diagonal (it only keeps
/// coordinates of no variance and no noise, such as a zero-length bone, solvable).
const RIDGE: f64 = 1e-9;

/// A clean motion's mean pose and lagged covariances, and the Wiener smoother built on them
/// (see the module's text).
///
/// # Example
/// ```
/// use gkpca::temporal::wiener::WienerSmoother;
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((100, 2), |(t, j)| ((t as f64) / 5.0 + j as f64).cos());
/// let w = WienerSmoother::fit(x.view(), 4).unwrap();
/// assert_eq!((w.width(), w.max_lag(), w.frames()), (2, 4, 100));
/// ```
#[derive(Debug, Clone)]
pub struct WienerSmoother {
    mean: Array1<f64>,
    autocov: Array3<f64>,
    frames: usize,
}

impl WienerSmoother {
    /// The mean and the lagged covariances of `poses` (frames × values, in time order) for
    /// lags `0..=max_lag` (fewer when the motion is shorter).
    ///
    /// # Errors
    /// Fewer than 2 frames, `max_lag` of 0, or a value that is not finite.
    ///
    /// # Example
    /// ```
    /// use gkpca::temporal::wiener::WienerSmoother;
    /// use ndarray::array;
    /// assert!(WienerSmoother::fit(array![[1.0, 2.0]].view(), 3).is_err());
    /// ```
    pub fn fit(poses: ArrayView2<'_, f64>, max_lag: usize) -> Result<Self> {
        check_matrix("poses", poses)?;
        let n = poses.nrows();
        if n < 2 {
            return Err(invalid(
                "poses",
                format!("a Wiener smoother needs at least 2 frames, got {n}"),
            ));
        }
        if max_lag < 1 {
            return Err(invalid("max_lag", "must be >= 1"));
        }
        let mean = poses.mean_axis(Axis(0)).expect("at least 2 frames");
        let centred = &poses - &mean;
        let autocov = lagged_sums(&centred, max_lag.min(n - 1)) / n as f64;
        Ok(WienerSmoother {
            mean,
            autocov,
            frames: n,
        })
    }

    /// Rebuilds a smoother from its arrays: the mean (`d`), the lagged covariances
    /// (`(max_lag + 1) × d × d`) and the number of frames they were estimated from, as from a
    /// model file.
    ///
    /// # Errors
    /// Shapes that do not agree, no lag, no frame, or a value that is not finite.
    ///
    /// # Example
    /// ```
    /// use gkpca::temporal::wiener::WienerSmoother;
    /// use ndarray::{Array1, Array3};
    /// assert!(WienerSmoother::from_parts(Array1::zeros(2), Array3::zeros((3, 2, 2)), 9).is_ok());
    /// assert!(WienerSmoother::from_parts(Array1::zeros(2), Array3::zeros((3, 2, 1)), 9).is_err());
    /// ```
    pub fn from_parts(mean: Array1<f64>, autocov: Array3<f64>, frames: usize) -> Result<Self> {
        let d = mean.len();
        let (l, d1, d2) = autocov.dim();
        if d == 0 || l < 2 || d1 != d || d2 != d {
            return Err(invalid(
                "wiener",
                format!(
                    "the lagged covariances ({l} x {d1} x {d2}) must be at least 2 lags x {d} x \
                     {d} for a mean of {d} values"
                ),
            ));
        }
        if frames == 0 {
            return Err(invalid("wiener", "was fitted on no frame"));
        }
        if !mean.iter().chain(autocov.iter()).all(|v| v.is_finite()) {
            return Err(invalid("wiener", "holds a value that is not finite"));
        }
        Ok(WienerSmoother {
            mean,
            autocov,
            frames,
        })
    }

    /// The mean pose (`d`).
    pub fn mean(&self) -> ArrayView1<'_, f64> {
        self.mean.view()
    }

    /// The lagged covariances, `R(τ)` at index `τ` (`(max_lag + 1) × d × d`).
    pub fn autocov(&self) -> ArrayView3<'_, f64> {
        self.autocov.view()
    }

    /// The frames the covariances were estimated from.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Values per pose.
    pub fn width(&self) -> usize {
        self.mean.len()
    }

    /// The longest lag held; a half window `h` needs `2 h <= max_lag`.
    pub fn max_lag(&self) -> usize {
        self.autocov.len_of(Axis(0)) - 1
    }

    /// The filter for the noise std of every coordinate and half window `half`: its
    /// coefficients `G` (`(2 half + 1) d × d`) solve `(Σ + N) G = Σ_{·,half}`, so the estimate
    /// of a frame is `μ + Gᵀ (window - μ)` with the window's frames stacked in time order.
    /// Build it once to smooth several motions with the same noise.
    ///
    /// # Errors
    /// `noise_std` not of `d` finite values `>= 0`, `2 half > max_lag`, a window covariance
    /// larger than the memory available ([`crate::memory::check`]), or one that is not
    /// positive definite.
    ///
    /// # Example
    /// ```
    /// use gkpca::temporal::wiener::WienerSmoother;
    /// use ndarray::{Array1, Array2};
    /// let x = Array2::from_shape_fn((100, 2), |(t, j)| ((t as f64) / 5.0 + j as f64).cos());
    /// let w = WienerSmoother::fit(x.view(), 4).unwrap();
    /// let f = w.filter(Array1::from_elem(2, 0.1).view(), 2).unwrap();
    /// assert_eq!((f.coef().dim(), f.half_window()), ((10, 2), 2));
    /// assert!(w.filter(Array1::from_elem(2, 0.1).view(), 3).is_err());
    /// ```
    pub fn filter(&self, noise_std: ArrayView1<'_, f64>, half: usize) -> Result<WienerFilter> {
        let d = self.width();
        if noise_std.len() != d {
            return Err(GkpcaError::ShapeMismatch {
                what: "noise_std",
                expected: format!("{d} values (one per coordinate)"),
                got: format!("{} values", noise_std.len()),
            });
        }
        if let Some(j) = noise_std.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(invalid(
                "noise_std",
                format!("must be finite and >= 0, got {} at {j}", noise_std[j]),
            ));
        }
        if 2 * half > self.max_lag() {
            return Err(invalid(
                "half_window",
                format!(
                    "a half window of {half} frames needs lags up to {}, the smoother holds {}",
                    2 * half,
                    self.max_lag()
                ),
            ));
        }
        let w = 2 * half + 1;
        let m = w * d;
        crate::memory::check(
            "half_window",
            &format!("the Wiener filter's {m} x {m} window covariance"),
            crate::memory::f64s(m, m + d, 1.0),
            "use a shorter half window",
        )?;
        // Σ + N + ridge, column-major for faer (symmetric, so the layout does not matter)
        let cov = |r: usize, c: usize| lagged_block(&self.autocov, r / d, c / d)[[r % d, c % d]];
        let mean_diag = (0..d).map(|j| self.autocov[[0, j, j]]).sum::<f64>() / d as f64;
        let ridge = (RIDGE * mean_diag).max(f64::MIN_POSITIVE);
        let l = faer::Mat::<f64>::from_fn(m, m, |r, c| {
            let noise = if r == c {
                noise_std[r % d] * noise_std[r % d] + ridge
            } else {
                0.0
            };
            cov(r, c) + noise
        });
        let mut rhs = faer::Mat::<f64>::from_fn(m, d, |r, c| cov(r, half * d + c));
        if !crate::spd::solve_in_place(l, &mut rhs) {
            return Err(GkpcaError::Numerical {
                stage: "Wiener smoother",
                reason: "the window's covariance plus the noise is not positive definite".into(),
            });
        }
        let g = Array2::from_shape_fn((m, d), |(r, c)| rhs[(r, c)]);
        if !g.iter().all(|v| v.is_finite()) {
            return Err(GkpcaError::Numerical {
                stage: "Wiener smoother",
                reason: "the filter's coefficients are not finite".into(),
            });
        }
        Ok(WienerFilter {
            mean: self.mean.clone(),
            coef: g,
            half,
        })
    }

    /// `x` (frames × `d`, in time order) smoothed: every frame the estimate of the clean pose
    /// from the `2 half + 1` frames around it, for the noise std of every coordinate (see the
    /// module's text); [`WienerSmoother::filter`] then [`WienerFilter::apply`].
    ///
    /// # Errors
    /// Those of [`WienerSmoother::filter`] and [`WienerFilter::apply`].
    ///
    /// # Example
    /// ```
    /// use gkpca::temporal::wiener::WienerSmoother;
    /// use ndarray::{Array1, Array2};
    /// let x = Array2::from_shape_fn((100, 2), |(t, j)| ((t as f64) / 5.0 + j as f64).cos());
    /// let w = WienerSmoother::fit(x.view(), 4).unwrap();
    /// // no noise: the frames are kept
    /// let z = w.smooth(x.view(), Array1::zeros(2).view(), 2).unwrap();
    /// assert!((&z - &x).iter().all(|v| v.abs() < 1e-5));
    /// ```
    pub fn smooth(
        &self,
        x: ArrayView2<'_, f64>,
        noise_std: ArrayView1<'_, f64>,
        half: usize,
    ) -> Result<Array2<f64>> {
        self.filter(noise_std, half)?.apply(x)
    }
}

/// A Wiener filter built by [`WienerSmoother::filter`] for one noise and half window.
///
/// # Example
/// ```
/// use gkpca::temporal::wiener::WienerSmoother;
/// use ndarray::{Array1, Array2};
/// let x = Array2::from_shape_fn((60, 3), |(t, j)| ((t as f64) / 6.0 + j as f64).sin());
/// let f = WienerSmoother::fit(x.view(), 2).unwrap().filter(Array1::from_elem(3, 0.1).view(), 1);
/// assert_eq!(f.unwrap().apply(x.view()).unwrap().dim(), (60, 3));
/// ```
#[derive(Debug, Clone)]
pub struct WienerFilter {
    mean: Array1<f64>,
    coef: Array2<f64>,
    half: usize,
}

impl WienerFilter {
    /// The coefficients `G` (`(2 half + 1) d × d`; the rows of window frame `w` are
    /// `w d..(w + 1) d`).
    pub fn coef(&self) -> ArrayView2<'_, f64> {
        self.coef.view()
    }

    /// The half window (frames on each side).
    pub fn half_window(&self) -> usize {
        self.half
    }

    /// `x` (frames × `d`, in time order) filtered: `μ + Σ_w G_wᵀ (x_{t+w-half} - μ)` for
    /// every frame `t`, frames outside the take mirrored.
    ///
    /// # Errors
    /// `x` empty, not finite or not `d` wide.
    ///
    /// # Example
    /// ```
    /// use gkpca::temporal::wiener::WienerSmoother;
    /// use ndarray::{Array1, Array2};
    /// let x = Array2::from_shape_fn((60, 3), |(t, j)| ((t as f64) / 6.0 + j as f64).sin());
    /// let w = WienerSmoother::fit(x.view(), 2).unwrap();
    /// let f = w.filter(Array1::zeros(3).view(), 1).unwrap();
    /// assert!((f.apply(x.view()).unwrap() - &x).iter().all(|v| v.abs() < 1e-5));
    /// assert!(f.apply(x.slice(ndarray::s![.., ..2])).is_err());
    /// ```
    pub fn apply(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
        check_matrix("x", x)?;
        check_features("x", x, self.mean.len())?;
        let (n, d) = x.dim();
        let half = self.half;
        let centred = &x - &self.mean;
        let mut out = Array2::<f64>::zeros((n, d));
        for w in 0..2 * half + 1 {
            let rows: Vec<usize> = (0..n)
                .map(|t| reflect_index(t as i64 + w as i64 - half as i64, n))
                .collect();
            let shifted = centred.select(Axis(0), &rows);
            out += &shifted.dot(&self.coef.slice(s![w * d..(w + 1) * d, ..]));
        }
        out += &self.mean;
        Ok(out)
    }
}

/// `Cov(c_a, c_b)` (`k × k`) of frames `a` and `b` from lagged covariances
/// `R(τ) = E[c_t c_{t+τ}ᵀ]` (`(lags + 1) × k × k`): `R(b - a)` when `b >= a`, else
/// `R(a - b)ᵀ`. The Wiener smoother's and the motion prior's block-Toeplitz covariances.
pub(crate) fn lagged_block(autocov: &Array3<f64>, a: usize, b: usize) -> ArrayView2<'_, f64> {
    if b >= a {
        autocov.index_axis(Axis(0), b - a)
    } else {
        autocov.index_axis(Axis(0), a - b).reversed_axes()
    }
}

/// `Σ_t c_t c_{t+τ}ᵀ` for `τ = 0..=lags` over the rows of `c` (`(lags + 1) × k × k`; a lag of
/// at least the number of rows sums nothing). The Wiener smoother's and the motion prior's
/// lagged covariances.
pub(crate) fn lagged_sums(c: &Array2<f64>, lags: usize) -> Array3<f64> {
    let (n, k) = c.dim();
    let mut out = Array3::<f64>::zeros((lags + 1, k, k));
    for tau in 0..=lags.min(n.saturating_sub(1)) {
        let r = c.slice(s![..n - tau, ..]).t().dot(&c.slice(s![tau.., ..]));
        out.index_axis_mut(Axis(0), tau).assign(&r);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two coupled channels and a third that follows the first: a motion whose coordinates
    /// move together.
    fn motion(n: usize) -> Array2<f64> {
        Array2::from_shape_fn((n, 3), |(t, j)| {
            let a = (t as f64 / 11.0).sin() + 0.4 * (t as f64 / 4.3).cos();
            match j {
                0 => a,
                1 => (t as f64 / 17.0).cos(),
                _ => 0.8 * a + 0.1 * (t as f64 / 3.1).sin(),
            }
        })
    }

    /// Fixed pseudo-random noise of std `std` (xorshift, the sum of 12 uniforms).
    fn noise(n: usize, d: usize, std: f64) -> Array2<f64> {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        Array2::from_shape_fn((n, d), |_| {
            std * ((0..12).map(|_| uniform()).sum::<f64>() - 6.0)
        })
    }

    #[test]
    fn the_filter_solves_the_normal_equations() {
        let w = WienerSmoother::fit(motion(300).view(), 6).unwrap();
        let sd = Array1::from(vec![0.05, 0.2, 0.1]);
        let half = 3;
        let f = w.filter(sd.view(), half).unwrap();
        let g = f.coef();
        let d = 3;
        let m = (2 * half + 1) * d;
        // the window covariance written out block by block from the lagged covariances
        let big = Array2::from_shape_fn((m, m), |(r, c)| {
            let (a, b) = (r / d, c / d);
            let lag = a.abs_diff(b);
            let blk = w.autocov().index_axis(Axis(0), lag).to_owned();
            let v = if b >= a {
                blk[[r % d, c % d]]
            } else {
                blk[[c % d, r % d]]
            };
            v + if r == c { sd[r % d] * sd[r % d] } else { 0.0 }
        });
        let lhs = big.dot(&g);
        for r in 0..m {
            for c in 0..d {
                let a = r / d;
                let want = if half >= a {
                    w.autocov()[[half - a, r % d, c]]
                } else {
                    w.autocov()[[a - half, c, r % d]]
                };
                assert!((lhs[[r, c]] - want).abs() < 1e-8, "{r} {c}");
            }
        }
    }

    #[test]
    fn it_removes_noise_and_keeps_a_clean_motion() {
        let clean = motion(400);
        let w = WienerSmoother::fit(clean.view(), 6).unwrap();
        let noisy = &clean + &noise(400, 3, 0.1);
        let err = |a: &Array2<f64>| (a - &clean).mapv(|v| v * v).sum();
        for half in 0..=3 {
            let z = w
                .smooth(noisy.view(), Array1::from_elem(3, 0.1).view(), half)
                .unwrap();
            // a single frame only gains from the coordinates' correlation
            let bound = if half == 0 { 0.9 } else { 0.6 };
            assert!(err(&z) < bound * err(&noisy), "half {half}");
            let kept = w
                .smooth(clean.view(), Array1::zeros(3).view(), half)
                .unwrap();
            // only the ridge moves a clean frame
            let energy = clean.mapv(|v| v * v).sum();
            assert!(err(&kept) < 1e-6 * energy, "half {half}: {}", err(&kept));
        }
        // with noise far above the motion, every frame tends to the mean
        let z = w
            .smooth(noisy.view(), Array1::from_elem(3, 1e4).view(), 2)
            .unwrap();
        assert!((&z - &w.mean()).iter().all(|v| v.abs() < 1e-3));
    }

    #[test]
    fn a_constant_coordinate_without_noise_is_solvable() {
        let mut x = motion(200);
        x.column_mut(1).fill(2.5);
        let w = WienerSmoother::fit(x.view(), 4).unwrap();
        let z = w
            .smooth(x.view(), Array1::from(vec![0.1, 0.0, 0.1]).view(), 2)
            .unwrap();
        assert!(z.column(1).iter().all(|v| (v - 2.5).abs() < 1e-9));
    }

    #[test]
    fn bad_input_is_refused() {
        let w = WienerSmoother::fit(motion(50).view(), 4).unwrap();
        let sd = Array1::from_elem(3, 0.1);
        assert!(WienerSmoother::fit(motion(50).view(), 0).is_err());
        assert!(
            w.smooth(Array2::zeros((5, 2)).view(), sd.view(), 1)
                .is_err()
        );
        assert!(
            w.smooth(motion(5).view(), Array1::zeros(2).view(), 1)
                .is_err()
        );
        let neg = Array1::from(vec![0.1, -0.1, 0.1]);
        let e = w.smooth(motion(5).view(), neg.view(), 1).unwrap_err();
        assert!(e.to_string().contains("noise_std"), "{e}");
        let e = w.smooth(motion(5).view(), sd.view(), 3).unwrap_err();
        assert!(e.to_string().contains("half_window"), "{e}");
        let mut nan = motion(5);
        nan[[2, 1]] = f64::NAN;
        assert!(w.smooth(nan.view(), sd.view(), 1).is_err());
        let bad = Array3::from_elem((3, 3, 3), f64::INFINITY);
        assert!(WienerSmoother::from_parts(Array1::zeros(3), bad, 5).is_err());
        assert!(WienerSmoother::from_parts(Array1::zeros(3), Array3::zeros((3, 3, 3)), 0).is_err());
    }

    #[test]
    fn from_parts_gives_the_same_smoother() {
        let x = motion(120);
        let w = WienerSmoother::fit(x.view(), 4).unwrap();
        let v = WienerSmoother::from_parts(w.mean().to_owned(), w.autocov().to_owned(), w.frames())
            .unwrap();
        let sd = Array1::from_elem(3, 0.05);
        assert_eq!(
            w.smooth(x.view(), sd.view(), 2).unwrap(),
            v.smooth(x.view(), sd.view(), 2).unwrap()
        );
    }
}
