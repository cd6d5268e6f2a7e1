//! Reduced-set (GKPCA) models: subset and Nyström axes against independent dense oracles.

use gkpca::eigen::top_eigenpairs;
use gkpca::greedy::{Basis, GreedyKpca, GreedyOptions};
use gkpca::kernel::gram;
use gkpca::select::{SelectOptions, Selection, select};
use gkpca::{
    EigenSolver, GkpcaError, KernelPca, KernelSpec, KpcaOptions, PreimageOptions, preimage,
};
use ndarray::{Array1, Array2, ArrayView2, Axis};
use proptest::prelude::*;

fn data(n: usize, d: usize, seed: u64) -> Array2<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    Array2::from_shape_fn((n, d), |_| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 4.0 - 2.0
    })
}

/// A 5 × 5 grid: well separated frames, full-rank Gaussian kernel matrix.
fn grid() -> Array2<f64> {
    Array2::from_shape_fn((25, 2), |(i, j)| {
        if j == 0 {
            (i % 5) as f64
        } else {
            (i / 5) as f64 * 1.1
        }
    })
}

fn gauss(s: f64) -> KernelSpec {
    KernelSpec::gaussian(s).unwrap()
}

fn opts(n_components: usize, basis: Basis, n_basis: Option<usize>) -> GreedyOptions {
    GreedyOptions {
        n_components,
        basis,
        select: SelectOptions {
            n_basis,
            fraction: None,
            ..Default::default()
        },
        eigen_solver: EigenSolver::Dense,
    }
}

