//! Reduced-set selection: greedy (Franc & Hlavac 2003, the seed's eqs. 6-10), greedy with a
//! p-step lookahead (Franc's `greedyappx`), randomly pivoted Cholesky, and a uniform subset.
//!
//! Every variant builds the same object: an incremental pivoted Cholesky factor `G` (N × M,
//! column `t` belongs to the `t`-th selected frame) with `K ≈ G Gᵀ`, and the per-frame residuals
//! `d_i = k(x_i, x_i) - |G_i|² = |Φ(x_i) - PΦ(x_i)|²`, the squared feature-space distance of
//! frame `i` to the span of the selected images. The N × N kernel matrix is never formed:
//! memory is `O(N·M)`, time `O(N·M·(d + M))`.
//!
//! One step with pivot `p` computes the kernel column `k(X, x_p)`, orthogonalises it against the
//! selected columns, `g = (k(X, x_p) - G G_pᵀ) / √d_p`, appends `g` to `G` and updates
//! `d_i -= g_i²` (clamped at 0). Rows are processed in fixed chunks in parallel (rayon); each
//! row's arithmetic is sequential and the chunk partition does not depend on the thread count,
//! so indices, factor and residual curves are bit-identical for any number of threads.
//!
//! A frame is *selectable* while it is not selected and its residual exceeds
//! [`RANK_RTOL`]` · max_i k(x_i, x_i)`; when no frame is selectable the span is exhausted and
//! selection stops (this guards the division by `√d_p`).

use ndarray::{Array1, Array2, ArrayView2, ShapeBuilder};
use rayon::prelude::*;

use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec, Rows};
use crate::validate::check_matrix;

mod blocked;
pub mod shard;

/// Relative residual below which a frame counts as already in the span of the selected images.
pub const RANK_RTOL: f64 = 1e-12;

/// Rows processed together, sequentially, by one task.
pub(crate) const CHUNK: usize = 2048;

/// The selection rule.
///
/// # Example
/// ```
/// use gkpca::select::Selection;
/// assert_eq!(Selection::parse("lookahead", 4).unwrap(), Selection::Lookahead { steps: 4 });
/// assert!(Selection::parse("lookahead", 1).is_err());
/// assert!(Selection::parse("kmeans", 2).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The seed's greedy rule: the frame with the largest residual (lowest index on ties).
    Greedy,
    /// Franc's `greedyappx` scoring: run `steps` greedy steps ahead, then pick the frame whose
    /// residual, restricted to the lookahead subspace, removes the most squared residual.
    Lookahead {
        /// Lookahead depth p ≥ 2 (p = 1 scores every frame equally).
        steps: usize,
    },
    /// Randomly pivoted Cholesky: the pivot is sampled with probability proportional to its
    /// residual (seeded).
    RpCholesky,
    /// A uniformly random subset (seeded), the baseline. Frames already in the span of the
    /// selected images (residual at most the rank tolerance) are skipped.
    Uniform,
}

impl Selection {
    /// Parses "greedy", "lookahead" (with depth `lookahead` ≥ 2), "rpcholesky" or "uniform".
    pub fn parse(name: &str, lookahead: usize) -> Result<Self> {
        match name {
            "greedy" => Ok(Selection::Greedy),
            "lookahead" => {
                if lookahead < 2 {
                    return Err(invalid(
                        "lookahead",
                        format!("the lookahead depth must be >= 2, got {lookahead}"),
                    ));
                }
                Ok(Selection::Lookahead { steps: lookahead })
            }
            "rpcholesky" => Ok(Selection::RpCholesky),
            "uniform" => Ok(Selection::Uniform),
            other => Err(invalid(
                "selection",
                format!(
                    "unknown selection {other:?}; expected \"greedy\", \"lookahead\", \
                     \"rpcholesky\" or \"uniform\""
                ),
            )),
        }
    }

    /// The name [`Selection::parse`] accepts.
    ///
    /// # Example
    /// ```
    /// assert_eq!(gkpca::select::Selection::RpCholesky.name(), "rpcholesky");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Selection::Greedy => "greedy",
            Selection::Lookahead { .. } => "lookahead",
            Selection::RpCholesky => "rpcholesky",
            Selection::Uniform => "uniform",
        }
    }
}

/// Options of [`select`]. Selection stops after the first step at which any rule holds.
///
/// # Example
/// ```
/// use gkpca::select::{SelectOptions, Selection};
/// let o = SelectOptions { n_basis: Some(50), tol_mean: Some(1e-3), ..Default::default() };
/// assert_eq!(o.selection, Selection::Greedy);
/// assert_eq!(o.count_limit(1000).unwrap(), 50);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectOptions {
    /// The selection rule.
    pub selection: Selection,
    /// At most this many frames (1 ≤ n_basis ≤ N). Takes precedence over `fraction`.
    pub n_basis: Option<usize>,
    /// At most `round(fraction · N)` frames (halves away from zero; at least 1), `0 < fraction ≤ 1`; used when
    /// `n_basis` is `None`. With neither, up to N frames.
    pub fraction: Option<f64>,
    /// Stop once the largest residual is at most this (≥ 0).
    pub tol_max: Option<f64>,
    /// Stop once the mean residual ε_MS (the seed's eqs. 7 and 9) is at most this (≥ 0).
    pub tol_mean: Option<f64>,
    /// Seed of the random variants.
    pub seed: u64,
}

impl Default for SelectOptions {
    /// Greedy, 30% of the frames (the seed's setting), no tolerances, seed 0.
    fn default() -> Self {
        SelectOptions {
            selection: Selection::Greedy,
            n_basis: None,
            fraction: Some(0.3),
            tol_max: None,
            tol_mean: None,
            seed: 0,
        }
    }
}

