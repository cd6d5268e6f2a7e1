//! Delay-embedded (singular-spectrum) fill of gaps (Kondrashov & Ghil 2006 style).
//!
//! A run of whole frames has nothing observed in the frame itself, so the fills that work per
//! frame (the take's PCA, the model) only see the motion at the gap's ends. The motion's
//! dynamics do: [`hankel_fill`] reduces the frames to their principal scores, stacks every
//! frame with its neighbours at offsets spanning about twice the longest whole-frame gap (a
//! delay or Hankel embedding; subsampled offsets so a row stays a few hundred values), and
//! fills the missing scores by iterative low-rank reconstruction of the embedded rows,
//! averaging each missing frame's estimates over every row that holds it. A quasi-periodic
//! motion (walking) repeats its trajectory, which a few components of the embedding span, so
//! the gap is filled from the shape of the other cycles, bent to meet the motion on both
//! sides.
//!
//! Frames with only some values missing (one joint occluded) are filled the same way, with
//! their observed values kept at each iteration: their scores come from the frame with its
//! current fill, and the pose basis is refitted to every frame at each iteration (the frames
//! with nothing missing may be few when long gaps of several joints overlap). Their window
//! only needs to reach a quarter of the longest such run: the other joints are observed in
//! the gap, and the embedding adds how the motion moves around each frame. This is an
//! iterative PCA gap fill (Gløersen & Federolf 2016 style) with the delay embedding as its
//! model of the motion.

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
    /// Half-width of the embedding window over the longest whole-frame gap (offsets `-h..=h`,
    /// `h = ceil(span × len)`).
    pub span: f64,
    /// `Some(f)`: frames with some values missing are filled too (their missing values follow
    /// the reconstruction, their observed ones stay), the half-width reaches at least
    /// `f ×` the longest run of one missing value, and the pose basis is refitted to every
    /// frame at each iteration (an EM-style PCA fill with the dynamics as its prior). `None`:
    /// only whole frames are filled, from the basis of the complete frames.
    pub partial_span: Option<f64>,
    /// Offsets in the embedding at most (the stride grows to keep to it).
    pub max_offsets: usize,
    /// Iterations at most.
    pub iters: usize,
    /// The iteration stops when the squared change of the filled values (whole frames only:
    /// of their scores) over their squared size (about the mean) falls to `tol`.
    pub tol: f64,
}

impl Default for HankelOptions {
    fn default() -> Self {
        HankelOptions {
            pose_variance: 0.999,
            max_scores: 20,
            variance: 0.999,
            span: 1.0,
            partial_span: Some(0.25),
            max_offsets: 9,
            iters: 60,
            tol: 1e-8,
        }
    }
}

/// The top `r` principal axes (or, `r = 0`, as many as keep `share` of the variance, at most
/// `max`) of the rows `z`, with their mean.
fn pose_basis(
    z: &Array2<f64>,
    r: usize,
    share: f64,
    max: usize,
) -> Result<(Array1<f64>, Array2<f64>)> {
    let mu = z.mean_axis(Axis(0)).expect("frames");
    let cen = z - &mu;
    let cov = cen.t().dot(&cen) / z.nrows() as f64;
    let cov = (&cov + &cov.t()) * 0.5;
    let (vals, vecs) = top_eigenpairs(cov.view(), z.ncols(), EigenSolver::Dense)?;
    let r = if r == 0 {
        frames::rank_for(&vals, share).min(max).max(1)
    } else {
        r
    };
    Ok((mu, vecs.slice(s![.., ..r]).to_owned()))
}

