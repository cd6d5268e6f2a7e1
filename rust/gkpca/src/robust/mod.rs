//! Missing values and outliers: gap filling from the learned motion and a robust pre-image.
//!
//! A motion (`n` frames × `d` values) holds `NaN` where a value is missing. [`complete`]
//! returns it complete:
//!
//! 1. **Temporal fill**: every gap is first filled along frames by linear interpolation
//!    (constant before the first and after the last observed frame; a value never observed
//!    takes the model's mean).
//! 2. **Spikes** (with [`RobustOptions`]): [`detect`] flags joints far from their cubic
//!    prediction from the neighbouring frames (in noise radii; joints of constant length
//!    must also be off their length) and replaces them by that prediction; the rest of the
//!    completion sees the replaced motion.
//! 3. **Masked projection and pre-image**, per window of frames (the model's samples), in
//!    parallel batches: the kernel distances to the basis use the observed coordinates only
//!    (weights `w`, scaled to the full width), the projection onto the `k` axes uses those
//!    kernel rows, and the fixed point of Mika et al. updates the missing coordinates freely
//!    while the observed ones are tied to the input with the fidelity `λ w_j` ([`KernelFill`]);
//!    linear PCA solves the masked least squares instead ([`PcaFill`]). The windows are folded
//!    back into frames (each frame the mean of its copies), the gaps refilled, and the
//!    projection repeated (the refilled values entering the kernel with weight
//!    `fill_weight`) until the fill moves less than `tol` (relative to the motion's spread) or
//!    `max_outer` passes. With [`RobustOptions::reweight`] every pass also reweighs the observed joints
//!    by the robust loss ([`Loss`], Huber or Tukey) of their residual against the pre-image
//!    (iteratively reweighted least squares; the residual in units of the larger of the noise
//!    radius and the model's typical residual on that joint); a joint the loss drops (Tukey weight 0, Huber
//!    residual above the threshold) whose temporal residual is above half the threshold is
//!    an outlier too.
//! 4. **Join**: the model's estimates are smoothed along frames (Gaussian, `smooth` frames)
//!    and are also computed on `margin` observed frames on each side of a gap (as if missing
//!    there); their offsets to the observed values there are
//!    ramped across the gap and added, so the fill meets the motion at both ends.
//!
//! Observed values that are not outliers are returned unchanged (bit for bit); outliers come
//! back at their prediction.
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
//! use gkpca::robust::{self, CompleteOptions, FillOptions, KernelFill};
//! use ndarray::Array2;
//! let x = Array2::from_shape_fn((120, 2), |(i, j)| {
//!     let t = i as f64 / 9.0;
//!     if j == 0 { t.cos() } else { t.sin() }
//! });
//! let opts = KpcaOptions { n_components: 6, eigen_solver: EigenSolver::Dense };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
//! let mut gappy = x.clone();
//! for t in 40..70 { gappy[[t, 1]] = f64::NAN; }
//! let fill = KernelFill::kpca(&m, &FillOptions { tol: 1e-8, ..Default::default() }).unwrap();
//! let out = robust::complete(&fill, gappy.view(), &CompleteOptions::default()).unwrap();
//! assert_eq!(out.filled.iter().filter(|&&f| f).count(), 30);
//! assert!((out.poses[[55, 1]] - x[[55, 1]]).abs() < 0.2);
//! ```

mod choose;
mod detect;
mod fill;
mod frames;
mod hankel;
mod prior;

pub use choose::{Candidate, ChooseOptions, Chosen, GapChoice, complete_chosen};
pub use detect::{Detection, detect};
pub use fill::{FillOptions, KernelFill, PcaFill, RowFill};
pub use frames::Loss;
pub use prior::{MotionPrior, PriorOptions};

use ndarray::{Array2, ArrayView2, Axis, s};
use rayon::prelude::*;

use crate::error::{GkpcaError, Result, invalid};

/// Rows per parallel batch (fixed, so results do not depend on the thread count).
const FILL_BATCH: usize = 128;