fn max_abs(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Max difference of two coordinate matrices after aligning the sign of each column.
fn max_abs_up_to_sign(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>) -> f64 {
    let mut worst = 0.0f64;
    for (ca, cb) in a.columns().into_iter().zip(b.columns()) {
        let s = if ca.dot(&cb) < 0.0 { -1.0 } else { 1.0 };
        for (x, y) in ca.iter().zip(cb.iter()) {
            worst = worst.max((x - s * y).abs());
        }
    }
    worst
}

/// The Nyström kernel K_XJ K_J⁻¹ K_JX by Gaussian elimination (independent of the factor).
fn nystrom_kernel(k: &Array2<f64>, j: &[usize]) -> Array2<f64> {
    let n = k.nrows();
    let m = j.len();
    let kj = k.select(Axis(0), j).select(Axis(1), j);
    let kxj = k.select(Axis(1), j);
    let mut aug = ndarray::concatenate![Axis(1), kj, kxj.t().to_owned()];
    for c in 0..m {
        let p = aug[[c, c]];
        for col in 0..m + n {
            aug[[c, col]] /= p;
        }
        for r in 0..m {
            if r != c {
                let f = aug[[r, c]];
                for col in 0..m + n {
                    aug[[r, col]] -= f * aug[[c, col]];
                }
            }
        }
    }
    kxj.dot(&aug.slice(ndarray::s![.., m..]))
}

fn centred(k: &Array2<f64>) -> Array2<f64> {
    let n = k.nrows() as f64;
    let m = k.sum_axis(Axis(0)) / n;
    let mm = m.sum() / n;
    Array2::from_shape_fn(k.dim(), |(i, j)| k[[i, j]] - m[i] - m[j] + mm)
}

#[test]
fn subset_equals_kpca_trained_on_the_selected_frames() {
    let x = data(60, 3, 1);
    let k = gauss(1.2);
    let m = GreedyKpca::fit(x.view(), k, opts(5, Basis::Subset, Some(20))).unwrap();
    let idx = m.selection().unwrap().indices.clone();
    assert_eq!(idx.len(), 20);
    let xj = x.select(Axis(0), &idx);
    assert_eq!(m.basis_x(), xj.view());
    let kp = KernelPca::fit(
        xj.view(),
        k,
        KpcaOptions {
            n_components: 5,
            eigen_solver: EigenSolver::Dense,
        },
    )
    .unwrap();
    assert!(
        max_abs(
            m.transform(x.view()).unwrap().view(),
            kp.transform(x.view()).unwrap().view()
        ) < 1e-10
    );
    assert!(
        max_abs(
            m.gamma(x.view(), Some(3)).unwrap().view(),
            kp.gamma(x.view(), Some(3)).unwrap().view()
        ) < 1e-10
    );
    let e1 = m.feature_space_error(x.view(), None).unwrap();
    let e2 = kp.feature_space_error(x.view(), None).unwrap();
    assert!((&e1 - &e2).mapv(f64::abs).iter().all(|&v| v < 1e-10));
    let o = PreimageOptions::default();
    let d1 = preimage::fixed_point::denoise(&m, x.view(), &o.validate().unwrap(), None).unwrap();
    let d2 = preimage::fixed_point::denoise(&kp, x.view(), &o.validate().unwrap(), None).unwrap();
    assert!(max_abs(d1.poses.view(), d2.poses.view()) < 1e-8);
}

#[test]
fn nystrom_with_every_frame_reproduces_full_kpca() {
    let x = grid();
    let k = gauss(0.9);
    let n = x.nrows();
    let full = KernelPca::fit(
        x.view(),
        k,
        KpcaOptions {
            n_components: 6,
            eigen_solver: EigenSolver::Dense,
        },
    )
    .unwrap();
    let m = GreedyKpca::fit(x.view(), k, opts(6, Basis::Nystrom, Some(n))).unwrap();
    let rec = m.selection().unwrap();
    assert_eq!(rec.indices.len(), n);
    assert!(*rec.residual_max.last().unwrap() < 1e-12);
    for (a, b) in m.eigenvalues().iter().zip(full.eigenvalues()) {
        assert!((a - b).abs() <= 1e-8 * b.abs().max(1.0), "{a} vs {b}");
    }
    let probe = ndarray::concatenate![Axis(0), x.view(), data(10, 2, 4).view()];
    let b1 = m.transform(probe.view()).unwrap();
    let b2 = full.transform(probe.view()).unwrap();
    assert!(max_abs_up_to_sign(b1.view(), b2.view()) < 1e-8);
    // γ over the basis (selection order) against γ over the training set (original order).
    let g1 = m.gamma(probe.view(), None).unwrap();
    let g2 = full
        .gamma(probe.view(), None)
        .unwrap()
        .select(Axis(1), &rec.indices);
    assert!(max_abs(g1.view(), g2.view()) < 1e-8);
    let e1 = m.feature_space_error(probe.view(), None).unwrap();
    let e2 = full.feature_space_error(probe.view(), None).unwrap();
    assert!((&e1 - &e2).mapv(f64::abs).iter().all(|&v| v < 1e-8));
    let o = PreimageOptions::default();
    let d1 =
        preimage::fixed_point::denoise(&m, probe.view(), &o.validate().unwrap(), None).unwrap();
    let d2 =
        preimage::fixed_point::denoise(&full, probe.view(), &o.validate().unwrap(), None).unwrap();
    assert!(max_abs(d1.poses.view(), d2.poses.view()) < 1e-6);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, rng_seed: proptest::test_runner::RngSeed::Fixed(0x6eed), ..ProptestConfig::default() })]

    /// Nyström axes are exact kernel PCA of the Nyström kernel K_XJ K_J⁻¹ K_JX: the
    /// eigenvalues agree and the training frames' coordinates are ±√λ_k v_k (checked on axes
    /// separated from their neighbours), whatever the selection rule.
    #[test]
    fn nystrom_is_kpca_of_the_nystrom_kernel(n in 6usize..28, seed in 0u64..1000, sigma in 0.5f64..2.0,
                                              frac in 0.2f64..0.9, v in 0usize..4) {
        let x = data(n, 2, seed);
        let k = gauss(sigma);
        let selection = [Selection::Greedy, Selection::Lookahead { steps: 3 }, Selection::RpCholesky, Selection::Uniform][v];
        let so = SelectOptions { selection, fraction: Some(frac), tol_max: Some(1e-6), seed, ..Default::default() };
        let sel = select(x.view(), &k, &so).unwrap();
        let mb = sel.indices.len();
        let kc = (mb / 2).max(1);
        let model = GreedyKpca::from_selection(x.view(), k, sel.clone(), Basis::Nystrom, kc, EigenSolver::Dense);
        let model = match model {
            Ok(m) => m,
            Err(GkpcaError::Numerical { .. }) => return Ok(()), // e.g. M = 1: no spread
            Err(e) => return Err(TestCaseError::fail(e.to_string())),
        };
        let kk = gram(&k, x.view()).unwrap();
        let kn = centred(&nystrom_kernel(&kk, &sel.indices));
        let (vals, vecs) = top_eigenpairs(kn.view(), kc + 1, EigenSolver::Dense).unwrap();
        let lmax = vals[0];
        let kept = model.n_components();
        for c in 0..kept {
            prop_assert!((model.eigenvalues()[c] - vals[c]).abs() <= 1e-8 * lmax.max(1.0));
        }
        let beta = model.transform(x.view()).unwrap();
        for c in 0..kept {
            let gap_lo = if c > 0 { vals[c - 1] - vals[c] } else { f64::INFINITY };
            let gap_hi = vals[c] - vals[c + 1];
            if gap_lo.min(gap_hi) < 1e-4 * lmax || vals[c] < 1e-6 * lmax {
                continue;
            }
            let want: Array1<f64> = vecs.column(c).mapv(|u| u * vals[c].sqrt());
            let got = beta.column(c);
            let s = if want.dot(&got) < 0.0 { -1.0 } else { 1.0 };
            let err = want.iter().zip(got.iter()).map(|(a, b)| (a - s * b).abs()).fold(0.0, f64::max);
            prop_assert!(err < 1e-6, "axis {}: {}", c, err);
        }
    }

    /// With every axis of the span kept, the projection is onto the span itself: the
    /// reconstruction error of each frame is its selection residual.
    #[test]
    fn all_nystrom_axes_reconstruct_the_span(n in 8usize..28, seed in 0u64..1000, sigma in 0.5f64..2.0) {
        let x = data(n, 2, seed);
        let k = gauss(sigma);
        let so = SelectOptions { n_basis: Some(n / 2), fraction: None, tol_max: Some(1e-6), ..Default::default() };
        let sel = select(x.view(), &k, &so).unwrap();
        let mb = sel.indices.len();
        let residuals = sel.residuals.clone();
        let model = GreedyKpca::from_selection(x.view(), k, sel, Basis::Nystrom, mb, EigenSolver::Dense).unwrap();
        prop_assume!(model.n_components() == mb);
        let e = model.feature_space_error(x.view(), None).unwrap();
        for i in 0..n {
            prop_assert!((e[i] - residuals[i]).abs() < 1e-8, "frame {}: {} vs {}", i, e[i], residuals[i]);
        }
    }
}

