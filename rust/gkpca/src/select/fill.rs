//! The register-tiled pass of the blocked greedy's catch-up ([`fill_chunk`]): for a chunk of
//! rows and a group of candidate frames, `k(x_r, x_c) - Σ_j G[r, j] G[c, j]` over a range of
//! factor columns, as a GEMM whose every entry is accumulated in the order of the
//! step-by-step update, one product and one subtraction per term (no fused multiply-add), so
//! the portable, AVX2 and AVX-512 tiles all give the same bits as `State::commit`
//! (`super::plain`).

use crate::kernel::{Kernel, KernelSpec};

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

/// [`gemm_tile`] in SIMD registers of `$lanes` f64 lanes, for `2 · $lanes` rows × `$lanes`
/// candidates (two registers per candidate); the same bits.
macro_rules! simd_gemm_tile {
    ($name:ident, $feature:literal, $lanes:literal, $zero:ident, $load:ident, $store:ident,
     $set1:ident, $sub:ident, $mul:ident) => {
        #[doc = concat!("[`gemm_tile`] with ", $feature, ", ", stringify!($lanes), " lanes.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        fn $name(a: &Args<'_>, gt: &[f64], c0: usize, acc: &mut [f64]) {
            use std::arch::x86_64::*;
            const W: usize = $lanes;
            const MR: usize = 2 * W;
            const NR: usize = W;
            let steps = a.t1 - a.j0;
            assert!(acc.len() == MR * NR && c0 + NR <= a.nc);
            assert!(gt.len() >= steps * MR && a.bp.len() >= steps * a.nc);
            // SAFETY: the asserts bound every pointer below: the packed rows of MR factor
            // values, candidate c0 + NR - 1 < nc of each packed candidate row, and the MR · NR
            // accumulators.
            unsafe {
                let mut v = [$zero(); MR];
                for (q, vq) in v.iter_mut().enumerate() {
                    *vq = $load(acc.as_ptr().add(q * W));
                }
                let mut gp = gt.as_ptr();
                let mut bp = a.bp.as_ptr().add(c0);
                for _ in 0..steps {
                    let g0 = $load(gp);
                    let g1 = $load(gp.add(W));
                    for q in 0..NR {
                        let b = $set1(*bp.add(q));
                        v[2 * q] = $sub(v[2 * q], $mul(g0, b));
                        v[2 * q + 1] = $sub(v[2 * q + 1], $mul(g1, b));
                    }
                    gp = gp.add(MR);
                    bp = bp.add(a.nc);
                }
                for (q, vq) in v.iter().enumerate() {
                    $store(acc.as_mut_ptr().add(q * W), *vq);
                }
            }
        }
    };
}

simd_gemm_tile!(
    gemm_tile_avx512,
    "avx512f",
    8,
    _mm512_setzero_pd,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_set1_pd,
    _mm512_sub_pd,
    _mm512_mul_pd
);
simd_gemm_tile!(
    gemm_tile_avx2,
    "avx2",
    4,
    _mm256_setzero_pd,
    _mm256_loadu_pd,
    _mm256_storeu_pd,
    _mm256_set1_pd,
    _mm256_sub_pd,
    _mm256_mul_pd
);

/// The register tile a fill pass uses.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    Avx512,
    Avx2,
    None,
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
