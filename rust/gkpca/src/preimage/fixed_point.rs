//! The fixed-point pre-image for the Gaussian kernel: Mika et al. (1999),
//! `z ← Σ_i γ_i k(z, b_i) b_i / Σ_i γ_i k(z, b_i)`, with the input-space penalty
//! `λ |z - x|²` of Abrahamsen & Hansen (2011), i.e.
//! `z ← (Σ_i γ_i k(z, b_i) b_i + λσ² x) / (Σ_i γ_i k(z, b_i) + λσ²)` (`λ = 0` is the seed's
//! iteration), started at the noisy pose, the nearest basis frame or the Kwok–Tsang pre-image
//! ([`Start`]). The linear kernel has the exact pre-image `z = (Σ_i γ_i b_i + λ x) / (1 + λ)`.
//!
//! Poses run in fixed batches of rows in parallel; inside a batch the kernel rows and the
//! weighted sums are GEMM work over tiles of the basis, and converged poses leave the batch.
//! A pose whose denominator collapses ([`COLLAPSE_RTOL`]) restarts once from its nearest
//! basis frame; when the restart collapses too it is flagged and the best candidate seen is
//! returned.
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
//! use gkpca::preimage::{Start, fixed_point};
//! use ndarray::Array2;
//! let x = Array2::from_shape_fn((60, 2), |(i, j)| {
//!     let t = i as f64 / 9.0;
//!     if j == 0 { t.cos() } else { t.sin() }
//! });
//! let opts = KpcaOptions { n_components: 6, eigen_solver: EigenSolver::Dense };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
//! let o = PreimageOptions { init: Start::KwokTsang, lambda: 1e-3, ..Default::default() };
//! let z = fixed_point::denoise(&m, x.view(), &o.validate().unwrap(), None).unwrap();
//! assert!(z.converged.iter().all(|&c| c));
//! ```

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView2, s};

use crate::error::{GkpcaError, Result, invalid};
use crate::kernel::{self, Kernel, KernelSpec};
use crate::preimage::common::{
    Denoised, Expansion, Projector, batches, batches_at, check_input, feature_distances,
    kernel_rows_of, nearest_basis, resolve_k, rms_spread, weighted_sum,
};
use crate::preimage::coordinates::BasisCoordinates;
use crate::preimage::kwok_tsang;
use crate::preimage::options::{PreimageOptions, Start, Valid};
use crate::validate::check_matrix;

/// A relative collapse threshold: the iteration's denominator `Σ γ_i k(z, x_i)` counts as
/// collapsed when its magnitude falls below this fraction of `Σ |γ_i| k(z, x_i)`.
pub const COLLAPSE_RTOL: f64 = 1e-10;

/// The fixed-point pre-image of every row of `x` (see the module documentation): `max_iter`,
/// `tol`, `init`, `lambda`, `n_components` and, for the Kwok–Tsang start, `n_neighbors`.
/// `coords` serve the Kwok–Tsang start (computed when `None`; pass them to avoid recomputing
/// them on every call).
///
/// Diagnostics: iterations, convergence, restarts and flags per pose, and the feature
/// distance of the returned pose; with `λ > 0` the denominator cannot collapse and the best
/// candidate tracked is the one of least penalised objective.
///
/// # Errors
/// Feature count unlike fit's, non-finite input, too many axes, coordinates of another model,
/// or a kernel without a pre-image (polynomial).
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 0.2], [2.0, 0.1], [3.0, 0.0]];
/// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// // a huge penalty keeps the pre-image at the noisy pose
/// let o = PreimageOptions { lambda: 1e12, ..Default::default() }.validate().unwrap();
/// let d = gkpca::preimage::fixed_point::denoise(&m, x.view(), &o, None).unwrap();
/// assert!((&d.poses - &x).iter().all(|v| v.abs() < 1e-9));
/// ```
pub fn denoise<P: Projector + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    opts: &Valid<PreimageOptions>,
    coords: Option<&BasisCoordinates>,
) -> Result<Denoised> {
    check_input(model, x)?;
    let k = resolve_k(model, opts.n_components)?;
    let coords = match opts.init {
        Start::KwokTsang => Some(BasisCoordinates::for_model(model, coords, Some(k))?),
        _ => None,
    };
    let coords = coords.as_deref();
    let scale = rms_spread(model.basis());
    let kern = *model.kernel();
    Ok(batches(x, |xb, sb| {
        let e = model.expand(xb, sb, k);
        let z0 = coords.map(|c| {
            let (_, beta) = model.expand_coords(xb, sb, c.n_components());
            kwok_tsang::batch(model, c, beta.view(), opts.n_neighbors).0
        });
        match kern {
            KernelSpec::Linear => linear_batch(model, xb, e, opts.lambda),
            _ => iterate(model, xb, e, z0, opts, scale),
        }
    }))
}

