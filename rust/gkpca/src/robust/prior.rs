//! The motion prior: how the training motion moves over time, for runs of whole missing
//! frames.
//!
//! A run of whole frames has no observed value to project, and the take's own dynamics (the
//! delay-embedded fill) need the take to repeat itself. The prior learns the training
//! motion's dynamics instead: its principal axes (the share `variance` of the pose variance)
//! and the autocovariance of the frames' scores on them, `R(τ) = E[s_t s_{t+τ}ᵀ]` for lags
//! `τ = 0..=max_lag` (the biased estimate, `1/N` at every lag, so every block-Toeplitz matrix
//! built from it is positive semi-definite). At fill time the take's own complete frames are
//! added to it ([`MotionPrior::with_take`]: each counts as one more training frame), so a take
//! of another subject or a different movement brings its own dynamics. A gap's frames are
//! then the Gaussian conditional mean of their scores given the observed frames next to it
//! (kriging with that covariance; a ridge of `RIDGE` times the mean variance stands for the
//! noise).

use ndarray::{Array1, Array2, Array3, ArrayView1, ArrayView2, ArrayView3, Axis, s};

use crate::error::{Result, invalid};
use crate::temporal::wiener::{lagged_block, lagged_sums};
use crate::validate::check_matrix;

/// The ridge added to the observed frames' covariance, relative to its mean diagonal.
const RIDGE: f64 = 1e-2;

/// Observed frames on each side of a run that the fill conditions on.
pub(super) const PRIOR_CONTEXT: usize = 4;

/// Options of [`MotionPrior::fit`].
///
/// # Example
/// ```
/// let o = gkpca::robust::PriorOptions { variance: 1.5, ..Default::default() };
/// assert!(o.validate().is_err());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PriorOptions {
    /// Share of the pose variance the axes keep, in `(0, 1]`.
    pub variance: f64,
    /// The longest lag of the autocovariance (frames); a gap with its context must span at
    /// most this many frames plus one.
    pub max_lag: usize,
}

impl Default for PriorOptions {
    fn default() -> Self {
        PriorOptions {
            variance: 0.99,
            max_lag: 128,
        }
    }
}

impl PriorOptions {
    /// Checks `variance` in `(0, 1]` and `max_lag ≥ 1`.
    pub fn validate(&self) -> Result<()> {
        if !(self.variance > 0.0 && self.variance <= 1.0) {
            return Err(invalid(
                "variance",
                format!("must be in (0, 1], got {}", self.variance),
            ));
        }
        if self.max_lag < 1 {
            return Err(invalid("max_lag", "must be >= 1"));
        }
        Ok(())
    }
}

/// The training motion's dynamics: mean pose, principal axes and the autocovariance of the
/// scores on them (see the module's text).
///
/// # Example
/// ```
/// use gkpca::robust::{MotionPrior, PriorOptions};
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((400, 4), |(t, j)| ((t as f64) / 8.0 + j as f64).sin());
/// let p = MotionPrior::fit(x.view(), &PriorOptions::default()).unwrap();
/// assert_eq!(p.width(), 4);
/// assert_eq!(p.max_lag(), 128);
/// // frames 100..130 from the 4 frames on each side
/// let known: Vec<usize> = (96..100).chain(130..134).collect();
/// let want: Vec<usize> = (100..130).collect();
/// let z = p.condition(x.view(), &known, &want).unwrap();
/// assert!((z[[15, 0]] - x[[115, 0]]).abs() < 0.1);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct MotionPrior {
    mean: Array1<f64>,
    axes: Array2<f64>,
    autocov: Array3<f64>,
    frames: usize,
}

