//! Properties of the temporal filters and the noise estimator (`gkpca::temporal`,
//! `gkpca::noise`): constants pass, polynomials and lines are kept, thread counts do not
//! change a bit, bad input is an error. The scipy equivalence is checked from Python
//! (`tests/test_temporal.py`), where scipy is.

use gkpca::noise::estimate_noise;
use gkpca::parallel::with_threads;
use gkpca::temporal::{self, RtsOptions};
use gkpca::{GkpcaError, Result};
use ndarray::Array2;
use proptest::prelude::*;

type Filter = fn(&Array2<f64>) -> Result<Array2<f64>>;

fn filters() -> Vec<(&'static str, Filter)> {
    vec![
        ("butterworth", |x| {
            temporal::filtfilt(x.view(), 120.0, 8.0, 2)
        }),
        ("butterworth-4", |x| {
            temporal::filtfilt(x.view(), 30.0, 5.0, 4)
        }),
        ("savgol", |x| temporal::savgol(x.view(), 9, 3)),
        ("gaussian", |x| temporal::gaussian(x.view(), 2.5)),
        ("rts", |x| {
            let o = RtsOptions {
                noise_std: Some(vec![0.1]),
                process_std: Some(vec![3.0]),
                cutoff: None,
            };
            temporal::rts_smooth(x.view(), 120.0, &o)
        }),
        ("rts-default", |x| {
            temporal::rts_smooth(x.view(), 120.0, &RtsOptions::default())
        }),
    ]
}

/// A deterministic rough signal (a linear congruential walk plus sines).
fn rough(n: usize, d: usize, seed: u64) -> Array2<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut walk = vec![0.0; d];
    Array2::from_shape_fn((n, d), |(i, j)| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        walk[j] += u;
        walk[j] + (i as f64 / 9.0 + j as f64).sin()
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, rng_seed: proptest::test_runner::RngSeed::Fixed(0x7e3a), ..ProptestConfig::default() })]

    #[test]
    fn constant_signals_pass_unchanged(c in -1e3f64..1e3, n in 40usize..200, d in 1usize..4) {
        let x = Array2::from_elem((n, d), c);
        for (name, f) in filters() {
            let y = f(&x).unwrap();
            for v in y.iter() {
                prop_assert!((v - c).abs() <= 1e-10 * (1.0 + c.abs()), "{name}: {v} vs {c}");
            }
        }
    }

    #[test]
    fn savgol_keeps_lines_exactly_and_butterworth_away_from_the_ends(
        a in -50f64..50.0, b in -5f64..5.0,
    ) {
        let n = 900;
        let x = Array2::from_shape_fn((n, 1), |(i, _)| a + b * i as f64);
        let scale = 1.0 + a.abs() + n as f64 * b.abs();
        let s = temporal::savgol(x.view(), 11, 2).unwrap();
        prop_assert!((&s - &x).iter().all(|v| v.abs() < 1e-10 * scale));
        let y = temporal::filtfilt(x.view(), 120.0, 6.0, 2).unwrap();
        for i in 300..600 {
            prop_assert!((y[[i, 0]] - x[[i, 0]]).abs() < 1e-9 * scale);
        }
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count(seed in 0u64..1000) {
        let x = rough(200, 5, seed);
        for (name, f) in filters() {
            let one = with_threads(Some(1), || f(&x)).unwrap().unwrap();
            let three = with_threads(Some(3), || f(&x)).unwrap().unwrap();
            prop_assert_eq!(&one, &three, "{}", name);
        }
        let one = with_threads(Some(1), || estimate_noise(x.view(), 120.0)).unwrap().unwrap();
        let three = with_threads(Some(3), || estimate_noise(x.view(), 120.0)).unwrap().unwrap();
        prop_assert_eq!(one, three);
        let c1 = with_threads(Some(1), || temporal::winter_cutoff(x.view(), 120.0, 2));
        let c3 = with_threads(Some(3), || temporal::winter_cutoff(x.view(), 120.0, 2));
        prop_assert_eq!(c1.unwrap().unwrap(), c3.unwrap().unwrap());
    }

    #[test]
    fn noise_estimate_scales_with_the_motion(seed in 0u64..1000, k in 0.01f64..100.0) {
        let x = rough(150, 6, seed);
        let s = estimate_noise(x.view(), 30.0).unwrap();
        let sk = estimate_noise(x.mapv(|v| k * v + 3.0).view(), 30.0).unwrap();
        for (a, b) in s.iter().zip(sk.iter()) {
            prop_assert!((k * a - b).abs() <= 1e-9 * k * a.abs().max(1e-300));
        }
    }
}

#[test]
fn non_finite_input_is_an_error_naming_row_and_column() {
    let mut x = rough(60, 3, 1);
    x[[17, 2]] = f64::NAN;
    for (name, f) in filters() {
        let e = f(&x).unwrap_err();
        assert!(
            matches!(
                e,
                GkpcaError::NonFinite {
                    row: 17,
                    col: 2,
                    ..
                }
            ),
            "{name}: {e}"
        );
    }
    assert!(estimate_noise(x.view(), 120.0).is_err());
    assert!(temporal::winter_cutoff(x.view(), 120.0, 2).is_err());
}

#[test]
fn empty_input_is_an_error() {
    let x = Array2::<f64>::zeros((0, 3));
    for (_, f) in filters() {
        assert!(f(&x).is_err());
    }
    let x = Array2::<f64>::zeros((50, 0));
    for (_, f) in filters() {
        assert!(f(&x).is_err());
    }
}

#[test]
fn smoothing_lowers_white_noise() {
    let x = rough(600, 2, 7);
    let noisy_rough = x.clone();
    for (name, f) in filters() {
        let y = f(&noisy_rough).unwrap();
        let d2: f64 = y
            .rows()
            .into_iter()
            .zip(y.rows().into_iter().skip(1))
            .map(|(a, b)| (&b - &a).mapv(|v| v * v).sum())
            .sum();
        let x2: f64 = x
            .rows()
            .into_iter()
            .zip(x.rows().into_iter().skip(1))
            .map(|(a, b)| (&b - &a).mapv(|v| v * v).sum())
            .sum();
        assert!(d2 < 0.5 * x2, "{name}: frame-to-frame energy {d2} vs {x2}");
    }
}
