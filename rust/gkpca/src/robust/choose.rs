//! The fill of every gap chosen by cross-validation on the take itself.
//!
//! [`complete_chosen`] runs [`super::complete`] (the model's masked-kernel fill) and a set of
//! other fills ([`Candidate`]): cubic-spline and linear interpolation along frames, the
//! iterative PCA fill from the take's own principal components (Gløersen & Federolf 2016
//! style) and the same with the model's training poses stacked under the take (both joined to
//! the motion at the gap's ends like the model's fill), the take's most similar stretch, and
//! the delay-embedded (singular-spectrum) fill from the take's dynamics at two ranks
//! ([`Candidate::Hankel`], [`Candidate::HankelLow`]), and, for runs of whole frames, the
//! training motion's dynamics ([`Candidate::Prior`], when [`ChooseOptions::prior`] is given).
//! For every gap (a joint — a group of
//! values — over a run of frames, or a run of whole frames) it hides observed runs of the same
//! joint and length elsewhere in the take (deterministic positions spread over the take, each
//! with `context` observed frames on both sides), fills them with every candidate and keeps
//! the non-negative convex combination of the candidates (weights summing to 1) with the
//! least squared error on the hidden values (the exact minimum over the simplex). So the fill
//! is never worse than the spline on those hidden runs. A gap at the take's start or end is an
//! extrapolation from one side: for one joint its runs are the same frames of other joints;
//! for whole frames, the frames next to it and at the take's other end, each hidden in a
//! round of its own and weighed alike with the runs of that length inside the take. A gap with nothing to hide falls back
//! to the spline (gaps up to `short` frames) or the model.
//!
//! Observed values are never changed (the choice replaces missing values only), and a take
//! with nothing missing is returned as [`super::complete`] returns it.
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};
//! use gkpca::robust::{self, ChooseOptions, CompleteOptions, FillOptions, KernelFill};
//! use ndarray::Array2;
//! let x = Array2::from_shape_fn((300, 3), |(i, j)| (i as f64 / 9.0 + j as f64).sin());
//! let opts = KpcaOptions { n_components: 6, eigen_solver: EigenSolver::Dense };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
//! let mut gappy = x.clone();
//! for t in 140..145 { for j in 0..3 { gappy[[t, j]] = f64::NAN; } }
//! let fill = KernelFill::kpca(&m, &FillOptions { tol: 1e-8, ..Default::default() }).unwrap();
//! let out = robust::complete_chosen(&fill, gappy.view(), &CompleteOptions::default(),
//!                                   &ChooseOptions::default()).unwrap();
//! assert_eq!(out.choices.len(), 1);
//! assert!((out.completed.poses[[142, 1]] - x[[142, 1]]).abs() < 0.01);
//! ```

use ndarray::{Array1, Array2, ArrayView2, Axis};

use super::hankel::{HankelOptions, hankel_fill};
use super::prior::{MotionPrior, PRIOR_CONTEXT, prior_fill};
use super::{CompleteOptions, Completed, RowFill, complete, frames};
use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::{Result, invalid};

/// A fill that [`complete_chosen`] can choose.
///
/// # Example
/// ```
/// use gkpca::robust::Candidate;
/// assert_eq!(Candidate::ALL[1].name(), "spline");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Candidate {
    /// The model's masked-kernel (or masked least-squares) fill of [`super::complete`].
    Model,
    /// Natural cubic spline along frames per value (nearest observed value outside the
    /// observed range).
    Spline,
    /// Linear interpolation along frames per value.
    Linear,
    /// Iterative PCA fill from the take's own components (standardised values), joined.
    TakePca,
    /// Iterative PCA fill from the components of the take and the model's training poses.
    TrainPca,
    /// The take's own most similar stretch (a repeated movement: the nearest segment of the
    /// take, in the gap's context and the other joints, not overlapping it), joined.
    Segment,
    /// The delay-embedded (singular-spectrum) fill from the take's own dynamics
    /// ([`super::hankel`], components keeping 99.9% of the embedded variance), joined: whole
    /// frames from the neighbouring frames' scores, partly observed frames also from their
    /// observed values.
    Hankel,
    /// As [`Candidate::Hankel`] with few components (90% of the embedded variance: the
    /// dominant cycle alone).
    HankelLow,
    /// Runs of whole frames from the training motion's dynamics ([`super::MotionPrior`]:
    /// the Gaussian conditional given the frames next to the run), joined; other gaps keep
    /// the linear fill. Only with [`ChooseOptions::prior`].
    Prior,
}

impl Candidate {
    /// The candidate of a [`Candidate::name`].
    ///
    /// # Errors
    /// An unknown name.
    ///
    /// # Example
    /// ```
    /// use gkpca::robust::Candidate;
    /// assert_eq!(Candidate::parse("take_pca").unwrap(), Candidate::TakePca);
    /// assert!(Candidate::parse("cubic").is_err());
    /// ```
    pub fn parse(name: &str) -> Result<Self> {
        Candidate::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Candidate::ALL.iter().map(|c| c.name()).collect();
                invalid(
                    "candidates",
                    format!(
                        "unknown fill {name:?}; expected one of {}",
                        names.join(", ")
                    ),
                )
            })
    }

    /// Every candidate, in the order of [`GapChoice::weights`].
    pub const ALL: [Candidate; 9] = [
        Candidate::Model,
        Candidate::Spline,
        Candidate::Linear,
        Candidate::TakePca,
        Candidate::TrainPca,
        Candidate::Segment,
        Candidate::Hankel,
        Candidate::HankelLow,
        Candidate::Prior,
    ];

    /// A short name (`model`, `spline`, `linear`, `take_pca`, `train_pca`, `segment`,
    /// `hankel`, `hankel_low`, `prior`).
    pub fn name(self) -> &'static str {
        match self {
            Candidate::Model => "model",
            Candidate::Spline => "spline",
            Candidate::Linear => "linear",
            Candidate::TakePca => "take_pca",
            Candidate::TrainPca => "train_pca",
            Candidate::Segment => "segment",
            Candidate::Hankel => "hankel",
            Candidate::HankelLow => "hankel_low",
            Candidate::Prior => "prior",
        }
    }
}

/// Options of [`complete_chosen`].
///
/// # Example
/// ```
/// let o = gkpca::robust::ChooseOptions { n_hidden: 0, ..Default::default() };
/// assert!(o.validate().is_err());
/// ```
#[derive(Debug, Clone)]
pub struct ChooseOptions {
    /// Hidden runs per gap (joint and length) at most.
    pub n_hidden: usize,
    /// Rounds the hidden runs are spread over (each round refills the take once per
    /// candidate; hidden runs of one round never share frames on one joint).
    pub rounds: usize,
    /// Observed frames required on both sides of a hidden run.
    pub context: usize,
    /// Fit a convex combination (`true`) or take the single best candidate.
    pub combine: bool,
    /// Pool the hidden runs of every joint with gaps of one length (`true`: one choice per
    /// gap length and kind; `false`: one per joint and length).
    pub pool: bool,
    /// A gap with no room for a hidden run takes the spline up to this length, else the model
    /// (when allowed; else the first candidate allowed).
    pub short: usize,
    /// Share of the (standardised) variance the PCA fills keep.
    pub pca_variance: f64,
    /// Iterations of the PCA fills at most.
    pub pca_iter: usize,
    /// The candidates allowed (`None`: all of [`Candidate::ALL`]).
    pub candidates: Option<Vec<Candidate>>,
    /// The training motion's dynamics, for [`Candidate::Prior`] (`None`: that candidate is
    /// not run). Its width must be the take's.
    pub prior: Option<std::sync::Arc<MotionPrior>>,
}