impl MotionPrior {
    /// Fits the prior on `poses` (frames × values, in time order).
    ///
    /// # Errors
    /// Invalid options; fewer than 2 frames, a non-finite value, or poses without variance.
    ///
    /// # Example
    /// ```
    /// use gkpca::robust::{MotionPrior, PriorOptions};
    /// use ndarray::array;
    /// let still = array![[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]];
    /// assert!(MotionPrior::fit(still.view(), &PriorOptions::default()).is_err());
    /// ```
    pub fn fit(poses: ArrayView2<'_, f64>, opts: &PriorOptions) -> Result<Self> {
        opts.validate()?;
        check_matrix("poses", poses)?;
        let (n, d) = poses.dim();
        if n < 2 {
            return Err(invalid(
                "poses",
                format!("a motion prior needs at least 2 frames, got {n}"),
            ));
        }
        let pca = crate::Pca::fit(poses, n.min(d))?;
        let k = super::frames::rank_for(&pca.explained_variance().to_owned(), opts.variance);
        let axes = pca.components().slice(s![..k, ..]).to_owned();
        let mean = pca.mean().to_owned();
        let scores = (&poses - &mean).dot(&axes.t());
        let autocov = lagged_sums(&scores, opts.max_lag.min(n - 1)) / n as f64;
        Ok(MotionPrior {
            mean,
            axes,
            autocov,
            frames: n,
        })
    }

    /// Rebuilds a prior from its arrays: the mean (`d`), the axes (`k × d`), the
    /// autocovariance (`(max_lag + 1) × k × k`) and the number of frames it was fitted on, as
    /// from a model file.
    ///
    /// # Errors
    /// Shapes that do not agree, no axis, no frame, or a non-finite value.
    ///
    /// # Example
    /// ```
    /// use gkpca::robust::MotionPrior;
    /// use ndarray::{Array1, Array2, Array3};
    /// let p = MotionPrior::from_parts(Array1::zeros(3), Array2::eye(3), Array3::zeros((5, 3, 3)), 10);
    /// assert_eq!(p.unwrap().max_lag(), 4);
    /// let bad = MotionPrior::from_parts(Array1::zeros(3), Array2::eye(3), Array3::zeros((5, 2, 2)), 10);
    /// assert!(bad.is_err());
    /// ```
    pub fn from_parts(
        mean: Array1<f64>,
        axes: Array2<f64>,
        autocov: Array3<f64>,
        frames: usize,
    ) -> Result<Self> {
        let (k, d) = axes.dim();
        let (l, k1, k2) = autocov.dim();
        if k == 0 || d != mean.len() {
            return Err(invalid(
                "prior",
                format!(
                    "the axes ({k} x {d}) must be at least one row of the mean's {} values",
                    mean.len()
                ),
            ));
        }
        if l == 0 || k1 != k || k2 != k {
            return Err(invalid(
                "prior",
                format!("the autocovariance ({l} x {k1} x {k2}) must be lags x {k} x {k}"),
            ));
        }
        if frames == 0 {
            return Err(invalid("prior", "was fitted on no frame"));
        }
        let finite = mean.iter().chain(axes.iter()).chain(autocov.iter());
        if !finite.into_iter().all(|v| v.is_finite()) {
            return Err(invalid("prior", "holds a value that is not finite"));
        }
        Ok(MotionPrior {
            mean,
            axes,
            autocov,
            frames,
        })
    }

    /// The prior with the frames of `x` that `complete` marks added to its autocovariance
    /// (lags up to `max_lag`, and the prior's own), each counting as one training frame: the
    /// sums of lagged products of the scores, over the training frames and those frames.
    ///
    /// # Example
    /// ```
    /// use gkpca::robust::{MotionPrior, PriorOptions};
    /// use ndarray::Array2;
    /// let x = Array2::from_shape_fn((200, 3), |(t, j)| ((t as f64) / 7.0 + j as f64).sin());
    /// let p = MotionPrior::fit(x.view(), &PriorOptions::default()).unwrap();
    /// let q = p.with_take(x.view(), &vec![true; 200], 40);
    /// assert_eq!((q.frames(), q.max_lag()), (400, 40));
    /// ```
    pub fn with_take(&self, x: ArrayView2<'_, f64>, complete: &[bool], max_lag: usize) -> Self {
        let lags = max_lag.min(self.max_lag());
        let n = x.nrows().min(complete.len());
        let mut scores = (&x.slice(s![..n, ..]) - &self.mean).dot(&self.axes.t());
        for (t, mut row) in scores.rows_mut().into_iter().enumerate() {
            if !complete[t] || !row.iter().all(|v| v.is_finite()) {
                row.fill(0.0);
            }
        }
        let used = (0..n).filter(|&t| complete[t]).count();
        let total = (self.frames + used) as f64;
        let prior = self.autocov.slice(s![..=lags, .., ..]).to_owned() * self.frames as f64;
        let autocov = (prior + lagged_sums(&scores, lags)) / total;
        MotionPrior {
            mean: self.mean.clone(),
            axes: self.axes.clone(),
            autocov,
            frames: self.frames + used,
        }
    }

