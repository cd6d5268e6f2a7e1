//! The spike detector: each joint against its prediction from the neighbouring frames.
//!
//! Per frame `t` and joint (a group of `group` values) the joint is predicted from the same
//! joint on the frames around it, leaving `t` out: the cubic through `t - 2, t - 1, t + 1,
//! t + 2` (weights `-1/6, 2/3, 2/3, -1/6`), the quadratic through `t - 1, t + 1, t + 2` one
//! frame from an end and the line through the next two frames at an end. The distance of the
//! observed joint to its prediction, over the joint's noise radius `sqrt(Σ σ_j²)` (from the
//! noise estimate) times the prediction's own noise factor `sqrt(1 + Σ w²)`, is the joint's
//! **score**: pure noise gives about 1, a spike its displacement in noise radii. Where the
//! motion is faster than a cubic follows the score of clean joints rises too, so the score
//! is divided by its running median over `2 * LOCAL_HALF + 1` frames of the joint (over
//! `MEDIAN_RADIUS`, never below 1).
//!
//! A joint is flagged when its score reaches `threshold` and is the largest of its joint's
//! scores within two frames (a spike also raises the scores of the frames whose prediction
//! it enters). Flagged joints are replaced by their predictions and the scores recomputed,
//! until nothing new is flagged (at most `MAX_PASSES`). Last, two neighbouring frames of a
//! joint that are both spikes hide each other from the cubic: each such pair is predicted from
//! `t - 2, t - 1, t + 2, t + 3` and flagged when both scores reach `threshold`.
//!
//! Missing values (`NaN`) are never flagged; a prediction that would use one is not made.

use ndarray::{Array2, ArrayView2};

use super::RobustOptions;
use super::frames;
use crate::error::Result;

/// Half width (frames) of the running median that scales the scores.
const LOCAL_HALF: usize = 15;
/// Passes of flagging and re-predicting.
const MAX_PASSES: usize = 4;

/// What [`detect`] found.
#[derive(Debug, Clone)]
pub struct Detection {
    /// Flagged values (`n × d`; all values of a flagged joint).
    pub outliers: Array2<bool>,
    /// The score of every frame and joint (`n × d / group`) on the last pass, in noise radii
    /// (after the running-median scale; 0 where no prediction was made).
    pub score: Array2<f64>,
    /// The motion with every flagged joint replaced by its prediction (missing values stay
    /// `NaN`; everything else bit for bit).
    pub replaced: Array2<f64>,
    /// Passes run.
    pub n_passes: usize,
}

/// Stencil `(offsets, weights)` of the prediction of frame `t` of `n` (`None`: too short).
fn stencil(t: usize, n: usize) -> Option<(&'static [isize], &'static [f64])> {
    const CUBIC: (&[isize], &[f64]) = (
        &[-2, -1, 1, 2],
        &[-1.0 / 6.0, 2.0 / 3.0, 2.0 / 3.0, -1.0 / 6.0],
    );
    const QUAD_L: (&[isize], &[f64]) = (&[-1, 1, 2], &[1.0 / 3.0, 1.0, -1.0 / 3.0]);
    const QUAD_R: (&[isize], &[f64]) = (&[1, -1, -2], &[1.0 / 3.0, 1.0, -1.0 / 3.0]);
    const LINE_L: (&[isize], &[f64]) = (&[1, 2], &[2.0, -1.0]);
    const LINE_R: (&[isize], &[f64]) = (&[-1, -2], &[2.0, -1.0]);
    if n < 5 {
        return None;
    }
    Some(if t >= 2 && t + 2 < n {
        CUBIC
    } else if t == 1 {
        QUAD_L
    } else if t + 2 == n {
        QUAD_R
    } else if t == 0 {
        LINE_L
    } else {
        LINE_R
    })
}

/// The pair stencil: frames `t` and `t + 1` from `t - 2, t - 1, t + 2, t + 3` (cubic).
const PAIR_OFFSETS: [isize; 4] = [-2, -1, 2, 3];
const PAIR_FIRST: [f64; 4] = [-0.3, 1.0, 0.5, -0.2];
const PAIR_SECOND: [f64; 4] = [-0.2, 0.5, 1.0, -0.3];

fn factor(w: &[f64]) -> f64 {
    (1.0 + w.iter().map(|v| v * v).sum::<f64>()).sqrt()
}

