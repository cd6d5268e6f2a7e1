//! Greedy selection over rows held by several processes: the per-row half of the greedy step,
//! for a driver (gkpca's Dask code) that keeps the rows of a large training set in shards on
//! different machines.
//!
//! A [`Shard`] owns a contiguous range of the N frames (global indices `start..start + n`),
//! their residuals `d_i` and their rows of the pivoted Cholesky factor `G`. The driver
//!
//! 1. builds one shard per range ([`Shard::new`]), sets the global rank tolerance
//!    [`RANK_RTOL`](super::RANK_RTOL)` · max_i k(x_i, x_i)` from every shard's [`Shard::diag_max`]
//!    ([`Shard::set_rank_tol`]);
//! 2. at each step combines the shards' [`ChunkStats`] in global chunk order ([`combine`]): the
//!    largest residual (lowest index on ties) is the pivot, as in single-machine greedy;
//! 3. takes the pivot's row ([`Shard::row`]: its pose, squared norm, factor row and residual)
//!    from the shard that holds it and hands it to every shard's [`Shard::step`], which
//!    computes the new factor column on its rows and updates its residuals.
//!
//! Every row goes through the same floating-point operations, in the same order, as in
//! [`select`](super::select) (the kernel value from the same dot product, the factor columns
//! subtracted one by one, the division by `√d_p`, the clamped residual update: the code is
//! shared), so the pivots and the factor are bit-identical to the single-machine selection. When
//! every shard but the last holds a multiple of [`SHARD_CHUNK`] rows, the chunk
//! statistics are those of the single machine too, so the residual curves (and a `tol_mean`
//! stop) are bit-identical as well.

use ndarray::{Array2, ArrayView2, ShapeBuilder};
use rayon::prelude::*;

use super::CHUNK;
use super::plain::{Stats, finish_column, kernel_column_chunk};
use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec};
use crate::validate::check_matrix;

/// Rows per statistics chunk; a shard's first row should be a multiple of this for the
/// residual sums to be bit-identical to the single-machine ones.
pub const SHARD_CHUNK: usize = CHUNK;

/// Residual statistics of one chunk of rows (global row indices).
///
/// # Example
/// ```
/// use gkpca::select::shard::{ChunkStats, combine};
/// let a = ChunkStats { max: 2.0, argmax: 7, sum: 3.0, wsum: 3.0 };
/// let b = ChunkStats { max: 2.0, argmax: 3000, sum: 1.0, wsum: 0.5 };
/// let c = combine(&[a, b]);
/// assert_eq!((c.max, c.argmax, c.sum), (2.0, 7, 4.0));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkStats {
    /// Largest residual of the chunk.
    pub max: f64,
    /// Its global row index (the lowest on ties; `usize::MAX` for an empty chunk).
    pub argmax: usize,
    /// Sum of the residuals.
    pub sum: f64,
    /// Sum of the residuals of the selectable rows (not selected, above the rank tolerance).
    pub wsum: f64,
}

impl ChunkStats {
    fn from_local(s: Stats, start: usize) -> ChunkStats {
        ChunkStats {
            max: s.max,
            argmax: if s.argmax == usize::MAX {
                usize::MAX
            } else {
                s.argmax + start
            },
            sum: s.sum,
            wsum: s.wsum,
        }
    }

    fn stats(&self) -> Stats {
        Stats {
            max: self.max,
            argmax: self.argmax,
            sum: self.sum,
            wsum: self.wsum,
        }
    }
}

/// Combines chunk statistics given in global chunk order: the largest residual (lowest index
/// on ties) and the sums added in order from 0, exactly as the single-machine selection does.
///
/// # Example
/// ```
/// use gkpca::select::shard::{ChunkStats, combine};
/// let e = combine(&[]);
/// assert_eq!((e.max, e.sum), (f64::NEG_INFINITY, 0.0));
/// ```
pub fn combine(parts: &[ChunkStats]) -> ChunkStats {
    let s: Vec<Stats> = parts.iter().map(ChunkStats::stats).collect();
    let c = Stats::combine(&s);
    ChunkStats {
        max: c.max,
        argmax: c.argmax,
        sum: c.sum,
        wsum: c.wsum,
    }
}

