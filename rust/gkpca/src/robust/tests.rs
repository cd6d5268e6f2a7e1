use super::*;
use crate::greedy::{GreedyKpca, GreedyOptions};
use crate::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, Pca};
use proptest::prelude::*;

/// A smooth 3-joint motion on a closed curve (9 values per frame), deterministic.
fn motion(n: usize, phase: f64) -> Array2<f64> {
    motion_at(n, phase, 15.0)
}

/// [`motion`] with `per_radian` frames per radian of its phase.
fn motion_at(n: usize, phase: f64, per_radian: f64) -> Array2<f64> {
    Array2::from_shape_fn((n, 9), |(i, j)| {
        let t = i as f64 / per_radian + phase;
        let g = (j / 3) as f64;
        match j % 3 {
            0 => (t + g).cos() * (1.0 + 0.2 * g),
            1 => (t + g).sin(),
            _ => 0.3 * (2.0 * t + g).cos(),
        }
    })
}

fn kpca(x: &Array2<f64>) -> KernelPca {
    let opts = KpcaOptions {
        n_components: 8,
        eigen_solver: EigenSolver::Dense,
    };
    KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap()
}

fn gap_error(out: &Completed, truth: &Array2<f64>) -> f64 {
    let mut s = 0.0;
    let mut c = 0;
    for ((t, j), &f) in out.filled.indexed_iter() {
        if f {
            s += (out.poses[[t, j]] - truth[[t, j]]).powi(2);
            c += 1;
        }
    }
    (s / c.max(1) as f64).sqrt()
}

fn with_gap(
    x: &Array2<f64>,
    frames: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
) -> Array2<f64> {
    let mut g = x.clone();
    for t in frames {
        for j in cols.clone() {
            g[[t, j]] = f64::NAN;
        }
    }
    g
}

/// The kernel fill's settings with the iteration cap `max_iter` and step tolerance `tol`.
pub(super) fn fill_opts(max_iter: usize, tol: f64) -> FillOptions {
    FillOptions {
        max_iter,
        tol,
        ..Default::default()
    }
}

#[test]
fn a_long_gap_is_filled_better_than_linear_interpolation() {
    let train = motion(400, 0.0);
    let test = motion(200, 0.37);
    let m = kpca(&train);
    let gappy = with_gap(&test, 60..110, 3..6);
    let f = KernelFill::kpca(&m, &fill_opts(300, 1e-9)).unwrap();
    let out = complete(&f, gappy.view(), &CompleteOptions::default()).unwrap();
    let lin = interpolate(gappy.view()).unwrap();
    let lin_out = Completed {
        poses: lin,
        ..out.clone()
    };
    let (e, el) = (gap_error(&out, &test), gap_error(&lin_out, &test));
    assert!(e < 0.25 * el, "model fill {e} against linear {el}");
}

#[test]
fn greedy_and_pca_models_fill_too_and_whole_frames_and_ends() {
    let train = motion(400, 0.0);
    let test = motion(150, 0.21);
    let g = GreedyKpca::fit(
        train.view(),
        KernelSpec::gaussian(1.0).unwrap(),
        GreedyOptions {
            n_components: 8,
            ..Default::default()
        },
    )
    .unwrap();
    // whole frames at the start, one joint at the end
    let mut gappy = with_gap(&test, 60..70, 0..9);
    gappy = with_gap(&gappy, 0..15, 0..3);
    gappy = with_gap(&gappy, 130..150, 6..9);
    let f = KernelFill::greedy(&g, &fill_opts(300, 1e-9)).unwrap();
    let out = complete(&f, gappy.view(), &CompleteOptions::default()).unwrap();
    assert!(out.poses.iter().all(|v| v.is_finite()));
    let lin = Completed {
        poses: interpolate(gappy.view()).unwrap(),
        ..out.clone()
    };
    let el = gap_error(&lin, &test);
    assert!(
        gap_error(&out, &test) < 0.5 * el,
        "{} {el}",
        gap_error(&out, &test)
    );
    let p = Pca::fit(train.view(), 6).unwrap();
    let pf = PcaFill::new(&p, None).unwrap();
    let out = complete(&pf, gappy.view(), &CompleteOptions::default()).unwrap();
    assert!(
        gap_error(&out, &test) < el,
        "{} {el}",
        gap_error(&out, &test)
    );
}

#[test]
fn windows_of_frames_are_filled() {
    let train = motion(300, 0.0);
    let test = motion(120, 0.5);
    let w = 3;
    let stacked = frames::stack(&train, w);
    let m = kpca(&stacked);
    let gappy = with_gap(&test, 40..80, 0..3);
    let f = KernelFill::kpca(&m, &fill_opts(300, 1e-9)).unwrap();
    let opts = CompleteOptions {
        window: w,
        ..Default::default()
    };
    let out = complete(&f, gappy.view(), &opts).unwrap();
    assert!(gap_error(&out, &test) < 0.15, "{}", gap_error(&out, &test));
    // a width unlike the model's is refused
    assert!(complete(&f, gappy.view(), &CompleteOptions::default()).is_err());
}