/// The fixed-point pre-image of given feature-space points: row `p` of `gamma` (`n × M`, over
/// the model's `M` basis frames) is the point `Σ_i γ_pi Φ(b_i)`, mapped back to a pose by the
/// iteration of [`denoise`] started at row `p` of `x` (or at its nearest basis frame,
/// [`Start::Nearest`]; `λ` pulls toward `x`). [`denoise`] is this with the projection's
/// expansion `γ(x)`; a corrupted or hand-made `γ` (noise added in feature space, a mix of
/// projections) is not a projection of any pose, which is what this entry point is for.
/// `max_iter`, `tol`, `init` and `lambda` of `opts` apply (`n_components` does not: `γ` is
/// given). Diagnostics as for [`denoise`]; the feature distance is `|Φ(z) - Σ_i γ_pi Φ(b_i)|²`.
///
/// # Errors
/// `x` with a feature count unlike fit's or non-finite, `gamma` not `n × M` or non-finite,
/// the Kwok–Tsang start (it needs coordinates on the axes, which a given `γ` has not), or a
/// kernel without a pre-image (polynomial).
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
/// use gkpca::preimage::{Projector, fixed_point};
/// use ndarray::{Array1, Array2};
/// let x = Array2::from_shape_fn((50, 2), |(i, j)| {
///     let t = i as f64 / 8.0;
///     if j == 0 { t.cos() } else { t.sin() }
/// });
/// let opts = KpcaOptions { n_components: 5, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
/// let o = PreimageOptions::default().validate().unwrap();
/// // the projection's own expansion gives exactly what `denoise` gives
/// let sq: Array1<f64> = x.rows().into_iter().map(|r| r.dot(&r)).collect();
/// let gamma = m.expand(x.view(), sq.view(), 5).gamma;
/// let a = fixed_point::from_expansion(&m, x.view(), gamma.view(), &o).unwrap();
/// let b = fixed_point::denoise(&m, x.view(), &o, None).unwrap();
/// assert_eq!(a.poses, b.poses);
/// ```
pub fn from_expansion<P: Projector + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    gamma: ArrayView2<'_, f64>,
    opts: &Valid<PreimageOptions>,
) -> Result<Denoised> {
    check_input(model, x)?;
    let m = model.basis().nrows();
    if gamma.dim() != (x.nrows(), m) {
        return Err(GkpcaError::ShapeMismatch {
            what: "gamma",
            expected: format!(
                "({}, {m}): one row per pose of x, one column per basis frame",
                x.nrows()
            ),
            got: format!("({}, {})", gamma.nrows(), gamma.ncols()),
        });
    }
    check_matrix("gamma", gamma)?;
    if opts.init == Start::KwokTsang {
        return Err(invalid(
            "init",
            "the Kwok–Tsang start needs the coordinates of a projection; with a given gamma \
             start at the input or the nearest basis frame",
        ));
    }
    let gamma = gamma.as_standard_layout();
    let basis = model.basis().to_owned();
    let kbb = kernel_rows_of(model, &basis);
    let scale = rms_spread(model.basis());
    let kern = *model.kernel();
    Ok(batches_at(x, |rows, xb, _| {
        let g = gamma.slice(s![rows, ..]).to_owned();
        let kg = g.dot(&kbb);
        let proj_sq_norm = kg
            .rows()
            .into_iter()
            .zip(g.rows())
            .map(|(a, b)| a.dot(&b))
            .collect();
        let e = Expansion {
            kx: kernel_rows_of(model, &xb.to_owned()),
            gamma: g,
            proj_sq_norm,
        };
        match kern {
            KernelSpec::Linear => linear_batch(model, xb, e, opts.lambda),
            _ => iterate(model, xb, e, None, opts, scale),
        }
    }))
}