impl SelectOptions {
    /// Checks the options for `n` frames and returns the largest number of frames to select.
    ///
    /// # Errors
    /// `n_basis` outside `1..=n`, `fraction` outside (0, 1], negative or non-finite tolerances,
    /// a lookahead depth below 2.
    ///
    /// # Example
    /// ```
    /// use gkpca::select::SelectOptions;
    /// let o = SelectOptions { fraction: Some(0.3), ..Default::default() };
    /// assert_eq!(o.count_limit(10).unwrap(), 3);
    /// let bad = SelectOptions { fraction: Some(1.5), ..Default::default() };
    /// assert!(bad.count_limit(10).unwrap_err().to_string().contains("fraction"));
    /// ```
    pub fn count_limit(&self, n: usize) -> Result<usize> {
        if let Selection::Lookahead { steps } = self.selection
            && steps < 2
        {
            return Err(invalid(
                "lookahead",
                format!("the lookahead depth must be >= 2, got {steps}"),
            ));
        }
        for (name, tol) in [("tol", self.tol_max), ("tol_mean", self.tol_mean)] {
            if let Some(t) = tol
                && !(t.is_finite() && t >= 0.0)
            {
                return Err(invalid(name, format!("must be finite and >= 0, got {t}")));
            }
        }
        if let Some(f) = self.fraction
            && !(f.is_finite() && f > 0.0 && f <= 1.0)
        {
            return Err(invalid("fraction", format!("must be in (0, 1], got {f}")));
        }
        match (self.n_basis, self.fraction) {
            (Some(m), _) if m < 1 || m > n => Err(invalid(
                "n_basis",
                format!("must be in 1..={n} (the number of frames), got {m}"),
            )),
            (Some(m), _) => Ok(m),
            (None, Some(f)) => Ok(((f * n as f64).round() as usize).clamp(1, n)),
            (None, None) => Ok(n),
        }
    }
}

/// Why selection stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `n_basis` (or `fraction · N`) frames were selected.
    Count,
    /// The largest residual reached `tol_max`.
    TolMax,
    /// The mean residual reached `tol_mean`.
    TolMean,
    /// No frame is left outside the span of the selected images.
    Exhausted,
}

impl StopReason {
    /// "count", "tol", "tol_mean" or "exhausted" (the option that stopped the selection).
    ///
    /// # Example
    /// ```
    /// use gkpca::select::StopReason;
    /// assert_eq!(StopReason::parse(StopReason::TolMean.name()).unwrap(), StopReason::TolMean);
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::Count => "count",
            StopReason::TolMax => "tol",
            StopReason::TolMean => "tol_mean",
            StopReason::Exhausted => "exhausted",
        }
    }

    /// Parses a name given by [`StopReason::name`].
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "count" => Ok(StopReason::Count),
            "tol" => Ok(StopReason::TolMax),
            "tol_mean" => Ok(StopReason::TolMean),
            "exhausted" => Ok(StopReason::Exhausted),
            other => Err(invalid("stop", format!("unknown stop reason {other:?}"))),
        }
    }
}

/// The result of [`select`].
#[derive(Debug, Clone)]
pub struct Selected {
    /// Selected frame indices, in selection order.
    pub indices: Vec<usize>,
    /// Mean residual ε_MS after each step (`indices.len()` values).
    pub residual_mean: Vec<f64>,
    /// Largest residual after each step.
    pub residual_max: Vec<f64>,
    /// The final residual `|Φ(x_i) - PΦ(x_i)|²` of every frame (0 for selected frames).
    pub residuals: Array1<f64>,
    /// The pivoted Cholesky factor `G`, N × M in column-major layout, `G Gᵀ ≈ K`; its rows at
    /// `indices` form the lower-triangular Cholesky factor of `K_J` (exact zeros above the
    /// diagonal).
    pub factor: Array2<f64>,
    /// Why selection stopped.
    pub stop: StopReason,
}

/// Selects a reduced set of the rows of `x` (N frames × d values) whose feature-space span
/// represents all frames.
///
/// # Errors
/// Empty or non-finite `x`, invalid kernel or options (see [`SelectOptions::count_limit`]),
/// kernel values that overflow, or a factor that does not fit in memory.
///
/// # Example
/// ```
/// use gkpca::select::{select, SelectOptions};
/// use gkpca::KernelSpec;
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((50, 2), |(i, j)| ((i * (j + 3)) % 7) as f64 / 3.0);
/// let opts = SelectOptions { n_basis: Some(10), ..Default::default() };
/// let s = select(x.view(), &KernelSpec::gaussian(1.0).unwrap(), &opts).unwrap();
/// assert_eq!(s.indices[0], 0); // all residuals start at 1: the lowest index wins
/// assert!(s.residual_mean.windows(2).all(|w| w[1] <= w[0]));
/// assert_eq!(s.factor.shape(), &[50, s.indices.len()]);
/// ```
pub fn select(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
) -> Result<Selected> {
    select_impl(x, kernel, opts, CHUNK)
}

/// [`select`] with the blocking of greedy selection chosen: `blocked = true` is what
/// [`select`] does; `false` runs the step-by-step reference, which reads the whole factor at
/// every step. Both give bit-identical indices, factor and residuals (only the time differs);
/// rules other than greedy are always step by step.
///
/// # Errors
/// As [`select`].
///
/// # Example
/// ```
/// use gkpca::select::{select_blocking, SelectOptions};
/// use gkpca::KernelSpec;
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((300, 3), |(i, j)| ((i * (j + 5)) % 11) as f64 / 4.0);
/// let k = KernelSpec::gaussian(0.8).unwrap();
/// let opts = SelectOptions { n_basis: Some(40), ..Default::default() };
/// let a = select_blocking(x.view(), &k, &opts, true).unwrap();
/// let b = select_blocking(x.view(), &k, &opts, false).unwrap();
/// assert_eq!(a.indices, b.indices);
/// assert_eq!(a.factor, b.factor);
/// ```
pub fn select_blocking(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
    blocked: bool,
) -> Result<Selected> {
    select_with(x, kernel, opts, CHUNK, blocked)
}

/// [`select`] with an explicit row-chunk size (tests use small chunks to exercise the
/// parallel partition).
pub(crate) fn select_impl(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
    chunk: usize,
) -> Result<Selected> {
    select_with(x, kernel, opts, chunk, true)
}

/// [`select_impl`] choosing between the blocked greedy (`blocked`, the default) and the
/// step-by-step greedy; both give bit-identical results, the blocked one faster. The other
/// rules are always step by step.
pub(crate) fn select_with(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
    chunk: usize,
    blocked: bool,
) -> Result<Selected> {
    select_tuned(x, kernel, opts, chunk, blocked.then(blocked::Tune::default))
}