/// Flags the spikes of the motion `x` (frames × values, `NaN` = missing, never flagged); see
/// the module documentation.
///
/// # Errors
/// Invalid options (`r.noise_std` must have one value per column) or infinite values.
///
/// # Example
/// ```
/// use gkpca::robust::{self, RobustOptions};
/// use ndarray::Array2;
/// let mut x = Array2::from_shape_fn((200, 6), |(i, j)| {
///     (i as f64 / 20.0 + j as f64).sin() + 0.001 * (((i * 7 + j * 3) % 5) as f64 - 2.0)
/// });
/// for j in 3..6 { x[[100, j]] += 0.03; }
/// let d = robust::detect(x.view(), &RobustOptions::new(vec![0.001; 6])).unwrap();
/// assert!(d.outliers[[100, 3]]);
/// assert_eq!(d.outliers.iter().filter(|&&o| o).count(), 3);
/// ```
pub fn detect(x: ArrayView2<'_, f64>, r: &RobustOptions) -> Result<Detection> {
    super::check_motion(x)?;
    let (n, d) = x.dim();
    r.validate(d)?;
    let group = r.group;
    let ng = d / group;
    let nan = x.mapv(|v| v.is_nan());
    let mut work = frames::interpolate(x, &nan, &vec![0.0; d]);
    let observed = |t: usize, g: usize| (g * group..(g + 1) * group).all(|j| !nan[[t, j]]);
    let radius: Vec<f64> = (0..ng)
        .map(|g| frames::group_radius(&r.noise_std, g * group..(g + 1) * group))
        .collect();
    // rigid joints (a segment of constant length, as the blocks of a pose vector): a spike
    // changes the length, fast motion does not
    let lengths = Lengths::of(x, &nan, group, &radius, r.length_threshold);
    let mut flags = Array2::<bool>::from_elem((n, ng), false);
    let mut score = Array2::<f64>::zeros((n, ng));
    let mut local = Array2::<f64>::ones((n, ng));
    let mut pred = Array2::<f64>::zeros((n, d));
    let mut n_passes = 0;
    for pass in 0..MAX_PASSES {
        n_passes = pass + 1;
        // raw scores and predictions
        let mut raw = Array2::<f64>::zeros((n, ng));
        for t in 0..n {
            let Some((offs, w)) = stencil(t, n) else {
                continue;
            };
            let f = factor(w);
            let frames_of: Vec<usize> = offs.iter().map(|&o| (t as isize + o) as usize).collect();
            for g in 0..ng {
                if !observed(t, g) || frames_of.iter().any(|&s| !observed(s, g)) {
                    continue;
                }
                let mut r2 = 0.0;
                for j in g * group..(g + 1) * group {
                    let p: f64 = frames_of
                        .iter()
                        .zip(w)
                        .map(|(&s, &wi)| wi * work[[s, j]])
                        .sum();
                    pred[[t, j]] = p;
                    r2 += (work[[t, j]] - p).powi(2);
                }
                raw[[t, g]] = r2.max(0.0).sqrt() / (radius[g] * f);
            }
        }
        local = local_scale(&raw);
        score = &raw / &local;
        let mut any = false;
        for t in 0..n {
            for g in 0..ng {
                let s = score[[t, g]];
                if flags[[t, g]] || s < lengths.threshold_of(g, r) || !lengths.changed(x, t, g) {
                    continue;
                }
                let lo = t.saturating_sub(2);
                let hi = (t + 3).min(n);
                if (lo..hi).any(|u| u != t && score[[u, g]] > s) {
                    continue;
                }
                flags[[t, g]] = true;
                any = true;
                for j in g * group..(g + 1) * group {
                    work[[t, j]] = pred[[t, j]];
                }
            }
        }
        if !any {
            break;
        }
    }
    // pairs of neighbouring spikes
    if n >= 6 {
        let f1 = factor(&PAIR_FIRST);
        let f2 = factor(&PAIR_SECOND);
        for t in 2..n - 3 {
            for g in 0..ng {
                if flags[[t, g]] || flags[[t + 1, g]] {
                    continue;
                }
                let src: Vec<usize> = PAIR_OFFSETS
                    .iter()
                    .map(|&o| (t as isize + o) as usize)
                    .collect();
                if !observed(t, g) || !observed(t + 1, g) || src.iter().any(|&s| !observed(s, g)) {
                    continue;
                }
                let (mut a2, mut b2) = (0.0, 0.0);
                for j in g * group..(g + 1) * group {
                    let pa: f64 = src
                        .iter()
                        .zip(&PAIR_FIRST)
                        .map(|(&s, &w)| w * work[[s, j]])
                        .sum();
                    let pb: f64 = src
                        .iter()
                        .zip(&PAIR_SECOND)
                        .map(|(&s, &w)| w * work[[s, j]])
                        .sum();
                    a2 += (work[[t, j]] - pa).powi(2);
                    b2 += (work[[t + 1, j]] - pb).powi(2);
                }
                let sa = a2.max(0.0).sqrt() / (radius[g] * f1 * local[[t, g]]);
                let sb = b2.max(0.0).sqrt() / (radius[g] * f2 * local[[t + 1, g]]);
                let th = lengths.threshold_of(g, r);
                if sa >= th && sb >= th && lengths.changed(x, t, g) && lengths.changed(x, t + 1, g)
                {
                    flags[[t, g]] = true;
                    flags[[t + 1, g]] = true;
                    for j in g * group..(g + 1) * group {
                        let pa: f64 = src
                            .iter()
                            .zip(&PAIR_FIRST)
                            .map(|(&s, &w)| w * work[[s, j]])
                            .sum();
                        let pb: f64 = src
                            .iter()
                            .zip(&PAIR_SECOND)
                            .map(|(&s, &w)| w * work[[s, j]])
                            .sum();
                        work[[t, j]] = pa;
                        work[[t + 1, j]] = pb;
                    }
                }
            }
        }
    }
    let mut outliers = Array2::<bool>::from_elem((n, d), false);
    let mut replaced = x.to_owned();
    for ((t, g), &f) in flags.indexed_iter() {
        if f {
            for j in g * group..(g + 1) * group {
                outliers[[t, j]] = true;
                replaced[[t, j]] = work[[t, j]];
            }
        }
    }
    Ok(Detection {
        outliers,
        score,
        replaced,
        n_passes,
    })
}

