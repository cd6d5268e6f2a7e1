//! Delay-embedded (singular-spectrum) fill of whole-frame gaps (Kondrashov & Ghil 2006 style).
//!
//! A run of whole frames has nothing observed in the frame itself, so the fills that work per
//! frame (the take's PCA, the model) only see the motion at the gap's ends. The motion's
//! dynamics do: [`hankel_fill`] reduces the frames to their principal scores (from the frames
//! with nothing missing), stacks every frame with its neighbours at offsets spanning about
//! twice the longest whole-frame gap (a delay or Hankel embedding; subsampled offsets so a row
//! stays a few hundred values), and fills the missing scores by iterative low-rank
//! reconstruction of the embedded rows, averaging each missing frame's estimates over every
//! row that holds it. A quasi-periodic motion (walking) repeats its trajectory, which a few
//! components of the embedding span, so the gap is filled from the shape of the other
//! cycles, bent to meet the motion on both sides.

use ndarray::{Array1, Array2, ArrayView2, Axis, s};

use super::frames;
use crate::eigen::{EigenSolver, top_eigenpairs};
use crate::error::Result;

/// Settings of [`hankel_fill`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct HankelOptions {
    /// Share of the variance of the frames the principal scores keep.
    pub pose_variance: f64,
    /// Principal scores at most.
    pub max_scores: usize,
    /// Share of the variance of the embedded rows the reconstruction keeps.
    pub variance: f64,
    /// Half-width of the embedding window over the longest gap (offsets `-h..=h`,
    /// `h = ceil(span × len)`).
    pub span: f64,
    /// Offsets in the embedding at most (the stride grows to keep to it).
    pub max_offsets: usize,
    /// Iterations at most.
    pub iters: usize,
}

impl Default for HankelOptions {
    fn default() -> Self {
        HankelOptions {
            pose_variance: 0.999,
            max_scores: 20,
            variance: 0.999,
            span: 1.0,
            max_offsets: 9,
            iters: 60,
        }
    }
}

/// The number of leading eigenvalues (sorted, non-negative) that reach `share` of their sum.
fn rank_for(vals: &Array1<f64>, share: f64) -> usize {
    let tot: f64 = vals.iter().map(|v| v.max(0.0)).sum();
    if tot <= 0.0 {
        return 1;
    }
    let mut acc = 0.0;
    for (i, v) in vals.iter().enumerate() {
        acc += v.max(0.0);
        if acc / tot >= share {
            return i + 1;
        }
    }
    vals.len()
}

