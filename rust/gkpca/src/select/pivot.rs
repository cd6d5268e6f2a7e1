//! The selection rules: which frame each step adds ([`Pivots::next`]). Greedy takes the
//! largest residual, the lookahead scores frames by Franc's `greedyappx` criterion,
//! RPCholesky samples in proportion to the residual and the uniform rule walks a seeded
//! permutation; all read the [`State`] of the factor without changing it. [`run`] is the
//! step-by-step selection that applies a rule.

use rayon::prelude::*;

use super::plain::{Problem, State, Stats, new_column};
use super::stop::Rules;
use super::{Selected, Selection, StopReason};
use crate::kernel;

/// Step-by-step selection from the initial state `st` with the pivot rule `pivots`: fills
/// `out` (indices, curves, stop reason) and leaves the factor and residuals in `st`.
pub(super) fn run(
    prob: &Problem<'_>,
    st: &mut State,
    pivots: &mut Pivots,
    rules: &Rules,
    out: &mut Selected,
) {
    loop {
        let Some(p) = pivots.next(prob, st) else {
            out.stop = StopReason::Exhausted;
            return;
        };
        st.commit(prob, p);
        out.indices.push(p);
        if let Some(reason) = rules.after_step(out, st.total()) {
            out.stop = reason;
            return;
        }
    }
}

/// A selection rule with its random state.
pub(super) enum Pivots {
    Greedy,
    Lookahead(usize),
    RpCholesky(SplitMix64),
    /// A seeded permutation of the frames and the position reached in it.
    Uniform(Vec<usize>, usize),
}

impl Pivots {
    /// The rule `selection` for `n` frames, seeded with `seed`.
    pub(super) fn new(selection: Selection, n: usize, seed: u64) -> Pivots {
        let mut rng = SplitMix64::new(seed);
        match selection {
            Selection::Greedy => Pivots::Greedy,
            Selection::Lookahead { steps } => Pivots::Lookahead(steps),
            Selection::RpCholesky => Pivots::RpCholesky(rng),
            Selection::Uniform => {
                let mut perm: Vec<usize> = (0..n).collect();
                for i in (1..n).rev() {
                    let j = rng.below(i as u64 + 1) as usize;
                    perm.swap(i, j);
                }
                Pivots::Uniform(perm, 0)
            }
        }
    }

    /// The next pivot, `None` when no frame is selectable (the span is exhausted).
    pub(super) fn next(&mut self, prob: &Problem<'_>, st: &State) -> Option<usize> {
        match self {
            Pivots::Greedy => st.greedy_pivot(),
            Pivots::Lookahead(steps) => lookahead_pivot(st, prob, *steps),
            Pivots::RpCholesky(rng) => sampled_pivot(st, prob, rng),
            Pivots::Uniform(perm, pos) => {
                while *pos < perm.len() {
                    let i = perm[*pos];
                    *pos += 1;
                    if st.selectable(i) {
                        return Some(i);
                    }
                }
                None
            }
        }
    }
}

/// Samples a selectable frame with probability proportional to its residual.
fn sampled_pivot(st: &State, prob: &Problem<'_>, rng: &mut SplitMix64) -> Option<usize> {
    let total = st.total();
    if total.wsum <= 0.0 || total.max <= st.rank_tol {
        return None;
    }
    let u = rng.next_f64() * total.wsum;
    let mut acc = 0.0;
    let mut last = None;
    for (c, s) in st.chunks.iter().enumerate() {
        if s.wsum <= 0.0 {
            continue;
        }
        if acc + s.wsum > u {
            let r0 = c * prob.chunk;
            let r1 = (r0 + prob.chunk).min(st.n);
            for r in r0..r1 {
                if st.selectable(r) {
                    acc += st.d[r];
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
        last = (c * prob.chunk..((c + 1) * prob.chunk).min(st.n))
            .rev()
            .find(|&r| st.selectable(r));
    }
    last
}

/// Franc's lookahead score: `steps` greedy steps on a copy of the state give the
/// coordinates `z_j` of every residual in the lookahead subspace; the pivot maximises
/// `z_jᵀ (Σ_k z_k z_kᵀ) z_j / |z_j|²` over the selectable frames (lowest index on ties).
fn lookahead_pivot(st: &State, prob: &Problem<'_>, steps: usize) -> Option<usize> {
    let n = st.n;
    let mut d = st.d.clone();
    let mut sel = st.selected.clone();
    let mut extra: Vec<Vec<f64>> = Vec::with_capacity(steps);
    let mut stats = st.total();
    for _ in 0..steps {
        if stats.max <= st.rank_tol {
            break;
        }
        let q = stats.argmax;
        sel[q] = true;
        let mut col = vec![0.0; n];
        let parts = new_column(
            prob,
            &st.cols,
            st.t,
            &extra,
            q,
            &sel,
            &mut d,
            &mut col,
            st.rank_tol,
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
        .filter(|&j| st.selectable(j))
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