impl Default for ChooseOptions {
    fn default() -> Self {
        ChooseOptions {
            n_hidden: 6,
            rounds: 6,
            context: 4,
            combine: true,
            pool: true,
            short: 10,
            pca_variance: 0.99,
            pca_iter: 150,
            candidates: None,
            prior: None,
        }
    }
}

impl ChooseOptions {
    /// Checks `n_hidden ≥ 1`, `rounds ≥ 1`, `pca_variance` in `(0, 1]`, `pca_iter ≥ 1` and
    /// a non-empty candidate list.
    pub fn validate(&self) -> Result<()> {
        if self.n_hidden < 1 {
            return Err(invalid("n_hidden", "must be >= 1"));
        }
        if self.rounds < 1 {
            return Err(invalid("rounds", "must be >= 1"));
        }
        if !(self.pca_variance > 0.0 && self.pca_variance <= 1.0) {
            return Err(invalid(
                "pca_variance",
                format!("must be in (0, 1], got {}", self.pca_variance),
            ));
        }
        if self.pca_iter < 1 {
            return Err(invalid("pca_iter", "must be >= 1"));
        }
        if let Some(c) = &self.candidates
            && c.is_empty()
        {
            return Err(invalid("candidates", "must not be empty"));
        }
        Ok(())
    }

    fn allowed(&self) -> Vec<bool> {
        Candidate::ALL
            .iter()
            .map(|c| self.candidates.as_ref().is_none_or(|v| v.contains(c)))
            .collect()
    }
}

/// What was chosen for one gap.
#[derive(Debug, Clone)]
pub struct GapChoice {
    /// The values (columns) of the gap: `[start, end)`.
    pub cols: (usize, usize),
    /// The frames of the gap: `[start, end)`.
    pub frames: (usize, usize),
    /// Whether the gap removes whole frames.
    pub whole: bool,
    /// Weight of every candidate of [`Candidate::ALL`] (non-negative, summing to 1).
    pub weights: Vec<f64>,
    /// Hidden runs the choice was fitted on (0: the fallback).
    pub n_hidden: usize,
    /// RMSE of every candidate on the hidden values (`NaN` when none or not allowed; for
    /// whole frames at an edge of the take, the mean square of its own runs and of the runs
    /// inside the take count alike).
    pub cv_rmse: Vec<f64>,
    /// RMSE of the chosen fill on the hidden values (`NaN` when none).
    pub chosen_rmse: f64,
}

impl GapChoice {
    /// The name of the chosen fill: a candidate's name, or `mix` when two or more have a
    /// weight of 5% or more.
    ///
    /// # Example
    /// ```
    /// let g = gkpca::robust::GapChoice { cols: (0, 3), frames: (5, 9), whole: false,
    ///     weights: vec![0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], n_hidden: 6,
    ///     cv_rmse: vec![f64::NAN; 8],
    ///     chosen_rmse: f64::NAN };
    /// assert_eq!(g.method(), "spline");
    /// ```
    pub fn method(&self) -> &'static str {
        let big: Vec<usize> = (0..self.weights.len())
            .filter(|&c| self.weights[c] >= 0.05)
            .collect();
        match big.as_slice() {
            [c] => Candidate::ALL[*c].name(),
            [] => "none",
            _ => "mix",
        }
    }
}

/// The output of [`complete_chosen`]: the completed motion and the choice per gap.
#[derive(Debug, Clone)]
pub struct Chosen {
    /// As [`super::complete`], with every gap's values replaced by the chosen fill.
    pub completed: Completed,
    /// One entry per gap, in the order: whole-frame gaps, then by joint and frame.
    pub choices: Vec<GapChoice>,
}

/// A gap: columns `c0..c1`, frames `a..b`.
#[derive(Debug, Clone, Copy)]
struct Unit {
    c0: usize,
    c1: usize,
    a: usize,
    b: usize,
    whole: bool,
}

/// The gaps of the `NaN` mask: runs of whole frames, then per group runs of frames with a
/// missing value (not whole).
fn units(nan: &Array2<bool>, group: usize) -> Vec<Unit> {
    let (n, d) = nan.dim();
    let whole: Vec<bool> = (0..n).map(|t| nan.row(t).iter().all(|&m| m)).collect();
    let mut out: Vec<Unit> = frames::runs(whole.iter().copied())
        .into_iter()
        .map(|(a, b)| Unit {
            c0: 0,
            c1: d,
            a,
            b,
            whole: true,
        })
        .collect();
    for g in 0..d / group {
        let (c0, c1) = (g * group, (g + 1) * group);
        let flags = (0..n).map(|t| !whole[t] && (c0..c1).any(|j| nan[[t, j]]));
        for (a, b) in frames::runs(flags) {
            out.push(Unit {
                c0,
                c1,
                a,
                b,
                whole: false,
            });
        }
    }
    out
}

/// Hidden-run starts for a gap of `len` frames where `ok[t]` (the values observed), none
/// within `occupied`; up to `k`, spread over the take (the valid start nearest each of `k`
/// evenly spaced targets). Marks the chosen runs and their context as occupied.
fn hidden_starts(
    ok: &[bool],
    occupied: &mut [bool],
    len: usize,
    context: usize,
    k: usize,
) -> Vec<usize> {
    let n = ok.len();
    let span = len + 2 * context;
    if span > n {
        return Vec::new();
    }
    let mut out = Vec::new();
    for i in 0..k {
        // targets at the centres of k equal parts of the starts' range
        let hi = n - span;
        let target = ((2 * i + 1) * hi) / (2 * k);
        let valid = |s: usize, occ: &[bool]| (s..s + span).all(|t| ok[t] && !occ[t]);
        let mut best = None;
        for dist in 0..=hi {
            let lo = target.checked_sub(dist);
            let up = (target + dist <= hi).then_some(target + dist);
            if lo.is_none() && up.is_none() {
                break;
            }
            if let Some(s) = lo
                && valid(s, occupied)
            {
                best = Some(s);
                break;
            }
            if let Some(s) = up
                && valid(s, occupied)
            {
                best = Some(s);
                break;
            }
        }
        let Some(s) = best else { break };
        for o in &mut occupied[s..s + span] {
            *o = true;
        }
        out.push(s + context);
    }
    out.sort_unstable();
    out
}

/// Natural cubic spline along frames through the observed (`!mask`) values of every column,
/// evaluated at the masked frames; outside the observed range the nearest observed value,
/// fewer than 3 observed values: linear interpolation. Observed values are returned as is.
fn spline(x: ArrayView2<'_, f64>, mask: &Array2<bool>, lin: &Array2<f64>) -> Array2<f64> {
    let (n, d) = x.dim();
    let mut out = lin.clone();
    for j in 0..d {
        let col = mask.column(j);
        if !col.iter().any(|&m| m) {
            continue;
        }
        let tk: Vec<usize> = (0..n).filter(|&t| !col[t]).collect();
        let m = tk.len();
        if m < 3 {
            continue;
        }
        let y: Vec<f64> = tk.iter().map(|&t| x[[t, j]]).collect();
        let h: Vec<f64> = (0..m - 1).map(|i| (tk[i + 1] - tk[i]) as f64).collect();
        // second derivatives M (natural: M_0 = M_{m-1} = 0), Thomas algorithm on the interior
        let k = m - 2;
        let mut diag = vec![0.0; k];
        let mut rhs = vec![0.0; k];
        for i in 0..k {
            diag[i] = 2.0 * (h[i] + h[i + 1]);
            rhs[i] = 6.0 * ((y[i + 2] - y[i + 1]) / h[i + 1] - (y[i + 1] - y[i]) / h[i]);
        }
        for i in 1..k {
            let f = h[i] / diag[i - 1];
            diag[i] -= f * h[i];
            rhs[i] -= f * rhs[i - 1];
        }
        let mut mm = vec![0.0; m];
        for i in (0..k).rev() {
            let up = if i + 1 < k { h[i + 1] * mm[i + 2] } else { 0.0 };
            mm[i + 1] = (rhs[i] - up) / diag[i];
        }
        let mut seg = 0;
        for t in 0..n {
            if !col[t] || t < tk[0] || t > tk[m - 1] {
                continue;
            }
            while tk[seg + 1] < t {
                seg += 1;
            }
            let (t0, hi) = (tk[seg] as f64, h[seg]);
            let u = t as f64 - t0;
            let v = hi - u;
            out[[t, j]] = mm[seg] * v * v * v / (6.0 * hi)
                + mm[seg + 1] * u * u * u / (6.0 * hi)
                + (y[seg] / hi - mm[seg] * hi / 6.0) * v
                + (y[seg + 1] / hi - mm[seg + 1] * hi / 6.0) * u;
        }
    }
    out
}