/// Spike detection and reweighting.
///
/// # Example
/// ```
/// let mut r = gkpca::robust::RobustOptions::new(vec![0.01; 6]);
/// assert!(r.validate(6).is_ok());
/// assert!(r.validate(5).is_err());
/// // the rig: two joints of 3 values, joint 1 below joint 0
/// r.parents = Some(vec![None, Some(0)]);
/// assert!(r.validate(6).is_ok());
/// r.parents = Some(vec![Some(1), Some(0)]); // a cycle
/// assert!(r.validate(6).is_err());
/// ```
#[derive(Debug, Clone)]
pub struct RobustOptions {
    /// The loss of the reweighting.
    pub loss: Loss,
    /// Outlier threshold, in noise radii of a joint (default 4).
    pub threshold: f64,
    /// Noise std of every value of a frame (`d`; e.g. `gkpca.estimate_noise`).
    pub noise_std: Vec<f64>,
    /// Values per joint (3 for positions or bone vectors; must divide `d`).
    pub group: usize,
    /// Score threshold of a joint of constant length, whose length deviation is checked too
    /// ([`detect`]; default 3).
    pub rigid_threshold: f64,
    /// Length deviation (in noise stds of the length) from which a joint of constant length
    /// (a segment of a pose vector) may be a spike ([`detect`]; default 2).
    pub length_threshold: f64,
    /// Score from which a joint of constant length whose length is not off may still be a
    /// spike, when it is a lone one-frame excursion: both one-sided extrapolations miss it
    /// and no other joint of its frame is off ([`detect`]; default 4.5).
    pub turn_threshold: f64,
    /// The parent of every joint (group) when the rig is known (`None`: a joint below the
    /// root, or the rig unknown when the whole field is `None`). A lone excursion is then
    /// only checked against the joints a real turn would move with it: its ancestors, and
    /// every joint below its parent ([`detect`]; default `None`: every joint of the frame).
    pub parents: Option<Vec<Option<usize>>>,
    /// Reweigh the observed joints by the loss in the refill passes (IRLS; default off: the
    /// flagged joints are filled as gaps and the rest kept).
    pub reweight: bool,
}

impl RobustOptions {
    /// Tukey loss, thresholds 4 and 3 (rigid joints), length threshold 2, turn threshold 4.5,
    /// groups of 3 (or 1 when 3 does not divide `d`), no reweighting.
    pub fn new(noise_std: Vec<f64>) -> Self {
        let group = if noise_std.len().is_multiple_of(3) {
            3
        } else {
            1
        };
        RobustOptions {
            loss: Loss::Tukey,
            threshold: 4.0,
            noise_std,
            group,
            rigid_threshold: 3.0,
            length_threshold: 2.0,
            turn_threshold: 4.5,
            parents: None,
            reweight: false,
        }
    }

    /// Checks the threshold (> 0), the noise (`d` finite values ≥ 0), the group and the
    /// parents (one per joint, each another joint, no cycle).
    pub fn validate(&self, d: usize) -> Result<()> {
        for (name, v) in [
            ("threshold", self.threshold),
            ("rigid_threshold", self.rigid_threshold),
            ("length_threshold", self.length_threshold),
            ("turn_threshold", self.turn_threshold),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(name, format!("must be finite and > 0, got {v}")));
            }
        }
        if self.noise_std.len() != d {
            return Err(invalid(
                "noise_std",
                format!(
                    "needs one value per coordinate ({d}), got {}",
                    self.noise_std.len()
                ),
            ));
        }
        if let Some((j, v)) = self
            .noise_std
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(invalid(
                "noise_std",
                format!("value {j} is {v}; must be finite and >= 0"),
            ));
        }
        if self.group == 0 || !d.is_multiple_of(self.group) {
            return Err(invalid(
                "group",
                format!("must divide the {d} values per frame, got {}", self.group),
            ));
        }
        if let Some(parents) = &self.parents {
            check_parents(parents, d / self.group)?;
        }
        Ok(())
    }
}