/// Per joint the running median of the scores `raw` over `2 * LOCAL_HALF + 1` frames (those
/// with a prediction, `raw > 0`), over `MEDIAN_RADIUS`, at least 1.
fn local_scale(raw: &Array2<f64>) -> Array2<f64> {
    let (n, ng) = raw.dim();
    let mut out = Array2::<f64>::ones((n, ng));
    let mut v = Vec::with_capacity(2 * LOCAL_HALF + 1);
    for g in 0..ng {
        for t in 0..n {
            let lo = t.saturating_sub(LOCAL_HALF);
            let hi = (t + LOCAL_HALF + 1).min(n);
            v.clear();
            v.extend((lo..hi).map(|u| raw[[u, g]]).filter(|&s| s > 0.0));
            if v.len() >= 3 {
                out[[t, g]] = (frames::median(&mut v) / frames::MEDIAN_RADIUS).max(1.0);
            }
        }
    }
    out
}

/// A joint is rigid when its length's robust spread is at most this many noise stds.
const RIGID_SPREAD: f64 = 2.0;

/// The length `|x_g|` of every joint over the frames: its median, its noise std and whether
/// the joint is rigid (its robust spread within `RIGID_SPREAD` noise stds).
struct Lengths {
    group: usize,
    threshold: f64,
    median: Vec<f64>,
    std: Vec<f64>,
    rigid: Vec<bool>,
}

impl Lengths {
    fn of(
        x: ArrayView2<'_, f64>,
        nan: &Array2<bool>,
        group: usize,
        radius: &[f64],
        threshold: f64,
    ) -> Self {
        let (n, d) = x.dim();
        let ng = d / group;
        let (mut median, mut std, mut rigid) = (vec![0.0; ng], vec![1.0; ng], vec![false; ng]);
        let mut v = Vec::with_capacity(n);
        for g in 0..ng {
            let cols = g * group..(g + 1) * group;
            v.clear();
            v.extend(
                (0..n)
                    .filter(|&t| cols.clone().all(|j| !nan[[t, j]]))
                    .map(|t| {
                        cols.clone()
                            .map(|j| x[[t, j]] * x[[t, j]])
                            .sum::<f64>()
                            .sqrt()
                    }),
            );
            if v.len() < 8 || group < 2 {
                continue;
            }
            let m = frames::median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|l| (l - m).abs()).collect();
            let spread = 1.4826 * frames::median(&mut dev);
            // the noise along a segment: one of its `group` coordinates' share of the radius
            let noise = radius[g] / (group as f64).sqrt();
            median[g] = m;
            std[g] = spread.max(noise);
            rigid[g] = m > 0.0 && spread <= RIGID_SPREAD * noise;
        }
        Lengths {
            group,
            threshold,
            median,
            std,
            rigid,
        }
    }

    /// The score threshold of joint `g`: `rigid_threshold` for a rigid joint (its length is
    /// the second evidence), else `threshold`.
    fn threshold_of(&self, g: usize, r: &RobustOptions) -> f64 {
        if self.rigid[g] {
            r.rigid_threshold
        } else {
            r.threshold
        }
    }

    /// Whether joint `g` of frame `t` could be a spike by its length: always for a joint that
    /// is not rigid, else when its length is `threshold` stds off the median.
    fn changed(&self, x: ArrayView2<'_, f64>, t: usize, g: usize) -> bool {
        if !self.rigid[g] {
            return true;
        }
        let l = (g * self.group..(g + 1) * self.group)
            .map(|j| x[[t, j]] * x[[t, j]])
            .sum::<f64>()
            .sqrt();
        (l - self.median[g]).abs() >= self.threshold * self.std[g]
    }
}