/// Iterative PCA fill (standardised values; `extra`: complete rows stacked under the take,
/// fixed): starting from `z`, the masked values are replaced by their reconstruction from the
/// components keeping `variance` until they move less than 1e-5 of their RMS. Returns the
/// reconstruction of every frame within `margin` of a masked value (other frames: `z`). Only
/// those frames are recomputed per iteration (the others' moments are summed once).
fn pca_fill(
    mut z: Array2<f64>,
    mask: &Array2<bool>,
    extra: Option<&Array2<f64>>,
    variance: f64,
    iters: usize,
    margin: usize,
) -> Result<Array2<f64>> {
    let (n, d) = z.dim();
    let masked: Vec<bool> = (0..n).map(|t| mask.row(t).iter().any(|&m| m)).collect();
    let mut near = masked.clone();
    for (t, &m) in masked.iter().enumerate() {
        if m {
            for v in &mut near[t.saturating_sub(margin)..(t + margin + 1).min(n)] {
                *v = true;
            }
        }
    }
    let fixed: Vec<usize> = (0..n).filter(|&t| !masked[t]).collect();
    let moving: Vec<usize> = (0..n).filter(|&t| masked[t]).collect();
    let active: Vec<usize> = (0..n).filter(|&t| near[t]).collect();
    let zf = z.select(Axis(0), &fixed);
    let (mut e1, mut e2) = (zf.sum_axis(Axis(0)), zf.t().dot(&zf));
    if let Some(e) = extra {
        e1 += &e.sum_axis(Axis(0));
        e2 += &e.t().dot(e);
    }
    let total = (n + extra.map_or(0, |e| e.nrows())) as f64;
    let mut recon = z.clone();
    for _ in 0..iters {
        let zm = z.select(Axis(0), &moving);
        let mu = (&zm.sum_axis(Axis(0)) + &e1) / total;
        let mut cov = (&zm.t().dot(&zm) + &e2) / total;
        for i in 0..d {
            for j in 0..d {
                cov[[i, j]] -= mu[i] * mu[j];
            }
        }
        let sd: Array1<f64> = (0..d)
            .map(|i| {
                let v = cov[[i, i]].max(0.0).sqrt();
                if v > 1e-12 { v } else { 1.0 }
            })
            .collect();
        let mut corr = cov;
        for i in 0..d {
            for j in 0..d {
                corr[[i, j]] /= sd[i] * sd[j];
            }
        }
        let corr = (&corr + &corr.t()) * 0.5;
        let (vals, vecs) = top_eigenpairs(corr.view(), d, EigenSolver::Dense)?;
        let vals = vals.mapv(|v| v.max(0.0));
        let k = frames::rank_for(&vals, variance);
        let vk = vecs.slice(ndarray::s![.., ..k]).to_owned();
        let za = z.select(Axis(0), &active);
        let nz = (&za - &mu) / &sd;
        let ra = nz.dot(&vk).dot(&vk.t()) * &sd + &mu;
        let (mut ch, mut sc) = (0.0, 0.0);
        for (r, &t) in active.iter().enumerate() {
            for j in 0..d {
                recon[[t, j]] = ra[[r, j]];
                if mask[[t, j]] {
                    ch += (ra[[r, j]] - z[[t, j]]).powi(2);
                    sc += z[[t, j]].powi(2);
                    z[[t, j]] = ra[[r, j]];
                }
            }
        }
        if ch <= 1e-10 * sc.max(1e-300) {
            break;
        }
    }
    Ok(recon)
}

/// The segment fill: every gap of `mask` (as [`units`]) takes the values of the take's
/// stretch of the same length whose surroundings match the gap's best — mean squared
/// difference over the observed values of the frames `[a - c, b + c)` (every column) against
/// the same offsets from the source, `c = clamp(len, 4, 20)` — among sources not overlapping
/// the gap with the gap's columns observed over the whole stretch; the offsets at `margin`
/// observed frames on both sides are ramped across the gap. A gap with no source keeps `lin`.
fn segment(
    x: ArrayView2<'_, f64>,
    mask: &Array2<bool>,
    group: usize,
    margin: usize,
    lin: &Array2<f64>,
) -> Array2<f64> {
    let (n, d) = x.dim();
    let mut out = lin.clone();
    for u in units(mask, group) {
        let len = u.b - u.a;
        let c = len.clamp(4, 20);
        let lo = u.a.saturating_sub(c);
        let hi = (u.b + c).min(n);
        let mut best: Option<(f64, usize)> = None;
        for s0 in 0..n {
            // the source of frame t is t + s0 - u.a
            if s0 + (hi - u.a) > n || s0 + lo < u.a {
                continue;
            }
            let (src_lo, src_hi) = (s0 + lo - u.a, s0 + hi - u.a);
            if src_lo < hi && lo < src_hi {
                continue; // overlaps the gap's own stretch
            }
            let cols_ok = (src_lo..src_hi).all(|t| (u.c0..u.c1).all(|j| !mask[[t, j]]));
            if !cols_ok {
                continue;
            }
            let (mut ss, mut cnt) = (0.0, 0usize);
            for t in lo..hi {
                let ts = t + s0 - u.a;
                for j in 0..d {
                    if !mask[[t, j]] && !mask[[ts, j]] {
                        ss += (x[[t, j]] - x[[ts, j]]).powi(2);
                        cnt += 1;
                    }
                }
            }
            if cnt == 0 {
                continue;
            }
            let v = ss / cnt as f64;
            if best.is_none_or(|(b, _)| v < b) {
                best = Some((v, s0));
            }
        }
        let Some((_, s0)) = best else { continue };
        let m = margin.max(1);
        for j in u.c0..u.c1 {
            let offset = |t: usize| (!mask[[t, j]]).then(|| x[[t, j]] - x[[t + s0 - u.a, j]]);
            let before = frames::side_mean(u.a.saturating_sub(m).max(lo)..u.a, offset);
            let after = frames::side_mean(u.b..(u.b + m).min(hi), offset);
            for t in u.a..u.b {
                if mask[[t, j]] {
                    let off = frames::ramp(before, after, t - u.a, len).unwrap_or(0.0);
                    out[[t, j]] = x[[t + s0 - u.a, j]] + off;
                }
            }
        }
    }
    out
}

/// What every call of [`candidates`] on one take shares.
struct Shared<'a, F: RowFill + ?Sized> {
    fill: &'a F,
    x: ArrayView2<'a, f64>,
    opts: &'a CompleteOptions,
    copts: &'a ChooseOptions,
    train: Option<&'a Array2<f64>>,
    frame_mean: &'a [f64],
    allowed: &'a [bool],
    group: usize,
}