fn linear_batch<P: Projector + ?Sized>(
    model: &P,
    xb: ArrayView2<'_, f64>,
    e: Expansion,
    lambda: f64,
) -> Denoised {
    let mut z = weighted_sum(&e.gamma, model.basis());
    if lambda > 0.0 {
        z.scaled_add(lambda, &xb);
        z.mapv_inplace(|v| v / (1.0 + lambda));
    }
    let fd = feature_distances(model, &z, &e);
    Denoised::non_iterative(z, vec![false; xb.nrows()], fd)
}

struct PoseState {
    z: Array1<f64>,
    best_z: Option<(f64, Array1<f64>)>,
    iters: usize,
    restarted: bool,
    flagged: bool,
    converged: bool,
}

/// Basis rows per tile of the fused fixed-point sums: a tile of the basis and of the kernel
/// rows stay in cache between the two GEMMs that use them.
const SUM_TILE: usize = 512;

/// The fixed point's sums for a batch `z` (poses `active` of the expansion `gamma`):
/// `num = Σ_j w_j b_j`, `den = Σ_j w_j` and `Σ_j |w_j|` with `w_j = γ_j k(z, b_j)`.
struct KernelSums {
    num: Array2<f64>,
    den: Vec<f64>,
    den_abs: Vec<f64>,
}

/// [`KernelSums`] over tiles of [`SUM_TILE`] basis rows: per tile one GEMM for the dot
/// products, the kernel map and the weights, one GEMM accumulating into `num`, so the kernel
/// rows are never materialised in full (sequential; batches run in parallel).
fn weighted_kernel_sums<P: Projector + ?Sized>(
    model: &P,
    z: &Array2<f64>,
    gamma: &Array2<f64>,
    active: &[usize],
) -> KernelSums {
    let basis = model.basis();
    let bsq = model.basis_sq_norms();
    let bsq = bsq.to_slice().expect("contiguous");
    let bdata = basis.as_slice().expect("standard layout");
    let (a, d) = z.dim();
    let m = basis.nrows();
    let zsq = kernel::row_sq_norms(z.view());
    let zm = MatRef::from_row_major_slice(z.as_slice().expect("contiguous"), a, d);
    let mut num = Array2::<f64>::zeros((a, d));
    let mut den = vec![0.0; a];
    let mut den_abs = vec![0.0; a];
    let mut tile = vec![0.0; a * SUM_TILE.min(m)];
    for c0 in (0..m).step_by(SUM_TILE) {
        let t = SUM_TILE.min(m - c0);
        let bt = MatRef::from_row_major_slice(&bdata[c0 * d..(c0 + t) * d], t, d);
        let w = &mut tile[..a * t];
        matmul(
            MatMut::from_row_major_slice_mut(w, a, t),
            Accum::Replace,
            zm,
            bt.transpose(),
            1.0,
            Par::Seq,
        );
        for (r, row) in w.chunks_exact_mut(t).enumerate() {
            model.kernel().eval_dots(row, zsq[r], &bsq[c0..c0 + t]);
            let g = gamma.slice(s![active[r], c0..c0 + t]);
            let (mut s, mut s_abs) = (den[r], den_abs[r]);
            for (v, &gi) in row.iter_mut().zip(g) {
                *v *= gi;
                s += *v;
                s_abs += v.abs();
            }
            den[r] = s;
            den_abs[r] = s_abs;
        }
        matmul(
            MatMut::from_row_major_slice_mut(num.as_slice_mut().expect("contiguous"), a, d),
            Accum::Add,
            MatRef::from_row_major_slice(w, a, t),
            bt,
            1.0,
            Par::Seq,
        );
    }
    KernelSums { num, den, den_abs }
}

