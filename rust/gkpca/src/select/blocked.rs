//! Blocked exact greedy selection: the same pivots, factor, residuals and residual curves as
//! the step-by-step greedy of the parent module, bit for bit, with the factor read once per
//! block instead of once per step.
//!
//! Residuals only decrease, so a frame whose residual is at most a threshold `θ` cannot be the
//! greedy pivot while some frame's residual exceeds `θ`. A block starting at step `t0` picks
//! `θ` so that a few thousand frames (the *active* rows `A`, sorted by index) lie above it,
//! copies their factor rows into a compact panel, and runs plain greedy on `A` alone (one
//! kernel column and one small GEMV over `|A|` rows per step) for as long as the largest
//! active residual exceeds `θ`: that frame is then the largest over *all* frames (lowest
//! index on ties), so the pivots are exactly those of plain greedy. When the block ends (the
//! largest active residual fell to `θ`, the count or the residual tolerance is reached, or the
//! block is full), the other rows catch up on the block's `s` pivots at once: a register-
//! blocked GEMM `k(x_r, x_c) - Σ_{j<t0} G[r, j] G[c, j]` for the `s` pivot columns (the factor
//! read once), then the small triangle of in-block columns and the residual updates, column by
//! column. Every factor entry is accumulated in the same order, with the same operations, as
//! the step-by-step update (no fused multiply-add, so every SIMD width gives the same bits),
//! and the residual statistics of every step are summed over rows in the same order, so the
//! curves are bit-identical too. A mean-residual tolerance is only known after the catch-up;
//! if it holds at a step inside the block, the later steps are undone.

use std::time::Instant;

use rayon::prelude::*;

use super::fill::{Args, fill_chunk};
use super::plain::{Problem, State, Stats};
use super::stop::Rules;
use super::{Selected, StopReason};
use crate::kernel::{self, Kernel};

/// Candidates are handled in groups of this many (the widest register tile's width).
const GROUP: usize = 8;
/// Largest number of steps in one block (the catch-up's GEMM width).
const S_MAX: usize = 256;
/// Smallest block capacity (steps).
const S_MIN: usize = 16;
/// The catch-up's `N × s` partial columns may take about `1/R_FRACTION` of the factor's
/// memory (and at most [`R_BYTES`]), but room for at least [`S_MIN`] steps. Blocks last about
/// 20-30 steps with the default active rows, so a larger capacity would mostly cost memory.
const R_FRACTION: usize = 20;
const R_BYTES: usize = 1 << 30;
/// Active rows per block: `N / ACTIVE_DIV`, at least [`ACTIVE_MIN`].
const ACTIVE_DIV: usize = 64;
const ACTIVE_MIN: usize = 512;
/// Active rows processed together, sequentially, by one task of a block step.
const ACHUNK: usize = 256;

/// Sizes of the blocked greedy (`Blocking::Sizes`, or chosen from N and M).
#[derive(Debug, Clone, Copy)]
pub(super) struct Sizes {
    /// Active rows per block (≥ 1).
    pub active: usize,
    /// Largest number of steps per block (≥ 1).
    pub steps: usize,
}

impl Sizes {
    /// The default sizes for `n` rows and at most `m_cap` steps (`Blocking::Auto`): the step
    /// capacity a multiple of [`GROUP`].
    pub(super) fn auto(n: usize, m_cap: usize) -> Sizes {
        let by_mem = (R_BYTES / (8 * n.max(1))).min(m_cap / R_FRACTION);
        let s = by_mem.clamp(S_MIN, S_MAX);
        Sizes {
            active: (n / ACTIVE_DIV).max(ACTIVE_MIN),
            steps: (s + GROUP / 2) / GROUP * GROUP,
        }
    }
}

/// Where the time of a run went (logged at the `debug` level).
#[derive(Debug, Default)]
struct Profile {
    blocks: usize,
    block_steps: usize,
    longest: usize,
    plain_steps: usize,
    undone: usize,
    active_rows: usize,
    threshold_s: f64,
    gather_s: f64,
    step_s: f64,
    gemm_s: f64,
    tri_s: f64,
    gemm_flop: f64,
    kernel_flop: f64,
    step_flop: f64,
}