/// Every allowed candidate's fill of the take with `mask` missing (`model`: the model's fill
/// if already computed). Not allowed candidates are `None`.
fn candidates<F: RowFill + ?Sized>(
    sh: &Shared<'_, F>,
    mask: &Array2<bool>,
    model: Option<Array2<f64>>,
) -> Result<Vec<Option<Array2<f64>>>> {
    let (fill, x, opts, copts) = (sh.fill, sh.x, sh.opts, sh.copts);
    let (train, frame_mean, allowed, group) = (sh.train, sh.frame_mean, sh.allowed, sh.group);
    let lin = frames::interpolate(x, mask, frame_mean);
    let mut out: Vec<Option<Array2<f64>>> = vec![None; Candidate::ALL.len()];
    for (c, cand) in Candidate::ALL.iter().enumerate() {
        if !allowed[c] {
            continue;
        }
        out[c] = Some(match cand {
            Candidate::Model => match &model {
                Some(m) => m.clone(),
                None => {
                    let mut xm = x.to_owned();
                    for ((t, j), v) in xm.indexed_iter_mut() {
                        if mask[[t, j]] {
                            *v = f64::NAN;
                        }
                    }
                    let o = CompleteOptions {
                        robust: None,
                        ..opts.clone()
                    };
                    complete(fill, xm.view(), &o)?.poses
                }
            },
            Candidate::Spline => spline(x, mask, &lin),
            Candidate::Linear => lin.clone(),
            Candidate::TakePca => {
                let r = pca_fill(
                    lin.clone(),
                    mask,
                    None,
                    copts.pca_variance,
                    copts.pca_iter,
                    opts.margin.max(1),
                )?;
                frames::joined(x, &r, mask, opts.margin)
            }
            Candidate::TrainPca => match train {
                Some(e) => {
                    let r = pca_fill(
                        lin.clone(),
                        mask,
                        Some(e),
                        copts.pca_variance,
                        copts.pca_iter,
                        opts.margin.max(1),
                    )?;
                    frames::joined(x, &r, mask, opts.margin)
                }
                None => continue,
            },
            Candidate::Segment => segment(x, mask, group, opts.margin, &lin),
            Candidate::Prior => match &copts.prior {
                Some(p) => {
                    let r = prior_fill(p, x, mask, PRIOR_CONTEXT, opts.margin, &lin);
                    frames::joined(x, &r, mask, opts.margin)
                }
                None => continue,
            },
            Candidate::Hankel | Candidate::HankelLow => {
                // the two ranks: the CV finds which one (or which mix) fits the take
                let variance = if *cand == Candidate::Hankel {
                    0.999
                } else {
                    0.9
                };
                let o = HankelOptions {
                    variance,
                    ..HankelOptions::default()
                };
                hankel_fill(x, mask, &spline(x, mask, &lin), opts.margin, &o)?.0
            }
        });
    }
    Ok(out)
}

/// Minimises `|P w - y|²` over the simplex (`w ≥ 0`, `Σ w = 1`) for the `c` columns of `P`
/// given as the Gram `g = PᵀP`, `b = Pᵀy` and `yy = yᵀy`: exactly, by the equality-
/// constrained solution on every subset of the candidates `on` (kept when non-negative).
/// `combine = false`: the best single column. Returns the weights and the minimum.
fn simplex_ls(g: &Array2<f64>, b: &[f64], yy: f64, on: &[usize], combine: bool) -> (Vec<f64>, f64) {
    let c = b.len();
    let obj = |w: &[f64]| {
        let mut s = yy;
        for i in 0..c {
            s -= 2.0 * w[i] * b[i];
            for j in 0..c {
                s += w[i] * g[[i, j]] * w[j];
            }
        }
        s.max(0.0)
    };
    let mut best_w = vec![0.0; c];
    let mut best = f64::INFINITY;
    for &i in on {
        let mut w = vec![0.0; c];
        w[i] = 1.0;
        let o = obj(&w);
        if o < best {
            best = o;
            best_w = w;
        }
    }
    if !combine {
        return (best_w, best);
    }
    let k = on.len();
    for bits in 1u32..(1u32 << k) {
        if bits.count_ones() < 2 {
            continue;
        }
        let sub: Vec<usize> = (0..k)
            .filter(|&i| bits >> i & 1 == 1)
            .map(|i| on[i])
            .collect();
        // KKT: [2G 1; 1ᵀ 0] [w; ν] = [2b; 1]
        let m = sub.len();
        let mut a = Array2::<f64>::zeros((m + 1, m + 2));
        let scale = (0..m)
            .map(|i| g[[sub[i], sub[i]]])
            .fold(0.0f64, f64::max)
            .max(1e-300);
        for (r, &i) in sub.iter().enumerate() {
            for (q, &j) in sub.iter().enumerate() {
                a[[r, q]] = 2.0 * g[[i, j]] / scale;
            }
            a[[r, r]] += 2.0 * 1e-12;
            a[[r, m]] = 1.0;
            a[[m, r]] = 1.0;
            a[[r, m + 1]] = 2.0 * b[i] / scale;
        }
        a[[m, m + 1]] = 1.0;
        let Some(sol) = solve(a) else { continue };
        if sol[..m].iter().any(|&v| !(v.is_finite() && v >= 0.0)) {
            continue;
        }
        let mut w = vec![0.0; c];
        for (r, &i) in sub.iter().enumerate() {
            w[i] = sol[r];
        }
        let o = obj(&w);
        if o < best {
            best = o;
            best_w = w;
        }
    }
    (best_w, best)
}

/// Gaussian elimination with partial pivoting of the augmented `a` (`m × (m + 1)`).
fn solve(mut a: Array2<f64>) -> Option<Vec<f64>> {
    let m = a.nrows();
    for col in 0..m {
        let p = (col..m).max_by(|&i, &j| a[[i, col]].abs().total_cmp(&a[[j, col]].abs()))?;
        if a[[p, col]].abs() < 1e-14 {
            return None;
        }
        for q in 0..=m {
            a.swap([col, q], [p, q]);
        }
        for r in col + 1..m {
            let f = a[[r, col]] / a[[col, col]];
            for q in col..=m {
                a[[r, q]] -= f * a[[col, q]];
            }
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let mut s = a[[r, m]];
        for q in r + 1..m {
            s -= a[[r, q]] * x[q];
        }
        x[r] = s / a[[r, r]];
    }
    Some(x)
}

/// The model's training poses, one frame per row (windows split into their frames), every
/// `step`-th so at most about 4000 rows.
fn train_frames<F: RowFill + ?Sized>(fill: &F, d: usize) -> Option<Array2<f64>> {
    let b = fill.basis_rows()?;
    let w = b.ncols() / d;
    if w == 0 || b.ncols() != w * d || b.nrows() == 0 {
        return None;
    }
    let rows = b.nrows() * w;
    let step = rows.div_ceil(4000).max(1);
    let idx: Vec<usize> = (0..rows).step_by(step).collect();
    Some(Array2::from_shape_fn((idx.len(), d), |(r, j)| {
        let k = idx[r];
        b[[k / w, (k % w) * d + j]]
    }))
}

/// Key of the hidden runs a gap shares: (whole, first column, length, edge: 0 inside the
/// take, 1 at its start, 2 at its end).
type Key = (bool, usize, usize, u8);

/// Where a gap is: 1 when it starts the take, 2 when it ends it, else 0.
fn edge(u: &Unit, n: usize) -> u8 {
    if u.a == 0 {
        1
    } else if u.b == n {
        2
    } else {
        0
    }
}

/// Hidden runs for a run of `len` whole frames at an edge of the take (`side` 1: its start,
/// 2: its end): the `len` frames next to the gap and the same frames at the other edge, where
/// observed with `context` more frames on their observed side. Filling either is an
/// extrapolation from one side, as the gap's own fill is; the runs [`hidden_starts`] picks
/// inside the take have the motion on both sides. Each is hidden in a round of its own, so
/// they need not keep clear of other hidden runs.
fn edge_hidden_whole(
    unavail: &Array2<bool>,
    len: usize,
    context: usize,
    side: u8,
) -> Vec<(usize, usize)> {
    let n = unavail.nrows();
    let span = len + context;
    if 2 * len + context > n {
        return Vec::new();
    }
    // (first hidden frame, frames that must be observed)
    let runs = if side == 1 {
        [(len, len..len + span), (n - len, n - span..n)]
    } else {
        [(n - 2 * len, n - len - span..n - len), (0, 0..span)]
    };
    runs.into_iter()
        .filter(|(_, seen)| seen.clone().all(|t| !unavail.row(t).iter().any(|&m| m)))
        .map(|(start, _)| (0, start))
        .collect()
}

/// What the choice of hidden runs reads: the values not observed, the group size (values per
/// joint), the observed frames a hidden run needs on each side and the runs wanted per gap.
struct Room<'a> {
    unavail: &'a Array2<bool>,
    group: usize,
    context: usize,
    k: usize,
}

