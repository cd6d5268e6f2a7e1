//! Fuzz targets for the engine's readers: model files ([`Model::from_bytes`], then a
//! de-noise of the loaded model) and `.npy` matrices ([`gkpca::npy::from_bytes`]), with
//! proptest (this environment has no nightly toolchain for cargo-fuzz).
//!
//! Inputs are arbitrary bytes and mutations of valid files (bit flips, byte overwrites,
//! truncation, insertion, deletion, duplication of a span, numbers in the JSON header replaced
//! by `nan`, `-1`, `1e308`, huge integers). The property: never a panic; a refused file is a
//! [`GkpcaError::Format`] (model) or a `GkpcaError` (npy).
//!
//! - `cargo test` replays a short deterministic corpus: a fixed seed, `PROPTEST_CASES` cases
//!   (default 64) per target.
//! - `make fuzz` runs the ignored `campaign` test: every target for `FUZZ_SECONDS` seconds
//!   (default 60) of random mutations, and prints per reader the cases, loads, clean errors,
//!   crashes (panics) and hangs (cases over 2 s).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

use gkpca::greedy::{GreedyKpca, GreedyOptions};
use gkpca::preimage::{LearnedOptions, LearnedPreimage};
use gkpca::{EigenSolver, GkpcaError, KernelPca, KernelSpec, KpcaOptions, Model, Pca};
use gkpca::{PreimageOptions, npy};
use ndarray::Array2;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn poses(n: usize, d: usize) -> Array2<f64> {
    Array2::from_shape_fn((n, d), |(i, j)| {
        let t = i as f64 / 7.0;
        (t * (j + 1) as f64).sin() + 0.01 * ((i * 31 + j * 7) % 13) as f64
    })
}

/// Valid model files of every kind (PCA, kernel PCA with and without a learned pre-image and a
/// window, greedy kernel PCA), and valid `.npy` files.
fn model_seeds() -> Vec<Vec<u8>> {
    let x = poses(40, 3);
    let opts = KpcaOptions {
        n_components: 4,
        eigen_solver: EigenSolver::Dense,
    };
    let g = KernelSpec::gaussian(1.0).unwrap();
    let pca = Model::pca(Pca::fit(x.view(), 2).unwrap());
    let kp = KernelPca::fit(x.view(), g, opts).unwrap();
    let learned =
        LearnedPreimage::fit(&kp, &LearnedOptions::default().validate().unwrap()).unwrap();
    let kpca = Model::kernel_pca(kp.clone(), &opts, &PreimageOptions::default());
    let mut with_learned = kpca.clone();
    with_learned.set_learned_preimage(Some(learned)).unwrap();
    let gopts = GreedyOptions {
        n_components: 3,
        ..Default::default()
    };
    let greedy = Model::greedy_kpca(
        GreedyKpca::fit(x.view(), g, gopts).unwrap(),
        &gopts,
        &PreimageOptions::default(),
    );
    let w = Array2::from_shape_fn((38, 9), |(i, j)| x[[i + j / 3, j % 3]]);
    let mut windowed = Model::pca(Pca::fit(w.view(), 2).unwrap());
    windowed.set_window(3).unwrap();
    [pca, kpca, with_learned, greedy, windowed]
        .iter()
        .map(|m| m.to_bytes().unwrap())
        .collect()
}

fn npy_seeds() -> Vec<Vec<u8>> {
    vec![
        npy::to_bytes(poses(5, 3).view()),
        npy::to_bytes(poses(1, 1).view()),
        npy::to_bytes(poses(3, 7).t()),
    ]
}

const NUMBERS: [&[u8]; 7] = [
    b"nan",
    b"-1",
    b"1e308",
    b"18446744073709551617",
    b"2305843009213693953",
    b"0",
    b"1e-320",
];

/// One mutation, from three random numbers.
fn mutate(blob: &mut Vec<u8>, op: u8, a: usize, b: usize) {
    let n = blob.len();
    match op % 7 {
        0 if n > 0 => blob[a % n] ^= 1 << (b % 8),
        1 if n > 0 => blob[a % n] = b as u8,
        2 => blob.truncate(a % (n + 1)),
        3 => {
            let at = a % (n + 1);
            blob.splice(at..at, std::iter::repeat_n(b as u8, 1 + b % 16));
        }
        4 if n > 0 => {
            let at = a % n;
            let end = (at + 1 + b % 64).min(n);
            blob.drain(at..end);
        }
        5 if n > 0 => {
            let at = a % n;
            let end = (at + 1 + b % 64).min(n);
            let span = blob[at..end].to_vec();
            blob.splice(end..end, span);
        }
        6 => {
            // a number in the text (the JSON header) replaced by a hostile one
            let digits: Vec<usize> = (0..n).filter(|&i| blob[i].is_ascii_digit()).collect();
            if let Some(&start) = digits.get(a % digits.len().max(1)) {
                let mut end = start;
                while end < n && (blob[end].is_ascii_digit() || blob[end] == b'.') {
                    end += 1;
                }
                blob.splice(start..end, NUMBERS[b % NUMBERS.len()].iter().copied());
            }
        }
        _ => {}
    }
}

