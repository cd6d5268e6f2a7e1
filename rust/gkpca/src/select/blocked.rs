//! Blocked exact greedy selection: the same pivots, factor and residuals as the step-by-step
//! greedy of the parent module, bit for bit, with the factor read once per block instead of
//! once per step.
//!
//! A block starts at step `t0` with the `b` selectable frames of largest residual as
//! candidates `C`. One pass over the factor computes, for every row `r` and candidate `c`, the
//! partial residual column `R[r, c] = k(x_r, x_c) - Σ_{j<t0} G[r, j] G[c, j]` (a register-
//! blocked GEMM, each entry accumulated in the same order, with the same operations, as the
//! step-by-step update; no fused multiply-add, so every SIMD width gives the same bits). While
//! the greedy pivot (the largest residual over *all* frames, computed exactly as before) is a
//! candidate, its column is finished with the few columns added since `t0` and committed; when
//! the pivot is not a candidate, a new block starts. The order of pivots is therefore exactly
//! that of plain greedy: blocking only decides which arithmetic is shared.

use rayon::prelude::*;

use super::{Problem, State, finish_column};
use crate::kernel::{Kernel, KernelSpec};

/// Smallest and largest number of candidates per block.
const B_MIN: usize = 16;
const B_MAX: usize = 256;
/// Candidate columns may take at most this many bytes, and at most `1/R_FRACTION` of the
/// factor's memory.
const R_BYTES: usize = 1 << 30;
const R_FRACTION: usize = 16;

/// The candidates of the current block and their partial residual columns.
pub(super) struct Blocked {
    cand: Vec<usize>,
    /// Factor columns already subtracted from each candidate's column.
    applied: Vec<usize>,
    /// `n × nc` partial residual columns, chunk-major: the rows of chunk `k` (`len` rows)
    /// occupy `[k·chunk·nc, k·chunk·nc + len·nc)`, column-major inside the chunk.
    r: Vec<f64>,
    /// Steps taken in the current block.
    used: usize,
    /// Candidates of the next block.
    next_b: usize,
    m_cap: usize,
    debug: bool,
    /// (blocks, steps) for diagnostics.
    pub(super) blocks: usize,
}

impl Blocked {
    pub(super) fn new(m_cap: usize) -> Blocked {
        Blocked {
            cand: Vec::new(),
            applied: Vec::new(),
            r: Vec::new(),
            used: 0,
            next_b: 32,
            m_cap,
            debug: std::env::var_os("GKPCA_DEBUG_SELECT").is_some(),
            blocks: 0,
        }
    }

    /// The most candidates the memory rules allow for `n` rows.
    fn cap(&self, n: usize) -> usize {
        let by_mem = R_BYTES / (8 * n.max(1));
        by_mem.min(self.m_cap / R_FRACTION).clamp(B_MIN, B_MAX)
    }

    /// Commits pivot `p` (the greedy pivot of `st`) exactly as `State::commit` would.
    pub(super) fn commit(&mut self, st: &mut State, prob: &Problem<'_>, p: usize) {
        let slot = match self.cand.iter().position(|&c| c == p) {
            Some(s) => s,
            None => {
                self.rebuild(st, prob, p);
                self.cand
                    .iter()
                    .position(|&c| c == p)
                    .expect("the greedy pivot is a candidate of a new block")
            }
        };
        self.used += 1;
        let n = st.n;
        let t = st.t;
        let chunk = prob.chunk;
        let nc = self.cand.len();
        let from = self.applied[slot];
        self.applied[slot] = t;
        st.selected[p] = true;
        let dp = st.d[p];
        let sdp = dp.sqrt();
        st.cols.resize(n * (t + 1), 0.0);
        let (old, new) = st.cols.split_at_mut(n * t);
        let old: &[f64] = old;
        let selected = &st.selected;
        let rank_tol = st.rank_tol;
        st.chunks = new
            .par_chunks_mut(chunk)
            .zip(st.d.par_chunks_mut(chunk))
            .zip(self.r.par_chunks_mut(chunk * nc))
            .enumerate()
            .map(|(ci, ((o, dc), rc))| {
                let r0 = ci * chunk;
                let len = o.len();
                let col = &mut rc[slot * len..(slot + 1) * len];
                for j in from..t {
                    let g = old[j * n + p];
                    let cj = &old[j * n + r0..j * n + r0 + len];
                    for (v, &cv) in col.iter_mut().zip(cj) {
                        *v -= cv * g;
                    }
                }
                o.copy_from_slice(col);
                finish_column(o, dc, r0, p, sdp, selected, rank_tol)
            })
            .collect();
        st.t += 1;
    }