/// Hidden runs inside the take for a gap of `len` frames of the values `c0..c0 + group` (or,
/// `whole`, of every value): up to `k` observed runs of those values with `context` observed
/// frames on both sides, not `occupied` (marked now), as `(first column, first frame)`.
fn inner_hidden(
    room: &Room<'_>,
    occupied: &mut [Vec<bool>],
    whole: bool,
    c0: usize,
    len: usize,
) -> Vec<(usize, usize)> {
    let Room {
        unavail,
        group,
        context,
        k,
    } = *room;
    let (n, d) = unavail.dim();
    let (cols, groups) = if whole {
        (0..d, 0..occupied.len())
    } else {
        (c0..c0 + group, c0 / group..c0 / group + 1)
    };
    let ok: Vec<bool> = (0..n)
        .map(|t| cols.clone().all(|j| !unavail[[t, j]]))
        .collect();
    let mut occ: Vec<bool> = (0..n)
        .map(|t| groups.clone().any(|g| occupied[g][t]))
        .collect();
    let starts = hidden_starts(&ok, &mut occ, len, context, k);
    for g in groups {
        for &s in &starts {
            for o in &mut occupied[g][s - context..s + len + context] {
                *o = true;
            }
        }
    }
    starts.into_iter().map(|s| (c0, s)).collect()
}

/// Hidden runs for a gap of `len` frames at an edge of the take: the same frames of up to `k`
/// other joints observed there with `context` more frames (spread over the joints).
fn edge_hidden(
    room: &Room<'_>,
    occupied: &mut [Vec<bool>],
    len: usize,
    side: u8,
) -> Vec<(usize, usize)> {
    let (unavail, group) = (room.unavail, room.group);
    let n = unavail.nrows();
    let span = len + room.context;
    if span > n {
        return Vec::new();
    }
    let lo = if side == 1 { 0 } else { n - span };
    let start = if side == 1 { 0 } else { n - len };
    let valid: Vec<usize> = (0..occupied.len())
        .filter(|&g| {
            (lo..lo + span)
                .all(|t| !occupied[g][t] && (g * group..(g + 1) * group).all(|j| !unavail[[t, j]]))
        })
        .collect();
    let m = valid.len().min(room.k);
    let picks: Vec<usize> = (0..m)
        .map(|i| valid[(2 * i + 1) * valid.len() / (2 * m)])
        .collect();
    for &g in &picks {
        for o in &mut occupied[g][lo..lo + span] {
            *o = true;
        }
    }
    picks.into_iter().map(|g| (g * group, start)).collect()
}

