//! The incremental pivoted Cholesky factor every selection rule builds.
//!
//! [`State`] holds the factor columns (column-major, one per selected frame), the residuals
//! `d_i` and the residual statistics of every row chunk. One step with pivot `p`
//! ([`State::commit`]) computes the kernel column `k(X, x_p)`, orthogonalises it against the
//! selected columns, `g = (k(X, x_p) - G G_pᵀ) / √d_p`, appends `g` and updates
//! `d_i -= g_i²` (clamped at 0). Rows are processed in fixed chunks of [`Problem::chunk`] rows
//! in parallel; each row's arithmetic is sequential and the chunk partition does not depend on
//! the thread count, so every result is bit-identical for any number of threads.
//! [`kernel_column_chunk`] and [`finish_column`] are the per-row halves of a step, shared with
//! the blocked greedy and the distributed [`shard`](super::shard)s.

use rayon::prelude::*;

use super::RANK_RTOL;
use crate::error::{GkpcaError, Result};
use crate::kernel::{self, Kernel, KernelSpec, Rows};

/// The frames and kernel of one selection.
pub(super) struct Problem<'a> {
    pub(super) kern: &'a KernelSpec,
    pub(super) x: Rows<'a>,
    /// Rows processed together, sequentially, by one task.
    pub(super) chunk: usize,
}

/// Residual statistics of one chunk of rows.
#[derive(Debug, Clone, Copy)]
pub(super) struct Stats {
    /// Largest residual and its (lowest) index.
    pub(super) max: f64,
    pub(super) argmax: usize,
    /// Sum of all residuals.
    pub(super) sum: f64,
    /// Sum of the residuals of selectable frames.
    pub(super) wsum: f64,
}

impl Stats {
    pub(super) const EMPTY: Stats = Stats {
        max: f64::NEG_INFINITY,
        argmax: usize::MAX,
        sum: 0.0,
        wsum: 0.0,
    };

    /// Combines chunk statistics in chunk order (the max/argmax is order independent; the sums
    /// are added in chunk order, so they do not depend on the thread count).
    pub(super) fn combine(parts: &[Stats]) -> Stats {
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

    pub(super) fn of(d: &[f64], r0: usize, selected: &[bool], rank_tol: f64) -> Stats {
        let mut s = Stats::EMPTY;
        for (i, &v) in d.iter().enumerate() {
            s.push(r0 + i, v, selected[r0 + i], rank_tol);
        }
        s
    }

    #[inline]
    pub(super) fn push(&mut self, r: usize, v: f64, selected: bool, rank_tol: f64) {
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
pub(super) struct State {
    pub(super) n: usize,
    /// Residuals.
    pub(super) d: Vec<f64>,
    pub(super) selected: Vec<bool>,
    /// Factor columns, column-major, `t` columns of length `n`.
    pub(super) cols: Vec<f64>,
    pub(super) t: usize,
    pub(super) rank_tol: f64,
    /// Statistics of each row chunk after the last step.
    pub(super) chunks: Vec<Stats>,
}

impl State {
    pub(super) fn new(prob: &Problem<'_>, m_cap: usize) -> Result<State> {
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

    pub(super) fn total(&self) -> Stats {
        Stats::combine(&self.chunks)
    }

    pub(super) fn selectable(&self, i: usize) -> bool {
        !self.selected[i] && self.d[i] > self.rank_tol
    }

    pub(super) fn greedy_pivot(&self) -> Option<usize> {
        let s = self.total();
        (s.max > self.rank_tol).then_some(s.argmax)
    }

    /// Adds frame `p` to the selection: one new factor column and the residual update.
    pub(super) fn commit(&mut self, prob: &Problem<'_>, p: usize) {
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
pub(super) fn new_column(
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
pub(super) fn kernel_column_chunk<'c>(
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
pub(super) fn finish_column(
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