    /// Starts a block at the current step: the top candidates by residual and their partial
    /// residual columns.
    fn rebuild(&mut self, st: &State, prob: &Problem<'_>, p: usize) {
        let n = st.n;
        if self.blocks > 0 {
            // Size the next block from how long this one lasted.
            let want = (2 * self.used).next_multiple_of(8);
            self.next_b = want.clamp(B_MIN, B_MAX);
        }
        if self.debug && self.blocks > 0 {
            eprintln!(
                "select block {}: t0={} nc={} used={}",
                self.blocks,
                st.t - self.used,
                self.cand.len(),
                self.used
            );
        }
        self.blocks += 1;
        self.used = 0;
        let remaining = self.m_cap.saturating_sub(st.t).max(1);
        let b = self
            .next_b
            .min(self.cap(n))
            .min(remaining.next_multiple_of(8))
            .max(1);
        let d = &st.d;
        let mut idx: Vec<usize> = (0..n).filter(|&i| st.selectable(i)).collect();
        let key = |a: &usize, c: &usize| d[*c].total_cmp(&d[*a]).then(a.cmp(c));
        if idx.len() > b {
            idx.select_nth_unstable_by(b - 1, key);
            idx.truncate(b);
        }
        idx.sort_unstable();
        debug_assert!(idx.contains(&p));
        let nc = idx.len();
        let t0 = st.t;
        let dim = prob.x.d;
        // Packed candidate data: factor rows (t0 × nc), coordinates (d × nc), squared norms.
        let mut bp = vec![0.0; t0 * nc];
        for j in 0..t0 {
            for (c, &i) in idx.iter().enumerate() {
                bp[j * nc + c] = st.cols[j * n + i];
            }
        }
        let mut xcp = vec![0.0; dim * nc];
        for k in 0..dim {
            for (c, &i) in idx.iter().enumerate() {
                xcp[k * nc + c] = prob.x.data[i * dim + k];
            }
        }
        let sqc: Vec<f64> = idx.iter().map(|&i| prob.x.sq[i]).collect();
        self.r.clear();
        self.r.resize(n * nc, 0.0);
        let chunk = prob.chunk;
        let args = Args {
            kern: prob.kern,
            x: prob.x.data,
            sq: prob.x.sq,
            dim,
            cols: &st.cols[..n * t0],
            n,
            t0,
            bp: &bp,
            xcp: &xcp,
            sqc: &sqc,
            nc,
        };
        self.r
            .par_chunks_mut(chunk * nc)
            .enumerate()
            .for_each(|(ci, rc)| fill_chunk(&args, ci * chunk, rc));
        self.applied = vec![t0; nc];
        self.cand = idx;
    }
}

/// Inputs of the block pass.
pub(crate) struct Args<'a> {
    pub kern: &'a KernelSpec,
    /// Row-major frames (`n × dim`) and their squared norms.
    pub x: &'a [f64],
    pub sq: &'a [f64],
    pub dim: usize,
    /// The first `t0` factor columns, column-major (`n` rows).
    pub cols: &'a [f64],
    pub n: usize,
    pub t0: usize,
    /// Candidates' factor rows, `t0 × nc` row-major.
    pub bp: &'a [f64],
    /// Candidates' coordinates, `dim × nc` row-major.
    pub xcp: &'a [f64],
    pub sqc: &'a [f64],
    pub nc: usize,
}

/// Fills the partial residual columns of the rows `r0..r0 + len` (`out` is `len × nc`,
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

/// One entry the slow way (row and candidate tails).
#[inline(always)]
fn entry(a: &Args<'_>, r: usize, c: usize) -> f64 {
    let mut v = kval(a, r, c);
    for j in 0..a.t0 {
        v -= a.cols[j * a.n + r] * a.bp[j * a.nc + c];
    }
    v
}