fn iterate<P: Projector + ?Sized>(
    model: &P,
    xb: ArrayView2<'_, f64>,
    e: Expansion,
    z0: Option<Array2<f64>>,
    opts: &PreimageOptions,
    scale: f64,
) -> Denoised {
    let basis = model.basis();
    let b = xb.nrows();
    let d = xb.ncols();
    let sigma = match model.kernel() {
        KernelSpec::Gaussian { sigma } => *sigma,
        _ => 1.0,
    };
    let lambda = opts.lambda;
    // λ |z - x|² against |Φ(z) - PΦ(x)|²: the update weighs x by c = λσ²
    let c = lambda * sigma * sigma;
    let mut states: Vec<PoseState> = (0..b)
        .map(|i| {
            let z = match (&z0, opts.init) {
                (Some(z0), _) => z0.row(i).to_owned(),
                (None, Start::Nearest) => basis.row(nearest_basis(basis, xb.row(i))).to_owned(),
                (None, _) => xb.row(i).to_owned(),
            };
            PoseState {
                z,
                best_z: None,
                iters: 0,
                restarted: false,
                flagged: false,
                converged: false,
            }
        })
        .collect();
    let mut active: Vec<usize> = (0..b).collect();
    let step_tol = opts.tol * scale;
    for _ in 0..opts.max_iter {
        if active.is_empty() {
            break;
        }
        let mut z = Array2::<f64>::zeros((active.len(), d));
        for (r, &i) in active.iter().enumerate() {
            z.row_mut(r).assign(&states[i].z);
        }
        let sums = weighted_kernel_sums(model, &z, &e.gamma, &active);
        let num = sums.num;
        let den = sums.den;
        let collapsed: Vec<bool> = den
            .iter()
            .zip(&sums.den_abs)
            .map(|(&s, &s_abs)| {
                if c > 0.0 {
                    let (t, t_abs) = (s + c, s_abs + c);
                    !(t.is_finite() && t.abs() > COLLAPSE_RTOL * t_abs)
                } else {
                    !(s.is_finite() && s.abs() > COLLAPSE_RTOL * s_abs && s_abs > f64::MIN_POSITIVE)
                }
            })
            .collect();
        let mut still = Vec::with_capacity(active.len());
        for (r, &i) in active.iter().enumerate() {
            let st = &mut states[i];
            st.iters += 1;
            if collapsed[r] {
                if !st.restarted {
                    st.restarted = true;
                    st.z = basis.row(nearest_basis(basis, xb.row(i))).to_owned();
                    still.push(i);
                } else {
                    st.flagged = true;
                    if let Some((_, bz)) = st.best_z.take() {
                        st.z = bz;
                    }
                }
                continue;
            }
            // Σ γ_i k(z, b_i) - (λ/2)|z - x|² is maximal where the penalised objective is
            // minimal.
            let score = if c > 0.0 {
                let pen: f64 =
                    st.z.iter()
                        .zip(xb.row(i).iter())
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                den[r] - 0.5 * lambda * pen
            } else {
                den[r]
            };
            if st.best_z.as_ref().is_none_or(|(bd, _)| score > *bd) {
                st.best_z = Some((score, st.z.clone()));
            }
            let znew = if c > 0.0 {
                let t = den[r] + c;
                let xr = xb.row(i);
                let mut zn = num.row(r).to_owned();
                zn.scaled_add(c, &xr);
                zn.mapv_inplace(|v| v / t);
                zn
            } else {
                num.row(r).mapv(|v| v / den[r])
            };
            let step = znew
                .iter()
                .zip(st.z.iter())
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            st.z = znew;
            if step <= step_tol {
                st.converged = true;
            } else {
                still.push(i);
            }
        }
        active = still;
    }
    let mut poses = Array2::<f64>::zeros((b, d));
    for (i, st) in states.iter().enumerate() {
        poses.row_mut(i).assign(&st.z);
    }
    let fd = feature_distances(model, &poses, &e);
    Denoised {
        poses,
        n_iter: states.iter().map(|s| s.iters).collect(),
        converged: states.iter().map(|s| s.converged).collect(),
        restarted: states.iter().map(|s| s.restarted).collect(),
        flagged: states.iter().map(|s| s.flagged).collect(),
        feature_distance: fd,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::EigenSolver;
    use crate::greedy::{GreedyKpca, GreedyOptions};
    use crate::kpca::{KernelPca, KpcaOptions};

    pub(crate) fn spiral(n: usize, noise: f64) -> Array2<f64> {
        Array2::from_shape_fn((n, 3), |(i, j)| {
            let t = i as f64 / 7.0;
            let jitter = noise * (((i * 31 + j * 17) % 23) as f64 / 11.0 - 1.0);
            jitter
                + match j {
                    0 => t.cos() * (1.0 + 0.1 * t),
                    1 => t.sin() * (1.0 + 0.1 * t),
                    _ => 0.2 * t,
                }
        })
    }

    pub(crate) fn kpca(x: &Array2<f64>, k: usize, sigma: f64) -> KernelPca {
        let opts = KpcaOptions {
            n_components: k,
            eigen_solver: EigenSolver::Dense,
        };
        KernelPca::fit(x.view(), KernelSpec::gaussian(sigma).unwrap(), opts).unwrap()
    }

    fn run<P: Projector>(m: &P, x: &Array2<f64>, o: PreimageOptions) -> Denoised {
        denoise(m, x.view(), &o.validate().unwrap(), None).unwrap()
    }

    /// The penalised fixed point written out plainly, pose by pose and basis frame by basis
    /// frame, from the model's expansion γ: an oracle independent of the engine's batched,
    /// tiled GEMM iteration (same start, update, step rule and cap; no collapse handling, which
    /// these well-conditioned inputs never reach).
    fn oracle<P: Projector>(
        m: &P,
        noisy: &Array2<f64>,
        sigma: f64,
        o: &PreimageOptions,
    ) -> Array2<f64> {
        let sq: Array1<f64> = noisy.rows().into_iter().map(|r| r.dot(&r)).collect();
        let e = m.expand(noisy.view(), sq.view(), m.max_components());
        oracle_from(m, noisy, &e.gamma, sigma, o)
    }

    /// [`oracle`] from a given expansion γ (one row per pose of `noisy`).
    fn oracle_from<P: Projector + ?Sized>(
        m: &P,
        noisy: &Array2<f64>,
        gamma: &Array2<f64>,
        sigma: f64,
        o: &PreimageOptions,
    ) -> Array2<f64> {
        let b = m.basis();
        let tol = o.tol * rms_spread(b);
        let c = o.lambda * sigma * sigma;
        let mut out = noisy.clone();
        for (p, mut z) in out.rows_mut().into_iter().enumerate() {
            let x = noisy.row(p).to_owned();
            if o.init == Start::Nearest {
                let d2 = |r: ndarray::ArrayView1<'_, f64>| (&r - &x).mapv(|v| v * v).sum();
                let near = (0..b.nrows())
                    .min_by(|&i, &j| d2(b.row(i)).total_cmp(&d2(b.row(j))).then(i.cmp(&j)))
                    .unwrap();
                z.assign(&b.row(near));
            }
            for _ in 0..o.max_iter {
                let (mut num, mut den) = (&x * c, c);
                for (i, bi) in b.rows().into_iter().enumerate() {
                    let d2 = (&z - &bi).mapv(|v| v * v).sum();
                    let w = gamma[[p, i]] * (-d2 / (2.0 * sigma * sigma)).exp();
                    num.scaled_add(w, &bi);
                    den += w;
                }
                let next = num / den;
                let step = (&next - &z).mapv(|v| v * v).sum().sqrt();
                z.assign(&next);
                if step <= tol {
                    break;
                }
            }
        }
        out
    }

    /// The KPCA (12 axes) and greedy KPCA (8 axes) models of `x`, sigma 0.9.
    fn both_models(x: &Array2<f64>) -> (KernelPca, GreedyKpca) {
        let m = kpca(x, 12, 0.9);
        let g = GreedyKpca::fit(
            x.view(),
            KernelSpec::gaussian(0.9).unwrap(),
            GreedyOptions {
                n_components: 8,
                ..Default::default()
            },
        )
        .unwrap();
        (m, g)
    }

    /// Both starts, λ = 0 and 0.05, 60 iterations.
    fn option_grid() -> Vec<PreimageOptions> {
        let mut out = Vec::new();
        for init in [Start::Input, Start::Nearest] {
            for lambda in [0.0, 0.05] {
                out.push(PreimageOptions {
                    max_iter: 60,
                    init,
                    lambda,
                    ..Default::default()
                });
            }
        }
        out
    }

    #[test]
    fn fixed_point_matches_a_plain_loop_for_every_start_lambda_and_model() {
        let x = spiral(150, 0.0);
        let noisy = spiral(150, 0.15);
        let (m, g) = both_models(&x);
        let tol = 1e-5 * rms_spread(m.basis());
        for o in option_grid() {
            {
                for (got, want) in [
                    (run(&m, &noisy, o).poses, oracle(&m, &noisy, 0.9, &o)),
                    (run(&g, &noisy, o).poses, oracle(&g, &noisy, 0.9, &o)),
                ] {
                    let err = (&got - &want).mapv(f64::abs).fold(0.0f64, |a, &v| a.max(v));
                    assert!(
                        err <= tol,
                        "{:?}, λ = {}: differs from the plain loop by {err} (tol {tol})",
                        o.init,
                        o.lambda
                    );
                    // the iteration moved the poses: the oracle is not the identity
                    let moved = (&want - &noisy)
                        .mapv(f64::abs)
                        .fold(0.0f64, |a, &v| a.max(v));
                    assert!(moved > 100.0 * tol, "the plain loop barely moved ({moved})");
                }
            }
        }
    }

    #[test]
    fn huge_lambda_returns_the_input_and_moderate_lambda_interpolates() {
        let x = spiral(120, 0.0);
        let noisy = spiral(120, 0.2);
        let m = kpca(&x, 10, 1.0);
        let o = PreimageOptions {
            lambda: 1e14,
            ..Default::default()
        };
        let d = run(&m, &noisy, o);
        assert!((&d.poses - &noisy).iter().all(|v| v.abs() < 1e-9));
        let plain = run(&m, &noisy, PreimageOptions::default());
        let mid = run(
            &m,
            &noisy,
            PreimageOptions {
                lambda: 0.5,
                ..Default::default()
            },
        );
        let dist = |a: &Array2<f64>| (a - &noisy).mapv(|v| v * v).sum();
        assert!(dist(&mid.poses) < dist(&plain.poses));
        assert!(mid.converged.iter().all(|&c| c));
    }

    #[test]
    fn kwok_tsang_start_uses_given_or_computed_coordinates_alike() {
        let x = spiral(100, 0.0);
        let noisy = spiral(100, 0.2);
        let m = kpca(&x, 10, 0.8);
        let c = BasisCoordinates::compute(&m, None).unwrap();
        let o = PreimageOptions {
            init: Start::KwokTsang,
            ..Default::default()
        }
        .validate()
        .unwrap();
        let a = denoise(&m, noisy.view(), &o, Some(&c)).unwrap();
        let b = denoise(&m, noisy.view(), &o, None).unwrap();
        assert_eq!(a.poses, b.poses);
        assert_eq!(a.n_iter, b.n_iter);
        assert!(a.poses.iter().all(|v| v.is_finite()));
        // the start matters: it is not the input start's result
        let input = run(&m, &noisy, PreimageOptions::default());
        assert_ne!(a.poses, input.poses);
        let other = BasisCoordinates::compute(&kpca(&spiral(20, 0.0), 5, 1.0), None).unwrap();
        assert!(denoise(&m, noisy.view(), &o, Some(&other)).is_err());
    }

    /// γ of the model's projection of `x` plus a fixed perturbation: a feature-space point
    /// that is no pose's projection.
    fn corrupted_gamma<P: Projector>(m: &P, x: &Array2<f64>, amount: f64) -> Array2<f64> {
        let sq: Array1<f64> = x.rows().into_iter().map(|r| r.dot(&r)).collect();
        let e = m.expand(x.view(), sq.view(), m.max_components());
        let scale = e.gamma.mapv(f64::abs).fold(0.0f64, |a, &v| a.max(v));
        let mut g = e.gamma;
        for ((p, i), v) in g.indexed_iter_mut() {
            *v += amount * scale * ((((p * 13 + i * 7) % 17) as f64) / 8.0 - 1.0);
        }
        g
    }

    #[test]
    fn from_expansion_matches_a_plain_loop_on_a_corrupted_expansion() {
        let x = spiral(150, 0.0);
        let start = spiral(150, 0.1);
        let (m, g) = both_models(&x);
        let tol = 1e-5 * rms_spread(m.basis());
        for o in option_grid() {
            {
                let v = o.validate().unwrap();
                for (model, gm) in [
                    (&m as &dyn Projector, corrupted_gamma(&m, &start, 0.05)),
                    (&g as &dyn Projector, corrupted_gamma(&g, &start, 0.05)),
                ] {
                    let got = from_expansion(model, start.view(), gm.view(), &v).unwrap();
                    let want = oracle_from(model, &start, &gm, 0.9, &o);
                    let err = (&got.poses - &want)
                        .mapv(f64::abs)
                        .fold(0.0f64, |a, &v| a.max(v));
                    assert!(
                        err <= tol,
                        "{:?}, λ = {}: {err} from the plain loop",
                        o.init,
                        o.lambda
                    );
                    // the corruption matters: the result is not the projection's pre-image
                    let plain = denoise(model, start.view(), &v, None).unwrap();
                    let moved = (&got.poses - &plain.poses)
                        .mapv(f64::abs)
                        .fold(0.0f64, |a, &v| a.max(v));
                    assert!(
                        moved > 100.0 * tol,
                        "the corruption did not move the pre-image"
                    );
                    // the feature distance is to the given point, not to the projection
                    let kbb = kernel_rows_of(model, &model.basis().to_owned());
                    let kz = kernel_rows_of(model, &got.poses);
                    for p in 0..start.nrows() {
                        let gp = gm.row(p);
                        let want_fd =
                            (1.0 - 2.0 * kz.row(p).dot(&gp) + gp.dot(&kbb.dot(&gp))).max(0.0);
                        assert!((got.feature_distance[p] - want_fd).abs() <= 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn from_expansion_refuses_bad_gamma_and_the_kwok_tsang_start() {
        let x = spiral(60, 0.0);
        let m = kpca(&x, 6, 0.9);
        let o = PreimageOptions::default().validate().unwrap();
        let good = corrupted_gamma(&m, &x, 0.0);
        assert!(from_expansion(&m, x.view(), good.view(), &o).is_ok());
        let short = good.slice(s![.., 1..]).to_owned();
        let err = from_expansion(&m, x.view(), short.view(), &o).unwrap_err();
        assert!(err.to_string().contains("gamma"), "{err}");
        let mut nan = good.clone();
        nan[[3, 4]] = f64::NAN;
        assert!(from_expansion(&m, x.view(), nan.view(), &o).is_err());
        let kt = PreimageOptions {
            init: Start::KwokTsang,
            ..Default::default()
        }
        .validate()
        .unwrap();
        let err = from_expansion(&m, x.view(), good.view(), &kt).unwrap_err();
        assert!(err.to_string().contains("init"), "{err}");
    }
}