/// Checks a rig's parents: `ng` entries, each `None` or another joint, and no joint its own
/// ancestor. Every entry is checked before any chain is walked.
fn check_parents(parents: &[Option<usize>], ng: usize) -> Result<()> {
    if parents.len() != ng {
        return Err(invalid(
            "parents",
            format!(
                "needs one entry per joint ({ng}: values per frame / group), got {}",
                parents.len()
            ),
        ));
    }
    if let Some((g, p)) = parents
        .iter()
        .enumerate()
        .find_map(|(g, p)| p.filter(|&p| p >= ng || p == g).map(|p| (g, p)))
    {
        return Err(invalid(
            "parents",
            format!("parents[{g}] = {p} is not another joint of the {ng} (or none)"),
        ));
    }
    if let Some(g) = (0..ng).find(|&g| ancestors(parents, g).any(|a| a == g)) {
        return Err(invalid(
            "parents",
            format!("joint {g} is its own ancestor (a cycle)"),
        ));
    }
    Ok(())
}

/// The ancestors of joint `g` in a rig's `parents` (every entry a joint index), nearest
/// first; at most `parents.len()` of them, so a cycle ends too.
pub(crate) fn ancestors(parents: &[Option<usize>], g: usize) -> impl Iterator<Item = usize> + '_ {
    std::iter::successors(parents[g], |&q| parents[q]).take(parents.len())
}

/// Options of [`complete`].
///
/// # Example
/// ```
/// let o = gkpca::robust::CompleteOptions { max_outer: 0, ..Default::default() };
/// assert!(o.validate().is_err());
/// ```
#[derive(Debug, Clone)]
pub struct CompleteOptions {
    /// Frames per model sample (the estimator's `window`).
    pub window: usize,
    /// Refill passes (≥ 1).
    pub max_outer: usize,
    /// Stop when the fill moves less than `tol` × the motion's RMS spread.
    pub tol: f64,
    /// Weight of the refilled values in the kernel distances of later passes, in `[0, 1]`.
    pub fill_weight: f64,
    /// Observed frames on each side of a gap where the model's estimate is joined.
    pub margin: usize,
    /// Std (frames) of the Gaussian smoothing of the model's estimates along frames before
    /// the join (0: none).
    pub smooth: f64,
    /// Spike detection and reweighting (`None`: off).
    pub robust: Option<RobustOptions>,
}

impl Default for CompleteOptions {
    fn default() -> Self {
        CompleteOptions {
            window: 1,
            max_outer: 3,
            tol: 1e-4,
            fill_weight: 0.0,
            margin: 3,
            smooth: 2.0,
            robust: None,
        }
    }
}

impl CompleteOptions {
    /// Checks `window ≥ 1`, `max_outer ≥ 1`, `tol ≥ 0` and `fill_weight` in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        if self.window < 1 {
            return Err(invalid("window", "must be >= 1"));
        }
        if self.max_outer < 1 {
            return Err(invalid("max_outer", "must be >= 1"));
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(invalid(
                "tol",
                format!("must be finite and >= 0, got {}", self.tol),
            ));
        }
        if !(self.smooth.is_finite() && self.smooth >= 0.0) {
            return Err(invalid(
                "smooth",
                format!("must be finite and >= 0, got {}", self.smooth),
            ));
        }
        if !(0.0..=1.0).contains(&self.fill_weight) {
            return Err(invalid(
                "fill_weight",
                format!("must be in [0, 1], got {}", self.fill_weight),
            ));
        }
        Ok(())
    }
}

/// The output of [`complete`].
#[derive(Debug, Clone)]
pub struct Completed {
    /// The complete motion (`n × d`).
    pub poses: Array2<f64>,
    /// What was missing (`NaN` in the input) and filled.
    pub filled: Array2<bool>,
    /// Observed values flagged as outliers (and replaced by the fill).
    pub outliers: Array2<bool>,
    /// The final weight of every value (0: missing or outlier).
    pub weights: Array2<f64>,
    /// Refill passes run.
    pub n_outer: usize,
}

/// Linear interpolation along frames across the `NaN` of every column (constant at the ends;
/// a column with no value takes 0).
///
/// # Errors
/// An empty motion or an infinite value (naming its frame and column).
///
/// # Example
/// ```
/// use ndarray::array;
/// let x = array![[0.0], [f64::NAN], [2.0]];
/// assert_eq!(gkpca::robust::interpolate(x.view()).unwrap()[[1, 0]], 1.0);
/// ```
pub fn interpolate(x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
    check_motion(x)?;
    let missing = x.mapv(|v| v.is_nan());
    Ok(frames::interpolate(x, &missing, &vec![0.0; x.ncols()]))
}