    /// The frames the autocovariance was estimated from.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The mean pose (`d`).
    pub fn mean(&self) -> ArrayView1<'_, f64> {
        self.mean.view()
    }

    /// The principal axes, one per row (`k × d`).
    pub fn axes(&self) -> ArrayView2<'_, f64> {
        self.axes.view()
    }

    /// The autocovariance of the scores, `R(τ)` at index `τ` (`(max_lag + 1) × k × k`).
    pub fn autocov(&self) -> ArrayView3<'_, f64> {
        self.autocov.view()
    }

    /// Values per pose.
    pub fn width(&self) -> usize {
        self.mean.len()
    }

    /// The longest lag the prior knows.
    pub fn max_lag(&self) -> usize {
        self.autocov.dim().0 - 1
    }

    /// `Cov(s_a, s_b)`, `k × k`.
    fn cov(&self, a: usize, b: usize) -> ArrayView2<'_, f64> {
        lagged_block(&self.autocov, a, b)
    }

    /// The conditional mean of the poses at frames `want` given the poses of `x` at frames
    /// `known` (rows of `x`, complete), one row per frame of `want`. `None` when `known` is
    /// empty, two frames lie more than [`MotionPrior::max_lag`] apart, `x` has the wrong width,
    /// or the solve fails.
    pub fn condition(
        &self,
        x: ArrayView2<'_, f64>,
        known: &[usize],
        want: &[usize],
    ) -> Option<Array2<f64>> {
        let k = self.axes.nrows();
        if known.is_empty() || x.ncols() != self.width() {
            return None;
        }
        let frames = known.iter().chain(want);
        let lo = *frames.clone().min()?;
        if frames.max()? - lo > self.max_lag() || known.iter().any(|&t| t >= x.nrows()) {
            return None;
        }
        let no = known.len() * k;
        let mut coo = Array2::<f64>::zeros((no, no));
        for (i, &a) in known.iter().enumerate() {
            for (j, &b) in known.iter().enumerate() {
                coo.slice_mut(s![i * k..(i + 1) * k, j * k..(j + 1) * k])
                    .assign(&self.cov(a, b));
            }
        }
        let lam = RIDGE * coo.diag().sum() / no as f64;
        coo.diag_mut()
            .mapv_inplace(|v| v + lam.max(f64::MIN_POSITIVE));
        let obs = x.select(Axis(0), known);
        let so = (&obs - &self.mean).dot(&self.axes.t());
        let rhs = Array1::from_iter(so.iter().copied());
        let y = super::fill::cholesky_solve(coo, rhs)?;
        let mut out = Array2::<f64>::zeros((want.len(), k));
        for (r, &t) in want.iter().enumerate() {
            let mut row = out.row_mut(r);
            for (i, &a) in known.iter().enumerate() {
                row += &self.cov(t, a).dot(&y.slice(s![i * k..(i + 1) * k]));
            }
        }
        let z = out.dot(&self.axes) + &self.mean;
        z.iter().all(|v| v.is_finite()).then_some(z)
    }
}

