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

use super::{Problem, SelectOptions, Selected, State, Stats, StopReason};
use crate::kernel::{self, Kernel, KernelSpec};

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

/// Sizes of the blocked greedy; `None` chooses from N and M (tests vary them).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Tune {
    /// Active rows per block.
    pub active: Option<usize>,
    /// Largest number of steps per block.
    pub steps: Option<usize>,
}

impl Tune {
    /// The largest number of steps per block for `n` rows and at most `m_cap` steps (a
    /// multiple of [`GROUP`]).
    fn steps_for(&self, n: usize, m_cap: usize) -> usize {
        if let Some(s) = self.steps {
            return s.max(1);
        }
        let by_mem = (R_BYTES / (8 * n.max(1))).min(m_cap / R_FRACTION);
        let s = by_mem.clamp(S_MIN, S_MAX);
        (s + GROUP / 2) / GROUP * GROUP
    }

    fn active_for(&self, n: usize) -> usize {
        if let Some(a) = self.active {
            return a.max(1);
        }
        env_usize("GKPCA_SELECT_ACTIVE").unwrap_or((n / ACTIVE_DIV).max(ACTIVE_MIN))
    }
}

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// Where the time of a run went (printed with `GKPCA_DEBUG_SELECT=1`).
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

/// Greedy selection (the rule of `Selection::Greedy`) from the initial state `st`, blocked;
/// fills `out` (indices, curves, stop reason) and leaves the factor and residuals in `st`.
pub(super) fn greedy(
    prob: &Problem<'_>,
    st: &mut State,
    opts: &SelectOptions,
    m_cap: usize,
    tune: Tune,
    out: &mut Selected,
) {
    let n = st.n;
    let debug = std::env::var_os("GKPCA_DEBUG_SELECT").is_some();
    let mut prof = Profile::default();
    let t_all = Instant::now();
    let s_cap = tune.steps_for(n, m_cap);
    let a_target = tune.active_for(n);
    let mut r: Vec<f64> = Vec::new();
    let mut apos: Vec<usize> = Vec::new();
    // The panel and residual history, reused by every block (only grown).
    let mut bufs: (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    loop {
        let t0 = st.t;
        if t0 == m_cap {
            out.stop = StopReason::Count;
            break;
        }
        let Some(p0) = st.greedy_pivot() else {
            out.stop = StopReason::Exhausted;
            break;
        };
        let tt = Instant::now();
        let theta = threshold(&st.d, a_target).max(st.rank_tol);
        let active: Vec<usize> = (0..n).filter(|&i| st.d[i] > theta).collect();
        prof.threshold_s += tt.elapsed().as_secs_f64();
        if active.is_empty() {
            // Ties at the top: one step over all rows.
            plain_step(prob, st, p0);
            prof.plain_steps += 1;
            out.indices.push(p0);
            if record_curve(out, opts, st.total(), n) {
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
        blk.run(prob, st, opts, theta, m_cap, &mut prof);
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
            if record_curve(out, opts, total, n) {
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
    if debug {
        let p = &prof;
        eprintln!(
            "select: N {n}, {} steps in {} blocks (mean {:.1}, longest {} of {s_cap} steps, {:.0} \
             active rows), {} plain steps, {} undone; {:.2} s total: threshold {:.2} s, gather {:.2} s, block steps {:.2} s \
             ({:.1} GFLOP), catch-up GEMM {:.2} s ({:.1} GFLOP + {:.1} GFLOP kernel), triangle and \
             stats {:.2} s",
            p.block_steps,
            p.blocks,
            p.block_steps as f64 / p.blocks.max(1) as f64,
            p.longest,
            p.active_rows as f64 / p.blocks.max(1) as f64,
            p.plain_steps,
            p.undone,
            t_all.elapsed().as_secs_f64(),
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

/// Appends a step's mean and largest residual; returns whether a stopping rule holds (and
/// sets the stop reason), in the order of the step-by-step loop.
fn record_curve(out: &mut Selected, opts: &SelectOptions, total: Stats, n: usize) -> bool {
    let mean = total.sum / n as f64;
    out.residual_mean.push(mean);
    out.residual_max.push(total.max);
    if opts.tol_max.is_some_and(|t| total.max <= t) {
        out.stop = StopReason::TolMax;
        return true;
    }
    if opts.tol_mean.is_some_and(|t| mean <= t) {
        out.stop = StopReason::TolMean;
        return true;
    }
    false
}

/// One step over all rows: `State::commit` (the factor keeps its preallocated capacity).
fn plain_step(prob: &Problem<'_>, st: &mut State, p: usize) {
    st.commit(prob, p);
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
        opts: &SelectOptions,
        theta: f64,
        m_cap: usize,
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
            if t + 1 == m_cap || s + 1 == self.s_max {
                break;
            }
            // Above θ the active maximum is the maximum over all rows: its tolerance is known.
            if mx > theta && opts.tol_max.is_some_and(|tol| mx <= tol) {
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

/// Inputs of the block pass.
pub(crate) struct Args<'a> {
    pub kern: &'a KernelSpec,
    /// Row-major frames (`n × dim`) and their squared norms.
    pub x: &'a [f64],
    pub sq: &'a [f64],
    pub dim: usize,
    /// The factor columns, column-major (`n` rows); columns `j0..t1` are subtracted.
    pub cols: &'a [f64],
    pub n: usize,
    pub j0: usize,
    pub t1: usize,
    /// Start from the kernel values (else from the columns' current values).
    pub kernel: bool,
    /// Candidates' factor rows `j0..t1`, `(t1 - j0) × nc` row-major.
    pub bp: &'a [f64],
    /// Candidates' coordinates, `dim × nc` row-major, and squared norms.
    pub xcp: &'a [f64],
    pub sqc: &'a [f64],
    /// Number of candidates (a multiple of 8) and the slot of each (repeats allowed).
    pub nc: usize,
    pub slots: &'a [usize],
    /// Slots per row (the chunk's column count).
    pub ns: usize,
}

/// Updates the candidates' columns of the rows `r0..r0 + len` (`out` is `len × ns`,
/// column-major), choosing the widest SIMD the CPU offers; every path computes the same bits.
pub(crate) fn fill_chunk(a: &Args<'_>, r0: usize, out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            unsafe { fill_avx512(a, r0, out) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { fill_avx2(a, r0, out) };
            return;
        }
    }
    fill_generic::<4, 4>(a, r0, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fill_avx512(a: &Args<'_>, r0: usize, out: &mut [f64]) {
    fill_generic::<16, 8>(a, r0, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fill_avx2(a: &Args<'_>, r0: usize, out: &mut [f64]) {
    fill_generic::<8, 4>(a, r0, out);
}

/// The kernel value of row `r` and candidate `c`, as `kernel::dot` and `eval_dot` compute it.
#[inline(always)]
fn kval(a: &Args<'_>, r: usize, c: usize) -> f64 {
    let xr = &a.x[r * a.dim..(r + 1) * a.dim];
    let mut s = -0.0f64; // the start value of `f64: Sum`, as in `kernel::dot`
    for (k, &v) in xr.iter().enumerate() {
        s += v * a.xcp[k * a.nc + c];
    }
    a.kern.eval_dot(s, a.sq[r], a.sqc[c])
}

/// One entry the slow way (row tails): `v` is the current value (ignored when starting from
/// the kernel value).
#[inline(always)]
fn entry(a: &Args<'_>, r: usize, c: usize, v: f64) -> f64 {
    let mut v = if a.kernel { kval(a, r, c) } else { v };
    for j in a.j0..a.t1 {
        v -= a.cols[j * a.n + r] * a.bp[(j - a.j0) * a.nc + c];
    }
    v
}

/// `acc[q·MR + l] -= Σ_j G[r + l, j] · bp[j, c0 + q]` for `j` in order (one product, one
/// subtraction per term: no fused multiply-add); `gt` holds the rows' factor values packed
/// `(t1 - j0) × MR`. The accumulators live in a local array that the compiler keeps in
/// (vector) registers when it is small enough.
#[inline(always)]
fn gemm_tile<const MR: usize, const NR: usize>(
    a: &Args<'_>,
    gt: &[f64],
    c0: usize,
    acc: &mut [f64],
) {
    let mut v = [[0.0f64; MR]; NR];
    for (q, vq) in v.iter_mut().enumerate() {
        vq.copy_from_slice(&acc[q * MR..(q + 1) * MR]);
    }
    let steps = a.t1 - a.j0;
    let gt = &gt[..steps * MR];
    let bp = &a.bp[..steps * a.nc];
    for (g, b) in gt.chunks_exact(MR).zip(bp.chunks_exact(a.nc)) {
        let g: &[f64; MR] = g.try_into().expect("MR values");
        let b: &[f64; NR] = b[c0..c0 + NR].try_into().expect("NR values");
        for q in 0..NR {
            for l in 0..MR {
                v[q][l] -= g[l] * b[q];
            }
        }
    }
    for (q, vq) in v.iter().enumerate() {
        acc[q * MR..(q + 1) * MR].copy_from_slice(vq);
    }
}

/// `dots[l·NR + q] = x_{r+l} · x_{c0+q}`, each summed over the coordinates in order from
/// `-0.0` (as `kernel::dot`), the portable version.
#[inline(always)]
fn dots_tile<const MR: usize, const NR: usize>(
    a: &Args<'_>,
    r: usize,
    c0: usize,
    dots: &mut [f64],
) {
    for l in 0..MR {
        let xr = &a.x[(r + l) * a.dim..(r + l + 1) * a.dim];
        let dv = &mut dots[l * NR..(l + 1) * NR];
        dv.fill(-0.0);
        for (k, &xv) in xr.iter().enumerate() {
            let xc = &a.xcp[k * a.nc + c0..k * a.nc + c0 + NR];
            for (d, &c) in dv.iter_mut().zip(xc) {
                *d += xv * c;
            }
        }
    }
}

/// [`dots_tile`] for 16 rows × 8 candidates in AVX-512 registers (16 independent chains); the
/// same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn dots_tile_avx512(a: &Args<'_>, r: usize, c0: usize, dots: &mut [f64]) {
    use std::arch::x86_64::*;
    const MR: usize = 16;
    const NR: usize = 8;
    assert!(dots.len() == MR * NR && c0 + NR <= a.nc && (r + MR) * a.dim <= a.x.len());
    assert!(a.xcp.len() >= a.dim * a.nc);
    // SAFETY: the asserts bound the reads: rows r..r + 16 of x, candidates c0..c0 + 8 of each
    // of the dim packed coordinate rows, and the 128 outputs.
    unsafe {
        let mut v = [_mm512_set1_pd(-0.0); MR];
        let xp = a.x.as_ptr().add(r * a.dim);
        for k in 0..a.dim {
            let c = _mm512_loadu_pd(a.xcp.as_ptr().add(k * a.nc + c0));
            for (l, vl) in v.iter_mut().enumerate() {
                let xv = _mm512_set1_pd(*xp.add(l * a.dim + k));
                *vl = _mm512_add_pd(*vl, _mm512_mul_pd(xv, c));
            }
        }
        for (l, vl) in v.iter().enumerate() {
            _mm512_storeu_pd(dots.as_mut_ptr().add(l * NR), *vl);
        }
    }
}

/// Packs `G[r..r + MR, j0..t1]` into `gt` (`(t1 - j0) × MR`), prefetching ahead: the factor's
/// columns are `n` values apart, too far for the hardware prefetcher.
#[inline(always)]
fn pack_rows<const MR: usize>(a: &Args<'_>, r: usize, gt: &mut [f64]) {
    const AHEAD: usize = 24;
    for j in a.j0..a.t1 {
        #[cfg(target_arch = "x86_64")]
        if j + AHEAD < a.t1 {
            let p = a.cols[(j + AHEAD) * a.n + r..].as_ptr() as *const i8;
            for off in (0..MR * 8).step_by(64) {
                // SAFETY: prefetching never faults; the address is in (or just past) the
                // factor's buffer.
                unsafe {
                    std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                        p.wrapping_add(off),
                    )
                };
            }
        }
        let o = (j - a.j0) * MR;
        gt[o..o + MR].copy_from_slice(&a.cols[j * a.n + r..j * a.n + r + MR]);
    }
}

/// [`gemm_tile`] for 16 rows × 8 candidates in AVX-512 registers; the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn gemm_tile_avx512(a: &Args<'_>, gt: &[f64], c0: usize, acc: &mut [f64]) {
    use std::arch::x86_64::*;
    const MR: usize = 16;
    const NR: usize = 8;
    assert!(acc.len() == MR * NR && c0 + NR <= a.nc);
    let steps = a.t1 - a.j0;
    assert!(gt.len() >= steps * MR && a.bp.len() >= steps * a.nc);
    // SAFETY: the asserts bound every pointer below: the packed rows of 16 factor values,
    // candidate c0 + 7 < nc of each packed candidate row, and the 128 accumulators.
    unsafe {
        let mut v = [_mm512_setzero_pd(); 16];
        for (q, vq) in v.iter_mut().enumerate() {
            *vq = _mm512_loadu_pd(acc.as_ptr().add(q * 8));
        }
        let mut gp = gt.as_ptr();
        let mut bp = a.bp.as_ptr().add(c0);
        for _ in 0..steps {
            let g0 = _mm512_loadu_pd(gp);
            let g1 = _mm512_loadu_pd(gp.add(8));
            for q in 0..NR {
                let b = _mm512_set1_pd(*bp.add(q));
                v[2 * q] = _mm512_sub_pd(v[2 * q], _mm512_mul_pd(g0, b));
                v[2 * q + 1] = _mm512_sub_pd(v[2 * q + 1], _mm512_mul_pd(g1, b));
            }
            gp = gp.add(MR);
            bp = bp.add(a.nc);
        }
        for (q, vq) in v.iter().enumerate() {
            _mm512_storeu_pd(acc.as_mut_ptr().add(q * 8), *vq);
        }
    }
}

/// The register tile a fill pass uses.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    Avx512,
    Avx2,
    None,
}

/// [`gemm_tile`] for 8 rows × 4 candidates in AVX2 registers; the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gemm_tile_avx2(a: &Args<'_>, gt: &[f64], c0: usize, acc: &mut [f64]) {
    use std::arch::x86_64::*;
    const MR: usize = 8;
    const NR: usize = 4;
    let steps = a.t1 - a.j0;
    assert!(acc.len() == MR * NR && c0 + NR <= a.nc);
    assert!(gt.len() >= steps * MR && a.bp.len() >= steps * a.nc);
    // SAFETY: the asserts bound every pointer below: the packed rows of 8 factor values,
    // candidate c0 + 3 < nc of each packed candidate row, and the 32 accumulators.
    unsafe {
        let mut v = [_mm256_setzero_pd(); 8];
        for (q, vq) in v.iter_mut().enumerate() {
            *vq = _mm256_loadu_pd(acc.as_ptr().add(q * 4));
        }
        let mut gp = gt.as_ptr();
        let mut bp = a.bp.as_ptr().add(c0);
        for _ in 0..steps {
            let g0 = _mm256_loadu_pd(gp);
            let g1 = _mm256_loadu_pd(gp.add(4));
            for q in 0..NR {
                let b = _mm256_set1_pd(*bp.add(q));
                v[2 * q] = _mm256_sub_pd(v[2 * q], _mm256_mul_pd(g0, b));
                v[2 * q + 1] = _mm256_sub_pd(v[2 * q + 1], _mm256_mul_pd(g1, b));
            }
            gp = gp.add(MR);
            bp = bp.add(a.nc);
        }
        for (q, vq) in v.iter().enumerate() {
            _mm256_storeu_pd(acc.as_mut_ptr().add(q * 4), *vq);
        }
    }
}

#[inline(always)]
fn fill_generic<const MR: usize, const NR: usize>(a: &Args<'_>, r0: usize, out: &mut [f64]) {
    debug_assert!(a.nc.is_multiple_of(NR));
    let len = out.len() / a.ns.max(1);
    #[cfg(target_arch = "x86_64")]
    let simd = if MR == 16 && NR == 8 && std::arch::is_x86_feature_detected!("avx512f") {
        Simd::Avx512
    } else if MR == 8 && NR == 4 && std::arch::is_x86_feature_detected!("avx2") {
        Simd::Avx2
    } else {
        Simd::None
    };
    let mut acc = vec![0.0f64; MR * NR];
    let mut dots = vec![0.0f64; MR * NR];
    let mut gt = vec![0.0f64; (a.t1 - a.j0) * MR];
    let mut i = 0;
    while i + MR <= len {
        let r = r0 + i;
        pack_rows::<MR>(a, r, &mut gt);
        for c0 in (0..a.nc).step_by(NR) {
            if a.kernel {
                // Kernel values: vectorised over candidates, each a sequential dot product.
                #[cfg(target_arch = "x86_64")]
                if simd == Simd::Avx512 {
                    // SAFETY: AVX-512F is available (checked above).
                    unsafe { dots_tile_avx512(a, r, c0, &mut dots) };
                } else {
                    dots_tile::<MR, NR>(a, r, c0, &mut dots);
                }
                #[cfg(not(target_arch = "x86_64"))]
                dots_tile::<MR, NR>(a, r, c0, &mut dots);
                for l in 0..MR {
                    let row = &mut dots[l * NR..(l + 1) * NR];
                    a.kern.eval_dots(row, a.sq[r + l], &a.sqc[c0..c0 + NR]);
                    for (q, &v) in row.iter().enumerate() {
                        acc[q * MR + l] = v;
                    }
                }
            } else {
                for q in 0..NR {
                    let o = a.slots[c0 + q] * len + i;
                    acc[q * MR..(q + 1) * MR].copy_from_slice(&out[o..o + MR]);
                }
            }
            // Subtract the factor's contribution, column by column in order.
            #[cfg(target_arch = "x86_64")]
            match simd {
                Simd::Avx512 => {
                    // SAFETY: AVX-512F is available (checked above).
                    unsafe { gemm_tile_avx512(a, &gt, c0, &mut acc) }
                }
                Simd::Avx2 => {
                    // SAFETY: AVX2 is available (checked above).
                    unsafe { gemm_tile_avx2(a, &gt, c0, &mut acc) }
                }
                Simd::None => gemm_tile::<MR, NR>(a, &gt, c0, &mut acc),
            }
            #[cfg(not(target_arch = "x86_64"))]
            gemm_tile::<MR, NR>(a, &gt, c0, &mut acc);
            for q in 0..NR {
                let o = a.slots[c0 + q] * len + i;
                out[o..o + MR].copy_from_slice(&acc[q * MR..(q + 1) * MR]);
            }
        }
        i += MR;
    }
    for l in i..len {
        let mut vals = vec![0.0; a.nc];
        for (c, v) in vals.iter_mut().enumerate() {
            *v = entry(a, r0 + l, c, out[a.slots[c] * len + l]);
        }
        for (c, v) in vals.into_iter().enumerate() {
            out[a.slots[c] * len + l] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel;

    /// Every SIMD path, in one pass or split in two (kernel values and the first columns, then
    /// the rest), gives the same bits as `kernel::dot` + `eval_dot` followed by the
    /// step-by-step subtraction.
    #[test]
    fn fill_matches_scalar_reference() {
        let (n, dim, t1, nc, ns) = (37, 5, 9, 16, 19);
        let mut s = 1u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let x: Vec<f64> = (0..n * dim).map(|_| rnd()).collect();
        let sq: Vec<f64> = (0..n)
            .map(|r| kernel::dot(&x[r * dim..(r + 1) * dim], &x[r * dim..(r + 1) * dim]))
            .collect();
        let cols: Vec<f64> = (0..n * t1).map(|_| rnd()).collect();
        let cand: Vec<usize> = (0..nc).map(|c| (c * 3) % n).collect();
        let slots: Vec<usize> = (0..nc).map(|c| (c * 7) % ns).collect();
        let xcp: Vec<f64> = (0..dim * nc)
            .map(|e| x[cand[e % nc] * dim + e / nc])
            .collect();
        let sqc: Vec<f64> = cand.iter().map(|&c| sq[c]).collect();
        let bp = |j0: usize, j1: usize| -> Vec<f64> {
            (0..(j1 - j0) * nc)
                .map(|e| cols[(j0 + e / nc) * n + cand[e % nc]])
                .collect()
        };
        for kern in [KernelSpec::gaussian(0.7).unwrap(), KernelSpec::Linear] {
            let mut want = vec![0.0; n * ns];
            for r in 0..n {
                let xr = &x[r * dim..(r + 1) * dim];
                for c in 0..nc {
                    let xc = &x[cand[c] * dim..(cand[c] + 1) * dim];
                    let mut v = kern.eval_dot(kernel::dot(xr, xc), sq[r], sq[cand[c]]);
                    for j in 0..t1 {
                        v -= cols[j * n + r] * cols[j * n + cand[c]];
                    }
                    want[slots[c] * n + r] = v;
                }
            }
            let paths: [fn(&Args<'_>, usize, &mut [f64]); 4] = [
                fill_generic::<4, 4>,
                fill_generic::<8, 4>,
                fill_generic::<16, 8>,
                fill_chunk,
            ];
            for f in paths {
                for split in [t1, 4] {
                    let mut out = vec![0.0; n * ns];
                    for (j0, j1, kfirst) in [(0, split, true), (split, t1, false)] {
                        if j0 == j1 && !kfirst {
                            continue;
                        }
                        let b = bp(j0, j1);
                        let a = Args {
                            kern: &kern,
                            x: &x,
                            sq: &sq,
                            dim,
                            cols: &cols,
                            n,
                            j0,
                            t1: j1,
                            kernel: kfirst,
                            bp: &b,
                            xcp: &xcp,
                            sqc: &sqc,
                            nc,
                            slots: &slots,
                            ns,
                        };
                        f(&a, 0, &mut out);
                    }
                    for &sl in &slots {
                        for r in 0..n {
                            assert_eq!(
                                out[sl * n + r].to_bits(),
                                want[sl * n + r].to_bits(),
                                "slot {sl} row {r} split {split}"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod rate {
    use super::*;

    /// `cargo test --release -p gkpca fill_rate -- --ignored --nocapture`: the block pass's
    /// GFLOP/s on one thread (factor columns counted as 2 flops per row, candidate and column).
    #[test]
    #[ignore]
    fn fill_rate() {
        let (n, dim, t1, nc) = (2048usize, 90usize, 600usize, 64usize);
        let x: Vec<f64> = (0..n * dim).map(|i| (i % 17) as f64 * 0.01).collect();
        let sq: Vec<f64> = (0..n).map(|_| 1.0).collect();
        let cols: Vec<f64> = (0..n * t1).map(|i| (i % 13) as f64 * 1e-3).collect();
        let bp: Vec<f64> = (0..t1 * nc).map(|i| (i % 7) as f64 * 1e-3).collect();
        let xcp: Vec<f64> = (0..dim * nc).map(|i| (i % 5) as f64 * 0.01).collect();
        let sqc = vec![1.0; nc];
        let slots: Vec<usize> = (0..nc).collect();
        let kern = KernelSpec::gaussian(1.0).unwrap();
        let mut out = vec![0.0; n * nc];
        for kernel in [false, true] {
            let a = Args {
                kern: &kern,
                x: &x,
                sq: &sq,
                dim,
                cols: &cols,
                n,
                j0: 0,
                t1,
                kernel,
                bp: &bp,
                xcp: &xcp,
                sqc: &sqc,
                nc,
                slots: &slots,
                ns: nc,
            };
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let t = std::time::Instant::now();
                fill_chunk(&a, 0, &mut out);
                best = best.min(t.elapsed().as_secs_f64());
            }
            let flops = 2.0 * (n * t1 * nc) as f64;
            eprintln!(
                "kernel={kernel}: {:.2} ms, {:.1} GFLOP/s (factor part)",
                best * 1e3,
                flops / best * 1e-9
            );
        }
    }
}