/// [`select_with`] with the blocked greedy's sizes given (`None`: step by step).
pub(crate) fn select_tuned(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
    chunk: usize,
    tune: Option<blocked::Tune>,
) -> Result<Selected> {
    check_matrix("x", x)?;
    let kernel = kernel.validated()?;
    let n = x.nrows();
    let m_cap = opts.count_limit(n)?;
    let x = x.as_standard_layout();
    let sq = kernel::row_sq_norms(x.view());
    let rows = kernel::rows(&x, sq.as_slice().expect("contiguous"));
    let prob = Problem {
        kern: &kernel,
        x: rows,
        chunk: chunk.max(1),
    };
    let mut st = State::new(&prob, m_cap)?;
    let mut rng = SplitMix64::new(opts.seed);
    let mut perm: Vec<usize> = Vec::new();
    let mut perm_pos = 0;
    if opts.selection == Selection::Uniform {
        perm = (0..n).collect();
        for i in (1..n).rev() {
            let j = rng.below(i as u64 + 1) as usize;
            perm.swap(i, j);
        }
    }
    let mut out = Selected {
        indices: Vec::with_capacity(m_cap),
        residual_mean: Vec::with_capacity(m_cap),
        residual_max: Vec::with_capacity(m_cap),
        residuals: Array1::zeros(0),
        factor: Array2::zeros((0, 0)),
        stop: StopReason::Exhausted,
    };
    if let (Some(tune), Selection::Greedy) = (tune, opts.selection) {
        blocked::greedy(&prob, &mut st, opts, m_cap, tune, &mut out);
    } else {
        loop {
            if out.indices.len() == m_cap {
                out.stop = StopReason::Count;
                break;
            }
            let pivot = match opts.selection {
                Selection::Greedy => st.greedy_pivot(),
                Selection::Lookahead { steps } => st.lookahead_pivot(&prob, steps),
                Selection::RpCholesky => st.sampled_pivot(&prob, &mut rng),
                Selection::Uniform => {
                    let mut found = None;
                    while perm_pos < n {
                        let i = perm[perm_pos];
                        perm_pos += 1;
                        if st.selectable(i) {
                            found = Some(i);
                            break;
                        }
                    }
                    found
                }
            };
            let Some(p) = pivot else {
                out.stop = StopReason::Exhausted;
                break;
            };
            st.commit(&prob, p);
            let total = st.total();
            let mean = total.sum / n as f64;
            out.indices.push(p);
            out.residual_mean.push(mean);
            out.residual_max.push(total.max);
            if opts.tol_max.is_some_and(|t| total.max <= t) {
                out.stop = StopReason::TolMax;
                break;
            }
            if opts.tol_mean.is_some_and(|t| mean <= t) {
                out.stop = StopReason::TolMean;
                break;
            }
        }
    }
    let m = st.t;
    st.cols.truncate(n * m);
    out.factor = Array2::from_shape_vec((n, m).f(), st.cols).expect("factor buffer matches");
    out.residuals = Array1::from(st.d);
    Ok(out)
}

struct Problem<'a> {
    kern: &'a KernelSpec,
    x: Rows<'a>,
    chunk: usize,
}

/// Residual statistics of one chunk of rows.
#[derive(Debug, Clone, Copy)]
struct Stats {
    /// Largest residual and its (lowest) index.
    max: f64,
    argmax: usize,
    /// Sum of all residuals.
    sum: f64,
    /// Sum of the residuals of selectable frames.
    wsum: f64,
}

impl Stats {
    const EMPTY: Stats = Stats {
        max: f64::NEG_INFINITY,
        argmax: usize::MAX,
        sum: 0.0,
        wsum: 0.0,
    };

    /// Combines chunk statistics in chunk order (the max/argmax is order independent; the sums
    /// are added in chunk order, so they do not depend on the thread count).
    fn combine(parts: &[Stats]) -> Stats {
        let mut acc = Stats::EMPTY;
        for s in parts {
            if s.max > acc.max || (s.max == acc.max && s.argmax < acc.argmax) {
                acc.max = s.max;
                acc.argmax = s.argmax;
            }
            acc.sum += s.sum;
            acc.wsum += s.wsum;
        }
        acc
    }

    fn of(d: &[f64], r0: usize, selected: &[bool], rank_tol: f64) -> Stats {
        let mut s = Stats::EMPTY;
        for (i, &v) in d.iter().enumerate() {
            s.push(r0 + i, v, selected[r0 + i], rank_tol);
        }
        s
    }

    #[inline]
    fn push(&mut self, r: usize, v: f64, selected: bool, rank_tol: f64) {
        if v > self.max {
            self.max = v;
            self.argmax = r;
        }
        self.sum += v;
        if !selected && v > rank_tol {
            self.wsum += v;
        }
    }
}

/// The state of an incremental pivoted Cholesky factorisation.
struct State {
    n: usize,
    /// Residuals.
    d: Vec<f64>,
    selected: Vec<bool>,
    /// Factor columns, column-major, `t` columns of length `n`.
    cols: Vec<f64>,
    t: usize,
    rank_tol: f64,
    /// Statistics of each row chunk after the last step.
    chunks: Vec<Stats>,
}

