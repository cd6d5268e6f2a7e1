//! Properties of the engine: kernels, centring, eigenpairs, projections and the fixed point.

use gkpca::kernel::{gram, kernel_block};
use gkpca::{
    EigenSolver, Kernel, KernelPca, KernelSpec, KpcaOptions, Pca, PreimageOptions, Start, preimage,
};
use ndarray::{Array1, Array2, Axis};
use proptest::prelude::*;

fn matrix(max_n: usize, max_d: usize) -> impl Strategy<Value = Array2<f64>> {
    (2..=max_n, 1..=max_d).prop_flat_map(|(n, d)| {
        prop::collection::vec(-3.0f64..3.0, n * d)
            .prop_map(move |v| Array2::from_shape_vec((n, d), v).unwrap())
    })
}

fn kernels() -> impl Strategy<Value = KernelSpec> {
    prop_oneof![
        (0.3f64..5.0).prop_map(|s| KernelSpec::gaussian(s).unwrap()),
        Just(KernelSpec::Linear),
        (1u32..4, 0.1f64..2.0, 0.0f64..2.0)
            .prop_map(|(d, g, c)| KernelSpec::polynomial(d, g, c).unwrap()),
    ]
}

fn naive(k: &KernelSpec, x: &[f64], y: &[f64]) -> f64 {
    match *k {
        KernelSpec::Gaussian { sigma } => {
            let d2: f64 = x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
            (-d2 / (2.0 * sigma * sigma)).exp()
        }
        KernelSpec::Linear => x.iter().zip(y).map(|(a, b)| a * b).sum(),
        KernelSpec::Polynomial {
            degree,
            gamma,
            coef0,
        } => {
            let d: f64 = x.iter().zip(y).map(|(a, b)| a * b).sum();
            (gamma * d + coef0).powi(degree as i32)
        }
        _ => unreachable!(),
    }
}