/// The data of a pivot every shard needs for a step: its pose, squared norm, factor row (the
/// `t` columns so far) and residual, as held by the shard that owns it.
///
/// # Example
/// ```
/// use gkpca::select::shard::Shard;
/// use gkpca::KernelSpec;
/// use ndarray::array;
/// let s = Shard::new(array![[0.0, 1.0], [2.0, 0.5]].view(), 10, &KernelSpec::Linear, 2).unwrap();
/// let p = s.row(11).unwrap();
/// assert_eq!((p.index, p.sq, p.residual), (11, 4.25, 4.25));
/// assert!(p.factor.is_empty());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PivotRow {
    /// Global row index.
    pub index: usize,
    /// The pose (d values).
    pub x: Vec<f64>,
    /// Its squared norm, as the owning shard computed it.
    pub sq: f64,
    /// Its factor row: `t` values.
    pub factor: Vec<f64>,
    /// Its residual `d_p`.
    pub residual: f64,
}

/// Rows `start..start + n` of a selection's training set: their poses, residuals and factor
/// rows. See the [module documentation](self).
///
/// # Example
/// Two shards driven by hand pick what [`select`](super::select) picks:
/// ```
/// use gkpca::select::{select, SelectOptions, RANK_RTOL};
/// use gkpca::select::shard::{Shard, combine};
/// use gkpca::KernelSpec;
/// use ndarray::{Array2, s};
/// let x = Array2::from_shape_fn((40, 2), |(i, j)| ((i * (j + 3)) % 7) as f64 / 3.0);
/// let k = KernelSpec::gaussian(1.0).unwrap();
/// let opts = SelectOptions { n_basis: Some(8), ..Default::default() };
/// let want = select(x.view(), &k, &opts).unwrap();
/// let mut shards = vec![
///     Shard::new(x.slice(s![..25, ..]), 0, &k, 8).unwrap(),
///     Shard::new(x.slice(s![25.., ..]), 25, &k, 8).unwrap(),
/// ];
/// let tol = RANK_RTOL * shards.iter().map(|s| s.diag_max()).fold(0.0, f64::max);
/// shards.iter_mut().for_each(|s| s.set_rank_tol(tol));
/// let mut picks = Vec::new();
/// for _ in 0..8 {
///     let all: Vec<_> = shards.iter().flat_map(|s| s.stats()).collect();
///     let c = combine(&all);
///     if c.max <= tol {
///         break; // every frame is in the span (7 distinct frames here)
///     }
///     let p = c.argmax;
///     let row = shards.iter().find(|s| s.owns(p)).unwrap().row(p).unwrap();
///     for sh in shards.iter_mut() {
///         sh.step(&row).unwrap();
///     }
///     picks.push(p);
/// }
/// assert_eq!(picks, want.indices);
/// assert_eq!(picks.len(), 7);
/// ```
#[derive(Debug, Clone)]
pub struct Shard {
    kern: KernelSpec,
    start: usize,
    n: usize,
    dim: usize,
    x: Vec<f64>,
    sq: Vec<f64>,
    d: Vec<f64>,
    selected: Vec<bool>,
    /// Factor columns, column-major (`t` columns of `n`).
    cols: Vec<f64>,
    t: usize,
    cap: usize,
    rank_tol: f64,
    chunks: Vec<Stats>,
}