/// The delay-embedded fill of the gaps of `mask` in `x` (module documentation): the
/// whole-frame gaps, and with [`HankelOptions::partial_span`] the partly observed frames too.
/// `init` holds a fill of every masked value (the spline): it starts the iteration, and
/// masked values it does not fill (every value when there are too few frames to fill from)
/// are returned from it. Observed values are returned as in `x`. The fill of each gap is
/// joined to the motion at its ends (the offsets of the reconstruction on `margin` observed
/// frames on both sides, ramped across the gap). Also returns the iterations run (0: no fill
/// from the embedding).
pub(crate) fn hankel_fill(
    x: ArrayView2<'_, f64>,
    mask: &Array2<bool>,
    init: &Array2<f64>,
    margin: usize,
    o: &HankelOptions,
) -> Result<(Array2<f64>, usize)> {
    let (n, d) = x.dim();
    let mut out = init.clone();
    for ((t, j), v) in out.indexed_iter_mut() {
        if !mask[[t, j]] {
            *v = x[[t, j]];
        }
    }
    let full: Vec<bool> = (0..n).map(|t| mask.row(t).iter().all(|&m| m)).collect();
    let longest_whole = frames::runs(full.iter().copied())
        .iter()
        .map(|&(a, b)| b - a)
        .max();
    // the longest run of one missing value outside whole frames (partial mode only)
    let longest_part = o.partial_span.and_then(|_| {
        (0..d)
            .flat_map(|j| frames::runs((0..n).map(|t| mask[[t, j]] && !full[t])))
            .map(|(a, b)| b - a)
            .max()
    });
    let mut h = 0usize;
    if let Some(len) = longest_whole {
        h = h.max((o.span * len as f64).ceil() as usize);
    }
    if let (Some(len), Some(f)) = (longest_part, o.partial_span) {
        h = h.max((f * len as f64).ceil() as usize);
    }
    // the frames the iteration fills, and whether the basis is refitted to them
    let refit = longest_part.is_some();
    let target: Vec<bool> = (0..n)
        .map(|t| full[t] || (refit && mask.row(t).iter().any(|&m| m)))
        .collect();
    let h_max = n.saturating_sub(1) / 2;
    if h == 0 || h_max == 0 || d == 0 {
        return Ok((out, 0));
    }
    let h = h.clamp(1, h_max);
    // the principal scores of the frames: the basis from the complete frames, or refitted
    // to every frame at each iteration (of the rank the complete frames need, when there are
    // enough of them: the starting fill's own variance would add axes that keep it)
    let complete: Vec<usize> = (0..n)
        .filter(|&t| !mask.row(t).iter().any(|&m| m))
        .collect();
    let enough = complete.len() >= 8;
    let from_complete = || {
        pose_basis(
            &out.select(Axis(0), &complete),
            0,
            o.pose_variance,
            o.max_scores,
        )
    };
    let (mut mu, mut v) = match (refit, enough) {
        (false, false) => return Ok((out, 0)),
        (false, true) => from_complete()?,
        (true, _) if n < 8 => return Ok((out, 0)),
        (true, true) => {
            let r = from_complete()?.1.ncols();
            pose_basis(&out, r, o.pose_variance, o.max_scores)?
        }
        (true, false) => pose_basis(&out, 0, o.pose_variance, o.max_scores)?,
    };
    let r = v.ncols();
    let mut sc = (&out - &mu).dot(&v); // n × r; the gaps start from `init`'s
    let mut xf = out.clone(); // the take with the current fill (kept when refitting)
    // the embedding: offsets -h..=h with a stride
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
        return Ok((out, 0));
    }
    let holds_gap = |tau: usize| offs.iter().any(|&k| target[(tau as isize + k) as usize]);
    let fixed: Vec<usize> = rows.iter().copied().filter(|&t| !holds_gap(t)).collect();
    let moving: Vec<usize> = rows.iter().copied().filter(|&t| holds_gap(t)).collect();
    let embed = |sc: &Array2<f64>, taus: &[usize]| {
        Array2::from_shape_fn((taus.len(), w), |(i, c)| {
            let (k, q) = (c / r, c % r);
            sc[[(taus[i] as isize + offs[k]) as usize, q]]
        })
    };
    let moments = |sc: &Array2<f64>| {
        let ef = embed(sc, &fixed);
        (ef.sum_axis(Axis(0)), ef.t().dot(&ef))
    };
    let (mut f1, mut f2) = moments(&sc);
    let total = rows.len() as f64;
    let missing: Vec<usize> = (0..n).filter(|&t| target[t]).collect();
    let mut done = 0;
    for it in 0..o.iters {
        done = it + 1;
        if refit && it > 0 {
            (mu, v) = pose_basis(&xf, r, o.pose_variance, o.max_scores)?;
            sc = (&xf - &mu).dot(&v);
            (f1, f2) = moments(&sc);
        }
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
        let q = frames::rank_for(&ev, o.variance);
        let vk = evec.slice(s![.., ..q]).to_owned();
        let rec = (&em - &m1).dot(&vk).dot(&vk.t()) + &m1;
        // the average of every missing frame's estimates
        let mut acc = Array2::<f64>::zeros((n, r));
        let mut cnt = vec![0usize; n];
        for (i, &tau) in moving.iter().enumerate() {
            for (k, &off) in offs.iter().enumerate() {
                let t = (tau as isize + off) as usize;
                if target[t] {
                    cnt[t] += 1;
                    for qq in 0..r {
                        acc[[t, qq]] += rec[[i, k * r + qq]];
                    }
                }
            }
        }
        let (mut ch, mut size) = (0.0, 0.0);
        let (mut chx, mut sizex) = (0.0, 0.0);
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
            if refit {
                // the frame's missing values from its new scores (the basis is refitted to
                // them), and a partly observed frame's scores from the frame
                let est = sc.row(t).dot(&v.t()) + &mu;
                for j in 0..d {
                    if mask[[t, j]] {
                        chx += (est[j] - xf[[t, j]]).powi(2);
                        sizex += (est[j] - mu[j]).powi(2);
                        xf[[t, j]] = est[j];
                    }
                }
                if !full[t] {
                    let row = (&xf.row(t) - &mu).dot(&v);
                    sc.row_mut(t).assign(&row);
                }
            }
        }
        // refitting, the scores of partly observed frames are re-projected from the frame, so
        // they never settle on the embedding's estimate: the filled values' change decides
        let (ch, size) = if refit { (chx, sizex) } else { (ch, size) };
        if ch <= o.tol * size.max(1e-300) {
            break;
        }
    }
    // back to the frames (observed frames: their projection, for the offsets at the gaps'
    // ends), joined to the motion at the gaps' ends
    let mut recon = sc.dot(&v.t()) + &mu;
    for t in (0..n).filter(|&t| target[t] && !full[t]) {
        recon.row_mut(t).assign(&xf.row(t));
    }
    let tmask = Array2::from_shape_fn((n, d), |(t, j)| target[t] && mask[[t, j]]);
    Ok((frames::joined(out.view(), &recon, &tmask, margin), done))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::TestCaseError;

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

    /// `x` with `NaN` where `m`, and its linear interpolation across those gaps.
    fn gapped(x: &Array2<f64>, m: &Array2<bool>) -> (Array2<f64>, Array2<f64>) {
        let mut g = x.clone();
        for ((t, j), v) in g.indexed_iter_mut() {
            if m[[t, j]] {
                *v = f64::NAN;
            }
        }
        let lin = frames::interpolate(g.view(), m, &vec![0.0; x.ncols()]);
        (g, lin)
    }

    /// Fills the gaps `m` of `x` from the linear interpolation and checks the fill within
    /// 0.02 × the interpolation's error and every observed value returned as it is.
    fn filled_within(
        x: &Array2<f64>,
        m: &Array2<bool>,
        o: &HankelOptions,
    ) -> std::result::Result<(), TestCaseError> {
        let (g, lin) = gapped(x, m);
        let (z, _) = hankel_fill(g.view(), m, &lin, 4, o).unwrap();
        let (e, e0) = (rmse(&z, x, m), rmse(&lin, x, m));
        prop_assert!(e <= 0.02 * e0 + 1e-9, "hankel {e} vs linear {e0}");
        for ((t, j), &v) in g.indexed_iter() {
            if !m[[t, j]] {
                prop_assert_eq!(z[[t, j]], v);
            }
        }
        Ok(())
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
            let o = HankelOptions { variance: 0.9, ..Default::default() };
            filled_within(&x, &m, &o)?;
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, rng_seed: proptest::test_runner::RngSeed::Fixed(9), ..ProptestConfig::default() })]
        /// Gaps of some values only (one joint of three, up to 120 frames, some at the take's
        /// end): filled from the other joints and the cycle, and the observed values come back
        /// as they are. On this exact take the fill converges to the truth slowly from the
        /// linear start (the missing joint's share of the scores is updated at each step), so
        /// the iteration cap is raised above the default's (on the gaps evaluation's real takes
        /// 200 iterations instead of 60 moved no cell's error by more than 0.04, at twice the
        /// time).
        #[test]
        fn a_periodic_take_with_gaps_of_one_joint_is_filled_and_observed_values_are_kept(
            period in 25.0f64..60.0,
            phase in 0.0f64..6.0,
            a in 10usize..120,
            len in 5usize..120,
            second in 0usize..2,
        ) {
            let x = periodic(300, 9, period, phase);
            let mut m = Array2::from_elem(x.dim(), false);
            m.slice_mut(s![a..a + len, 0..3]).fill(true);
            let c = 3 + 3 * second;
            m.slice_mut(s![a + 130..(a + 130 + len).min(300), c..c + 3]).fill(true);
            let o = HankelOptions { iters: 400, ..Default::default() };
            filled_within(&x, &m, &o)?;
        }
    }

    #[test]
    fn without_partial_frames_only_whole_frame_gaps_are_filled() {
        let x = periodic(200, 6, 30.0, 0.3);
        let mut m = remove(&x, &[(60, 12)]);
        for t in 120..130 {
            m[[t, 2]] = true; // one value missing: not a whole frame
        }
        let mut init = x.clone();
        for t in 120..130 {
            init[[t, 2]] = 7.0;
        }
        let o = HankelOptions {
            partial_span: None,
            ..HankelOptions::default()
        };
        let (z, _) = hankel_fill(x.view(), &m, &init, 4, &o).unwrap();
        for t in 120..130 {
            assert_eq!(z[[t, 2]], 7.0);
        }
        assert!(rmse(&z, &x, &remove(&x, &[(60, 12)])) < 0.05);
    }

    #[test]
    fn the_fill_of_partly_observed_frames_stops_once_its_values_settle() {
        // refitting, the scores of partly observed frames are re-projected from the frame at
        // each step and never settle on the embedding's estimate (here the take is noisy, as
        // a real one: its observed values are off the embedding's model): the filled values
        // decide
        let clean = periodic(300, 9, 37.0, 0.4);
        let x = Array2::from_shape_fn(clean.dim(), |(t, j)| {
            clean[[t, j]] + 0.02 * ((t * 7919 + j * 104_729) as f64 * 0.618).sin()
        });
        let mut m = Array2::from_elem(x.dim(), false);
        m.slice_mut(s![100..130, 0..3]).fill(true);
        m.slice_mut(s![200..230, 3..6]).fill(true);
        let (g, lin) = gapped(&x, &m);
        let o = HankelOptions {
            iters: 3000,
            ..Default::default()
        };
        let (z, its) = hankel_fill(g.view(), &m, &lin, 4, &o).unwrap();
        assert!(its > 1 && its < o.iters, "{its} iterations");
        let (e, e0) = (rmse(&z, &clean, &m), rmse(&lin, &clean, &m));
        assert!(e <= 0.1 * e0, "hankel {e} vs linear {e0}");
    }
}