#[test]
fn from_parts_round_trip() {
    let x = data(50, 3, 8);
    for basis in [Basis::Subset, Basis::Nystrom] {
        let m = GreedyKpca::fit(x.view(), gauss(1.0), opts(4, basis, Some(15))).unwrap();
        let r = GreedyKpca::from_parts(
            *m.kernel(),
            m.basis_kind(),
            m.basis_x().to_owned(),
            m.alpha().to_owned(),
            m.eigenvalues().to_owned(),
            m.mean_coef().to_owned(),
            m.selection().cloned(),
        )
        .unwrap();
        assert_eq!(
            r.transform(x.view()).unwrap(),
            m.transform(x.view()).unwrap()
        );
        assert_eq!(
            r.gamma(x.view(), None).unwrap(),
            m.gamma(x.view(), None).unwrap()
        );
        assert_eq!(r.selection(), m.selection());
        let bad = GreedyKpca::from_parts(
            *m.kernel(),
            basis,
            m.basis_x().to_owned(),
            m.alpha().slice(ndarray::s![..3, ..]).to_owned(),
            m.eigenvalues().to_owned(),
            m.mean_coef().to_owned(),
            None,
        );
        assert!(matches!(
            bad,
            Err(GkpcaError::ShapeMismatch { what: "alpha", .. })
        ));
        let mut nan = m.alpha().to_owned();
        nan[[0, 0]] = f64::NAN;
        let bad = GreedyKpca::from_parts(
            *m.kernel(),
            basis,
            m.basis_x().to_owned(),
            nan,
            m.eigenvalues().to_owned(),
            m.mean_coef().to_owned(),
            None,
        );
        assert!(matches!(bad, Err(GkpcaError::Format(_))));
        let bad = GreedyKpca::from_parts(
            *m.kernel(),
            basis,
            m.basis_x().to_owned(),
            m.alpha().to_owned(),
            m.eigenvalues().to_owned(),
            Array1::zeros(3),
            None,
        );
        assert!(matches!(
            bad,
            Err(GkpcaError::ShapeMismatch {
                what: "mean_coef",
                ..
            })
        ));
    }
}

