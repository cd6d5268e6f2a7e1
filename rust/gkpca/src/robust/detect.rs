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
//! it enters). A joint whose length hardly varies over the take (a segment of a pose
//! vector, its robust spread within `RIGID_SPREAD` noise stds) needs a second piece of
//! evidence, as fast motion turns a segment without changing its length: its length must be
//! `length_threshold` noise stds off its median; such joints use `rigid_threshold` instead
//! of `threshold`, and a neighbour whose length is not off does not outrank them.
//!
//! A spike can also turn a segment without changing its length (a displacement across the
//! segment, a marker taking the place of one at the same distance). A rigid joint whose
//! length is not off, the largest score within two frames, is flagged still when either
//! - it is a **lone one-frame excursion**: its score reaches `turn_threshold`; both one-sided
//!   extrapolations (the line through `t - 2, t - 1` and the one through `t + 1, t + 2`)
//!   miss it by `ONE_SIDED` noise radii (times their factor `sqrt(6)` and the running
//!   median), where at a velocity change (a foot at a heel strike) the joint lies on one of
//!   them; and no other joint of its frame is flagged or `ALONE` noise radii off its
//!   prediction (unscaled), where a joint of the body that turns also turns the segments
//!   below it (measured on the evaluation's takes, such turns, real or glitches of the
//!   capture, are what flagging them without this condition lost); or
//! - it is a **swap**: its score reaches `rigid_threshold` and its vector is within
//!   `SWAP_NEAR` noise radii of another joint's, the two `SWAP_APART` apart on frames
//!   `t - 1` and `t + 1`.
//!
//! Flagged joints are replaced by their predictions and the scores recomputed,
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
    let related = related_joints(r.parents.as_deref(), ng);
    let mut flags = Array2::<bool>::from_elem((n, ng), false);
    let mut score = Array2::<f64>::zeros((n, ng));
    let mut local;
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
        // pairs first: a pair raises its outer neighbours' scores above its own
        let mut near_pair = Array2::<bool>::from_elem((n, ng), false);
        let mut any = false;
        if n >= 6 {
            let (f1, f2) = (factor(&PAIR_FIRST), factor(&PAIR_SECOND));
            for t in 2..n - 3 {
                for g in 0..ng {
                    if flags[[t, g]]
                        || flags[[t + 1, g]]
                        || near_pair[[t, g]]
                        || !observed(t, g)
                        || !observed(t + 1, g)
                        || PAIR_OFFSETS
                            .iter()
                            .any(|&o| !observed((t as isize + o) as usize, g))
                    {
                        continue;
                    }
                    let cols = g * group..(g + 1) * group;
                    let pair = |wts: &[f64; 4], j: usize| -> f64 {
                        PAIR_OFFSETS
                            .iter()
                            .zip(wts)
                            .map(|(&o, &wi)| wi * work[[(t as isize + o) as usize, j]])
                            .sum()
                    };
                    let (mut a2, mut b2) = (0.0, 0.0);
                    for j in cols.clone() {
                        a2 += (work[[t, j]] - pair(&PAIR_FIRST, j)).powi(2);
                        b2 += (work[[t + 1, j]] - pair(&PAIR_SECOND, j)).powi(2);
                    }
                    let sa = a2.max(0.0).sqrt() / (radius[g] * f1 * local[[t, g]]);
                    let sb = b2.max(0.0).sqrt() / (radius[g] * f2 * local[[t + 1, g]]);
                    let th = lengths.threshold_of(g, r);
                    // both off their pair prediction, and more than any of the six is off its single one
                    // (a lone spike next to the pair is off more)
                    if sa.min(sb) >= th
                        && (t.saturating_sub(2)..(t + 4).min(n)).all(|u| score[[u, g]] < sa.min(sb))
                        && lengths.changed(x, t, g)
                        && lengths.changed(x, t + 1, g)
                    {
                        let (pa, pb): (Vec<f64>, Vec<f64>) = cols
                            .clone()
                            .map(|j| (pair(&PAIR_FIRST, j), pair(&PAIR_SECOND, j)))
                            .unzip();
                        for (k, j) in cols.enumerate() {
                            work[[t, j]] = pa[k];
                            work[[t + 1, j]] = pb[k];
                        }
                        flags[[t, g]] = true;
                        flags[[t + 1, g]] = true;
                        any = true;
                        for u in t.saturating_sub(2)..(t + 4).min(n) {
                            near_pair[[u, g]] = true;
                        }
                    }
                }
            }
        }
        // the flags and motion before the single joints of this pass (a joint flagged in this
        // pass scores at least `rigid_threshold`, so it is not alone either)
        let flagged = flags.clone();
        let before = work.clone();
        let ctx = Lone {
            work: &before,
            raw: &raw,
            local: &local,
            flagged: &flagged,
            radius: &radius,
            related: &related,
            group,
            observed: &observed,
        };
        for t in 0..n {
            for g in 0..ng {
                let s = score[[t, g]];
                if flags[[t, g]] || near_pair[[t, g]] || s < lengths.threshold_of(g, r) {
                    continue;
                }
                let lo = t.saturating_sub(2);
                let hi = (t + 3).min(n);
                // the largest score within two frames (for a joint whose length is off, a
                // neighbour whose length rules it out does not count)
                let changed = lengths.changed(x, t, g);
                if (lo..hi)
                    .any(|u| u != t && score[[u, g]] > s && (!changed || lengths.changed(x, u, g)))
                {
                    continue;
                }
                // a rigid joint whose length is not off: a lone one-frame excursion or a swap
                let lone = || s >= r.turn_threshold && ctx.excursion(t, g) && ctx.alone(t, g);
                if !changed && !lone() && !ctx.swapped(t, g) {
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

/// Both one-sided extrapolations of a lone excursion miss the joint by this many noise radii
/// (scaled as the score); a velocity change (a heel strike) meets one of them.
const ONE_SIDED: f64 = 2.0;
/// A lone excursion's frame has no other joint this many noise radii off its prediction (raw
/// score), nor flagged.
const ALONE: f64 = 2.0;
/// A swapped joint is within this many noise radii (of the pair) of another joint's vector...
const SWAP_NEAR: f64 = 1.5;
/// ...which is at least this many away on both neighbouring frames.
const SWAP_APART: f64 = 3.0;

/// What the second evidences of a rigid joint whose length is not off look at.
struct Lone<'a, F: Fn(usize, usize) -> bool> {
    work: &'a Array2<f64>,
    raw: &'a Array2<f64>,
    local: &'a Array2<f64>,
    flagged: &'a Array2<bool>,
    radius: &'a [f64],
    related: &'a Array2<bool>,
    group: usize,
    observed: &'a F,
}

impl<F: Fn(usize, usize) -> bool> Lone<'_, F> {
    fn cols(&self, g: usize) -> std::ops::Range<usize> {
        g * self.group..(g + 1) * self.group
    }

    /// Whether joint `g` of frame `t` is off both its extrapolations from the left (the line
    /// through `t - 2, t - 1`) and from the right (`t + 1, t + 2`), by `ONE_SIDED` noise radii
    /// times their noise factor `sqrt(6)` and the running median: a one-frame excursion that
    /// returns; at a velocity change the joint lies on one of the two lines.
    fn excursion(&self, t: usize, g: usize) -> bool {
        let n = self.work.nrows();
        if t < 2 || t + 2 >= n || (t - 2..t + 3).any(|u| !(self.observed)(u, g)) {
            return false;
        }
        let w = self.work;
        let (mut l2, mut r2) = (0.0, 0.0);
        for j in self.cols(g) {
            l2 += (w[[t, j]] - 2.0 * w[[t - 1, j]] + w[[t - 2, j]]).powi(2);
            r2 += (w[[t, j]] - 2.0 * w[[t + 1, j]] + w[[t + 2, j]]).powi(2);
        }
        let unit = self.radius[g] * 6f64.sqrt() * self.local[[t, g]];
        l2.min(r2).max(0.0).sqrt() >= ONE_SIDED * unit
    }

    /// Whether no other joint of frame `t` that a turn would move with `g` (all, when the rig
    /// is unknown) is flagged or off its prediction by `ALONE` noise radii (the raw score,
    /// not scaled down where the motion is fast): a spike moves one joint, a turn of a joint
    /// of the body also turns the segments below it.
    fn alone(&self, t: usize, g: usize) -> bool {
        (0..self.raw.ncols()).all(|h| {
            h == g || !self.related[[g, h]] || (!self.flagged[[t, h]] && self.raw[[t, h]] < ALONE)
        })
    }

    /// Whether joint `g` of frame `t` took another joint's vector: within `SWAP_NEAR` noise
    /// radii of it, while the two are `SWAP_APART` apart on frames `t - 1` and `t + 1`.
    fn swapped(&self, t: usize, g: usize) -> bool {
        let n = self.work.nrows();
        if t == 0 || t + 1 >= n || (t - 1..t + 2).any(|u| !(self.observed)(u, g)) {
            return false;
        }
        let w = self.work;
        let dist = |u: usize, h: usize| -> f64 {
            self.cols(g)
                .zip(self.cols(h))
                .map(|(a, b)| (w[[u, a]] - w[[u, b]]).powi(2))
                .sum::<f64>()
                .max(0.0)
                .sqrt()
        };
        (0..self.raw.ncols()).any(|h| {
            let rr = self.radius[g].hypot(self.radius[h]);
            h != g
                && rr > 0.0
                && (t - 1..t + 2).all(|u| (self.observed)(u, h))
                && dist(t, h) <= SWAP_NEAR * rr
                && dist(t - 1, h) >= SWAP_APART * rr
                && dist(t + 1, h) >= SWAP_APART * rr
        })
    }
}

/// `related[[g, h]]`: whether a turn that moves joint `g` may move joint `h`, given the
/// rig's `parents`: `h` is an ancestor of `g`, or below `g`'s parent (`g`'s own segments and
/// its siblings', which a turn at the parent moves too). With no rig, or for a joint with no
/// parent, every joint.
fn related_joints(parents: Option<&[Option<usize>]>, ng: usize) -> Array2<bool> {
    let mut out = Array2::<bool>::from_elem((ng, ng), true);
    let Some(parents) = parents else {
        return out;
    };
    for g in 0..ng {
        let Some(p) = parents[g] else { continue };
        for h in 0..ng {
            out[[g, h]] = super::ancestors(parents, g).any(|a| a == h)
                || super::ancestors(parents, h).any(|a| a == p);
        }
    }
    out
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Deterministic standard normals (splitmix64 and Box-Muller).
    struct Normal(u64);

    impl Normal {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn next(&mut self) -> f64 {
            let u = self.uniform().max(1e-300);
            let v = self.uniform();
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    const JOINTS: usize = 8;

    /// `n` frames of `JOINTS` joints: rigid joints are segments of constant length turning
    /// smoothly (as a pose vector's blocks), free ones move on curves of changing radius.
    /// `per_cycle` frames per cycle of the motion.
    fn motion(n: usize, rigid: bool, per_cycle: f64, phase: f64) -> Array2<f64> {
        Array2::from_shape_fn((n, 3 * JOINTS), |(i, j)| {
            let g = (j / 3) as f64;
            let w = std::f64::consts::TAU * i as f64 / per_cycle + phase + 0.7 * g;
            if rigid {
                let length = 0.5 + 0.2 * g;
                let theta = 1.2 + 0.5 * w.sin();
                let phi = 0.8 * w.cos() + 0.3 * g;
                length
                    * match j % 3 {
                        0 => theta.sin() * phi.cos(),
                        1 => theta.sin() * phi.sin(),
                        _ => theta.cos(),
                    }
            } else {
                let radius = 1.0 + 0.3 * (0.5 * w).sin();
                match j % 3 {
                    0 => radius * w.cos(),
                    1 => radius * w.sin(),
                    _ => 0.4 * (2.0 * w).cos(),
                }
            }
        })
    }

    /// Noise of std `sigma` and spikes of `magnitude × sigma` per value (random signs) on
    /// `rate × n` distinct frames, one joint each: the motion and the spiked joints.
    fn spiked(
        clean: &Array2<f64>,
        sigma: f64,
        rate: f64,
        magnitude: f64,
        seed: u64,
    ) -> (Array2<f64>, Array2<bool>) {
        let (n, d) = clean.dim();
        let mut rng = Normal(seed);
        let mut x = clean.mapv(|v| v + sigma * rng.next());
        let mut spikes = Array2::<bool>::from_elem((n, d / 3), false);
        let want = ((rate * n as f64).round() as usize).max(1);
        let mut placed = 0;
        while placed < want {
            let t = (rng.uniform() * n as f64) as usize % n;
            if spikes.row(t).iter().any(|&s| s) {
                continue;
            }
            let g = (rng.uniform() * (d / 3) as f64) as usize % (d / 3);
            spikes[[t, g]] = true;
            for j in 3 * g..3 * g + 3 {
                let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                x[[t, j]] += sign * magnitude * sigma;
            }
            placed += 1;
        }
        (x, spikes)
    }

    fn joint_flags(d: &Detection) -> Array2<bool> {
        let (n, dd) = d.outliers.dim();
        Array2::from_shape_fn((n, dd / 3), |(t, g)| d.outliers[[t, 3 * g]])
    }

    fn length(x: &Array2<f64>, t: usize, g: usize) -> f64 {
        (3 * g..3 * g + 3)
            .map(|j| x[[t, j]] * x[[t, j]])
            .sum::<f64>()
            .sqrt()
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 16,
            rng_seed: proptest::test_runner::RngSeed::Fixed(14),
            ..ProptestConfig::default()
        })]

        /// At several rates and magnitudes: at least 95 % of the spikes are flagged (on rigid
        /// joints, of those that change the joint's length by 3 noise stds or more: a spike
        /// that keeps a segment's length looks like motion) and at most 1 % of clean joints.
        #[test]
        fn spikes_are_flagged_and_clean_joints_are_not(
            rate_i in 0usize..3,
            magnitude in 10.0f64..16.0,
            rigid in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let rate = [0.005, 0.01, 0.02][rate_i];
            let sigma = 0.01;
            let clean = motion(2400, rigid, 150.0, 0.3);
            let (x, spikes) = spiked(&clean, sigma, rate, magnitude, seed);
            let det = detect(x.view(), &RobustOptions::new(vec![sigma; 3 * JOINTS])).unwrap();
            let flags = joint_flags(&det);
            let (mut hit, mut total, mut false_flags, mut n_clean) = (0, 0, 0, 0);
            for ((t, g), &s) in spikes.indexed_iter() {
                if s {
                    let changed = (length(&x, t, g) - length(&clean, t, g)).abs() >= 3.0 * sigma;
                    if !rigid || changed {
                        total += 1;
                        hit += usize::from(flags[[t, g]]);
                    }
                } else {
                    n_clean += 1;
                    false_flags += usize::from(flags[[t, g]]);
                }
            }
            prop_assert!(hit as f64 >= 0.95 * total as f64, "{hit} of {total} spikes flagged");
            prop_assert!(
                false_flags as f64 <= 0.01 * n_clean as f64,
                "{false_flags} of {n_clean} clean joints flagged"
            );
            // flagged spikes come back at their prediction, near the clean motion: in RMS
            // within 2 noise radii (the spikes were `magnitude` radii off)
            let (mut e2, mut m) = (0.0, 0usize);
            for ((t, g), &f) in flags.indexed_iter() {
                if f && spikes[[t, g]] {
                    e2 += (3 * g..3 * g + 3)
                        .map(|j| (det.replaced[[t, j]] - clean[[t, j]]).powi(2))
                        .sum::<f64>();
                    m += 1;
                }
            }
            let rms = (e2 / m.max(1) as f64).sqrt();
            prop_assert!(rms < 2.0 * sigma * 3f64.sqrt(), "replaced spikes {rms} off");
        }
    }

    /// `v` turned by `angle` about the unit axis perpendicular to `v` and to `(0, 0, 1)` (or
    /// `(1, 0, 0)`): its length kept.
    fn turned(v: [f64; 3], angle: f64) -> [f64; 3] {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let u = [v[0] / l, v[1] / l, v[2] / l];
        let e = if u[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        // w: the unit vector in the plane of u and e, perpendicular to u
        let d = e[0] * u[0] + e[1] * u[1] + e[2] * u[2];
        let w = [e[0] - d * u[0], e[1] - d * u[1], e[2] - d * u[2]];
        let wl = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        let (c, s) = (angle.cos(), angle.sin());
        [0, 1, 2].map(|k| l * (c * u[k] + s * w[k] / wl))
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 12,
            rng_seed: proptest::test_runner::RngSeed::Fixed(15),
            ..ProptestConfig::default()
        })]

        /// Segments (joints of constant length) turned at one frame by a large angle keep
        /// their length, so the length rule cannot see them: on 2 % of the frames, one joint
        /// each, at least 75 % are flagged as lone one-frame excursions (a turned segment is
        /// not alone when noise puts another joint of its frame 2 radii off), and at most 1 %
        /// of the clean joints.
        #[test]
        fn segments_turned_at_one_frame_are_flagged(
            chord in 12.0f64..30.0,
            seed in any::<u64>(),
        ) {
            let (n, sigma) = (1200, 0.01);
            let clean = motion(n, true, 150.0, 0.2);
            let mut rng = Normal(seed);
            let mut x = clean.mapv(|v| v + sigma * rng.next());
            let mut spikes = Array2::<bool>::from_elem((n, JOINTS), false);
            // every 50th frame from a random start, a random joint
            let start = 5 + (rng.uniform() * 40.0) as usize;
            for t in (start..n - 5).step_by(50) {
                let g = (rng.uniform() * JOINTS as f64) as usize % JOINTS;
                let v = [x[[t, 3 * g]], x[[t, 3 * g + 1]], x[[t, 3 * g + 2]]];
                let l = length(&x, t, g);
                // the chord of the turn, in noise radii of the joint
                let w = turned(v, 2.0 * (chord * sigma * 3f64.sqrt() / (2.0 * l)).asin());
                for k in 0..3 {
                    x[[t, 3 * g + k]] = w[k];
                }
                prop_assert!((length(&x, t, g) - l).abs() < 1e-9);
                spikes[[t, g]] = true;
            }
            let det = detect(x.view(), &RobustOptions::new(vec![sigma; 3 * JOINTS])).unwrap();
            let flags = joint_flags(&det);
            let (mut hit, mut total, mut false_flags) = (0, 0, 0);
            for ((t, g), &s) in spikes.indexed_iter() {
                if s {
                    total += 1;
                    hit += usize::from(flags[[t, g]]);
                } else {
                    false_flags += usize::from(flags[[t, g]]);
                }
            }
            prop_assert!(hit as f64 >= 0.75 * total as f64, "{hit} of {total} turned segments flagged");
            prop_assert!(false_flags as f64 <= 0.01 * (n * JOINTS) as f64, "{false_flags} clean joints flagged");
        }

        /// A segment whose turning reverses at one frame (a velocity change, as a foot at a heel
        /// strike) is far from the cubic through its neighbours (its score above the turn
        /// threshold), but it lies on the lines extrapolated from either side: nothing is
        /// flagged.
        #[test]
        fn a_sharp_reversal_of_a_segment_is_not_flagged(
            t0 in 30usize..370,
            g in 0usize..JOINTS,
            omega in 0.08f64..0.11,
            seed in any::<u64>(),
        ) {
            let sigma = 0.01;
            let mut clean = motion(400, true, 150.0, 0.4);
            // joint g: a segment of length 3 turning at `omega` rad a frame towards frame t0
            // and back
            for i in 0..400 {
                let phi = 0.3 + omega * (i as f64 - t0 as f64).abs();
                let theta = 1.1 + 0.002 * i as f64;
                clean[[i, 3 * g]] = 3.0 * theta.sin() * phi.cos();
                clean[[i, 3 * g + 1]] = 3.0 * theta.sin() * phi.sin();
                clean[[i, 3 * g + 2]] = 3.0 * theta.cos();
            }
            let mut rng = Normal(seed);
            let x = clean.mapv(|v| v + sigma * rng.next());
            // the length rule off (a noise draw may put the length off): the turn rule alone
            let r = RobustOptions {
                length_threshold: 1e9,
                ..RobustOptions::new(vec![sigma; 3 * JOINTS])
            };
            let det = detect(x.view(), &r).unwrap();
            let n_flag = joint_flags(&det).iter().filter(|&&f| f).count();
            prop_assert_eq!(n_flag, 0);
            // and the reversal is one the score alone would flag
            prop_assert!(det.score[[t0, g]] >= r.turn_threshold, "score {}", det.score[[t0, g]]);
        }
    }

    #[test]
    fn segments_turning_together_at_one_frame_are_not_flagged() {
        // a joint of the body that turns for one frame turns the segments below it too; two
        // segments off at the same frame by as much as a lone turned one (which is flagged)
        // are left to the de-noiser
        let sigma = 0.01;
        let clean = motion(400, true, 150.0, 0.2);
        let mut rng = Normal(3);
        let noisy = clean.mapv(|v| v + sigma * rng.next());
        let chord = 20.0 * sigma * 3f64.sqrt();
        let turn = |x: &mut Array2<f64>, t: usize, g: usize| turn_at(x, t, g, chord);
        let opts = RobustOptions::new(vec![sigma; 3 * JOINTS]);
        let mut lone = noisy.clone();
        turn(&mut lone, 200, 4);
        let det = detect(lone.view(), &opts).unwrap();
        assert!(joint_flags(&det)[[200, 4]]);
        let mut together = lone.clone();
        turn(&mut together, 200, 5);
        let det = detect(together.view(), &opts).unwrap();
        assert!(det.score[[200, 4]] >= opts.turn_threshold);
        let fl = joint_flags(&det);
        assert!(!fl[[200, 4]] && !fl[[200, 5]], "{:?}", det.score.row(200));
    }

    /// A lone turn of `chord` (in absolute units) of joint `g` at frame `t`, its length kept.
    fn turn_at(x: &mut Array2<f64>, t: usize, g: usize, chord: f64) {
        let v = [x[[t, 3 * g]], x[[t, 3 * g + 1]], x[[t, 3 * g + 2]]];
        let w = turned(v, 2.0 * (chord / (2.0 * length(x, t, g))).asin());
        for k in 0..3 {
            x[[t, 3 * g + k]] = w[k];
        }
    }

    /// Two chains: 0 → 1 → 2 → 3 and 4 → 5 → 6 → 7.
    fn two_chains() -> Vec<Option<usize>> {
        vec![
            None,
            Some(0),
            Some(1),
            Some(2),
            None,
            Some(4),
            Some(5),
            Some(6),
        ]
    }

    #[test]
    fn with_the_rig_known_a_turn_elsewhere_in_the_body_does_not_hide_a_lone_one() {
        // joints 2 and 5, on different chains, turned at the same frame: without the rig each
        // is "not alone" and neither is flagged; with it both are
        let sigma = 0.01;
        let clean = motion(400, true, 150.0, 0.2);
        let mut rng = Normal(3);
        let mut x = clean.mapv(|v| v + sigma * rng.next());
        let chord = 20.0 * sigma * 3f64.sqrt();
        turn_at(&mut x, 200, 2, chord);
        turn_at(&mut x, 200, 5, chord);
        let plain = RobustOptions::new(vec![sigma; 3 * JOINTS]);
        let fl = joint_flags(&detect(x.view(), &plain).unwrap());
        assert!(!fl[[200, 2]] && !fl[[200, 5]]);
        let rig = RobustOptions {
            parents: Some(two_chains()),
            ..plain.clone()
        };
        let fl = joint_flags(&detect(x.view(), &rig).unwrap());
        assert!(fl[[200, 2]] && fl[[200, 5]]);
        assert_eq!(fl.iter().filter(|&&f| f).count(), 2);
        // a turn that moves a joint and the one below it (5 and 6) stays unflagged
        let mut y = clean.mapv(|v| v + sigma * rng.next());
        turn_at(&mut y, 200, 5, chord);
        turn_at(&mut y, 200, 6, chord);
        let det = detect(y.view(), &rig).unwrap();
        assert!(det.score[[200, 5]] >= rig.turn_threshold);
        let fl = joint_flags(&det);
        assert!(!fl[[200, 5]] && !fl[[200, 6]], "{:?}", det.score.row(200));
    }

    #[test]
    fn a_rig_that_relates_every_joint_flags_as_no_rig() {
        // one chain 0 → 1 → ... → 7: every joint an ancestor of, or below the parent of,
        // every other, as when the rig is unknown
        let chain: Vec<Option<usize>> = (0..JOINTS).map(|g| g.checked_sub(1)).collect();
        for seed in 0..4 {
            let (x, _) = spiked(&motion(300, true, 60.0, 0.1), 0.01, 0.05, 8.0, seed);
            let plain = RobustOptions::new(vec![0.01; 3 * JOINTS]);
            let rig = RobustOptions {
                parents: Some(chain.clone()),
                ..plain.clone()
            };
            let (a, b) = (
                detect(x.view(), &plain).unwrap(),
                detect(x.view(), &rig).unwrap(),
            );
            assert_eq!(a.outliers, b.outliers);
        }
    }

    #[test]
    fn a_rig_with_the_wrong_joints_or_a_cycle_is_refused() {
        let x = motion(50, true, 60.0, 0.0);
        for (parents, what) in [
            (vec![None; JOINTS - 1], "one entry per joint"),
            (vec![Some(JOINTS); JOINTS], "not another joint"),
            // a bad entry that an earlier joint's chain reaches
            (
                (0..JOINTS)
                    .map(|g| Some(if g == 1 { 99 } else { 1 }))
                    .collect(),
                "parents[1] = 99",
            ),
            ((0..JOINTS).map(Some).collect(), "not another joint"),
            (
                (0..JOINTS).map(|g| Some((g + 1) % JOINTS)).collect(),
                "its own ancestor",
            ),
        ] {
            let r = RobustOptions {
                parents: Some(parents),
                ..RobustOptions::new(vec![0.01; 3 * JOINTS])
            };
            let err = detect(x.view(), &r).unwrap_err().to_string();
            assert!(err.contains("parents") && err.contains(what), "{err}");
        }
    }

    #[test]
    fn a_swap_between_segments_of_one_length_is_flagged() {
        // joints 2 and 5 of the same length; at frame 150 joint 5 takes joint 2's vector
        let sigma = 0.01;
        let mut clean = motion(300, true, 150.0, 0.0);
        let f = length(&clean, 0, 2) / length(&clean, 0, 5);
        for i in 0..300 {
            for j in 15..18 {
                clean[[i, j]] *= f;
            }
        }
        let mut rng = Normal(8);
        let mut x = clean.mapv(|v| v + sigma * rng.next());
        for k in 0..3 {
            x[[150, 15 + k]] = x[[150, 6 + k]];
        }
        // the swap rule alone: no turn rule
        let opts = RobustOptions {
            turn_threshold: 1e9,
            ..RobustOptions::new(vec![sigma; 3 * JOINTS])
        };
        let det = detect(x.view(), &opts).unwrap();
        let flags = joint_flags(&det);
        assert!(flags[[150, 5]]);
        assert_eq!(flags.iter().filter(|&&f| f).count(), 1);
    }

    #[test]
    fn a_clean_take_has_almost_no_flags() {
        // slow and fast motion (a cycle per 150 and per 40 frames), rigid and free joints
        for (k, (rigid, per_cycle)) in [(false, 150.0), (true, 150.0), (false, 40.0), (true, 40.0)]
            .into_iter()
            .enumerate()
        {
            let sigma = 0.01;
            let clean = motion(800, rigid, per_cycle, 0.1);
            let mut rng = Normal(99 + k as u64);
            let x = clean.mapv(|v| v + sigma * rng.next());
            let det = detect(x.view(), &RobustOptions::new(vec![sigma; 3 * JOINTS])).unwrap();
            let n_flag = joint_flags(&det).iter().filter(|&&f| f).count();
            assert!(
                n_flag as f64 <= 0.001 * (800 * JOINTS) as f64,
                "{n_flag} clean joints flagged (rigid {rigid}, {per_cycle} frames a cycle)"
            );
            // nothing flagged: the motion comes back bit for bit
            for ((t, j), v) in det.replaced.indexed_iter() {
                if !det.outliers[[t, j]] {
                    assert_eq!(v.to_bits(), x[[t, j]].to_bits());
                }
            }
        }
    }

    #[test]
    fn neighbouring_spikes_and_missing_values() {
        let sigma = 0.01;
        let clean = motion(300, false, 150.0, 0.0);
        let mut rng = Normal(5);
        let mut x = clean.mapv(|v| v + sigma * rng.next());
        // two neighbouring frames of joint 2 spiked the same way (a marker stuck for 2 frames)
        for t in [120, 121] {
            for j in 6..9 {
                x[[t, j]] += 12.0 * sigma;
            }
        }
        // a gap elsewhere: never flagged, stays NaN
        for t in 40..60 {
            x[[t, 0]] = f64::NAN;
        }
        let det = detect(x.view(), &RobustOptions::new(vec![sigma; 3 * JOINTS])).unwrap();
        assert!(det.outliers[[120, 6]] && det.outliers[[121, 6]]);
        assert!((40..60).all(|t| !det.outliers[[t, 0]] && det.replaced[[t, 0]].is_nan()));
        let n_flag = det.outliers.iter().filter(|&&o| o).count();
        assert_eq!(n_flag, 6);
        // bad noise is refused, naming it
        let e = detect(x.view(), &RobustOptions::new(vec![sigma; 5])).unwrap_err();
        assert!(e.to_string().contains("noise_std"), "{e}");
    }
}