impl Shard {
    /// A shard of the rows `x` (n × d), the first at global index `start`, for a selection of
    /// at most `capacity` frames (the factor's memory, `8 · n · capacity` bytes, is reserved
    /// now). The residuals start at `max(k(x_i, x_i), 0)`; the rank tolerance is 0 until
    /// [`Shard::set_rank_tol`].
    ///
    /// # Errors
    /// Empty or non-finite `x`, an invalid kernel, non-finite kernel values, a factor that
    /// does not fit in memory.
    pub fn new(
        x: ArrayView2<'_, f64>,
        start: usize,
        kernel: &KernelSpec,
        capacity: usize,
    ) -> Result<Shard> {
        check_matrix("x", x)?;
        let kern = kernel.validated()?;
        let x = x.as_standard_layout();
        let (n, dim) = x.dim();
        let sq = kernel::row_sq_norms(x.view()).to_vec();
        let mut d: Vec<f64> = sq.iter().map(|&s| kern.eval_dot(s, s, s)).collect();
        if let Some((i, v)) = d.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(GkpcaError::Numerical {
                stage: "selection",
                reason: format!(
                    "k(x_{}, x_{}) = {v} is not finite; rescale the data",
                    start + i,
                    start + i
                ),
            });
        }
        for v in d.iter_mut() {
            *v = v.max(0.0);
        }
        let mut cols = Vec::new();
        cols.try_reserve_exact(n.saturating_mul(capacity))
            .map_err(|_| GkpcaError::Numerical {
                stage: "selection",
                reason: format!(
                    "the shard's {n} x {capacity} factor ({:.1} GB) does not fit in memory; \
                     use more shards or lower n_basis",
                    (n as f64) * (capacity as f64) * 8e-9
                ),
            })?;
        let mut s = Shard {
            kern,
            start,
            n,
            dim,
            x: x.iter().copied().collect(),
            sq,
            d,
            selected: vec![false; n],
            cols,
            t: 0,
            cap: capacity,
            rank_tol: 0.0,
            chunks: Vec::new(),
        };
        s.restat();
        Ok(s)
    }

    fn restat(&mut self) {
        self.chunks = self
            .d
            .chunks(CHUNK)
            .enumerate()
            .map(|(c, dc)| Stats::of(dc, c * CHUNK, &self.selected, self.rank_tol))
            .collect();
    }

    /// The largest initial residual `max(k(x_i, x_i), 0)` over the shard's rows (0 when none
    /// is positive): the global rank tolerance is [`RANK_RTOL`](super::RANK_RTOL) times the largest of these.
    pub fn diag_max(&self) -> f64 {
        if self.t > 0 {
            // After steps the residuals have shrunk; recompute the diagonal.
            return self
                .sq
                .iter()
                .map(|&s| self.kern.eval_dot(s, s, s).max(0.0))
                .fold(0.0f64, f64::max);
        }
        self.d.iter().cloned().fold(0.0f64, f64::max)
    }

    /// Sets the global rank tolerance (before the first step).
    ///
    /// # Panics
    /// Never; a tolerance that is negative or not finite is stored as 0.
    pub fn set_rank_tol(&mut self, rank_tol: f64) {
        self.rank_tol = if rank_tol.is_finite() && rank_tol > 0.0 {
            rank_tol
        } else {
            0.0
        };
        self.restat();
    }

    /// The rank tolerance in use.
    pub fn rank_tol(&self) -> f64 {
        self.rank_tol
    }

    /// Whether global row `i` is in this shard.
    pub fn owns(&self, i: usize) -> bool {
        i >= self.start && i - self.start < self.n
    }

    /// Global index of the first row.
    pub fn start(&self) -> usize {
        self.start
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the shard has no rows (never: [`Shard::new`] rejects empty input).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Steps taken (factor columns).
    pub fn steps(&self) -> usize {
        self.t
    }

    /// Statistics of each chunk of [`SHARD_CHUNK`] rows after the last step (global indices).
    pub fn stats(&self) -> Vec<ChunkStats> {
        self.chunks
            .iter()
            .map(|&s| ChunkStats::from_local(s, self.start))
            .collect()
    }

    /// The row of global index `i`: what [`Shard::step`] needs of a pivot.
    ///
    /// # Errors
    /// `i` outside the shard.
    pub fn row(&self, i: usize) -> Result<PivotRow> {
        if !self.owns(i) {
            return Err(invalid(
                "index",
                format!(
                    "row {i} is not in this shard (rows {}..{})",
                    self.start,
                    self.start + self.n
                ),
            ));
        }
        let r = i - self.start;
        Ok(PivotRow {
            index: i,
            x: self.x[r * self.dim..(r + 1) * self.dim].to_vec(),
            sq: self.sq[r],
            factor: (0..self.t).map(|j| self.cols[j * self.n + r]).collect(),
            residual: self.d[r],
        })
    }

    /// One greedy step with pivot `p` on this shard's rows: marks the pivot selected if the
    /// shard holds it, appends the factor column `g = (k(X, x_p) - G G_pᵀ) / √d_p` of its rows
    /// (`√d_p` at the pivot, 0 at other selected rows), updates the residuals
    /// `d_i = max(d_i - g_i², 0)` and returns the new chunk statistics.
    ///
    /// # Errors
    /// A pivot whose pose or factor row has the wrong length, a non-positive or non-finite
    /// residual, or a step beyond the capacity.
    pub fn step(&mut self, p: &PivotRow) -> Result<Vec<ChunkStats>> {
        if p.x.len() != self.dim || p.factor.len() != self.t {
            return Err(GkpcaError::ShapeMismatch {
                what: "pivot row",
                expected: format!("{} values and a factor row of {}", self.dim, self.t),
                got: format!("{} values and {}", p.x.len(), p.factor.len()),
            });
        }
        if !(p.residual.is_finite() && p.residual > 0.0 && p.sq.is_finite()) {
            return Err(invalid(
                "pivot",
                format!(
                    "row {} has residual {} (must be positive and finite)",
                    p.index, p.residual
                ),
            ));
        }
        if self.t >= self.cap {
            return Err(invalid(
                "capacity",
                format!("the shard was built for {} steps", self.cap),
            ));
        }
        let n = self.n;
        let t = self.t;
        let local = if self.owns(p.index) {
            let r = p.index - self.start;
            self.selected[r] = true;
            r
        } else {
            usize::MAX
        };
        let sdp = p.residual.sqrt();
        self.cols.resize(n * (t + 1), 0.0);
        let (old, new) = self.cols.split_at_mut(n * t);
        let dim = self.dim;
        let (kern, x, sq) = (&self.kern, &self.x, &self.sq);
        let (selected, rank_tol) = (&self.selected, self.rank_tol);
        let old: &[f64] = old;
        // Rows in fixed chunks, in parallel; each row's arithmetic is sequential.
        self.chunks = new
            .par_chunks_mut(CHUNK)
            .zip(self.d.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (o, dc))| {
                let r0 = c * CHUNK;
                let len = o.len();
                kernel_column_chunk(
                    kern,
                    x,
                    sq,
                    dim,
                    &p.x,
                    p.sq,
                    r0,
                    o,
                    (0..t).map(|j| &old[j * n + r0..j * n + r0 + len]),
                    &p.factor,
                );
                finish_column(o, dc, r0, local, sdp, selected, rank_tol)
            })
            .collect();
        self.t += 1;
        Ok(self.stats())
    }

    /// The residuals of the shard's rows (0 for selected rows).
    pub fn residuals(&self) -> &[f64] {
        &self.d
    }

    /// The shard's rows of the factor: n × t.
    pub fn factor(&self) -> Array2<f64> {
        Array2::from_shape_vec((self.n, self.t).f(), self.cols[..self.n * self.t].to_vec())
            .expect("factor buffer matches")
    }

    /// Bytes held: poses, norms, residuals, flags and the reserved factor.
    pub fn memory_bytes(&self) -> usize {
        8 * (self.x.len() + self.sq.len() + self.d.len() + self.cols.capacity()) + self.n
    }
}