impl State {
    fn new(prob: &Problem<'_>, m_cap: usize) -> Result<State> {
        let x = prob.x;
        let n = x.n;
        let mut d = vec![0.0; n];
        d.par_chunks_mut(prob.chunk)
            .enumerate()
            .for_each(|(c, dc)| {
                for (i, v) in dc.iter_mut().enumerate() {
                    let r = c * prob.chunk + i;
                    *v = prob.kern.eval_dot(x.sq[r], x.sq[r], x.sq[r]);
                }
            });
        if let Some((i, v)) = d.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(GkpcaError::Numerical {
                stage: "selection",
                reason: format!("k(x_{i}, x_{i}) = {v} is not finite; rescale the data"),
            });
        }
        for v in d.iter_mut() {
            *v = v.max(0.0);
        }
        let dmax = d.iter().cloned().fold(0.0f64, f64::max);
        let rank_tol = RANK_RTOL * dmax;
        let mut cols = Vec::new();
        cols.try_reserve_exact(n.saturating_mul(m_cap))
            .map_err(|_| GkpcaError::Numerical {
                stage: "selection",
                reason: format!(
                    "the {n} x {m_cap} factor ({:.1} GB) does not fit in memory; lower n_basis or fraction",
                    (n as f64) * (m_cap as f64) * 8e-9
                ),
            })?;
        let selected = vec![false; n];
        let chunks = d
            .par_chunks(prob.chunk)
            .enumerate()
            .map(|(c, dc)| Stats::of(dc, c * prob.chunk, &selected, rank_tol))
            .collect();
        Ok(State {
            n,
            d,
            selected,
            cols,
            t: 0,
            rank_tol,
            chunks,
        })
    }

    fn total(&self) -> Stats {
        Stats::combine(&self.chunks)
    }

    fn selectable(&self, i: usize) -> bool {
        !self.selected[i] && self.d[i] > self.rank_tol
    }

    fn greedy_pivot(&self) -> Option<usize> {
        let s = self.total();
        (s.max > self.rank_tol).then_some(s.argmax)
    }

    /// Samples a selectable frame with probability proportional to its residual.
    fn sampled_pivot(&self, prob: &Problem<'_>, rng: &mut SplitMix64) -> Option<usize> {
        let total = self.total();
        if total.wsum <= 0.0 || total.max <= self.rank_tol {
            return None;
        }
        let u = rng.next_f64() * total.wsum;
        let mut acc = 0.0;
        let mut last = None;
        for (c, s) in self.chunks.iter().enumerate() {
            if s.wsum <= 0.0 {
                continue;
            }
            if acc + s.wsum > u {
                let r0 = c * prob.chunk;
                let r1 = (r0 + prob.chunk).min(self.n);
                for r in r0..r1 {
                    if self.selectable(r) {
                        acc += self.d[r];
                        last = Some(r);
                        if acc > u {
                            return Some(r);
                        }
                    }
                }
                // Round-off between the chunk sum and the walk: take the chunk's last one.
                return last;
            }
            acc += s.wsum;
            last = (c * prob.chunk..((c + 1) * prob.chunk).min(self.n))
                .rev()
                .find(|&r| self.selectable(r));
        }
        last
    }

    /// Franc's lookahead score: `steps` greedy steps on a copy of the state give the
    /// coordinates `z_j` of every residual in the lookahead subspace; the pivot maximises
    /// `z_jᵀ (Σ_k z_k z_kᵀ) z_j / |z_j|²` over the selectable frames (lowest index on ties).
    fn lookahead_pivot(&self, prob: &Problem<'_>, steps: usize) -> Option<usize> {
        let n = self.n;
        let mut d = self.d.clone();
        let mut sel = self.selected.clone();
        let mut extra: Vec<Vec<f64>> = Vec::with_capacity(steps);
        let mut stats = self.total();
        for _ in 0..steps {
            if stats.max <= self.rank_tol {
                break;
            }
            let q = stats.argmax;
            sel[q] = true;
            let mut col = vec![0.0; n];
            let parts = new_column(
                prob,
                &self.cols,
                self.t,
                &extra,
                q,
                &sel,
                &mut d,
                &mut col,
                self.rank_tol,
            );
            stats = Stats::combine(&parts);
            extra.push(col);
        }
        let q = extra.len();
        if q == 0 {
            return None;
        }
        // A = Z Zᵀ (q × q), each entry summed over rows in order.
        let mut a = vec![0.0; q * q];
        for i in 0..q {
            for j in 0..=i {
                let v = kernel::dot(&extra[i], &extra[j]);
                a[i * q + j] = v;
                a[j * q + i] = v;
            }
        }
        let best = (0..n)
            .into_par_iter()
            .with_min_len(prob.chunk)
            .filter(|&j| self.selectable(j))
            .filter_map(|j| {
                let z: Vec<f64> = extra.iter().map(|c| c[j]).collect();
                let z2 = kernel::dot(&z, &z);
                if z2 <= 0.0 {
                    return None;
                }
                let mut s = 0.0;
                for i in 0..q {
                    s += z[i] * kernel::dot(&a[i * q..(i + 1) * q], &z);
                }
                Some((s / z2, j))
            })
            .reduce_with(|x, y| {
                if y.0 > x.0 || (y.0 == x.0 && y.1 < x.1) {
                    y
                } else {
                    x
                }
            });
        best.map(|(_, j)| j)
    }

    /// Adds frame `p` to the selection: one new factor column and the residual update.
    fn commit(&mut self, prob: &Problem<'_>, p: usize) {
        let n = self.n;
        self.selected[p] = true;
        let t = self.t;
        self.cols.resize(n * (t + 1), 0.0);
        let (old, new) = self.cols.split_at_mut(n * t);
        self.chunks = new_column(
            prob,
            old,
            t,
            &[],
            p,
            &self.selected,
            &mut self.d,
            new,
            self.rank_tol,
        );
        self.t += 1;
    }
}

/// Computes the factor column of `pivot` (already marked in `selected`) against the `t`
/// committed columns `cols` (column-major) and the `extra` columns, writes it into `out`,
/// updates the residuals `d` and returns the statistics of each row chunk.
#[allow(clippy::too_many_arguments)]
fn new_column(
    prob: &Problem<'_>,
    cols: &[f64],
    t: usize,
    extra: &[Vec<f64>],
    pivot: usize,
    selected: &[bool],
    d: &mut [f64],
    out: &mut [f64],
    rank_tol: f64,
) -> Vec<Stats> {
    let n = prob.x.n;
    let dim = prob.x.d;
    let dp = d[pivot];
    let sdp = dp.sqrt();
    let gp: Vec<f64> = (0..t)
        .map(|j| cols[j * n + pivot])
        .chain(extra.iter().map(|c| c[pivot]))
        .collect();
    let xp = &prob.x.data[pivot * dim..(pivot + 1) * dim];
    let sqp = prob.x.sq[pivot];
    let chunk = prob.chunk;
    out.par_chunks_mut(chunk)
        .zip(d.par_chunks_mut(chunk))
        .enumerate()
        .map(|(c, (o, dc))| {
            let r0 = c * chunk;
            let len = o.len();
            let columns = (0..t)
                .map(|j| &cols[j * n + r0..j * n + r0 + len])
                .chain(extra.iter().map(|e| &e[r0..r0 + len]));
            kernel_column_chunk(
                prob.kern,
                prob.x.data,
                prob.x.sq,
                dim,
                xp,
                sqp,
                r0,
                o,
                columns,
                &gp,
            );
            finish_column(o, dc, r0, pivot, sdp, selected, rank_tol)
        })
        .collect()
}

/// The orthogonalised kernel column of a pivot on the rows `r0..r0 + o.len()` of `x`
/// (row-major, `dim` values per row, squared norms `sq`): `o_i = k(x_i, x_p) - Σ_j G[i, j]
/// G[p, j]`, the factor columns `columns` (the rows' part of each) subtracted one by one in
/// order. Shared by the single-machine step and the distributed [`shard`]s, so both compute
/// every entry with the same operations.
#[allow(clippy::too_many_arguments)]
fn kernel_column_chunk<'c>(
    kern: &KernelSpec,
    x: &[f64],
    sq: &[f64],
    dim: usize,
    xp: &[f64],
    sqp: f64,
    r0: usize,
    o: &mut [f64],
    columns: impl Iterator<Item = &'c [f64]>,
    gp: &[f64],
) {
    for (i, v) in o.iter_mut().enumerate() {
        let r = r0 + i;
        let xr = &x[r * dim..(r + 1) * dim];
        *v = kern.eval_dot(kernel::dot(xr, xp), sq[r], sqp);
    }
    for (col, &g) in columns.zip(gp) {
        for (v, &cv) in o.iter_mut().zip(col) {
            *v -= cv * g;
        }
    }
}