/// [`super::complete`] with every gap's fill chosen by cross-validation on the take (see the
/// module documentation).
///
/// # Errors
/// As [`super::complete`], and invalid [`ChooseOptions`].
pub fn complete_chosen<F: RowFill + ?Sized>(
    fill: &F,
    x: ArrayView2<'_, f64>,
    opts: &CompleteOptions,
    copts: &ChooseOptions,
) -> Result<Chosen> {
    copts.validate()?;
    let (n, d) = x.dim();
    if let Some(p) = &copts.prior
        && p.width() != d
    {
        return Err(invalid(
            "prior",
            format!("has {} values per pose, the take {d}", p.width()),
        ));
    }
    let base = complete(fill, x, opts)?;
    let nan = &base.filled;
    if !nan.iter().any(|&m| m) {
        return Ok(Chosen {
            completed: base,
            choices: Vec::new(),
        });
    }
    let group = match &opts.robust {
        Some(r) => r.group,
        None if d.is_multiple_of(3) => 3,
        None => 1,
    };
    let w = opts.window;
    let mean_row = fill.mean_row();
    let frame_mean: Vec<f64> = (0..d)
        .map(|j| (0..w).map(|s| mean_row[s * d + j]).sum::<f64>() / w as f64)
        .collect();
    let allowed = copts.allowed();
    let train = if allowed[4] {
        train_frames(fill, d)
    } else {
        None
    };
    let unavail = nan | &base.outliers;
    let gaps = units(nan, group);
    // hidden runs per key
    let mut keys: Vec<Key> = Vec::new();
    for u in &gaps {
        let k = (u.whole, u.c0, u.b - u.a, edge(u, n));
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let n_groups = d / group;
    let mut occupied = vec![vec![false; n]; n_groups];
    // hidden runs per key: (first column, first frame)
    let mut hidden: Vec<Vec<(usize, usize)>> = vec![Vec::new(); keys.len()];
    // whole-frame edge keys: their runs, each hidden in a round of its own (so they take no
    // room from the others), and whether they fall back to runs inside the take
    let mut edge_runs: Vec<Vec<(usize, usize)>> = vec![Vec::new(); keys.len()];
    let mut edge_free = vec![false; keys.len()];
    // first the edge gaps of one joint (they need the take's ends of other joints), then the
    // gaps inside the take, then whole-frame edge gaps with no edge run (runs inside it)
    let room = Room {
        unavail: &unavail,
        group,
        context: copts.context,
        k: copts.n_hidden,
    };
    for phase in 0..3 {
        for (ki, &(whole, c0, len, side)) in keys.iter().enumerate() {
            match (phase, side != 0, whole) {
                (0, true, false) => hidden[ki] = edge_hidden(&room, &mut occupied, len, side),
                (0, true, true) => {
                    edge_runs[ki] = edge_hidden_whole(&unavail, len, copts.context, side);
                    edge_free[ki] = edge_runs[ki].is_empty();
                }
                (1, false, _) | (2, true, true) if phase == 1 || edge_free[ki] => {
                    hidden[ki] = inner_hidden(&room, &mut occupied, whole, c0, len);
                }
                _ => {}
            }
        }
    }
    // the rounds: every candidate fills the take with the hidden runs of the round removed
    let c = Candidate::ALL.len();
    // the classes the errors are pooled over: per key, or per (whole, length) when pooled
    let mut classes: Vec<Key> = Vec::new();
    let class_of: Vec<usize> = keys
        .iter()
        .zip(&edge_free)
        .map(|(&(whole, c0, len, side), &free)| {
            let side = if free { 0 } else { side };
            let k = (whole, if copts.pool { 0 } else { c0 }, len, side);
            classes.iter().position(|&q| q == k).unwrap_or_else(|| {
                classes.push(k);
                classes.len() - 1
            })
        })
        .collect();
    let nc = classes.len();
    let shared = Shared {
        fill,
        x,
        opts,
        copts,
        train: train.as_ref(),
        frame_mean: &frame_mean,
        allowed: &allowed,
        group,
    };
    let mut gram: Vec<Array2<f64>> = vec![Array2::zeros((c, c)); nc];
    let mut bty: Vec<Vec<f64>> = vec![vec![0.0; c]; nc];
    let mut yy: Vec<f64> = vec![0.0; nc];
    let mut count: Vec<usize> = vec![0; nc];
    let mut nvals: Vec<usize> = vec![0; nc];
    // one candidate allowed: nothing to choose
    let rounds = if allowed.iter().filter(|&&a| a).count() > 1 {
        copts.rounds
    } else {
        0
    };
    // each round: (key, first column, first frame) of the runs it hides
    let mut round_runs: Vec<Vec<(usize, usize, usize)>> = (0..rounds)
        .map(|round| {
            (0..keys.len())
                .flat_map(|ki| {
                    hidden[ki]
                        .iter()
                        .enumerate()
                        .filter(|&(h, _)| h % copts.rounds == round)
                        .map(move |(_, &(c0, s))| (ki, c0, s))
                })
                .collect()
        })
        .collect();
    if rounds > 0 {
        for (ki, runs) in edge_runs.iter().enumerate() {
            round_runs.extend(runs.iter().map(|&(c0, s)| vec![(ki, c0, s)]));
        }
    }
    for runs in round_runs.iter().filter(|r| !r.is_empty()) {
        let mut mask = unavail.clone();
        let cols_of = |ki: usize, c0: usize| if keys[ki].0 { 0..d } else { c0..c0 + group };
        for &(ki, c0, s) in runs {
            for t in s..s + keys[ki].2 {
                for j in cols_of(ki, c0) {
                    mask[[t, j]] = true;
                }
            }
        }
        let cands = candidates(&shared, &mask, None)?;
        for &(ki, c0, s) in runs {
            let ci = class_of[ki];
            count[ci] += 1;
            for t in s..s + keys[ki].2 {
                for j in cols_of(ki, c0) {
                    nvals[ci] += 1;
                    let y = x[[t, j]];
                    let p: Vec<f64> = cands
                        .iter()
                        .map(|o| o.as_ref().map_or(0.0, |a| a[[t, j]]))
                        .collect();
                    yy[ci] += y * y;
                    for a in 0..c {
                        bty[ci][a] += p[a] * y;
                        for b in 0..c {
                            gram[ci][[a, b]] += p[a] * p[b];
                        }
                    }
                }
            }
        }
    }
    // the candidates on the take itself
    let real = candidates(&shared, &unavail, Some(base.poses.clone()))?;
    let on: Vec<usize> = (0..c).filter(|&a| real[a].is_some()).collect();
    if on.is_empty() {
        return Err(invalid(
            "candidates",
            "none of the fills allowed can run on this take (prior needs the training \
             motion's MotionPrior, train_pca a model with training poses)",
        ));
    }
    // a class of whole-frame gaps at an edge weighs its own runs (extrapolations, as its
    // gaps are, but at most two) and the runs of the same length inside the take alike: the
    // sums of squares of each, over its count of values
    let inner_of: Vec<Option<usize>> = (0..nc)
        .map(|ki| {
            let (whole, c0, len, side) = classes[ki];
            (whole && side != 0 && count[ki] > 0)
                .then(|| (0..nc).find(|&kj| classes[kj] == (whole, c0, len, 0) && count[kj] > 0))
                .flatten()
        })
        .collect();
    let mut weights_of: Vec<(Vec<f64>, Vec<f64>, f64)> = Vec::with_capacity(nc);
    for ki in 0..nc {
        let len = classes[ki].2;
        if count[ki] == 0 {
            let mut w = vec![0.0; c];
            let pref = if len <= copts.short { 1 } else { 0 };
            w[if on.contains(&pref) { pref } else { on[0] }] = 1.0;
            weights_of.push((w, vec![f64::NAN; c], f64::NAN));
            continue;
        }
        let (mut g, mut bt, mut y2, mut m) =
            (gram[ki].clone(), bty[ki].clone(), yy[ki], nvals[ki] as f64);
        if let Some(kj) = inner_of[ki] {
            let f = m / nvals[kj] as f64;
            g.scaled_add(f, &gram[kj]);
            bt.iter_mut().zip(&bty[kj]).for_each(|(a, b)| *a += f * b);
            y2 += f * yy[kj];
            m *= 2.0;
        }
        // the prior fills runs of whole frames only (elsewhere it is the linear fill)
        let runs_for = |a: usize| classes[ki].0 || Candidate::ALL[a] != Candidate::Prior;
        let on_k: Vec<usize> = on.iter().copied().filter(|&a| runs_for(a)).collect();
        let on_k = if on_k.is_empty() { on.clone() } else { on_k };
        let (w, best) = simplex_ls(&g, &bt, y2, &on_k, copts.combine);
        let cv: Vec<f64> = (0..c)
            .map(|a| {
                if real[a].is_none() || !on_k.contains(&a) {
                    return f64::NAN;
                }
                let s = y2 - 2.0 * bt[a] + g[[a, a]];
                (s.max(0.0) / m).sqrt()
            })
            .collect();
        weights_of.push((w, cv, (best / m).sqrt()));
    }
    let mut poses = base.poses.clone();
    let mut choices = Vec::with_capacity(gaps.len());
    for u in &gaps {
        let ki = keys
            .iter()
            .position(|&k| k == (u.whole, u.c0, u.b - u.a, edge(u, n)))
            .expect("every gap has a key");
        let ci = class_of[ki];
        let (w, cv, chosen) = &weights_of[ci];
        for t in u.a..u.b {
            for j in u.c0..u.c1 {
                if nan[[t, j]] {
                    let mut v = 0.0;
                    for (a, r) in real.iter().enumerate() {
                        if let Some(r) = r
                            && w[a] > 0.0
                        {
                            v += w[a] * r[[t, j]];
                        }
                    }
                    poses[[t, j]] = v;
                }
            }
        }
        choices.push(GapChoice {
            cols: (u.c0, u.c1),
            frames: (u.a, u.b),
            whole: u.whole,
            weights: w.clone(),
            n_hidden: count[ci] + inner_of[ci].map_or(0, |kj| count[kj]),
            cv_rmse: cv.clone(),
            chosen_rmse: *chosen,
        });
    }
    if !poses.iter().all(|v| v.is_finite()) {
        return Err(crate::error::GkpcaError::Numerical {
            stage: "the chosen gap fill",
            reason: "a filled value is not finite".into(),
        });
    }
    Ok(Chosen {
        completed: Completed { poses, ..base },
        choices,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robust::KernelFill;
    use crate::robust::tests::fill_opts;
    use proptest::prelude::*;

    #[test]
    fn natural_spline_reproduces_a_line_and_holds_the_ends() {
        let x = Array2::from_shape_fn((20, 1), |(t, _)| 2.0 * t as f64 + 1.0);
        let mut mask = Array2::from_elem((20, 1), false);
        for t in [0, 1, 7, 8, 9, 19] {
            mask[[t, 0]] = true;
        }
        let lin = frames::interpolate(x.view(), &mask, &[0.0]);
        let s = spline(x.view(), &mask, &lin);
        for t in 7..10 {
            assert!((s[[t, 0]] - x[[t, 0]]).abs() < 1e-9, "{t}: {}", s[[t, 0]]);
        }
        assert_eq!(s[[0, 0]], x[[2, 0]]);
        assert_eq!(s[[19, 0]], x[[18, 0]]);
    }

    #[test]
    fn spline_interpolates_a_smooth_curve_better_than_linear() {
        let x = Array2::from_shape_fn((80, 1), |(t, _)| (t as f64 / 6.0).sin());
        let mut mask = Array2::from_elem((80, 1), false);
        for t in 30..40 {
            mask[[t, 0]] = true;
        }
        let lin = frames::interpolate(x.view(), &mask, &[0.0]);
        let s = spline(x.view(), &mask, &lin);
        let err = |a: &Array2<f64>| {
            (30..40)
                .map(|t| (a[[t, 0]] - x[[t, 0]]).powi(2))
                .sum::<f64>()
        };
        assert!(err(&s) < 0.1 * err(&lin), "{} vs {}", err(&s), err(&lin));
    }

    use crate::{EigenSolver, KernelPca, KernelSpec, KpcaOptions};

    /// 4 joints (12 values): joints 0-2 smooth in time, joint 3 a fixed linear mix of them
    /// plus a fast wiggle in time the other joints share (`rough` > 0), so the spline misses
    /// it while the take's PCA follows it.
    fn take(n: usize, rough: f64) -> Array2<f64> {
        Array2::from_shape_fn((n, 12), |(i, j)| {
            let t = i as f64 / 12.0;
            let wig = rough * (i as f64 * 1.3).sin() * (i as f64 * 0.37).cos();
            let g = (j / 3) as f64;
            let base = |g: f64, c: usize| match c {
                0 => (t + g).cos(),
                1 => (0.7 * t + g).sin(),
                _ => 0.4 * (1.9 * t + g).cos(),
            };
            if j < 9 {
                base(g, j % 3) + wig * (1.0 + g) * 0.3
            } else {
                let c = j % 3;
                0.5 * base(0.0, c) - 0.3 * base(1.0, c) + 0.8 * base(2.0, c) + wig * 0.9
            }
        })
    }

    fn kpca(x: &Array2<f64>) -> KernelPca {
        let opts = KpcaOptions {
            n_components: 8,
            eigen_solver: EigenSolver::Dense,
        };
        KernelPca::fit(x.view(), KernelSpec::gaussian(1.5).unwrap(), opts).unwrap()
    }

    fn gappy(x: &Array2<f64>, gaps: &[(usize, usize, usize)]) -> Array2<f64> {
        let mut g = x.clone();
        for &(joint, a, len) in gaps {
            for t in a..a + len {
                for j in 3 * joint..3 * joint + 3 {
                    g[[t, j]] = f64::NAN;
                }
            }
        }
        g
    }

    fn err(z: &Array2<f64>, x: &Array2<f64>, g: &Array2<f64>) -> f64 {
        let (mut s, mut c) = (0.0, 0);
        for ((t, j), v) in g.indexed_iter() {
            if v.is_nan() {
                s += (z[[t, j]] - x[[t, j]]).powi(2);
                c += 1;
            }
        }
        (s / c as f64).sqrt()
    }

    #[test]
    fn the_choice_beats_the_model_alone_where_the_model_is_poor() {
        // the model learned another motion: its fill is poor, the spline is good on a smooth
        // take with short gaps; without the choice (the model's fill) the test fails
        let train = Array2::from_shape_fn((200, 12), |(i, j)| ((i * (j + 1)) as f64 / 17.0).sin());
        let m = kpca(&train);
        let fill = KernelFill::kpca(&m, &fill_opts(200, 1e-8)).unwrap();
        let x = take(400, 0.0);
        let g = gappy(&x, &[(3, 100, 5), (3, 250, 5), (1, 180, 5)]);
        let opts = CompleteOptions::default();
        let chosen = complete_chosen(&fill, g.view(), &opts, &ChooseOptions::default()).unwrap();
        let model = complete(&fill, g.view(), &opts).unwrap();
        let mask = g.mapv(|v| v.is_nan());
        let lin = frames::interpolate(g.view(), &mask, &[0.0; 12]);
        let sp = spline(g.view(), &mask, &lin);
        let (ec, em, es) = (
            err(&chosen.completed.poses, &x, &g),
            err(&model.poses, &x, &g),
            err(&sp, &x, &g),
        );
        assert!(
            em > 5.0 * es,
            "the model should be poor here: {em} vs spline {es}"
        );
        assert!(ec <= 1.5 * es, "chosen {ec} vs spline {es} (model {em})");
        assert_eq!(chosen.choices.len(), 3);
        assert!(
            chosen
                .choices
                .iter()
                .all(|c| c.n_hidden > 0 && c.weights[0] < 0.5)
        );
    }

    #[test]
    fn the_choice_follows_the_other_joints_where_the_spline_is_poor() {
        // joint 3 is a linear mix of the others plus their shared wiggle: the take's PCA
        // recovers a 30-frame gap that the spline (and linear interpolation) cannot
        let x = take(500, 0.3);
        let m = kpca(&x);
        let fill = KernelFill::kpca(&m, &fill_opts(200, 1e-8)).unwrap();
        let g = gappy(&x, &[(3, 120, 30), (3, 330, 30)]);
        let opts = CompleteOptions::default();
        let copts = ChooseOptions {
            candidates: Some(vec![
                Candidate::Spline,
                Candidate::Linear,
                Candidate::TakePca,
            ]),
            ..Default::default()
        };
        let chosen = complete_chosen(&fill, g.view(), &opts, &copts).unwrap();
        let mask = g.mapv(|v| v.is_nan());
        let lin = frames::interpolate(g.view(), &mask, &[0.0; 12]);
        let sp = spline(g.view(), &mask, &lin);
        let (ec, es) = (err(&chosen.completed.poses, &x, &g), err(&sp, &x, &g));
        assert!(ec <= 0.2 * es, "chosen {ec} vs spline {es}");
        for c in &chosen.choices {
            assert!(c.weights[3] > 0.5, "{:?}", c.weights);
            assert_eq!((c.weights[0], c.weights[4]), (0.0, 0.0));
        }
        // observed values are untouched
        for ((t, j), v) in g.indexed_iter() {
            if !v.is_nan() {
                assert_eq!(chosen.completed.poses[[t, j]], *v);
            }
        }
    }

    /// 6 joints of a quasi-periodic motion: a cycle of about 40 frames whose period drifts
    /// slowly, its second harmonic, and a small fixed noise (a seeded generator).
    fn cyclic(n: usize) -> Array2<f64> {
        let mut state: u64 = 11;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut phase = 0.0;
        let mut out = Array2::zeros((n, 18));
        for t in 0..n {
            phase += std::f64::consts::TAU / (40.0 + 3.0 * (t as f64 / 150.0).sin());
            for j in 0..18 {
                let g = j as f64;
                out[[t, j]] = (1.0 + 0.1 * g) * (phase + 0.3 * g).sin()
                    + 0.5 * (2.0 * phase + g).cos()
                    + 0.01 * noise();
            }
        }
        out
    }

    #[test]
    fn whole_frame_gaps_in_a_cyclic_take_are_filled_from_its_dynamics() {
        // whole frames missing: the spline only bridges the gap's ends, the take's PCA and the
        // model see no value of the frame; the delay-embedded fill follows the cycle
        let x = cyclic(480);
        let m = kpca(&x);
        let fill = KernelFill::kpca(&m, &fill_opts(100, 1e-6)).unwrap();
        let mut g = x.clone();
        for a in [100, 230, 360] {
            for t in a..a + 20 {
                g.row_mut(t).fill(f64::NAN);
            }
        }
        let opts = CompleteOptions::default();
        let chosen = complete_chosen(&fill, g.view(), &opts, &ChooseOptions::default()).unwrap();
        let mask = g.mapv(|v| v.is_nan());
        let lin = frames::interpolate(g.view(), &mask, &[0.0; 18]);
        let sp = spline(g.view(), &mask, &lin);
        let (ec, es) = (err(&chosen.completed.poses, &x, &g), err(&sp, &x, &g));
        assert!(ec <= 0.25 * es, "chosen {ec} vs spline {es}");
        let h = Candidate::ALL
            .iter()
            .position(|&c| c == Candidate::Hankel)
            .unwrap();
        let hl = Candidate::ALL
            .iter()
            .position(|&c| c == Candidate::HankelLow)
            .unwrap();
        for c in &chosen.choices {
            assert!(c.whole);
            assert!(c.weights[h] + c.weights[hl] > 0.5, "{:?}", c.weights);
        }
    }

    #[test]
    fn the_hankel_fill_alone_fills_long_gaps_of_one_joint_from_the_cycle() {
        // gaps of one joint over more than a cycle: the spline only bridges the ends, the
        // delay-embedded fill (allowed alone, with its basis refitted to the partly observed
        // frames) follows the cycle, from the other joints and the other cycles
        let x = cyclic(480);
        let m = kpca(&x);
        let fill = KernelFill::kpca(&m, &fill_opts(100, 1e-6)).unwrap();
        let g = gappy(&x, &[(2, 90, 50), (4, 300, 50)]);
        let mask = g.mapv(|v| v.is_nan());
        let lin = frames::interpolate(g.view(), &mask, &[0.0; 18]);
        let sp = spline(g.view(), &mask, &lin);
        for only in [Candidate::Hankel, Candidate::HankelLow] {
            let copts = ChooseOptions {
                candidates: Some(vec![only]),
                ..Default::default()
            };
            let out =
                complete_chosen(&fill, g.view(), &CompleteOptions::default(), &copts).unwrap();
            let (eh, es) = (err(&out.completed.poses, &x, &g), err(&sp, &x, &g));
            assert!(eh <= 0.2 * es, "{only:?} {eh} vs spline {es}");
            for ((t, j), &v) in g.indexed_iter() {
                if !v.is_nan() {
                    assert_eq!(out.completed.poses[[t, j]], v);
                }
            }
        }
    }

    #[test]
    fn whole_frame_gaps_at_an_edge_are_chosen_from_runs_at_the_edges() {
        // inside the take the delay-embedded fill is near exact, at its ends it is not (few
        // embedded rows reach the last frames): the choice for a gap that ends (or, the take
        // reversed, starts) the take comes from runs hidden next to it and at the other end.
        // Choosing it from the runs inside the take fills the end gap no better than the spline
        for (x, len) in [
            (cyclic(480), 20),
            (take(480, 0.0), 20),
            (take(480, 0.0), 40),
        ] {
            for reversed in [false, true] {
                let x = if reversed {
                    x.slice(ndarray::s![..;-1, ..]).to_owned()
                } else {
                    x.clone()
                };
                let (n, d) = x.dim();
                let edge = if reversed { 0..len } else { n - len..n };
                let mut g = x.clone();
                let mut at_edge = x.clone();
                for t in (200..200 + len).chain(edge.clone()) {
                    for j in 0..d {
                        g[[t, j]] = f64::NAN;
                        if edge.contains(&t) {
                            at_edge[[t, j]] = f64::NAN;
                        }
                    }
                }
                let m = kpca(&x);
                let fill = KernelFill::kpca(&m, &fill_opts(100, 1e-6)).unwrap();
                let out = complete_chosen(
                    &fill,
                    g.view(),
                    &CompleteOptions::default(),
                    &ChooseOptions::default(),
                )
                .unwrap();
                let mask = g.mapv(|v| v.is_nan());
                let lin = frames::interpolate(g.view(), &mask, &vec![0.0; d]);
                let sp = spline(g.view(), &mask, &lin);
                let (e, es) = (
                    err(&out.completed.poses, &x, &at_edge),
                    err(&sp, &x, &at_edge),
                );
                assert!(
                    e <= 0.5 * es,
                    "len {len} reversed {reversed}: {e} vs spline {es}"
                );
            }
        }
    }

    #[test]
    fn the_runs_hidden_for_a_whole_frame_edge_gap_are_next_to_it_and_at_the_other_end() {
        let mut unavail = Array2::from_elem((100, 6), false);
        for t in 90..100 {
            unavail.row_mut(t).fill(true);
        }
        // an end gap of 10 frames: frames 80..90 and 0..10, each with 4 frames of context
        assert_eq!(edge_hidden_whole(&unavail, 10, 4, 2), vec![(0, 80), (0, 0)]);
        // a value missing in the context of the run at the start: that run is left out
        unavail[[12, 3]] = true;
        assert_eq!(edge_hidden_whole(&unavail, 10, 4, 2), vec![(0, 80)]);
        // a start gap of 10 frames: frames 10..20 and 90..100, here with a value missing
        let mut unavail = Array2::from_elem((100, 6), false);
        for t in 0..10 {
            unavail.row_mut(t).fill(true);
        }
        assert_eq!(
            edge_hidden_whole(&unavail, 10, 2, 1),
            vec![(0, 10), (0, 90)]
        );
        unavail[[95, 0]] = true;
        assert_eq!(edge_hidden_whole(&unavail, 10, 2, 1), vec![(0, 10)]);
        // too short a take for the run next to the gap and its context
        assert!(edge_hidden_whole(&unavail, 48, 5, 2).is_empty());
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 6, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// On the hidden runs it was fitted on, the chosen fill is never worse than the spline
        /// (factor 1, up to rounding).
        #[test]
        fn chosen_fill_is_no_worse_than_the_spline_on_its_hidden_runs(
            joint in 0usize..4,
            start in 20usize..300,
            len in 3usize..40,
            rough in 0.0f64..0.4,
            whole in proptest::bool::ANY,
        ) {
            let x = take(360, rough);
            let m = kpca(&x);
            let fill = KernelFill::kpca(&m, &fill_opts(100, 1e-6)).unwrap();
            let mut g = gappy(&x, &[(joint, start, len)]);
            if whole {
                for t in start..start + len {
                    g.row_mut(t).fill(f64::NAN);
                }
            }
            let out = complete_chosen(&fill, g.view(), &CompleteOptions::default(),
                                      &ChooseOptions::default()).unwrap();
            prop_assert!(!out.choices.is_empty());
            for c in &out.choices {
                prop_assert!(c.n_hidden > 0);
                prop_assert!(c.chosen_rmse <= c.cv_rmse[1] * (1.0 + 1e-6) + 1e-12,
                    "chosen {} > spline {}", c.chosen_rmse, c.cv_rmse[1]);
                prop_assert!((c.weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(14), ..ProptestConfig::default() })]
        /// The simplex minimum is at most every vertex's value (every candidate alone), and
        /// its weights are a convex combination.
        #[test]
        fn simplex_minimum_is_no_worse_than_any_single_candidate(
            p in proptest::collection::vec(-3.0f64..3.0, 40),
            y in proptest::collection::vec(-3.0f64..3.0, 10),
        ) {
            let c = 4;
            let pm = Array2::from_shape_vec((10, c), p).unwrap();
            let yv = Array1::from(y);
            let g = pm.t().dot(&pm);
            let b = pm.t().dot(&yv).to_vec();
            let yy = yv.dot(&yv);
            let (w, best) = simplex_ls(&g, &b, yy, &[0, 1, 2, 3], true);
            prop_assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            prop_assert!(w.iter().all(|&v| v >= 0.0));
            let direct = (&pm.dot(&Array1::from(w.clone())) - &yv).mapv(|v| v * v).sum();
            prop_assert!((direct - best).abs() <= 1e-8 * (1.0 + direct));
            for a in 0..c {
                let e = (&pm.column(a) - &yv).mapv(|v| v * v).sum();
                prop_assert!(best <= e * (1.0 + 1e-9) + 1e-12, "{best} > {e} (vertex {a})");
            }
        }
    }
}