#[cfg(test)]
mod tests {
    use super::super::{RANK_RTOL, SelectOptions, select};
    use super::*;
    use proptest::prelude::*;

    fn drive(x: &Array2<f64>, k: &KernelSpec, cuts: &[usize], m: usize) -> (Vec<usize>, Vec<f64>) {
        let mut bounds = vec![0];
        bounds.extend_from_slice(cuts);
        bounds.push(x.nrows());
        let mut shards: Vec<Shard> = bounds
            .windows(2)
            .map(|w| Shard::new(x.slice(ndarray::s![w[0]..w[1], ..]), w[0], k, m).unwrap())
            .collect();
        let tol = RANK_RTOL * shards.iter().map(|s| s.diag_max()).fold(0.0, f64::max);
        shards.iter_mut().for_each(|s| s.set_rank_tol(tol));
        let mut picks = Vec::new();
        let mut means = Vec::new();
        for _ in 0..m {
            let all: Vec<ChunkStats> = shards.iter().flat_map(|s| s.stats()).collect();
            let c = combine(&all);
            if c.max <= tol {
                break;
            }
            let row = shards
                .iter()
                .find(|s| s.owns(c.argmax))
                .unwrap()
                .row(c.argmax)
                .unwrap();
            let mut after = Vec::new();
            for s in shards.iter_mut() {
                after.extend(s.step(&row).unwrap());
            }
            means.push(combine(&after).sum / x.nrows() as f64);
            picks.push(c.argmax);
        }
        (picks, means)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5a4d), ..ProptestConfig::default() })]
        /// Shards cut anywhere pick exactly what the single-machine greedy picks; cut at
        /// multiples of the chunk, the mean-residual curve is bit-identical too.
        #[test]
        fn shards_pick_what_select_picks(n in 5usize..60, seed in 0u64..1000, m in 1usize..20,
                                          cut in 1usize..4, sigma in 0.3f64..3.0) {
            let mut rng = super::super::pivot::SplitMix64::new(seed);
            let x = Array2::from_shape_fn((n, 3), |_| (rng.next_f64() * 4.0).round() / 2.0);
            let k = KernelSpec::gaussian(sigma).unwrap();
            let m = m.min(n);
            let want = select(x.view(), &k, &SelectOptions { n_basis: Some(m), ..Default::default() })
                .unwrap();
            let cuts: Vec<usize> = (1..cut).map(|c| c * n / cut).filter(|&c| c > 0 && c < n).collect();
            let (picks, means) = drive(&x, &k, &cuts, m);
            prop_assert_eq!(&picks, &want.indices);
            prop_assert_eq!(means.len(), want.residual_mean.len());
        }
    }

    #[test]
    fn chunk_aligned_shards_give_the_same_factor_and_curves() {
        let n = 2 * CHUNK + 300;
        let mut rng = super::super::pivot::SplitMix64::new(5);
        let x = Array2::from_shape_fn((n, 4), |_| rng.next_f64());
        let k = KernelSpec::gaussian(0.4).unwrap();
        let m = 30;
        let want = select(
            x.view(),
            &k,
            &SelectOptions {
                n_basis: Some(m),
                ..Default::default()
            },
        )
        .unwrap();
        let (picks, means) = drive(&x, &k, &[CHUNK, 2 * CHUNK], m);
        assert_eq!(picks, want.indices);
        assert_eq!(means, want.residual_mean);
        let mut a = Shard::new(x.slice(ndarray::s![..CHUNK, ..]), 0, &k, m).unwrap();
        let mut b = Shard::new(x.slice(ndarray::s![CHUNK.., ..]), CHUNK, &k, m).unwrap();
        let tol = RANK_RTOL * a.diag_max().max(b.diag_max());
        a.set_rank_tol(tol);
        b.set_rank_tol(tol);
        for &p in &want.indices {
            let row = if a.owns(p) { a.row(p) } else { b.row(p) }.unwrap();
            a.step(&row).unwrap();
            b.step(&row).unwrap();
        }
        let f = ndarray::concatenate![ndarray::Axis(0), a.factor(), b.factor()];
        assert_eq!(f, want.factor);
        let r: Vec<f64> = a.residuals().iter().chain(b.residuals()).copied().collect();
        assert_eq!(r, want.residuals.to_vec());
    }

    #[test]
    fn bad_pivots_and_rows_are_errors() {
        let x = ndarray::array![[0.0, 1.0], [1.0, 0.0]];
        let mut s = Shard::new(x.view(), 4, &KernelSpec::Linear, 1).unwrap();
        assert!(s.row(3).is_err() && s.row(6).is_err());
        let mut p = s.row(5).unwrap();
        p.x.push(0.0);
        assert!(s.step(&p).is_err());
        let mut p = s.row(5).unwrap();
        p.residual = 0.0;
        assert!(s.step(&p).is_err());
        let p = s.row(5).unwrap();
        s.step(&p).unwrap();
        let q = s.row(4).unwrap();
        assert!(s.step(&q).is_err(), "capacity");
        let bad = ndarray::array![[f64::NAN]];
        assert!(Shard::new(bad.view(), 0, &KernelSpec::Linear, 1).is_err());
    }
}