#[inline(always)]
fn fill_generic<const MR: usize, const NR: usize>(a: &Args<'_>, r0: usize, out: &mut [f64]) {
    let nc = a.nc;
    let len = out.len() / nc.max(1);
    let full_c = nc - nc % NR;
    let mut i = 0;
    while i + MR <= len {
        let r = r0 + i;
        let mut c0 = 0;
        while c0 < full_c {
            let mut acc = [[0.0f64; MR]; NR];
            // Kernel values: vectorised over candidates, each a sequential dot product.
            for l in 0..MR {
                let xr = &a.x[(r + l) * a.dim..(r + l + 1) * a.dim];
                let mut dv = [-0.0f64; NR];
                for (k, &xv) in xr.iter().enumerate() {
                    let xc: &[f64; NR] = a.xcp[k * nc + c0..k * nc + c0 + NR]
                        .try_into()
                        .expect("NR values");
                    for q in 0..NR {
                        dv[q] += xv * xc[q];
                    }
                }
                for q in 0..NR {
                    acc[q][l] = a.kern.eval_dot(dv[q], a.sq[r + l], a.sqc[c0 + q]);
                }
            }
            // Subtract the factor's contribution, column by column in order.
            for j in 0..a.t0 {
                let g: &[f64; MR] = a.cols[j * a.n + r..j * a.n + r + MR]
                    .try_into()
                    .expect("MR values");
                let b: &[f64; NR] = a.bp[j * nc + c0..j * nc + c0 + NR]
                    .try_into()
                    .expect("NR values");
                for q in 0..NR {
                    let bq = b[q];
                    for l in 0..MR {
                        acc[q][l] -= g[l] * bq;
                    }
                }
            }
            for q in 0..NR {
                out[(c0 + q) * len + i..(c0 + q) * len + i + MR].copy_from_slice(&acc[q]);
            }
            c0 += NR;
        }
        for c in full_c..nc {
            for l in 0..MR {
                out[c * len + i + l] = entry(a, r + l, c);
            }
        }
        i += MR;
    }
    for l in i..len {
        for c in 0..nc {
            out[c * len + l] = entry(a, r0 + l, c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel;

    /// Every SIMD path and the scalar entry give the same bits as `kernel::dot` + `eval_dot`
    /// followed by the step-by-step subtraction.
    #[test]
    fn fill_matches_scalar_reference() {
        let (n, dim, t0, nc) = (37, 5, 9, 11);
        let mut s = 1u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let x: Vec<f64> = (0..n * dim).map(|_| rnd()).collect();
        let sq: Vec<f64> = (0..n)
            .map(|r| kernel::dot(&x[r * dim..(r + 1) * dim], &x[r * dim..(r + 1) * dim]))
            .collect();
        let cols: Vec<f64> = (0..n * t0).map(|_| rnd()).collect();
        let cand: Vec<usize> = (0..nc).map(|c| (c * 3) % n).collect();
        let bp: Vec<f64> = (0..t0 * nc)
            .map(|e| cols[(e / nc) * n + cand[e % nc]])
            .collect();
        let xcp: Vec<f64> = (0..dim * nc)
            .map(|e| x[cand[e % nc] * dim + e / nc])
            .collect();
        let sqc: Vec<f64> = cand.iter().map(|&c| sq[c]).collect();
        for kern in [KernelSpec::gaussian(0.7).unwrap(), KernelSpec::Linear] {
            let a = Args {
                kern: &kern,
                x: &x,
                sq: &sq,
                dim,
                cols: &cols,
                n,
                t0,
                bp: &bp,
                xcp: &xcp,
                sqc: &sqc,
                nc,
            };
            let mut want = vec![0.0; n * nc];
            for r in 0..n {
                let xr = &x[r * dim..(r + 1) * dim];
                for c in 0..nc {
                    let xc = &x[cand[c] * dim..(cand[c] + 1) * dim];
                    let mut v = kern.eval_dot(kernel::dot(xr, xc), sq[r], sq[cand[c]]);
                    for j in 0..t0 {
                        v -= cols[j * n + r] * cols[j * n + cand[c]];
                    }
                    want[c * n + r] = v;
                }
            }
            let mut outs = Vec::new();
            let mut g = vec![0.0; n * nc];
            fill_generic::<4, 4>(&a, 0, &mut g);
            outs.push(g);
            let mut g = vec![0.0; n * nc];
            fill_generic::<16, 8>(&a, 0, &mut g);
            outs.push(g);
            let mut g = vec![0.0; n * nc];
            fill_chunk(&a, 0, &mut g);
            outs.push(g);
            for o in outs {
                for (u, v) in o.iter().zip(&want) {
                    assert_eq!(u.to_bits(), v.to_bits());
                }
            }
        }
    }
}