/// The delay-embedded fill of the whole-frame gaps of `mask` in `x` (module documentation).
/// `init` holds a fill of every masked value (the spline): it starts the iteration, and
/// masked values outside whole-frame gaps (and every value when there is no whole-frame gap or
/// too few complete frames) are returned from it. Observed values are returned as in `x`.
/// The fill of each whole-frame gap is joined to the motion at its ends (the offsets of the
/// reconstruction on `margin` observed frames on both sides, ramped across the gap).
pub(crate) fn hankel_fill(
    x: ArrayView2<'_, f64>,
    mask: &Array2<bool>,
    init: &Array2<f64>,
    margin: usize,
    o: &HankelOptions,
) -> Result<Array2<f64>> {
    let (n, d) = x.dim();
    let mut out = init.clone();
    for ((t, j), v) in out.indexed_iter_mut() {
        if !mask[[t, j]] {
            *v = x[[t, j]];
        }
    }
    let whole: Vec<bool> = (0..n).map(|t| mask.row(t).iter().all(|&m| m)).collect();
    let runs = frames::runs(whole.iter().copied());
    let Some(longest) = runs.iter().map(|&(a, b)| b - a).max() else {
        return Ok(out);
    };
    let complete: Vec<usize> = (0..n)
        .filter(|&t| !mask.row(t).iter().any(|&m| m))
        .collect();
    if complete.len() < 8 || d == 0 {
        return Ok(out);
    }
    // the principal scores of the frames (basis from the complete frames)
    let zc = out.select(Axis(0), &complete);
    let mu = zc.mean_axis(Axis(0)).expect("complete frames");
    let cen = &zc - &mu;
    let cov = cen.t().dot(&cen) / complete.len() as f64;
    let cov = (&cov + &cov.t()) * 0.5;
    let (vals, vecs) = top_eigenpairs(cov.view(), d, EigenSolver::Dense)?;
    let r = rank_for(&vals, o.pose_variance).min(o.max_scores).max(1);
    let v = vecs.slice(s![.., ..r]).to_owned();
    let mut sc = (&out - &mu).dot(&v); // n × r; whole-frame gaps start from the spline's
    // the embedding: offsets -h..=h with a stride
    let h_max = n.saturating_sub(1) / 2;
    if h_max == 0 {
        return Ok(out);
    }
    let h = ((o.span * longest as f64).ceil() as usize).clamp(1, h_max);
    let stride = (2 * h).div_ceil(o.max_offsets.max(2) - 1).max(1);
    let mut offs: Vec<isize> = (0..=h)
        .step_by(stride)
        .flat_map(|k| [-(k as isize), k as isize])
        .collect();
    offs.push(h as isize);
    offs.push(-(h as isize));
    offs.sort_unstable();
    offs.dedup();
    let nk = offs.len();
    let w = nk * r;
    // rows τ with every τ + o in range
    let rows: Vec<usize> = (h..n - h).collect();
    if rows.len() < 4 {
        return Ok(out);
    }
    let holds_gap = |tau: usize| offs.iter().any(|&k| whole[(tau as isize + k) as usize]);
    let fixed: Vec<usize> = rows.iter().copied().filter(|&t| !holds_gap(t)).collect();
    let moving: Vec<usize> = rows.iter().copied().filter(|&t| holds_gap(t)).collect();
    let embed = |sc: &Array2<f64>, taus: &[usize]| {
        Array2::from_shape_fn((taus.len(), w), |(i, c)| {
            let (k, q) = (c / r, c % r);
            sc[[(taus[i] as isize + offs[k]) as usize, q]]
        })
    };
    let ef = embed(&sc, &fixed);
    let (f1, f2) = (ef.sum_axis(Axis(0)), ef.t().dot(&ef));
    let total = rows.len() as f64;
    let missing: Vec<usize> = (0..n).filter(|&t| whole[t]).collect();
    for _ in 0..o.iters {
        let em = embed(&sc, &moving);
        let m1 = (&em.sum_axis(Axis(0)) + &f1) / total;
        let mut c2 = (&em.t().dot(&em) + &f2) / total;
        for i in 0..w {
            for j in 0..w {
                c2[[i, j]] -= m1[i] * m1[j];
            }
        }
        let c2 = (&c2 + &c2.t()) * 0.5;
        let (ev, evec) = top_eigenpairs(c2.view(), w, EigenSolver::Dense)?;
        let q = rank_for(&ev, o.variance);
        let vk = evec.slice(s![.., ..q]).to_owned();
        let rec = (&em - &m1).dot(&vk).dot(&vk.t()) + &m1;
        // the average of every missing frame's estimates
        let mut acc = Array2::<f64>::zeros((n, r));
        let mut cnt = vec![0usize; n];
        for (i, &tau) in moving.iter().enumerate() {
            for (k, &off) in offs.iter().enumerate() {
                let t = (tau as isize + off) as usize;
                if whole[t] {
                    cnt[t] += 1;
                    for qq in 0..r {
                        acc[[t, qq]] += rec[[i, k * r + qq]];
                    }
                }
            }
        }
        let (mut ch, mut size) = (0.0, 0.0);
        for &t in &missing {
            if cnt[t] == 0 {
                continue;
            }
            for qq in 0..r {
                let nv = acc[[t, qq]] / cnt[t] as f64;
                ch += (nv - sc[[t, qq]]).powi(2);
                size += nv * nv;
                sc[[t, qq]] = nv;
            }
        }
        if ch <= 1e-10 * size.max(1e-300) {
            break;
        }
    }
    // back to the frames, joined to the motion at the gaps' ends
    let recon = sc.dot(&v.t()) + &mu;
    let wmask = Array2::from_shape_fn((n, d), |(t, _)| whole[t]);
    Ok(frames::joined(out.view(), &recon, &wmask, margin))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// `d` values, each a fixed mix of two sinusoids of `period` frames (and its second
    /// harmonic): exactly periodic, so its delay embedding has rank 4.
    fn periodic(n: usize, d: usize, period: f64, phase: f64) -> Array2<f64> {
        Array2::from_shape_fn((n, d), |(t, j)| {
            let w = std::f64::consts::TAU * t as f64 / period + phase;
            let j = j as f64;
            (1.0 + 0.3 * j) * w.sin() + (0.5 - 0.2 * j) * w.cos() + 1.2 * (2.0 * w + j).sin()
        })
    }

    fn remove(x: &Array2<f64>, gaps: &[(usize, usize)]) -> Array2<bool> {
        let mut m = Array2::from_elem(x.dim(), false);
        for &(a, len) in gaps {
            m.slice_mut(s![a..a + len, ..]).fill(true);
        }
        m
    }

    fn rmse(z: &Array2<f64>, x: &Array2<f64>, m: &Array2<bool>) -> f64 {
        let (mut s, mut c) = (0.0, 0usize);
        for ((t, j), &v) in m.indexed_iter() {
            if v {
                s += (z[[t, j]] - x[[t, j]]).powi(2);
                c += 1;
            }
        }
        (s / c.max(1) as f64).sqrt()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, rng_seed: proptest::test_runner::RngSeed::Fixed(5), ..ProptestConfig::default() })]
        /// On an exactly periodic take the whole-frame gaps are filled (nearly) exactly, from
        /// the linear interpolation's start, and the observed values come back as they are.
        #[test]
        fn a_periodic_take_is_filled_exactly_and_observed_values_are_kept(
            period in 25.0f64..60.0,
            phase in 0.0f64..6.0,
            a in 40usize..120,
            len in 5usize..30,
        ) {
            let x = periodic(300, 6, period, phase);
            let m = remove(&x, &[(a, len), (a + 100, len)]);
            let mut g = x.clone();
            for ((t, j), v) in g.indexed_iter_mut() {
                if m[[t, j]] {
                    *v = f64::NAN;
                }
            }
            let lin = frames::interpolate(g.view(), &m, &[0.0; 6]);
            let o = HankelOptions { variance: 0.9, ..Default::default() };
            let z = hankel_fill(g.view(), &m, &lin, 4, &o).unwrap();
            let (e, e0) = (rmse(&z, &x, &m), rmse(&lin, &x, &m));
            prop_assert!(e <= 0.02 * e0 + 1e-9, "hankel {e} vs linear {e0}");
            for ((t, j), &v) in g.indexed_iter() {
                if !m[[t, j]] {
                    prop_assert_eq!(z[[t, j]], v);
                }
            }
        }
    }

    #[test]
    fn values_outside_whole_frame_gaps_keep_the_initial_fill() {
        let x = periodic(200, 6, 30.0, 0.3);
        let mut m = remove(&x, &[(60, 12)]);
        for t in 120..130 {
            m[[t, 2]] = true; // one value missing: not a whole frame
        }
        let mut init = x.clone();
        for t in 120..130 {
            init[[t, 2]] = 7.0;
        }
        let z = hankel_fill(x.view(), &m, &init, 4, &HankelOptions::default()).unwrap();
        for t in 120..130 {
            assert_eq!(z[[t, 2]], 7.0);
        }
        assert!(rmse(&z, &x, &remove(&x, &[(60, 12)])) < 0.05);
    }
}