/// The prior's fill of every run of whole missing frames of `mask` (others keep `lin`): the
/// prior with the take's complete frames added ([`MotionPrior::with_take`]), then the
/// conditional mean given the complete frames among the `context` on each side, also written
/// on the `margin` observed frames on each side (for the join). A run the prior cannot span
/// keeps `lin`.
pub(super) fn prior_fill(
    prior: &MotionPrior,
    x: ArrayView2<'_, f64>,
    mask: &Array2<bool>,
    context: usize,
    margin: usize,
    lin: &Array2<f64>,
) -> Array2<f64> {
    let n = x.nrows();
    let whole: Vec<bool> = mask
        .rows()
        .into_iter()
        .map(|r| r.iter().all(|&m| m))
        .collect();
    let complete: Vec<bool> = mask
        .rows()
        .into_iter()
        .map(|r| !r.iter().any(|&m| m))
        .collect();
    let mut out = lin.clone();
    let runs = super::frames::runs(whole.iter().copied());
    let side = context.max(margin);
    let span = runs
        .iter()
        .map(|(a, b)| b - a + 2 * side)
        .max()
        .unwrap_or(0);
    if span == 0 {
        return out;
    }
    let prior = prior.with_take(x, &complete, span);
    for (a, b) in runs {
        let lo = a.saturating_sub(side);
        let hi = (b + side).min(n);
        let known: Vec<usize> = (a.saturating_sub(context)..a)
            .chain(b..(b + context).min(n))
            .filter(|&t| complete[t])
            .collect();
        let want: Vec<usize> = (lo..hi).collect();
        if let Some(z) = prior.condition(x, &known, &want) {
            for (r, &t) in want.iter().enumerate() {
                if (a..b).contains(&t) || complete[t] {
                    out.row_mut(t).assign(&z.row(r));
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wave(n: usize, d: usize) -> Array2<f64> {
        Array2::from_shape_fn((n, d), |(t, j)| {
            let f = t as f64 / 11.0;
            (f + j as f64 * 0.7).sin() + 0.3 * (2.0 * f + j as f64).cos()
        })
    }

    /// The conditional mean is the kriging formula written out densely in the test (an
    /// independent oracle: one block-Toeplitz matrix and a plain solve).
    #[test]
    fn condition_is_the_dense_gaussian_conditional() {
        let x = wave(300, 5);
        let p = MotionPrior::fit(x.view(), &PriorOptions::default()).unwrap();
        let k = p.axes().nrows();
        let known = [40usize, 41, 42, 43, 60, 61, 62];
        let want = [44usize, 50, 59];
        let all: Vec<usize> = known.iter().chain(&want).copied().collect();
        let big = Array2::from_shape_fn((all.len() * k, all.len() * k), |(r, c)| {
            let (a, b) = (all[r / k], all[c / k]);
            let lag = a.abs_diff(b);
            let m = p.autocov().index_axis(Axis(0), lag).to_owned();
            if b >= a {
                m[[r % k, c % k]]
            } else {
                m[[c % k, r % k]]
            }
        });
        let no = known.len() * k;
        let mut coo = big.slice(s![..no, ..no]).to_owned();
        let lam = RIDGE * coo.diag().sum() / no as f64;
        coo.diag_mut().mapv_inplace(|v| v + lam);
        let so = (&x.select(Axis(0), &known) - &p.mean()).dot(&p.axes().t());
        let rhs = Array1::from_iter(so.iter().copied());
        // Gauss–Jordan on the dense system, independent of the Cholesky in the engine
        let mut aug = ndarray::concatenate![Axis(1), coo, rhs.insert_axis(Axis(1))];
        for i in 0..no {
            let piv = aug[[i, i]];
            let row = aug.row(i).to_owned() / piv;
            aug.row_mut(i).assign(&row);
            for r in 0..no {
                if r != i {
                    let f = aug[[r, i]];
                    let rr = aug.row(r).to_owned() - &row * f;
                    aug.row_mut(r).assign(&rr);
                }
            }
        }
        let y = aug.column(no).to_owned();
        let cwo = big.slice(s![no.., ..no]);
        let sw = cwo.dot(&y).into_shape_with_order((want.len(), k)).unwrap();
        let oracle = sw.dot(&p.axes()) + p.mean();
        let got = p.condition(x.view(), &known, &want).unwrap();
        for (g, o) in got.iter().zip(oracle.iter()) {
            assert!((g - o).abs() < 1e-9, "{g} vs {o}");
        }
    }

    /// On a smooth periodic motion the prior fills a 30-frame run of whole frames far better
    /// than a straight line across it (20 times less squared error).
    #[test]
    fn a_run_of_whole_frames_follows_the_training_dynamics() {
        let train = wave(600, 6);
        let p = MotionPrior::fit(train.view(), &PriorOptions::default()).unwrap();
        let take = wave(700, 6).slice(s![100.., ..]).to_owned();
        let mut mask = Array2::from_elem(take.dim(), false);
        mask.slice_mut(s![200..230, ..]).fill(true);
        let lin = super::super::frames::interpolate(take.view(), &mask, &[0.0; 6]);
        let z = prior_fill(&p, take.view(), &mask, 4, 3, &lin);
        let err = |f: &Array2<f64>, a: usize, b: usize| {
            (f.slice(s![a..b, ..]).to_owned() - take.slice(s![a..b, ..]))
                .mapv(|v| v * v)
                .sum()
        };
        let (e, el) = (err(&z, 200, 230), err(&lin, 200, 230));
        assert!(e < 0.05 * el, "{e} vs {el}");
        // a run at the take's start has frames on one side only: still far closer than the
        // constant the linear fill holds there
        let mut start = Array2::from_elem(take.dim(), false);
        start.slice_mut(s![..20, ..]).fill(true);
        let lin0 = super::super::frames::interpolate(take.view(), &start, &[0.0; 6]);
        let z0 = prior_fill(&p, take.view(), &start, 4, 3, &lin0);
        let (e, el) = (err(&z0, 0, 20), err(&lin0, 0, 20));
        assert!(e < 0.2 * el, "{e} vs {el}");
        // observed frames outside the run's margins keep the linear fill (= the input)
        assert_eq!(z.row(100), take.row(100));
    }

    /// The take's complete frames enter the lagged sums densely (an oracle written out per
    /// pair of frames), and what a frame that is not complete holds changes nothing: a run
    /// hidden to choose the fill cannot leak into its own fill.
    #[test]
    fn the_take_adds_its_complete_frames_and_nothing_else() {
        let p = MotionPrior::fit(wave(300, 4).view(), &PriorOptions::default()).unwrap();
        let mut take = wave(400, 4).slice(s![50..250, ..]).to_owned();
        let complete: Vec<bool> = (0..200).map(|t| !(80..110).contains(&t)).collect();
        let q = p.with_take(take.view(), &complete, 20);
        assert_eq!((q.frames(), q.max_lag()), (300 + 170, 20));
        let scores = (&take - &p.mean()).dot(&p.axes().t());
        for tau in [0usize, 1, 7, 20] {
            let mut r = p.autocov().index_axis(Axis(0), tau).to_owned() * 300.0;
            for t in 0..200 - tau {
                if complete[t] && complete[t + tau] {
                    let a = scores.row(t).insert_axis(Axis(1));
                    r += &a.dot(&scores.row(t + tau).insert_axis(Axis(0)));
                }
            }
            r /= 470.0;
            let got = q.autocov().index_axis(Axis(0), tau).to_owned();
            assert!((&got - &r).iter().all(|v| v.abs() < 1e-12), "lag {tau}");
        }
        take.slice_mut(s![80..110, ..]).fill(1e6);
        assert_eq!(p.with_take(take.view(), &complete, 20), q);
    }

    #[test]
    fn bad_parts_and_options_are_refused() {
        assert!(
            PriorOptions {
                max_lag: 0,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        let nan = Array1::from_elem(2, f64::NAN);
        let parts = |m, f| MotionPrior::from_parts(m, Array2::eye(2), Array3::zeros((3, 2, 2)), f);
        assert!(parts(nan, 5).is_err());
        assert!(parts(Array1::zeros(2), 0).is_err());
        assert!(parts(Array1::zeros(2), 5).is_ok());
        let p = MotionPrior::fit(wave(50, 3).view(), &PriorOptions::default()).unwrap();
        assert_eq!(p.max_lag(), 49);
        // a span longer than the prior knows, or a pose of the wrong width: no conditional
        let x = wave(200, 3);
        assert!(p.condition(x.view(), &[0], &[60]).is_none());
        assert!(p.condition(wave(10, 4).view(), &[0], &[1]).is_none());
        assert!(p.condition(x.view(), &[], &[1]).is_none());
    }
}