fn check_motion(x: ArrayView2<'_, f64>) -> Result<()> {
    if x.nrows() == 0 || x.ncols() == 0 {
        return Err(GkpcaError::Empty {
            what: "x",
            reason: "at least one frame and one value are required".into(),
        });
    }
    for (row, r) in x.rows().into_iter().enumerate() {
        if let Some((col, &value)) = r.iter().enumerate().find(|(_, v)| v.is_infinite()) {
            return Err(GkpcaError::NonFinite {
                what: "x",
                row,
                col,
                value,
            });
        }
    }
    Ok(())
}

/// Completes the motion `x` (frames × values, `NaN` = missing) with the model `fill` (see the
/// module documentation).
///
/// # Errors
/// Invalid options, a width unlike the model's (`window` × values per frame), fewer frames
/// than `window`, infinite values, or nothing observed at all.
pub fn complete<F: RowFill + ?Sized>(
    fill: &F,
    x: ArrayView2<'_, f64>,
    opts: &CompleteOptions,
) -> Result<Completed> {
    opts.validate()?;
    check_motion(x)?;
    let (n, d) = x.dim();
    let w = opts.window;
    if fill.width() != w * d {
        return Err(GkpcaError::ShapeMismatch {
            what: "x",
            expected: format!(
                "{} values per frame (model width {} / window {w})",
                fill.width() / w,
                fill.width()
            ),
            got: format!("{d} values per frame (shape [{n}, {d}])"),
        });
    }
    if n < w {
        return Err(invalid(
            "x",
            format!("has {n} frames, fewer than window={w}"),
        ));
    }
    if let Some(r) = &opts.robust {
        r.validate(d)?;
    }
    let nan = x.mapv(|v| v.is_nan());
    if nan.iter().all(|&m| m) {
        return Err(GkpcaError::Empty {
            what: "x",
            reason: "every value is missing (NaN); nothing to fill from".into(),
        });
    }
    let mean_row = fill.mean_row();
    let frame_mean: Vec<f64> = (0..d)
        .map(|j| (0..w).map(|s| mean_row[s * d + j]).sum::<f64>() / w as f64)
        .collect();
    // temporal fill and the spike detector
    let missing = nan.clone();
    let mut outliers = Array2::<bool>::from_elem((n, d), false);
    // the spikes: flagged and replaced by their prediction from the neighbouring frames
    // (closer than the model's fill of a single frame); the rest sees the replaced motion
    let replaced;
    let x = match &opts.robust {
        Some(r) => {
            let det = detect::detect(x, r)?;
            outliers = det.outliers;
            replaced = det.replaced;
            replaced.view()
        }
        None => x,
    };
    // the reweighting (IRLS) of the observed joints, when asked for
    let reweight = opts.robust.as_ref().filter(|r| r.reweight);
    let mut cur = frames::interpolate(x, &missing, &frame_mean);
    let est = frames::dilate(&missing, opts.margin);
    let spread = {
        let v = cur.var_axis(Axis(0), 0.0).mean().unwrap_or(0.0).sqrt();
        if v > 0.0 && v.is_finite() { v } else { 1.0 }
    };
    // robust weights per value (1: trusted)
    let mut rw = Array2::<f64>::ones((n, d));
    let mut scales = vec![1.0; reweight.map_or(0, |r| d / r.group)];
    let mut z = cur.clone();
    let mut n_outer = 0;
    for pass in 0..opts.max_outer {
        n_outer = pass + 1;
        let mut kw = Array2::<f64>::zeros((n, d));
        let mut fw = Array2::<f64>::zeros((n, d));
        for ((t, j), v) in kw.indexed_iter_mut() {
            if est[[t, j]] {
                *v = if pass > 0 { opts.fill_weight } else { 0.0 };
            } else {
                *v = rw[[t, j]];
                fw[[t, j]] = rw[[t, j]];
            }
        }
        let xr = frames::stack(&cur, w);
        let mut kwr = frames::stack(&kw, w);
        let fwr = frames::stack(&fw, w);
        // a window with nothing observed is projected from its temporal fill
        for mut row in kwr.rows_mut() {
            if row.iter().all(|&v| v <= 0.0) {
                row.fill(1.0);
            }
        }
        // only the windows that hold an estimated value (or, for the reweighting, a value
        // not fully trusted; every window on the first pass) need the pre-image
        let estr = frames::stack(&est, w);
        let rwr = frames::stack(&rw, w);
        let rows: Vec<usize> = (0..xr.nrows())
            .filter(|&r| {
                estr.row(r).iter().any(|&e| e)
                    || (reweight.is_some() && (pass == 0 || rwr.row(r).iter().any(|&v| v < 1.0)))
            })
            .collect();
        let xs = xr.select(Axis(0), &rows);
        let ks = kwr.select(Axis(0), &rows);
        let fs = fwr.select(Axis(0), &rows);
        let m = rows.len();
        let parts: Vec<Array2<f64>> = (0..m.div_ceil(FILL_BATCH))
            .into_par_iter()
            .map(|t| {
                let (r0, r1) = (t * FILL_BATCH, ((t + 1) * FILL_BATCH).min(m));
                fill.fill_rows(
                    xs.slice(s![r0..r1, ..]),
                    ks.slice(s![r0..r1, ..]),
                    fs.slice(s![r0..r1, ..]),
                )
            })
            .collect();
        let mut zr = xr.clone();
        let mut next = 0;
        for p in &parts {
            for row in p.rows() {
                zr.row_mut(rows[next]).assign(&row);
                next += 1;
            }
        }
        z = frames::fold(&zr, n, d, w);
        if !z.iter().all(|v| v.is_finite()) {
            return Err(GkpcaError::Numerical {
                stage: "the masked pre-image",
                reason: "a filled value is not finite".into(),
            });
        }
        let mut change = 0.0f64;
        for ((t, j), v) in cur.indexed_iter_mut() {
            if missing[[t, j]] {
                change = change.max((z[[t, j]] - *v).abs());
                *v = z[[t, j]];
            }
        }
        if let Some(r) = reweight {
            for (g, scale_g) in scales.iter_mut().enumerate() {
                let cols = g * r.group..(g + 1) * r.group;
                let radius = frames::group_radius(&r.noise_std, cols.clone());
                let u: Vec<Option<f64>> = (0..n)
                    .map(|t| {
                        (!cols.clone().any(|j| est[[t, j]])).then(|| {
                            let r2: f64 =
                                cols.clone().map(|j| (x[[t, j]] - z[[t, j]]).powi(2)).sum();
                            r2.max(0.0).sqrt() / radius
                        })
                    })
                    .collect();
                // the model's own error on this joint sets the scale when it is above the
                // noise's (a residual of pure noise has a median near 0.9 radii)
                // (from the first pass, where every window was projected)
                if pass == 0 {
                    let mut seen: Vec<f64> = u.iter().flatten().copied().collect();
                    *scale_g = if seen.is_empty() {
                        1.0
                    } else {
                        (frames::median(&mut seen) / frames::MEDIAN_RADIUS).max(1.0)
                    };
                }
                let scale = *scale_g;
                for (t, ut) in u.iter().enumerate() {
                    let Some(ut) = ut else { continue };
                    let wt = r.loss.weight(ut / scale, r.threshold);
                    for j in cols.clone() {
                        change = change.max((rw[[t, j]] - wt).abs() * spread);
                        rw[[t, j]] = wt;
                    }
                }
            }
        }
        if change <= opts.tol * spread {
            break;
        }
    }
    // the per-frame estimates jitter from frame to frame: smooth them along frames (the
    // engine's Gaussian filter) before joining them to the motion
    if opts.smooth > 0.0 && n > 1 {
        z = crate::temporal::gaussian(z.view(), opts.smooth)?;
    }
    let est_final = frames::dilate(&missing, opts.margin);
    let joined = frames::join_offsets(x, &z, &missing, &est_final);
    let mut poses = x.to_owned();
    let mut weights = rw;
    for ((t, j), v) in poses.indexed_iter_mut() {
        if missing[[t, j]] {
            *v = joined[[t, j]];
            weights[[t, j]] = 0.0;
        } else if outliers[[t, j]] {
            weights[[t, j]] = 0.0;
        }
    }
    Ok(Completed {
        poses,
        filled: nan,
        outliers,
        weights,
        n_outer,
    })
}

#[cfg(test)]
mod tests;