#[derive(Debug, PartialEq)]
enum Outcome {
    Loaded,
    CleanError,
    WrongError(String),
}

fn check_model(blob: &[u8]) -> Outcome {
    match Model::from_bytes(blob) {
        Ok(m) => {
            let d = m.n_features().max(1);
            let x = poses(m.window().clamp(1, 64) + 1, d);
            // de-noising a loaded model may fail (settings it refuses), but never panics
            let _ = m.denoise(x.view());
            Outcome::Loaded
        }
        Err(GkpcaError::Format(_)) => Outcome::CleanError,
        Err(e) => Outcome::WrongError(format!("{e:?}")),
    }
}

fn check_npy(blob: &[u8]) -> Outcome {
    match npy::from_bytes(blob) {
        Ok(_) => Outcome::Loaded,
        Err(_) => Outcome::CleanError,
    }
}

fn config() -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(64);
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x6b70_6361),
        failure_persistence: None,
        ..Config::default()
    }
}

fn mutations() -> impl Strategy<Value = Vec<(u8, usize, usize)>> {
    prop::collection::vec((any::<u8>(), any::<usize>(), any::<usize>()), 1..6)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn mutated_model_files_never_panic(seed in 0usize..5, ops in mutations()) {
        let mut blob = model_seeds().swap_remove(seed);
        for (op, a, b) in ops {
            mutate(&mut blob, op, a, b);
        }
        let out = check_model(&blob);
        prop_assert!(!matches!(out, Outcome::WrongError(_)), "{out:?}");
    }

    #[test]
    fn arbitrary_bytes_are_not_model_files(mut blob in prop::collection::vec(any::<u8>(), 0..512),
                                           prefix in any::<bool>()) {
        if prefix {
            let mut v = b"GKPCAMDL\x02\0\0\0".to_vec();
            v.extend_from_slice(&(blob.len() as u64).to_le_bytes());
            v.append(&mut blob);
            blob = v;
        }
        prop_assert_eq!(check_model(&blob), Outcome::CleanError);
    }

    #[test]
    fn mutated_npy_files_never_panic(seed in 0usize..3, ops in mutations()) {
        let mut blob = npy_seeds().swap_remove(seed);
        for (op, a, b) in ops {
            mutate(&mut blob, op, a, b);
        }
        check_npy(&blob);
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_npy_reader(blob in prop::collection::vec(any::<u8>(), 0..512)) {
        check_npy(&blob);
    }
}

/// A small deterministic generator for the campaign (splitmix64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

fn campaign_one(name: &str, seeds: &[Vec<u8>], check: fn(&[u8]) -> Outcome, seconds: f64) {
    let mut rng = Rng(0x5eed ^ name.len() as u64);
    let (mut cases, mut loaded, mut clean, mut crashes, mut hangs, mut wrong) =
        (0u64, 0, 0, 0, 0, 0);
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let mut blob = seeds[rng.next() as usize % seeds.len()].clone();
        if rng.next().is_multiple_of(16) {
            blob = (0..rng.next() % 1024).map(|_| rng.next() as u8).collect();
        }
        for _ in 0..1 + rng.next() % 5 {
            let (op, a, b) = (rng.next() as u8, rng.next() as usize, rng.next() as usize);
            mutate(&mut blob, op, a, b);
        }
        let t = Instant::now();
        let r = catch_unwind(AssertUnwindSafe(|| check(&blob)));
        if t.elapsed() > Duration::from_secs(2) {
            hangs += 1;
        }
        cases += 1;
        match r {
            Ok(Outcome::Loaded) => loaded += 1,
            Ok(Outcome::CleanError) => clean += 1,
            Ok(Outcome::WrongError(e)) => {
                wrong += 1;
                eprintln!("{name}: wrong error kind {e}");
            }
            Err(_) => crashes += 1,
        }
    }
    println!(
        "FUZZ {name}: cases {cases}, valid {loaded}, clean errors {clean}, other errors {wrong}, \
         crashes {crashes}, hangs {hangs}"
    );
    assert_eq!((crashes, hangs, wrong), (0, 0, 0), "{name}");
}

/// `make fuzz`: random mutations for `FUZZ_SECONDS` per reader, with counts.
#[test]
#[ignore = "a fuzz campaign: run by make fuzz"]
fn campaign() {
    let seconds = std::env::var("FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    std::panic::set_hook(Box::new(|_| {}));
    campaign_one("engine model file", &model_seeds(), check_model, seconds);
    campaign_one("engine npy", &npy_seeds(), check_npy, seconds);
}