/// The last part of a step on the rows `r0..r0 + o.len()`: `o` holds the orthogonalised kernel
/// column of `pivot` (already marked in `selected`), which becomes the factor column (`√d_p` at
/// the pivot, 0 at the other selected frames); the residuals `dc` are updated. Returns the
/// chunk's statistics.
fn finish_column(
    o: &mut [f64],
    dc: &mut [f64],
    r0: usize,
    pivot: usize,
    sdp: f64,
    selected: &[bool],
    rank_tol: f64,
) -> Stats {
    let mut s = Stats::EMPTY;
    for (i, (v, dv)) in o.iter_mut().zip(dc.iter_mut()).enumerate() {
        let r = r0 + i;
        if selected[r] {
            *v = if r == pivot { sdp } else { 0.0 };
            *dv = 0.0;
        } else {
            *v /= sdp;
            *dv = (*dv - *v * *v).max(0.0);
        }
        s.push(r, *dv, selected[r], rank_tol);
    }
    s
}

/// SplitMix64 (Steele, Lea & Flood 2014): a small, fast, seedable generator.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    pub(crate) fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub(crate) fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `0..n` (n ≥ 1), unbiased (Lemire's multiply-and-reject).
    pub(crate) fn below(&mut self, n: u64) -> u64 {
        let threshold = n.wrapping_neg() % n;
        loop {
            let m = (self.next_u64() as u128) * (n as u128);
            if (m as u64) >= threshold {
                return (m >> 64) as u64;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::gram;
    use ndarray::{Array2, s};
    use proptest::prelude::*;

    const ALL: [Selection; 5] = [
        Selection::Greedy,
        Selection::Lookahead { steps: 2 },
        Selection::Lookahead { steps: 5 },
        Selection::RpCholesky,
        Selection::Uniform,
    ];

    fn data(n: usize, d: usize, seed: u64) -> Array2<f64> {
        let mut rng = SplitMix64::new(seed);
        Array2::from_shape_fn((n, d), |_| 4.0 * rng.next_f64() - 2.0)
    }

    fn gauss(s: f64) -> KernelSpec {
        KernelSpec::gaussian(s).unwrap()
    }

    /// Residuals `K_ii - k_J(x_i)ᵀ K_J⁻¹ k_J(x_i)` of every frame, from a dense Cholesky of K_J
    /// (the seed's eq. 9 term by term); an oracle independent of the incremental factor.
    fn exact_residuals(k: &Array2<f64>, j: &[usize]) -> Vec<f64> {
        let m = j.len();
        let mut l = Array2::<f64>::zeros((m, m));
        for a in 0..m {
            for b in 0..=a {
                let mut v = k[[j[a], j[b]]];
                for c in 0..b {
                    v -= l[[a, c]] * l[[b, c]];
                }
                l[[a, b]] = if a == b { v.sqrt() } else { v / l[[b, b]] };
            }
        }
        (0..k.nrows())
            .map(|i| {
                let mut y = vec![0.0; m];
                for a in 0..m {
                    let mut v = k[[i, j[a]]];
                    for c in 0..a {
                        v -= l[[a, c]] * y[c];
                    }
                    y[a] = v / l[[a, a]];
                }
                k[[i, i]] - y.iter().map(|v| v * v).sum::<f64>()
            })
            .collect()
    }

    fn run(x: &Array2<f64>, k: &KernelSpec, opts: SelectOptions, chunk: usize) -> Selected {
        select_impl(x.view(), k, &opts, chunk).unwrap()
    }

    fn opts(selection: Selection, n_basis: Option<usize>) -> SelectOptions {
        SelectOptions {
            selection,
            n_basis,
            fraction: None,
            tol_max: None,
            tol_mean: None,
            seed: 7,
        }
    }

    fn check_invariants(x: &Array2<f64>, s: &Selected) {
        let n = x.nrows();
        let m = s.indices.len();
        assert_eq!(s.residual_mean.len(), m);
        assert_eq!(s.residual_max.len(), m);
        assert_eq!(s.factor.shape(), &[n, m]);
        let mut seen = vec![false; n];
        for &i in &s.indices {
            assert!(i < n, "index {i} out of range");
            assert!(!seen[i], "index {i} selected twice");
            seen[i] = true;
            assert_eq!(s.residuals[i], 0.0, "selected frame {i} keeps a residual");
        }
        assert!(s.residuals.iter().all(|&r| r >= 0.0));
        for t in 0..m {
            let (mean, max) = (s.residual_mean[t], s.residual_max[t]);
            let bound = (n - t - 1) as f64 / n as f64 * max;
            assert!(
                mean <= bound * (1.0 + 1e-12) + 1e-300,
                "step {t}: mean {mean} > bound {bound}"
            );
            assert!(mean >= -1e-12 && max >= -1e-12);
            if t > 0 {
                assert!(
                    mean <= s.residual_mean[t - 1],
                    "mean residual increased at step {t}"
                );
                assert!(
                    max <= s.residual_max[t - 1],
                    "max residual increased at step {t}"
                );
            }
        }
        // Lower-triangular in selection order, positive diagonal.
        for (a, &i) in s.indices.iter().enumerate() {
            assert!(s.factor[[i, a]] > 0.0);
            for b in a + 1..m {
                assert_eq!(s.factor[[i, b]], 0.0);
            }
        }
    }

    /// The body of `invariants_and_eq9`, also run on inputs that once failed.
    fn eq9_case(
        n: usize,
        d: usize,
        seed: u64,
        sigma: f64,
        v: usize,
    ) -> std::result::Result<(), TestCaseError> {
        let x = data(n, d, seed);
        let k = gauss(sigma);
        let o = SelectOptions {
            tol_max: Some(1e-6),
            seed,
            ..opts(ALL[v], None)
        };
        let s = run(&x, &k, o, 5);
        check_invariants(&x, &s);
        let kk = gram(&k, x.view()).unwrap();
        // The oracle's own round-off grows like n·ε/p_min, p_min the smallest pivot
        // (Schur complement) so far: K_J's conditioning. The tolerance follows it.
        let mut p_min = f64::INFINITY;
        for t in 0..s.indices.len() {
            p_min = p_min.min(s.factor[[s.indices[t], t]].powi(2));
            let tol = 1e-8 + 16.0 * n as f64 * f64::EPSILON / p_min;
            let r = exact_residuals(&kk, &s.indices[..=t]);
            let eps_ms = r.iter().sum::<f64>() / n as f64;
            prop_assert!(
                (eps_ms - s.residual_mean[t]).abs() <= tol,
                "step {}: eq. 9 gives {}, selection {} (tol {})",
                t,
                eps_ms,
                s.residual_mean[t],
                tol
            );
            if t + 1 == s.indices.len() {
                for (ri, si) in r.iter().zip(s.residuals.iter()) {
                    prop_assert!((ri.max(0.0) - si).abs() <= tol);
                }
            }
        }
        // K(X, X_J) = G L_Jᵀ: the factor reproduces the selected kernel columns.
        let g = &s.factor;
        let lj = g.select(ndarray::Axis(0), &s.indices);
        let kxj = kk.select(ndarray::Axis(1), &s.indices);
        let diff = (&g.dot(&lj.t()) - &kxj)
            .mapv(f64::abs)
            .fold(0.0f64, |a, &b| a.max(b));
        prop_assert!(diff <= 1e-9, "|G L^T - K_XJ| = {}", diff);
        Ok(())
    }

    /// A fresh clone's run once failed here: K_J ill-conditioned (1-D data, wide kernel), so
    /// the oracle itself is inexact; the tolerance follows the smallest pivot.
    #[test]
    fn eq9_ill_conditioned_regression() {
        // With the old fixed 1e-8 tolerance, 1.5167 and most widths near it failed.
        for i in 0..200 {
            eq9_case(18, 1, 835, 1.5167 + i as f64 * 1e-6, 1).unwrap();
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5e1ec7), ..ProptestConfig::default() })]

        /// The seed's bound (eq. 10), monotone residuals, zero residual of selected frames,
        /// unique indices, and ε_MS equal to eq. 9 recomputed from K_J⁻¹ for every variant.
        #[test]
        fn invariants_and_eq9(n in 3usize..24, d in 1usize..4, seed in 0u64..1000,
                              sigma in 0.4f64..2.5, v in 0usize..5) {
            eq9_case(n, d, seed, sigma, v)?;
        }

        /// Greedy picks the frame of largest exact residual at every step (checked where the
        /// top two residuals are separated by more than round-off).
        #[test]
        fn greedy_picks_largest_exact_residual(n in 3usize..20, seed in 0u64..1000, sigma in 0.4f64..2.0) {
            let x = data(n, 2, seed);
            let k = gauss(sigma);
            let s = run(&x, &k, SelectOptions { tol_max: Some(1e-6), ..opts(Selection::Greedy, None) }, 4);
            let kk = gram(&k, x.view()).unwrap();
            for t in 0..s.indices.len() {
                let r = if t == 0 { (0..n).map(|i| kk[[i, i]]).collect() } else { exact_residuals(&kk, &s.indices[..t]) };
                let mut order: Vec<usize> = (0..n).filter(|i| !s.indices[..t].contains(i)).collect();
                order.sort_by(|&a, &b| r[b].total_cmp(&r[a]).then(a.cmp(&b)));
                if order.len() > 1 && r[order[0]] - r[order[1]] < 1e-9 {
                    // Near tie: the pick must be one of the tied frames.
                    prop_assert!(r[order[0]] - r[s.indices[t]] < 1e-9);
                } else {
                    prop_assert_eq!(s.indices[t], order[0]);
                }
            }
        }

        /// Blocked greedy equals step-by-step greedy bit for bit (indices, factor, residuals,
        /// both curves, stop reason) for random data, block sizes and active-row counts (blocks
        /// ending on the threshold, on their size and on the count; ties handled by plain
        /// steps), chunk sizes, thread counts and residual tolerances (a mean tolerance that
        /// holds inside a block undoes the block's later steps).
        #[test]
        fn blocked_order_equals_plain_greedy(n in 5usize..160, d in 1usize..5, seed in 0u64..10_000,
                                             sigma in 0.2f64..3.0, active in 1usize..80,
                                             steps in 1usize..40, chunk in 1usize..70,
                                             threads in 1usize..4, m_frac in 0.05f64..1.0,
                                             tol in proptest::option::of(1e-4f64..0.3),
                                             tol_mean in proptest::option::of(1e-4f64..0.3),
                                             dup in 0usize..3) {
            let mut x = data(n, d, seed);
            if dup > 0 {
                // Duplicated and lattice-like frames: exact ties and exhausted spans.
                for i in 0..n / 3 {
                    let src = x.row((i * 7) % n).to_owned();
                    x.row_mut(n - 1 - i).assign(&src);
                }
                if dup == 2 {
                    x.mapv_inplace(|v| v.round());
                }
            }
            let m = ((m_frac * n as f64).ceil() as usize).clamp(1, n);
            let o = SelectOptions { tol_max: tol, tol_mean, ..opts(Selection::Greedy, Some(m)) };
            let tune = blocked::Tune { active: Some(active), steps: Some(steps) };
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let k = gauss(sigma);
            let (a, b) = pool.install(|| {
                (
                    select_tuned(x.view(), &k, &o, chunk, Some(tune)).unwrap(),
                    select_tuned(x.view(), &k, &o, chunk, None).unwrap(),
                )
            });
            prop_assert_eq!(&a.indices, &b.indices);
            prop_assert_eq!(&a.factor, &b.factor);
            prop_assert_eq!(&a.residuals, &b.residuals);
            prop_assert_eq!(&a.residual_max, &b.residual_max);
            prop_assert_eq!(&a.residual_mean, &b.residual_mean);
            prop_assert_eq!(a.stop, b.stop);
        }

        /// Stopping with n_basis = t yields the first t frames of the longer run, and each
        /// stopping rule is respected at the first step where it holds.
        #[test]
        fn stopping_rules(n in 4usize..20, seed in 0u64..500, v in 0usize..5, frac in 0.05f64..1.0,
                          tol in 1e-4f64..0.5) {
            let x = data(n, 2, seed);
            let k = gauss(1.0);
            let full = run(&x, &k, opts(ALL[v], None), 3);
            for t in 1..=full.indices.len() {
                let s = run(&x, &k, opts(ALL[v], Some(t)), 3);
                prop_assert_eq!(&s.indices[..], &full.indices[..t]);
                prop_assert_eq!(s.stop, StopReason::Count);
            }
            let f = run(&x, &k, SelectOptions { fraction: Some(frac), ..opts(ALL[v], None) }, 3);
            let want = ((frac * n as f64).round() as usize).clamp(1, n).min(full.indices.len());
            prop_assert_eq!(f.indices.len(), want);
            let a = run(&x, &k, SelectOptions { tol_max: Some(tol), ..opts(ALL[v], None) }, 3);
            let ta = full.residual_max.iter().position(|&m| m <= tol).map_or(full.indices.len(), |p| p + 1);
            prop_assert_eq!(a.indices.len(), ta);
            prop_assert!(a.stop == StopReason::TolMax || ta == full.indices.len());
            let b = run(&x, &k, SelectOptions { tol_mean: Some(tol), ..opts(ALL[v], None) }, 3);
            let tb = full.residual_mean.iter().position(|&m| m <= tol).map_or(full.indices.len(), |p| p + 1);
            prop_assert_eq!(b.indices.len(), tb);
            prop_assert!(b.stop == StopReason::TolMean || tb == full.indices.len());
        }
    }

    /// Well-separated frames: selecting all of them leaves zero residual everywhere.
    #[test]
    fn all_frames_of_full_rank_data() {
        let x = Array2::from_shape_fn((30, 2), |(i, j)| {
            if j == 0 {
                (i % 6) as f64
            } else {
                (i / 6) as f64
            }
        });
        for sel in ALL {
            let s = run(&x, &gauss(0.7), opts(sel, Some(30)), 4);
            check_invariants(&x, &s);
            assert_eq!(s.indices.len(), 30, "{sel:?}");
            assert_eq!(s.stop, StopReason::Count);
            assert!(*s.residual_max.last().unwrap() <= 1e-12);
            assert!(s.residuals.iter().all(|&r| r <= 1e-12));
        }
    }

    /// Bit-identical results on 1, 2 and 3 threads; greedy's indices and factor do not depend
    /// on the row-chunk size either.
    #[test]
    fn thread_count_and_chunk_independence() {
        let x = data(90, 3, 11);
        let k = gauss(0.8);
        for sel in ALL {
            let o = opts(sel, Some(40));
            let runs: Vec<Selected> = [1, 2, 3]
                .iter()
                .map(|&nt| {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(nt)
                        .build()
                        .unwrap();
                    pool.install(|| run(&x, &k, o, 7))
                })
                .collect();
            for r in &runs[1..] {
                assert_eq!(r.indices, runs[0].indices, "{sel:?}");
                assert_eq!(r.factor, runs[0].factor);
                assert_eq!(r.residual_mean, runs[0].residual_mean);
                assert_eq!(r.residual_max, runs[0].residual_max);
                assert_eq!(r.residuals, runs[0].residuals);
            }
        }
        let a = run(&x, &k, opts(Selection::Greedy, Some(40)), 7);
        let b = run(&x, &k, opts(Selection::Greedy, Some(40)), CHUNK);
        assert_eq!(a.indices, b.indices);
        assert_eq!(a.factor, b.factor);
        assert_eq!(a.residual_max, b.residual_max);
        for (u, v) in a.residual_mean.iter().zip(&b.residual_mean) {
            assert!((u - v).abs() <= 1e-14);
        }
    }

    /// Blocked greedy equals step-by-step greedy bit for bit, on data with many exact and near
    /// ties (a lattice, duplicates, 1e-9 jitter), for several widths, chunk sizes (row tails
    /// of every length) and thread counts.
    #[test]
    fn blocked_greedy_equals_step_by_step() {
        let mut rng = SplitMix64::new(3);
        let mut rows = Vec::new();
        for i in 0..9 {
            for j in 0..9 {
                for k in 0..3 {
                    rows.push([i as f64, j as f64, k as f64]);
                }
            }
        }
        for r in 0..60 {
            rows.push(rows[r]);
        }
        for r in 0..80 {
            let mut v = rows[r];
            v[0] += 1e-9 * (rng.next_f64() - 0.5);
            rows.push(v);
        }
        let n = rows.len();
        let x = Array2::from_shape_fn((n, 3), |(i, j)| rows[i][j]);
        for (sigma, m, chunk, threads) in [
            (1.5, 200, CHUNK, 2),
            (0.8, 300, 37, 3),
            (3.0, 150, 16, 1),
            (0.4, n, 100, 2),
        ] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let o = opts(Selection::Greedy, Some(m));
            let (a, b) = pool.install(|| {
                (
                    select_with(x.view(), &gauss(sigma), &o, chunk, true).unwrap(),
                    select_with(x.view(), &gauss(sigma), &o, chunk, false).unwrap(),
                )
            });
            assert_eq!(a.indices, b.indices, "sigma {sigma}");
            assert_eq!(a.factor, b.factor);
            assert_eq!(a.residuals, b.residuals);
            assert_eq!(a.residual_max, b.residual_max);
            assert_eq!(a.residual_mean, b.residual_mean);
            assert_eq!(a.stop, b.stop);
        }
        let o = opts(Selection::Greedy, Some(3));
        let a = select_with(x.view(), &KernelSpec::Linear, &o, 64, true).unwrap();
        let b = select_with(x.view(), &KernelSpec::Linear, &o, 64, false).unwrap();
        assert_eq!(a.indices, b.indices);
        assert_eq!(a.factor, b.factor);
    }

    #[test]
    fn seeded_variants_reproduce_and_depend_on_the_seed() {
        let x = data(60, 2, 3);
        let k = gauss(0.5);
        for sel in [Selection::RpCholesky, Selection::Uniform] {
            let a = run(
                &x,
                &k,
                SelectOptions {
                    seed: 1,
                    ..opts(sel, Some(15))
                },
                8,
            );
            let b = run(
                &x,
                &k,
                SelectOptions {
                    seed: 1,
                    ..opts(sel, Some(15))
                },
                8,
            );
            let c = run(
                &x,
                &k,
                SelectOptions {
                    seed: 2,
                    ..opts(sel, Some(15))
                },
                8,
            );
            assert_eq!(a.indices, b.indices);
            assert_eq!(a.factor, b.factor);
            assert_ne!(a.indices, c.indices, "{sel:?} ignores the seed");
        }
    }

    /// Franc's score with a full lookahead (the lookahead subspace is the whole residual
    /// space): score_j = Σ_k R_jk² / R_jj with R the dense residual kernel.
    #[test]
    fn full_lookahead_matches_dense_score() {
        let n = 14;
        let x = data(n, 2, 5);
        let k = gauss(0.6);
        let kk = gram(&k, x.view()).unwrap();
        let s = run(&x, &k, opts(Selection::Lookahead { steps: n }, Some(6)), 3);
        for t in 0..s.indices.len() {
            let j = &s.indices[..t];
            // R = K - K_XJ K_J⁻¹ K_JX via columns of the residual kernel.
            let r = residual_kernel(&kk, j);
            let mut best = (f64::NEG_INFINITY, usize::MAX);
            let mut scores = vec![f64::NEG_INFINITY; n];
            for a in (0..n).filter(|a| !j.contains(a)) {
                if r[[a, a]] <= 1e-12 {
                    continue;
                }
                let sc = (0..n).map(|b| r[[a, b]] * r[[a, b]]).sum::<f64>() / r[[a, a]];
                scores[a] = sc;
                if sc > best.0 {
                    best = (sc, a);
                }
            }
            let picked = s.indices[t];
            assert!(
                best.0 - scores[picked] <= 1e-9 * best.0.abs(),
                "step {t}: picked {picked}, best {best:?}"
            );
        }
    }

    fn residual_kernel(kk: &Array2<f64>, j: &[usize]) -> Array2<f64> {
        let n = kk.nrows();
        let m = j.len();
        if m == 0 {
            return kk.clone();
        }
        let kj = kk.select(ndarray::Axis(0), j).select(ndarray::Axis(1), j);
        let kxj = kk.select(ndarray::Axis(1), j);
        // Solve K_J W = K_JX by Gaussian elimination (small).
        let mut aug = ndarray::concatenate![ndarray::Axis(1), kj, kxj.t().to_owned()];
        for c in 0..m {
            let p = aug[[c, c]];
            for col in 0..m + n {
                aug[[c, col]] /= p;
            }
            for r in 0..m {
                if r != c {
                    let f = aug[[r, c]];
                    for col in 0..m + n {
                        aug[[r, col]] -= f * aug[[c, col]];
                    }
                }
            }
        }
        let w = aug.slice(s![.., m..]).to_owned();
        kk - &kxj.dot(&w)
    }

    /// The first RPCholesky pivot follows the diagonal: with the linear kernel, P(i) ∝ |x_i|².
    #[test]
    fn rpcholesky_samples_in_proportion_to_residual() {
        let x = ndarray::array![[1.0], [2.0], [0.0], [3.0]];
        let trials = 4000;
        let mut counts = [0usize; 4];
        for seed in 0..trials {
            let o = SelectOptions {
                seed,
                ..opts(Selection::RpCholesky, Some(1))
            };
            counts[run(&x, &KernelSpec::Linear, o, 2).indices[0]] += 1;
        }
        let p = [1.0 / 14.0, 4.0 / 14.0, 0.0, 9.0 / 14.0];
        for i in 0..4 {
            let expect = p[i] * trials as f64;
            let sd = (trials as f64 * p[i] * (1.0 - p[i])).sqrt();
            assert!(
                (counts[i] as f64 - expect).abs() <= 5.0 * sd + 1e-9,
                "{counts:?}"
            );
        }
        assert_eq!(counts[2], 0);
    }

    #[test]
    fn uniform_first_pick_is_uniform_and_duplicates_are_skipped() {
        let x = data(5, 1, 9);
        let mut counts = [0usize; 5];
        let trials = 5000;
        for seed in 0..trials {
            let o = SelectOptions {
                seed,
                ..opts(Selection::Uniform, Some(1))
            };
            counts[run(&x, &gauss(1.0), o, 2).indices[0]] += 1;
        }
        let sd = (trials as f64 * 0.2 * 0.8).sqrt();
        assert!(
            counts
                .iter()
                .all(|&c| (c as f64 - 1000.0).abs() <= 5.0 * sd),
            "{counts:?}"
        );
        // Identical frames span a single direction.
        let same = Array2::from_elem((6, 2), 0.5);
        for sel in ALL {
            let s = run(&same, &gauss(1.0), opts(sel, None), 2);
            assert_eq!(s.indices.len(), 1, "{sel:?}");
            assert_eq!(s.stop, StopReason::Exhausted);
            assert!(s.residuals.iter().all(|&r| r == 0.0));
        }
    }

    #[test]
    fn zero_diagonal_selects_nothing() {
        let x = Array2::<f64>::zeros((4, 2));
        let s = run(&x, &KernelSpec::Linear, opts(Selection::Greedy, None), 2);
        assert!(s.indices.is_empty());
        assert_eq!(s.stop, StopReason::Exhausted);
        assert_eq!(s.factor.shape(), &[4, 0]);
    }

    #[test]
    fn bad_input_is_an_error_naming_it() {
        let x = data(10, 2, 1);
        let k = gauss(1.0);
        let cases: Vec<(SelectOptions, &str)> = vec![
            (
                SelectOptions {
                    n_basis: Some(0),
                    ..Default::default()
                },
                "n_basis",
            ),
            (
                SelectOptions {
                    n_basis: Some(11),
                    ..Default::default()
                },
                "n_basis",
            ),
            (
                SelectOptions {
                    fraction: Some(0.0),
                    ..Default::default()
                },
                "fraction",
            ),
            (
                SelectOptions {
                    fraction: Some(1.01),
                    ..Default::default()
                },
                "fraction",
            ),
            (
                SelectOptions {
                    fraction: Some(f64::NAN),
                    ..Default::default()
                },
                "fraction",
            ),
            (
                SelectOptions {
                    tol_max: Some(-1e-3),
                    ..Default::default()
                },
                "tol",
            ),
            (
                SelectOptions {
                    tol_mean: Some(f64::NAN),
                    ..Default::default()
                },
                "tol_mean",
            ),
            (
                SelectOptions {
                    selection: Selection::Lookahead { steps: 1 },
                    ..Default::default()
                },
                "lookahead",
            ),
        ];
        for (o, name) in cases {
            match select(x.view(), &k, &o) {
                Err(GkpcaError::InvalidParameter { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{name}: expected an error, got {other:?}"),
            }
        }
        let mut bad = x.clone();
        bad[[3, 1]] = f64::INFINITY;
        assert!(matches!(
            select(bad.view(), &k, &SelectOptions::default()),
            Err(GkpcaError::NonFinite { row: 3, col: 1, .. })
        ));
        assert!(
            select(
                Array2::<f64>::zeros((0, 2)).view(),
                &k,
                &SelectOptions::default()
            )
            .is_err()
        );
        assert!(
            select(
                x.view(),
                &KernelSpec::Gaussian { sigma: -1.0 },
                &SelectOptions::default()
            )
            .is_err()
        );
        let huge = Array2::from_elem((3, 1), 1e200);
        let poly = KernelSpec::polynomial(3, 1.0, 1.0).unwrap();
        assert!(matches!(
            select(huge.view(), &poly, &SelectOptions::default()),
            Err(GkpcaError::Numerical { .. })
        ));
    }

    #[test]
    fn splitmix_below_is_in_range() {
        let mut r = SplitMix64::new(0);
        for n in 1..50u64 {
            for _ in 0..20 {
                assert!(r.below(n) < n);
            }
        }
    }
}