impl Profile {
    fn log(&self, n: usize, s_cap: usize, seconds: f64) {
        let p = self;
        log::debug!(
            "select: N {n}, {} steps in {} blocks (mean {:.1}, longest {} of {s_cap} steps, {:.0} \
             active rows), {} plain steps, {} undone; {seconds:.2} s total: threshold {:.2} s, \
             gather {:.2} s, block steps {:.2} s ({:.1} GFLOP), catch-up GEMM {:.2} s ({:.1} \
             GFLOP + {:.1} GFLOP kernel), triangle and stats {:.2} s",
            p.block_steps,
            p.blocks,
            p.block_steps as f64 / p.blocks.max(1) as f64,
            p.longest,
            p.active_rows as f64 / p.blocks.max(1) as f64,
            p.plain_steps,
            p.undone,
            p.threshold_s,
            p.gather_s,
            p.step_s,
            p.step_flop * 1e-9,
            p.gemm_s,
            p.gemm_flop * 1e-9,
            p.kernel_flop * 1e-9,
            p.tri_s,
        );
    }
}

/// Greedy selection (the rule of `Selection::Greedy`) from the initial state `st`, blocked;
/// fills `out` (indices, curves, stop reason) and leaves the factor and residuals in `st`.
pub(super) fn greedy(
    prob: &Problem<'_>,
    st: &mut State,
    rules: &Rules,
    sizes: Sizes,
    out: &mut Selected,
) {
    let n = st.n;
    let m_cap = rules.count;
    let mut prof = Profile::default();
    let t_all = Instant::now();
    let s_cap = sizes.steps;
    let mut r: Vec<f64> = Vec::new();
    let mut apos: Vec<usize> = Vec::new();
    // The panel and residual history, reused by every block (only grown).
    let mut bufs: (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    loop {
        let t0 = st.t;
        let Some(p0) = st.greedy_pivot() else {
            out.stop = StopReason::Exhausted;
            break;
        };
        let tt = Instant::now();
        let theta = threshold(&st.d, sizes.active).max(st.rank_tol);
        let active: Vec<usize> = (0..n).filter(|&i| st.d[i] > theta).collect();
        prof.threshold_s += tt.elapsed().as_secs_f64();
        if active.is_empty() {
            // Ties at the top: one step over all rows.
            st.commit(prob, p0);
            prof.plain_steps += 1;
            out.indices.push(p0);
            if let Some(reason) = rules.after_step(out, st.total()) {
                out.stop = reason;
                break;
            }
            continue;
        }
        if r.is_empty() {
            r = vec![0.0; n * s_cap];
            apos = vec![usize::MAX; n];
        }
        let s_max = s_cap.min(m_cap - t0);
        let mut blk = Block::start(st, &active, s_max, std::mem::take(&mut bufs), &mut prof);
        blk.run(prob, st, rules, theta, &mut prof);
        for (a, &i) in active.iter().enumerate() {
            apos[i] = a;
        }
        let stats = blk.catch_up(prob, st, &mut r, s_cap, &apos, &mut prof);
        for &i in &active {
            apos[i] = usize::MAX;
        }
        let s = blk.piv.len();
        bufs = (std::mem::take(&mut blk.pnl), std::mem::take(&mut blk.hist));
        prof.blocks += 1;
        prof.block_steps += blk.piv.len();
        prof.longest = prof.longest.max(blk.piv.len());
        prof.active_rows += active.len();
        // The curves and stopping rules, step by step.
        let mut stop_at = None;
        for (c, &(pa, _)) in blk.piv.iter().enumerate() {
            out.indices.push(active[pa]);
            let total = Stats::combine(&stats.iter().map(|v| v[c]).collect::<Vec<_>>());
            if let Some(reason) = rules.after_step(out, total) {
                out.stop = reason;
                stop_at = Some(c);
                break;
            }
        }
        let last = stop_at.unwrap_or(s - 1);
        st.chunks = stats.iter().map(|v| v[last]).collect();
        st.t = t0 + last + 1;
        if last + 1 < s {
            // A mean-residual tolerance held inside the block: undo the later steps.
            for &(pa, _) in &blk.piv[last + 1..] {
                st.selected[active[pa]] = false;
            }
            prof.undone += s - last - 1;
            recompute_residuals(prob, st);
            let chunk = prob.chunk;
            st.chunks =
                st.d.chunks(chunk)
                    .enumerate()
                    .map(|(c, dc)| Stats::of(dc, c * chunk, &st.selected, st.rank_tol))
                    .collect();
        }
        if stop_at.is_some() {
            break;
        }
    }
    prof.log(n, s_cap, t_all.elapsed().as_secs_f64());
}

/// The `(a + 1)`-th largest residual (`-∞` when there are at most `a` rows).
fn threshold(d: &[f64], a: usize) -> f64 {
    if a >= d.len() {
        return f64::NEG_INFINITY;
    }
    let mut v = d.to_vec();
    let (_, nth, _) = v.select_nth_unstable_by(a, |x, y| y.total_cmp(x));
    *nth
}

/// Residuals from the factor after undoing steps: `max(k(x_i, x_i), 0)` minus the squared
/// factor entries one column at a time, clamped at 0 (0 for selected frames), as the steps
/// computed them.
fn recompute_residuals(prob: &Problem<'_>, st: &mut State) {
    let n = st.n;
    let t = st.t;
    let chunk = prob.chunk;
    let cols = &st.cols[..n * t];
    let selected = &st.selected;
    let sq = prob.x.sq;
    st.d.par_chunks_mut(chunk).enumerate().for_each(|(ci, dc)| {
        let r0 = ci * chunk;
        for (i, v) in dc.iter_mut().enumerate() {
            let r = r0 + i;
            *v = prob.kern.eval_dot(sq[r], sq[r], sq[r]).max(0.0);
        }
        for j in 0..t {
            let col = &cols[j * n + r0..j * n + r0 + dc.len()];
            for (v, &g) in dc.iter_mut().zip(col) {
                *v = (*v - g * g).max(0.0);
            }
        }
        for (i, v) in dc.iter_mut().enumerate() {
            if selected[r0 + i] {
                *v = 0.0;
            }
        }
    });
}

/// One block: the active rows' panel and the block's pivots.
struct Block<'a> {
    active: &'a [usize],
    /// The active rows' factor (`t0 + s_max` columns) in tiles of [`ACHUNK`] rows, each tile
    /// column-major and contiguous (see [`Block::at`]).
    pnl: Vec<f64>,
    cap: usize,
    /// The active rows' residuals and their value after each block step (`s_max × |A|`).
    da: Vec<f64>,
    hist: Vec<f64>,
    /// The block step at which each active row was selected (`usize::MAX`: not selected).
    sel_step: Vec<usize>,
    /// The block's pivots: position in `active` and `√d_p`.
    piv: Vec<(usize, f64)>,
    t0: usize,
    s_max: usize,
}