#[test]
fn spikes_are_flagged_and_replaced_and_clean_joints_are_not() {
    // slower than the gap tests' motion: the detector's window scale rises where the motion
    // bends more than the noise within its 7 frames, as fast synthetic motion does
    let train = motion_at(1000, 0.0, 40.0);
    let clean = motion_at(300, 0.3, 40.0);
    let noise = 0.01;
    // deterministic pseudo-noise
    let mut x = Array2::from_shape_fn(clean.dim(), |(i, j)| {
        clean[[i, j]] + noise * ((((i * 7919 + j * 104729) % 1000) as f64 / 500.0) - 1.0) * 1.7
    });
    let spikes = [(17usize, 1usize), (90, 0), (91, 0), (200, 2), (250, 1)];
    for &(t, g) in &spikes {
        for j in g * 3..g * 3 + 3 {
            x[[t, j]] += 10.0 * noise;
        }
    }
    let m = kpca(&train);
    let f = KernelFill::kpca(&m, &fill_opts(300, 1e-9)).unwrap();
    let opts = CompleteOptions {
        robust: Some(RobustOptions::new(vec![noise; 9])),
        ..Default::default()
    };
    let out = complete(&f, x.view(), &opts).unwrap();
    for &(t, g) in &spikes {
        assert!(
            out.outliers[[t, g * 3]],
            "spike at frame {t} joint {g} not flagged"
        );
        assert!((out.poses[[t, g * 3]] - clean[[t, g * 3]]).abs() < 3.0 * noise);
    }
    let n_flag = out.outliers.iter().filter(|&&o| o).count();

    assert_eq!(n_flag, spikes.len() * 3);
    // every observed value not flagged is returned unchanged
    for ((t, j), &o) in out.outliers.indexed_iter() {
        if !o {
            assert_eq!(out.poses[[t, j]].to_bits(), x[[t, j]].to_bits());
        }
    }
}

#[test]
fn bad_input_is_refused_with_a_clear_error() {
    let train = motion(100, 0.0);
    let m = kpca(&train);
    let f = KernelFill::kpca(&m, &fill_opts(100, 1e-9)).unwrap();
    let all_nan = Array2::from_elem((10, 9), f64::NAN);
    let e = complete(&f, all_nan.view(), &CompleteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("missing"), "{e}");
    let mut inf = motion(10, 0.0);
    inf[[3, 4]] = f64::INFINITY;
    let e = complete(&f, inf.view(), &CompleteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("row 3"), "{e}");
    let lin = KernelPca::fit(
        train.view(),
        KernelSpec::Linear,
        KpcaOptions {
            n_components: 3,
            eigen_solver: EigenSolver::Dense,
        },
    )
    .unwrap();
    assert!(KernelFill::kpca(&lin, &fill_opts(100, 1e-9)).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, rng_seed: proptest::test_runner::RngSeed::Fixed(14), ..ProptestConfig::default() })]

    /// Observed values are returned bit for bit; the output is finite; only NaN is filled;
    /// the result does not depend on the thread count.
    #[test]
    fn observed_values_are_kept_and_threads_do_not_matter(
        start in 0usize..150, len in 1usize..60, j0 in 0usize..3, phase in 0.0f64..3.0
    ) {
        let train = motion(200, 0.0);
        let m = kpca(&train);
        let test = motion(180, phase);
        let end = (start + len).min(180);
        let gappy = with_gap(&test, start..end, j0 * 3..j0 * 3 + 3);
        let f = KernelFill::kpca(&m, &fill_opts(200, 1e-9)).unwrap();
        let o = CompleteOptions::default();
        let a = crate::parallel::with_threads(Some(1), || complete(&f, gappy.view(), &o)).unwrap().unwrap();
        let b = crate::parallel::with_threads(Some(2), || complete(&f, gappy.view(), &o)).unwrap().unwrap();
        prop_assert!(a.poses.iter().zip(b.poses.iter()).all(|(p, q)| p.to_bits() == q.to_bits()));
        prop_assert!(a.poses.iter().all(|v| v.is_finite()));
        for ((t, j), &v) in gappy.indexed_iter() {
            prop_assert_eq!(a.filled[[t, j]], v.is_nan());
            if !v.is_nan() {
                prop_assert_eq!(a.poses[[t, j]].to_bits(), v.to_bits());
            }
        }
    }
}