#[test]
fn deterministic_across_thread_counts() {
    // M > 128 exercises the tiled covariance; N > 2048 the row chunks of the selection.
    let x = data(2100, 2, 3);
    let xs = x.slice(ndarray::s![..300, ..]).to_owned();
    for (basis, xt, mb) in [
        (Basis::Nystrom, &x, 140),
        (Basis::Nystrom, &xs, 150),
        (Basis::Subset, &xs, 60),
    ] {
        let fit = |nt: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(nt)
                .build()
                .unwrap();
            pool.install(|| {
                let m = GreedyKpca::fit(xt.view(), gauss(0.3), opts(8, basis, Some(mb))).unwrap();
                let probe = xt.slice(ndarray::s![..100, ..]);
                let d = preimage::fixed_point::denoise(
                    &m,
                    probe,
                    &PreimageOptions::default().validate().unwrap(),
                    None,
                )
                .unwrap();
                (
                    m.alpha().to_owned(),
                    m.selection().unwrap().clone(),
                    d.poses,
                )
            })
        };
        let (a1, r1, p1) = fit(1);
        let (a2, r2, p2) = fit(2);
        assert_eq!(r1, r2);
        assert_eq!(a1, a2);
        assert_eq!(p1, p2);
    }
}

#[test]
fn bad_input_is_an_error() {
    let x = data(20, 2, 2);
    let k = gauss(1.0);
    let err = |o: GreedyOptions| GreedyKpca::fit(x.view(), k, o).unwrap_err();
    assert!(matches!(
        err(opts(0, Basis::Subset, Some(5))),
        GkpcaError::InvalidParameter {
            name: "n_components",
            ..
        }
    ));
    assert!(matches!(
        err(opts(6, Basis::Nystrom, Some(5))),
        GkpcaError::InvalidParameter {
            name: "n_components",
            ..
        }
    ));
    assert!(matches!(
        err(opts(2, Basis::Subset, Some(21))),
        GkpcaError::InvalidParameter {
            name: "n_basis",
            ..
        }
    ));
    assert!(matches!(
        Basis::parse("both"),
        Err(GkpcaError::InvalidParameter { name: "basis", .. })
    ));
    let mut bad = x.clone();
    bad[[0, 0]] = f64::NAN;
    assert!(GreedyKpca::fit(bad.view(), k, opts(2, Basis::Subset, Some(5))).is_err());
    let m = GreedyKpca::fit(x.view(), k, opts(2, Basis::Nystrom, Some(5))).unwrap();
    assert!(matches!(
        m.transform(data(3, 3, 1).view()),
        Err(GkpcaError::ShapeMismatch { .. })
    ));
    assert!(m.transform_k(x.view(), Some(3)).is_err());
    assert_eq!(m.transform_k(x.view(), Some(0)).unwrap().shape(), &[20, 0]);
    // No axes: every pose projects onto the (span-projected) mean.
    let g0 = m.gamma(x.view(), Some(0)).unwrap();
    assert!(g0.rows().into_iter().all(|r| r == m.mean_coef()));
    // A selection that does not belong to x.
    let sel = select(data(10, 2, 1).view(), &k, &SelectOptions::default()).unwrap();
    assert!(
        GreedyKpca::from_selection(x.view(), k, sel, Basis::Nystrom, 1, EigenSolver::Dense)
            .is_err()
    );
    // Nothing to select.
    let zeros = Array2::<f64>::zeros((5, 2));
    assert!(matches!(
        GreedyKpca::fit(
            zeros.view(),
            KernelSpec::Linear,
            opts(1, Basis::Subset, Some(2))
        ),
        Err(GkpcaError::Numerical { .. })
    ));
}

#[test]
fn expansion_runs_over_the_basis_only() {
    let x = data(80, 2, 5);
    for basis in [Basis::Subset, Basis::Nystrom] {
        let m = GreedyKpca::fit(x.view(), gauss(0.7), opts(3, basis, Some(12))).unwrap();
        assert_eq!(m.n_basis(), 12);
        assert_eq!(m.gamma(x.view(), None).unwrap().shape(), &[80, 12]);
        // The mean's expansion sums to one for the subset (uniform weights); γ of a projected
        // point reproduces β through the axes: β = Aᵀ K_B (γ - c).
        let kb = gram(&gauss(0.7), m.basis_x()).unwrap();
        let g = m.gamma(x.view(), None).unwrap();
        let beta = m.transform(x.view()).unwrap();
        let back = (&g - &m.mean_coef()).dot(&kb).dot(&m.alpha());
        assert!(max_abs(back.view(), beta.view()) < 1e-8, "{basis:?}");
    }
}