impl<'a> Block<'a> {
    /// The panel position of active row `a`, column `j`.
    #[inline]
    fn at(&self, a: usize, j: usize) -> usize {
        let a0 = a - a % ACHUNK;
        let lk = ACHUNK.min(self.active.len() - a0);
        a0 * self.cap + j * lk + (a - a0)
    }

    /// Copies the factor rows of `active` (in parallel over columns).
    fn start(
        st: &State,
        active: &'a [usize],
        s_max: usize,
        bufs: (Vec<f64>, Vec<f64>),
        prof: &mut Profile,
    ) -> Block<'a> {
        let tt = Instant::now();
        let n = st.n;
        let na = active.len();
        let t0 = st.t;
        let cap = t0 + s_max;
        // Every entry is written (columns below t0 here, the others by the block's steps)
        // before it is read, so grown buffers need no clearing.
        let (mut pnl, mut hist) = bufs;
        if pnl.len() < na * cap {
            pnl.resize(na * cap, 0.0);
        }
        pnl.truncate(na * cap);
        if hist.len() < na * s_max {
            hist.resize(na * s_max, 0.0);
        }
        pnl.par_chunks_mut(ACHUNK * cap)
            .zip(active.par_chunks(ACHUNK))
            .for_each(|(tile, rows)| {
                let lk = rows.len();
                for j in 0..t0 {
                    let col = &st.cols[j * n..(j + 1) * n];
                    for (v, &i) in tile[j * lk..(j + 1) * lk].iter_mut().zip(rows) {
                        *v = col[i];
                    }
                }
            });
        let da = active.iter().map(|&i| st.d[i]).collect();
        prof.gather_s += tt.elapsed().as_secs_f64();
        Block {
            active,
            pnl,
            cap,
            da,
            hist,
            sel_step: vec![usize::MAX; na],
            piv: Vec::with_capacity(s_max),
            t0,
            s_max,
        }
    }

    /// Greedy steps on the active rows while their largest residual exceeds `theta`.
    fn run(
        &mut self,
        prob: &Problem<'_>,
        st: &mut State,
        rules: &Rules,
        theta: f64,
        prof: &mut Profile,
    ) {
        let tt = Instant::now();
        let na = self.active.len();
        let dim = prob.x.d;
        let (mut mx, mut am) = (f64::NEG_INFINITY, 0);
        for (a, &v) in self.da.iter().enumerate() {
            if v > mx {
                (mx, am) = (v, a);
            }
        }
        while mx > theta {
            let s = self.piv.len();
            let t = self.t0 + s;
            let pa = am;
            let p = self.active[pa];
            st.selected[p] = true;
            self.sel_step[pa] = s;
            let sdp = self.da[pa].sqrt();
            self.piv.push((pa, sdp));
            let gp: Vec<f64> = (0..t).map(|j| self.pnl[self.at(pa, j)]).collect();
            let xp = &prob.x.data[p * dim..(p + 1) * dim];
            let sqp = prob.x.sq[p];
            let selected = &st.selected;
            let active = self.active;
            let cap = self.cap;
            let parts: Vec<(f64, usize)> = self
                .pnl
                .par_chunks_mut(ACHUNK * cap)
                .zip(self.da.par_chunks_mut(ACHUNK))
                .zip(self.hist[s * na..(s + 1) * na].par_chunks_mut(ACHUNK))
                .enumerate()
                .map(|(ci, ((tile, dc), hc))| {
                    let a0 = ci * ACHUNK;
                    let lk = dc.len();
                    let rows = &active[a0..a0 + lk];
                    let (old, rest) = tile.split_at_mut(t * lk);
                    let o = &mut rest[..lk];
                    kernel_values(prob, rows, xp, sqp, o);
                    for (col, &g) in old.chunks_exact(lk).zip(&gp) {
                        for (v, &cv) in o.iter_mut().zip(col) {
                            *v -= cv * g;
                        }
                    }
                    let (mut mx, mut am) = (f64::NEG_INFINITY, usize::MAX);
                    for (l, (v, dv)) in o.iter_mut().zip(dc.iter_mut()).enumerate() {
                        let r = rows[l];
                        if selected[r] {
                            *v = if r == p { sdp } else { 0.0 };
                            *dv = 0.0;
                        } else {
                            *v /= sdp;
                            *dv = (*dv - *v * *v).max(0.0);
                        }
                        hc[l] = *dv;
                        if *dv > mx {
                            (mx, am) = (*dv, a0 + l);
                        }
                    }
                    (mx, am)
                })
                .collect();
            prof.step_flop += (na * (2 * t + 2 * dim)) as f64;
            (mx, am) = (f64::NEG_INFINITY, 0);
            for (v, a) in parts {
                if v > mx {
                    (mx, am) = (v, a);
                }
            }
            if t + 1 == rules.count || s + 1 == self.s_max {
                break;
            }
            // Above θ the active maximum is the maximum over all rows: its tolerance is known.
            if mx > theta && rules.max_met(mx) {
                break;
            }
        }
        prof.step_s += tt.elapsed().as_secs_f64();
    }

    /// Brings every row to the end of the block: the other rows' factor entries for the block's
    /// pivots (GEMM, then the in-block triangle), the active rows' entries from the panel.
    /// Returns the statistics of every row chunk after every block step.
    fn catch_up(
        &self,
        prob: &Problem<'_>,
        st: &mut State,
        r: &mut [f64],
        ns: usize,
        apos: &[usize],
        prof: &mut Profile,
    ) -> Vec<Vec<Stats>> {
        let tt = Instant::now();
        let n = st.n;
        let na = self.active.len();
        let t0 = self.t0;
        let s = self.piv.len();
        let dim = prob.x.d;
        let chunk = prob.chunk;
        // The partial columns of the pivots over all rows (slot c: the c-th pivot).
        let mut sl: Vec<usize> = (0..s).collect();
        while !sl.len().is_multiple_of(GROUP) {
            sl.push(s - 1);
        }
        let nc = sl.len();
        let frame: Vec<usize> = sl.iter().map(|&c| self.active[self.piv[c].0]).collect();
        let mut bp = vec![0.0; t0 * nc];
        for j in 0..t0 {
            for (c, &slot) in sl.iter().enumerate() {
                bp[j * nc + c] = self.pnl[self.at(self.piv[slot].0, j)];
            }
        }
        let mut xcp = vec![0.0; dim * nc];
        for k in 0..dim {
            for (c, &i) in frame.iter().enumerate() {
                xcp[k * nc + c] = prob.x.data[i * dim + k];
            }
        }
        let sqc: Vec<f64> = frame.iter().map(|&i| prob.x.sq[i]).collect();
        {
            let args = Args {
                kern: prob.kern,
                x: prob.x.data,
                sq: prob.x.sq,
                dim,
                cols: &st.cols[..n * t0],
                n,
                j0: 0,
                t1: t0,
                kernel: true,
                bp: &bp,
                xcp: &xcp,
                sqc: &sqc,
                nc,
                slots: &sl,
                ns,
            };
            r.par_chunks_mut(chunk * ns)
                .enumerate()
                .for_each(|(ci, rc)| fill_chunk(&args, ci * chunk, rc));
        }
        prof.gemm_flop += (2 * n * t0 * nc) as f64;
        prof.kernel_flop += (2 * n * dim * nc) as f64;
        prof.gemm_s += tt.elapsed().as_secs_f64();
        let tt = Instant::now();
        // The in-block triangle: bn[c·s + j] = G[p_c, t0 + j] for j < c.
        let mut bn = vec![0.0; s * s];
        for c in 0..s {
            for j in 0..c {
                bn[c * s + j] = self.pnl[self.at(self.piv[c].0, t0 + j)];
            }
        }
        // The block's factor columns, first touched in parallel.
        st.cols.truncate(n * t0);
        st.cols.par_extend(rayon::iter::repeat_n(0.0, n * s));
        let nchunks = n.div_ceil(chunk);
        let mut per: Vec<Vec<&mut [f64]>> = (0..nchunks).map(|_| Vec::with_capacity(s)).collect();
        for col in st.cols[t0 * n..(t0 + s) * n].chunks_exact_mut(n) {
            for (k, part) in col.chunks_mut(chunk).enumerate() {
                per[k].push(part);
            }
        }
        let selected = &st.selected;
        let rank_tol = st.rank_tol;
        let stats = per
            .into_par_iter()
            .zip(st.d.par_chunks_mut(chunk))
            .zip(r.par_chunks_mut(chunk * ns))
            .enumerate()
            .map(|(ci, ((mut gcols, dc), rc))| {
                let r0 = ci * chunk;
                let len = dc.len();
                let lo = self.active.partition_point(|&i| i < r0);
                let hi = self.active.partition_point(|&i| i < r0 + len);
                // Rows selected before the block (their later entries and residuals are 0).
                let pre: Vec<usize> = (0..len)
                    .filter(|&l| selected[r0 + l] && apos[r0 + l] == usize::MAX)
                    .collect();
                let mut out = Vec::with_capacity(s);
                for c in 0..s {
                    let (done, cur) = gcols.split_at_mut(c);
                    let o = &mut *cur[0];
                    o.copy_from_slice(&rc[c * len..(c + 1) * len]);
                    for (j, gj) in done.iter().enumerate() {
                        let b = bn[c * s + j];
                        for (v, &cv) in o.iter_mut().zip(gj.iter()) {
                            *v -= cv * b;
                        }
                    }
                    let sdp = self.piv[c].1;
                    for (v, dv) in o.iter_mut().zip(dc.iter_mut()) {
                        *v /= sdp;
                        *dv = (*dv - *v * *v).max(0.0);
                    }
                    for &l in &pre {
                        o[l] = 0.0;
                        dc[l] = 0.0;
                    }
                    for &i in &self.active[lo..hi] {
                        let a = apos[i];
                        o[i - r0] = self.pnl[self.at(a, t0 + c)];
                        dc[i - r0] = self.hist[c * na + a];
                    }
                    if c + 1 < s {
                        // Only the sum (in row order, as `Stats::push`) and the maximum are
                        // used before the block's last step.
                        let mut stt = Stats::EMPTY;
                        for &v in dc.iter() {
                            stt.sum += v;
                            if v > stt.max {
                                stt.max = v;
                            }
                        }
                        out.push(stt);
                    } else {
                        out.push(Stats::of(dc, r0, selected, rank_tol));
                    }
                }
                out
            })
            .collect();
        prof.tri_s += tt.elapsed().as_secs_f64();
        stats
    }
}

/// `out[l] = k(x_{rows[l]}, x_p)`, each dot product summed in order from `-0.0` as
/// `kernel::dot` (eight rows at a time for independent chains).
fn kernel_values(prob: &Problem<'_>, rows: &[usize], xp: &[f64], sqp: f64, out: &mut [f64]) {
    let dim = prob.x.d;
    let x = prob.x.data;
    let mut i = 0;
    while i + 8 <= rows.len() {
        let xr: [&[f64]; 8] =
            std::array::from_fn(|l| &x[rows[i + l] * dim..(rows[i + l] + 1) * dim]);
        let mut acc = [-0.0f64; 8];
        for (k, &pk) in xp.iter().enumerate() {
            for l in 0..8 {
                acc[l] += xr[l][k] * pk;
            }
        }
        out[i..i + 8].copy_from_slice(&acc);
        i += 8;
    }
    for l in i..rows.len() {
        out[l] = kernel::dot(&x[rows[l] * dim..(rows[l] + 1) * dim], xp);
    }
    for (l, v) in out.iter_mut().enumerate() {
        *v = prob.kern.eval_dot(*v, prob.x.sq[rows[l]], sqp);
    }
}