/// Symmetric eigenvalues by the Jacobi method: an oracle independent of faer.
fn jacobi_eigenvalues(a: &Array2<f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut m = a.clone();
    for _ in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter(|(i, j)| i != j)
            .map(|(i, j)| m[[i, j]].powi(2))
            .sum();
        if off < 1e-22 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if m[[p, q]].abs() < 1e-300 {
                    continue;
                }
                let theta = (m[[q, q]] - m[[p, p]]) / (2.0 * m[[p, q]]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (mkp, mkq) = (m[[k, p]], m[[k, q]]);
                    m[[k, p]] = c * mkp - s * mkq;
                    m[[k, q]] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let (mpk, mqk) = (m[[p, k]], m[[q, k]]);
                    m[[p, k]] = c * mpk - s * mqk;
                    m[[q, k]] = s * mpk + c * mqk;
                }
            }
        }
    }
    let mut v: Vec<f64> = (0..n).map(|i| m[[i, i]]).collect();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(0xe6), ..ProptestConfig::default() })]

    #[test]
    fn block_agrees_with_naive_loops(a in matrix(12, 5), k in kernels(), seed in 0u64..1000) {
        let b = a.mapv(|v| v * 0.7 + (seed as f64) * 1e-3);
        let kb = kernel_block(&k, a.view(), b.view()).unwrap();
        for i in 0..a.nrows() {
            for j in 0..b.nrows() {
                let want = naive(&k, a.row(i).as_slice().unwrap(), b.row(j).as_slice().unwrap());
                prop_assert!((kb[[i, j]] - want).abs() <= 1e-10 * (1.0 + want.abs()), "{} vs {}", kb[[i, j]], want);
            }
        }
    }

    #[test]
    fn gram_is_symmetric_psd_with_unit_gaussian_diagonal(x in matrix(14, 4), k in kernels()) {
        let g = gram(&k, x.view()).unwrap();
        let n = x.nrows();
        for i in 0..n {
            for j in 0..n {
                prop_assert_eq!(g[[i, j]], g[[j, i]]);
            }
            if let KernelSpec::Gaussian { .. } = k {
                prop_assert_eq!(g[[i, i]], 1.0);
            }
        }
        let ev = jacobi_eigenvalues(&g);
        let scale = ev[0].abs().max(1.0);
        prop_assert!(*ev.last().unwrap() >= -1e-9 * scale * n as f64, "min eigenvalue {}", ev.last().unwrap());
    }

    #[test]
    fn gaussian_block_entries_in_unit_interval(x in matrix(10, 3), sigma in 0.05f64..10.0) {
        let k = KernelSpec::gaussian(sigma).unwrap();
        let kb = kernel_block(&k, x.view(), x.view()).unwrap();
        prop_assert!(kb.iter().all(|&v| (0.0..=1.0).contains(&v)));
    }

    #[test]
    fn eigenpairs_satisfy_kv_lambda_v(x in matrix(20, 3), sigma in 0.5f64..3.0) {
        let k = gram(&KernelSpec::gaussian(sigma).unwrap(), x.view()).unwrap();
        let n = k.nrows();
        let kk = n.min(5);
        let (vals, vecs) = gkpca::eigen::top_eigenpairs(k.view(), kk, EigenSolver::Dense).unwrap();
        let oracle = jacobi_eigenvalues(&k);
        for c in 0..kk {
            prop_assert!(c == 0 || vals[c] <= vals[c - 1]);
            prop_assert!((vals[c] - oracle[c]).abs() <= 1e-9 * oracle[0].max(1.0));
            let v = vecs.column(c);
            let kv = k.dot(&v);
            for r in 0..n {
                prop_assert!((kv[r] - vals[c] * v[r]).abs() <= 1e-9 * vals[0].max(1.0));
            }
            prop_assert!((v.dot(&v) - 1.0).abs() < 1e-10);
        }
    }

    #[test]
    fn centred_projection_matches_explicit_centring(x in matrix(12, 3), sigma in 0.5f64..3.0) {
        // Explicit H K H with H = I - 11ᵀ/N (only in the test) against the engine's β on training points.
        let n = x.nrows();
        let spec = KernelSpec::gaussian(sigma).unwrap();
        let k = gram(&spec, x.view()).unwrap();
        let h = Array2::<f64>::eye(n) - Array2::<f64>::from_elem((n, n), 1.0 / n as f64);
        let kc = h.dot(&k).dot(&h);
        let model = KernelPca::fit(x.view(), spec, KpcaOptions { n_components: n.min(3), eigen_solver: EigenSolver::Dense }).unwrap();
        let beta = model.transform(x.view()).unwrap();
        // β = K̃ α for training points.
        let want = kc.dot(&model.alpha());
        for (a, b) in beta.iter().zip(want.iter()) {
            prop_assert!((a - b).abs() <= 1e-8 * (1.0 + b.abs()));
        }
        // Unit-norm axes: αᵀ K̃ α = I.
        let g = model.alpha().t().dot(&kc).dot(&model.alpha());
        for i in 0..g.nrows() {
            for j in 0..g.ncols() {
                let want = if i == j { 1.0 } else { 0.0 };
                prop_assert!((g[[i, j]] - want).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn fixed_point_results_are_fixed_points(x in matrix(15, 3), sigma in 0.7f64..3.0) {
        let spec = KernelSpec::gaussian(sigma).unwrap();
        let n = x.nrows();
        let model = KernelPca::fit(x.view(), spec, KpcaOptions { n_components: n.min(4), eigen_solver: EigenSolver::Dense }).unwrap();
        let noisy = x.mapv(|v| v + 0.05);
        let opts = PreimageOptions { max_iter: 2000, tol: 1e-12, ..Default::default() };
        let out = preimage::fixed_point::denoise(&model, noisy.view(), &opts.validate().unwrap(), None).unwrap();
        let gamma = model.gamma(noisy.view(), None).unwrap();
        for i in 0..n {
            prop_assert!(out.poses.row(i).iter().all(|v| v.is_finite()));
            if !out.converged[i] || out.restarted[i] {
                continue;
            }
            let z = out.poses.row(i);
            let w: Array1<f64> = (0..n).map(|j| gamma[[i, j]] * spec.eval(z.as_slice().unwrap(), x.row(j).as_slice().unwrap())).collect();
            let den = w.sum();
            let next = w.dot(&x) / den;
            let step: f64 = next.iter().zip(z.iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
            prop_assert!(step < 1e-8, "step {}", step);
        }
    }

    #[test]
    fn pca_reconstructs_exact_low_rank_data(a in matrix(12, 2), d in 3usize..6) {
        let w = Array2::from_shape_fn((a.ncols(), d), |(i, j)| ((i * 3 + j) as f64).sin() + 0.5);
        let x = a.dot(&w);
        let k = a.ncols().min(x.nrows());
        let p = Pca::fit(x.view(), k).unwrap();
        let z = p.denoise(x.view()).unwrap();
        let scale = x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (u, v) in z.iter().zip(x.iter()) {
            prop_assert!((u - v).abs() <= 1e-8 * scale);
        }
    }
}

#[test]
fn iterative_solvers_agree_with_dense() {
    let n = 700;
    let x = Array2::from_shape_fn((n, 3), |(i, j)| {
        ((i * (j + 2)) as f64 * 0.013).sin() * (j + 1) as f64
    });
    let spec = KernelSpec::gaussian(0.8).unwrap();
    let fit = |s| {
        KernelPca::fit(
            x.view(),
            spec,
            KpcaOptions {
                n_components: 10,
                eigen_solver: s,
            },
        )
        .unwrap()
    };
    assert_eq!(EigenSolver::Auto.resolve(n, 10), EigenSolver::Block);
    let d = fit(EigenSolver::Dense);
    for solver in [EigenSolver::Lanczos, EigenSolver::Block] {
        let l = fit(solver);
        for (a, b) in d.eigenvalues().iter().zip(l.eigenvalues().iter()) {
            assert!((a - b).abs() <= 1e-8 * a.abs(), "{solver:?}: {a} vs {b}");
        }
        let (bd, bl) = (
            d.transform(x.view()).unwrap(),
            l.transform(x.view()).unwrap(),
        );
        let err = (&bd - &bl).mapv(f64::abs).fold(0.0f64, |m, &v| m.max(v));
        assert!(err < 1e-6, "{solver:?}: projection difference {err}");
    }
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let x = Array2::from_shape_fn((150, 4), |(i, j)| ((i * 7 + j * 13) as f64 * 0.05).cos());
    let noisy = x.mapv(|v| v * 1.01 + 0.02);
    let run = |t: usize| {
        gkpca::parallel::with_threads(Some(t), || {
            let spec = KernelSpec::gaussian(1.0).unwrap();
            let m = KernelPca::fit(
                x.view(),
                spec,
                KpcaOptions {
                    n_components: 8,
                    eigen_solver: EigenSolver::Auto,
                },
            )
            .unwrap();
            let d = preimage::fixed_point::denoise(
                &m,
                noisy.view(),
                &PreimageOptions::default().validate().unwrap(),
                None,
            )
            .unwrap();
            (m.alpha().to_owned(), d.poses, d.n_iter)
        })
        .unwrap()
    };
    let (a1, p1, i1) = run(1);
    let (a2, p2, i2) = run(2);
    let (a3, p3, i3) = run(3);
    assert_eq!(a1, a2);
    assert_eq!(a1, a3);
    assert_eq!(p1, p2);
    assert_eq!(p1, p3);
    assert_eq!(i1, i2);
    assert_eq!(i1, i3);
}

#[test]
fn linear_kernel_denoising_equals_pca() {
    let x = Array2::from_shape_fn((60, 5), |(i, j)| {
        ((i * (j + 1)) as f64 * 0.21).sin() * (5 - j) as f64
    });
    let noisy = x.mapv(|v| v + 0.03);
    let k = 3;
    let m = KernelPca::fit(
        x.view(),
        KernelSpec::Linear,
        KpcaOptions {
            n_components: k,
            eigen_solver: EigenSolver::Dense,
        },
    )
    .unwrap();
    let z = preimage::fixed_point::denoise(
        &m,
        noisy.view(),
        &PreimageOptions::default().validate().unwrap(),
        None,
    )
    .unwrap();
    let p = Pca::fit(x.view(), k)
        .unwrap()
        .denoise(noisy.view())
        .unwrap();
    let err = (&z.poses - &p)
        .mapv(f64::abs)
        .fold(0.0f64, |a, &b| a.max(b));
    assert!(err < 1e-8, "{err}");
}

#[test]
fn collapse_restarts_from_nearest_and_flags_when_hopeless() {
    // Two far-apart clusters and a query far from both: k(z, x_i) underflows to 0 everywhere.
    let x = Array2::from_shape_fn((10, 2), |(i, j)| {
        if i < 5 {
            (i + j) as f64 * 0.1
        } else {
            50.0 + (i * j) as f64 * 0.1
        }
    });
    let m = KernelPca::fit(
        x.view(),
        KernelSpec::gaussian(0.5).unwrap(),
        KpcaOptions {
            n_components: 3,
            eigen_solver: EigenSolver::Dense,
        },
    )
    .unwrap();
    let far = ndarray::array![[1000.0, -1000.0], [0.05, 0.1]];
    for init in [Start::Input, Start::Nearest] {
        let out = preimage::fixed_point::denoise(
            &m,
            far.view(),
            &PreimageOptions {
                init,
                ..Default::default()
            }
            .validate()
            .unwrap(),
            None,
        )
        .unwrap();
        assert!(out.poses.iter().all(|v| v.is_finite()), "{:?}", out.poses);
        if init == Start::Input {
            assert!(out.restarted[0], "the far pose must restart");
        }
        assert!(!out.flagged[1]);
        assert!(
            out.feature_distance
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0)
        );
    }
}

#[test]
fn feature_space_error_is_monotone_in_k() {
    let x = Array2::from_shape_fn((30, 3), |(i, j)| ((i * (j + 3)) as f64 * 0.17).sin());
    let m = KernelPca::fit(
        x.view(),
        KernelSpec::gaussian(1.0).unwrap(),
        KpcaOptions {
            n_components: 29,
            eigen_solver: EigenSolver::Dense,
        },
    )
    .unwrap();
    let q = x.mapv(|v| v + 0.1);
    let mut prev = f64::INFINITY;
    for k in 0..=m.n_components() {
        let e = m.feature_space_error(q.view(), Some(k)).unwrap().sum();
        assert!(e <= prev + 1e-10, "k={k}: {e} > {prev}");
        prev = e;
    }
    let train = m.feature_space_error(x.view(), None).unwrap();
    assert!(train.iter().all(|&v| v < 1e-6), "{train:?}");
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let spec = KernelSpec::gaussian(1.0).unwrap();
    let opts = KpcaOptions {
        n_components: 2,
        eigen_solver: EigenSolver::Auto,
    };
    let mut x = Array2::<f64>::zeros((4, 2));
    assert!(KernelPca::fit(Array2::<f64>::zeros((0, 2)).view(), spec, opts).is_err());
    assert!(KernelPca::fit(Array2::<f64>::zeros((3, 0)).view(), spec, opts).is_err());
    x[[2, 1]] = f64::NAN;
    let e = KernelPca::fit(x.view(), spec, opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("row 2, column 1"), "{e}");
    x[[2, 1]] = 0.5;
    assert!(
        KernelPca::fit(
            x.view(),
            spec,
            KpcaOptions {
                n_components: 5,
                ..opts
            }
        )
        .is_err()
    );
    assert!(
        KernelPca::fit(
            x.view(),
            spec,
            KpcaOptions {
                n_components: 0,
                ..opts
            }
        )
        .is_err()
    );
    assert!(KernelPca::fit(x.view(), KernelSpec::Gaussian { sigma: -1.0 }, opts).is_err());
    let m = KernelPca::fit(x.view(), spec, opts).unwrap();
    assert!(m.transform(Array2::<f64>::zeros((2, 3)).view()).is_err());
    let po = PreimageOptions {
        max_iter: 0,
        ..Default::default()
    };
    assert!(po.validate().is_err());
    let po = PreimageOptions {
        tol: f64::NAN,
        ..Default::default()
    };
    assert!(po.validate().is_err());
    let poly =
        KernelPca::fit(x.view(), KernelSpec::polynomial(2, 1.0, 1.0).unwrap(), opts).unwrap();
    assert!(
        preimage::fixed_point::denoise(
            &poly,
            x.view(),
            &PreimageOptions::default().validate().unwrap(),
            None
        )
        .is_err()
    );
    // Constant data: no positive eigenvalue, no panic; de-noising returns the constant.
    let c = Array2::<f64>::from_elem((5, 2), 3.0);
    let mc = KernelPca::fit(c.view(), spec, opts).unwrap();
    assert_eq!(mc.n_components(), 0);
    let z = preimage::fixed_point::denoise(
        &mc,
        c.mapv(|v| v + 0.1).view(),
        &PreimageOptions::default().validate().unwrap(),
        None,
    )
    .unwrap();
    assert!(
        z.poses.iter().all(|v| (v - 3.0).abs() < 1e-6),
        "{:?}",
        z.poses
    );
    let _ = x.sum_axis(Axis(0));
}

/// PCA of wide samples (N < d) takes the N × N Gram path; its axes and variances equal the
/// d × d covariance's, computed here independently.
#[test]
fn pca_of_wide_samples_matches_the_covariance_axes() {
    let (n, d) = (30, 50);
    let x = Array2::from_shape_fn((n, d), |(i, j)| {
        let t = i as f64 / 5.0;
        (t * (1.0 + j as f64 / 7.0)).sin() + 0.1 * ((i * 13 + j * 7) % 11) as f64
    });
    let k = 5;
    let p = gkpca::Pca::fit(x.view(), k).unwrap();
    let mean = x.mean_axis(ndarray::Axis(0)).unwrap();
    let xc = &x - &mean;
    let cov = xc.t().dot(&xc) / (n - 1) as f64;
    let (vals, vecs) =
        gkpca::eigen::top_eigenpairs(cov.view(), k, gkpca::EigenSolver::Dense).unwrap();
    assert_eq!(p.n_components(), k);
    for c in 0..k {
        let rel = (p.explained_variance()[c] - vals[c]).abs() / vals[0];
        assert!(rel < 1e-10, "variance {c}: {rel}");
        let dot = p.components().row(c).dot(&vecs.column(c));
        assert!((dot - 1.0).abs() < 1e-8, "axis {c}: cos {dot}");
    }
}

/// Degenerate fits are refused as input errors: constant data for PCA, one sample for kernel
/// PCA, widths whose square is not a normal number, data whose squared norms overflow.
#[test]
fn degenerate_fits_are_input_errors() {
    let opts = KpcaOptions {
        n_components: 1,
        eigen_solver: EigenSolver::Dense,
    };
    let g = KernelSpec::gaussian(1.0).unwrap();
    let one = ndarray::array![[1.0, 2.0, 3.0]];
    let e = KernelPca::fit(one.view(), g, opts).unwrap_err();
    assert!(
        e.is_input_error() && e.to_string().contains("no component"),
        "{e}"
    );
    let constant = Array2::from_elem((10, 4), 3.0);
    let e = gkpca::Pca::fit(constant.view(), 2).unwrap_err();
    assert!(
        e.is_input_error() && e.to_string().contains("no variance"),
        "{e}"
    );
    for s in [1e-300, 1e300] {
        assert!(KernelSpec::gaussian(s).unwrap_err().is_input_error());
    }
    let huge = Array2::from_shape_fn((6, 2), |(i, j)| (i + j) as f64 * 1e198);
    let e = KernelPca::fit(huge.view(), g, opts).unwrap_err();
    assert!(
        e.is_input_error() && e.to_string().contains("rescale"),
        "{e}"
    );
    let tiny = Array2::from_shape_fn((6, 2), |(i, j)| (i + j) as f64 * 1e-200);
    let e = KernelPca::fit(tiny.view(), g, opts).unwrap_err();
    assert!(e.is_input_error(), "{e}");
}
