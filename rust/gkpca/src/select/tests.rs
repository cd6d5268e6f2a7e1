//! Properties of [`select`](super::select): the seed's equations against a dense oracle, the
//! stopping rules, the blocked path against the step-by-step one, thread-count independence.

use super::pivot::SplitMix64;
use super::*;
use crate::error::GkpcaError;
use crate::kernel::gram;
use ndarray::Array2;
use proptest::prelude::*;

const ALL: [Selection; 5] = [
    Selection::Greedy,
    Selection::Lookahead { steps: 2 },
    Selection::Lookahead { steps: 5 },
    Selection::RpCholesky,
    Selection::Uniform,
];

fn data(n: usize, d: usize, seed: u64) -> Array2<f64> {
    let mut rng = SplitMix64::new(seed);
    Array2::from_shape_fn((n, d), |_| 4.0 * rng.next_f64() - 2.0)
}

fn gauss(s: f64) -> KernelSpec {
    KernelSpec::gaussian(s).unwrap()
}

/// `L⁻¹ K_JX` (m × n) with `L` the dense Cholesky factor of K_J: column `i` is `y_i` with
/// `y_iᵀ y_k = k_J(x_i)ᵀ K_J⁻¹ k_J(x_k)`; an oracle independent of the incremental factor.
fn solved(k: &Array2<f64>, j: &[usize]) -> Array2<f64> {
    let m = j.len();
    let mut l = Array2::<f64>::zeros((m, m));
    for a in 0..m {
        for b in 0..=a {
            let mut v = k[[j[a], j[b]]];
            for c in 0..b {
                v -= l[[a, c]] * l[[b, c]];
            }
            l[[a, b]] = if a == b { v.sqrt() } else { v / l[[b, b]] };
        }
    }
    let mut y = Array2::<f64>::zeros((m, k.nrows()));
    for i in 0..k.nrows() {
        for a in 0..m {
            let mut v = k[[i, j[a]]];
            for c in 0..a {
                v -= l[[a, c]] * y[[c, i]];
            }
            y[[a, i]] = v / l[[a, a]];
        }
    }
    y
}

/// Residuals `K_ii - k_J(x_i)ᵀ K_J⁻¹ k_J(x_i)` of every frame (the seed's eq. 9 term by term).
fn exact_residuals(k: &Array2<f64>, j: &[usize]) -> Vec<f64> {
    let y = solved(k, j);
    (0..k.nrows())
        .map(|i| k[[i, i]] - y.column(i).iter().map(|v| v * v).sum::<f64>())
        .collect()
}

fn run(x: &Array2<f64>, k: &KernelSpec, opts: SelectOptions, chunk: usize) -> Selected {
    select_chunked(x.view(), k, &opts, chunk).unwrap()
}

fn opts(selection: Selection, n_basis: Option<usize>) -> SelectOptions {
    SelectOptions {
        selection,
        n_basis,
        fraction: None,
        tol_max: None,
        tol_mean: None,
        seed: 7,
        blocking: Blocking::Auto,
    }
}

fn off(o: SelectOptions) -> SelectOptions {
    SelectOptions {
        blocking: Blocking::Off,
        ..o
    }
}

fn check_invariants(x: &Array2<f64>, s: &Selected) {
    let n = x.nrows();
    let m = s.indices.len();
    assert_eq!(s.residual_mean.len(), m);
    assert_eq!(s.residual_max.len(), m);
    assert_eq!(s.factor.shape(), &[n, m]);
    let mut seen = vec![false; n];
    for &i in &s.indices {
        assert!(i < n, "index {i} out of range");
        assert!(!seen[i], "index {i} selected twice");
        seen[i] = true;
        assert_eq!(s.residuals[i], 0.0, "selected frame {i} keeps a residual");
    }
    assert!(s.residuals.iter().all(|&r| r >= 0.0));
    for t in 0..m {
        let (mean, max) = (s.residual_mean[t], s.residual_max[t]);
        let bound = (n - t - 1) as f64 / n as f64 * max;
        assert!(
            mean <= bound * (1.0 + 1e-12) + 1e-300,
            "step {t}: mean {mean} > bound {bound}"
        );
        assert!(mean >= -1e-12 && max >= -1e-12);
        if t > 0 {
            assert!(
                mean <= s.residual_mean[t - 1],
                "mean residual increased at step {t}"
            );
            assert!(
                max <= s.residual_max[t - 1],
                "max residual increased at step {t}"
            );
        }
    }
    // Lower-triangular in selection order, positive diagonal.
    for (a, &i) in s.indices.iter().enumerate() {
        assert!(s.factor[[i, a]] > 0.0);
        for b in a + 1..m {
            assert_eq!(s.factor[[i, b]], 0.0);
        }
    }
}

/// The body of `invariants_and_eq9`, also run on inputs that once failed.
fn eq9_case(
    n: usize,
    d: usize,
    seed: u64,
    sigma: f64,
    v: usize,
) -> std::result::Result<(), TestCaseError> {
    let x = data(n, d, seed);
    let k = gauss(sigma);
    let o = SelectOptions {
        tol_max: Some(1e-6),
        seed,
        ..opts(ALL[v], None)
    };
    let s = run(&x, &k, o, 5);
    check_invariants(&x, &s);
    let kk = gram(&k, x.view()).unwrap();
    // The oracle's own round-off grows like n·ε·λ_max/λ_min(K_J): K_J's conditioning, which
    // the smallest pivot (Schur complement) only bounds from one side (λ_min ≤ p_min). The
    // tolerance follows both; λ_min is computed to about m·ε·λ_max, its floor.
    let mut p_min = f64::INFINITY;
    for t in 0..s.indices.len() {
        p_min = p_min.min(s.factor[[s.indices[t], t]].powi(2));
        let j = &s.indices[..=t];
        let kj = kk.select(ndarray::Axis(0), j).select(ndarray::Axis(1), j);
        let (lam, _) =
            crate::eigen::top_eigenpairs(kj.view(), j.len(), crate::EigenSolver::Dense).unwrap();
        let lmax = lam[0].max(f64::MIN_POSITIVE);
        let lmin = lam[j.len() - 1].max(j.len() as f64 * f64::EPSILON * lmax);
        let tol = 1e-8 + 16.0 * n as f64 * f64::EPSILON * lmax / p_min.min(lmin);
        let r = exact_residuals(&kk, &s.indices[..=t]);
        let eps_ms = r.iter().sum::<f64>() / n as f64;
        prop_assert!(
            (eps_ms - s.residual_mean[t]).abs() <= tol,
            "step {}: eq. 9 gives {}, selection {} (tol {})",
            t,
            eps_ms,
            s.residual_mean[t],
            tol
        );
        if t + 1 == s.indices.len() {
            for (ri, si) in r.iter().zip(s.residuals.iter()) {
                prop_assert!((ri.max(0.0) - si).abs() <= tol);
            }
        }
    }
    // K(X, X_J) = G L_Jᵀ: the factor reproduces the selected kernel columns.
    let g = &s.factor;
    let lj = g.select(ndarray::Axis(0), &s.indices);
    let kxj = kk.select(ndarray::Axis(1), &s.indices);
    let diff = (&g.dot(&lj.t()) - &kxj)
        .mapv(f64::abs)
        .fold(0.0f64, |a, &b| a.max(b));
    prop_assert!(diff <= 1e-9, "|G L^T - K_XJ| = {}", diff);
    Ok(())
}

/// A fresh clone's run once failed here: K_J ill-conditioned (1-D data, wide kernel), so
/// the oracle itself is inexact; the tolerance follows K_J's conditioning.
#[test]
fn eq9_ill_conditioned_regression() {
    // With the old fixed 1e-8 tolerance, 1.5167 and most widths near it failed.
    for i in 0..200 {
        eq9_case(18, 1, 835, 1.5167 + i as f64 * 1e-6, 1).unwrap();
    }
    // A lookahead pivot just above the rank tolerance: λ_min(K_J) far below the pivots.
    eq9_case(23, 1, 196, 0.9689438145262088, 1).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5e1ec7), ..ProptestConfig::default() })]

    /// The seed's bound (eq. 10), monotone residuals, zero residual of selected frames,
    /// unique indices, and ε_MS equal to eq. 9 recomputed from K_J⁻¹ for every variant.
    #[test]
    fn invariants_and_eq9(n in 3usize..24, d in 1usize..4, seed in 0u64..1000,
                          sigma in 0.4f64..2.5, v in 0usize..5) {
        eq9_case(n, d, seed, sigma, v)?;
    }

    /// Greedy picks the frame of largest exact residual at every step (checked where the
    /// top two residuals are separated by more than round-off).
    #[test]
    fn greedy_picks_largest_exact_residual(n in 3usize..20, seed in 0u64..1000, sigma in 0.4f64..2.0) {
        let x = data(n, 2, seed);
        let k = gauss(sigma);
        let s = run(&x, &k, SelectOptions { tol_max: Some(1e-6), ..opts(Selection::Greedy, None) }, 4);
        let kk = gram(&k, x.view()).unwrap();
        for t in 0..s.indices.len() {
            let r = if t == 0 { (0..n).map(|i| kk[[i, i]]).collect() } else { exact_residuals(&kk, &s.indices[..t]) };
            let mut order: Vec<usize> = (0..n).filter(|i| !s.indices[..t].contains(i)).collect();
            order.sort_by(|&a, &b| r[b].total_cmp(&r[a]).then(a.cmp(&b)));
            if order.len() > 1 && r[order[0]] - r[order[1]] < 1e-9 {
                // Near tie: the pick must be one of the tied frames.
                prop_assert!(r[order[0]] - r[s.indices[t]] < 1e-9);
            } else {
                prop_assert_eq!(s.indices[t], order[0]);
            }
        }
    }

    /// Blocked greedy equals step-by-step greedy bit for bit (indices, factor, residuals,
    /// both curves, stop reason) for random data, block sizes and active-row counts (blocks
    /// ending on the threshold, on their size and on the count; ties handled by plain
    /// steps), chunk sizes, thread counts and residual tolerances (a mean tolerance that
    /// holds inside a block undoes the block's later steps).
    #[test]
    fn blocked_order_equals_plain_greedy(n in 5usize..160, d in 1usize..5, seed in 0u64..10_000,
                                         sigma in 0.2f64..3.0, active in 1usize..80,
                                         steps in 1usize..40, chunk in 1usize..70,
                                         threads in 1usize..4, m_frac in 0.05f64..1.0,
                                         tol in proptest::option::of(1e-4f64..0.3),
                                         tol_mean in proptest::option::of(1e-4f64..0.3),
                                         dup in 0usize..3) {
        let mut x = data(n, d, seed);
        if dup > 0 {
            // Duplicated and lattice-like frames: exact ties and exhausted spans.
            for i in 0..n / 3 {
                let src = x.row((i * 7) % n).to_owned();
                x.row_mut(n - 1 - i).assign(&src);
            }
            if dup == 2 {
                x.mapv_inplace(|v| v.round());
            }
        }
        let m = ((m_frac * n as f64).ceil() as usize).clamp(1, n);
        let o = SelectOptions { tol_max: tol, tol_mean, ..opts(Selection::Greedy, Some(m)) };
        let blocking = Blocking::Sizes { active, steps };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let k = gauss(sigma);
        let (a, b) = pool.install(|| {
            (
                select_chunked(x.view(), &k, &SelectOptions { blocking, ..o }, chunk).unwrap(),
                select_chunked(x.view(), &k, &SelectOptions { blocking: Blocking::Off, ..o }, chunk).unwrap(),
            )
        });
        prop_assert_eq!(&a.indices, &b.indices);
        prop_assert_eq!(&a.factor, &b.factor);
        prop_assert_eq!(&a.residuals, &b.residuals);
        prop_assert_eq!(&a.residual_max, &b.residual_max);
        prop_assert_eq!(&a.residual_mean, &b.residual_mean);
        prop_assert_eq!(a.stop, b.stop);
    }

    /// Stopping with n_basis = t yields the first t frames of the longer run, and each
    /// stopping rule is respected at the first step where it holds.
    #[test]
    fn stopping_rules(n in 4usize..20, seed in 0u64..500, v in 0usize..5, frac in 0.05f64..1.0,
                      tol in 1e-4f64..0.5) {
        let x = data(n, 2, seed);
        let k = gauss(1.0);
        let full = run(&x, &k, opts(ALL[v], None), 3);
        for t in 1..=full.indices.len() {
            let s = run(&x, &k, opts(ALL[v], Some(t)), 3);
            prop_assert_eq!(&s.indices[..], &full.indices[..t]);
            prop_assert_eq!(s.stop, StopReason::Count);
        }
        let f = run(&x, &k, SelectOptions { fraction: Some(frac), ..opts(ALL[v], None) }, 3);
        let want = ((frac * n as f64).round() as usize).clamp(1, n).min(full.indices.len());
        prop_assert_eq!(f.indices.len(), want);
        let a = run(&x, &k, SelectOptions { tol_max: Some(tol), ..opts(ALL[v], None) }, 3);
        let ta = full.residual_max.iter().position(|&m| m <= tol).map_or(full.indices.len(), |p| p + 1);
        prop_assert_eq!(a.indices.len(), ta);
        prop_assert!(a.stop == StopReason::TolMax || ta == full.indices.len());
        let b = run(&x, &k, SelectOptions { tol_mean: Some(tol), ..opts(ALL[v], None) }, 3);
        let tb = full.residual_mean.iter().position(|&m| m <= tol).map_or(full.indices.len(), |p| p + 1);
        prop_assert_eq!(b.indices.len(), tb);
        prop_assert!(b.stop == StopReason::TolMean || tb == full.indices.len());
    }
}

/// Well-separated frames: selecting all of them leaves zero residual everywhere.
#[test]
fn all_frames_of_full_rank_data() {
    let x = Array2::from_shape_fn((30, 2), |(i, j)| {
        if j == 0 {
            (i % 6) as f64
        } else {
            (i / 6) as f64
        }
    });
    for sel in ALL {
        let s = run(&x, &gauss(0.7), opts(sel, Some(30)), 4);
        check_invariants(&x, &s);
        assert_eq!(s.indices.len(), 30, "{sel:?}");
        assert_eq!(s.stop, StopReason::Count);
        assert!(*s.residual_max.last().unwrap() <= 1e-12);
        assert!(s.residuals.iter().all(|&r| r <= 1e-12));
    }
}

/// Bit-identical results on 1, 2 and 3 threads; greedy's indices and factor do not depend
/// on the row-chunk size either.
#[test]
fn thread_count_and_chunk_independence() {
    let x = data(90, 3, 11);
    let k = gauss(0.8);
    for sel in ALL {
        let o = opts(sel, Some(40));
        let runs: Vec<Selected> = [1, 2, 3]
            .iter()
            .map(|&nt| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(nt)
                    .build()
                    .unwrap();
                pool.install(|| run(&x, &k, o, 7))
            })
            .collect();
        for r in &runs[1..] {
            assert_eq!(r.indices, runs[0].indices, "{sel:?}");
            assert_eq!(r.factor, runs[0].factor);
            assert_eq!(r.residual_mean, runs[0].residual_mean);
            assert_eq!(r.residual_max, runs[0].residual_max);
            assert_eq!(r.residuals, runs[0].residuals);
        }
    }
    let a = run(&x, &k, opts(Selection::Greedy, Some(40)), 7);
    let b = run(&x, &k, opts(Selection::Greedy, Some(40)), CHUNK);
    assert_eq!(a.indices, b.indices);
    assert_eq!(a.factor, b.factor);
    assert_eq!(a.residual_max, b.residual_max);
    for (u, v) in a.residual_mean.iter().zip(&b.residual_mean) {
        assert!((u - v).abs() <= 1e-14);
    }
}

/// Blocked greedy equals step-by-step greedy bit for bit, on data with many exact and near
/// ties (a lattice, duplicates, 1e-9 jitter), for several widths, chunk sizes (row tails
/// of every length) and thread counts.
#[test]
fn blocked_greedy_equals_step_by_step() {
    let mut rng = SplitMix64::new(3);
    let mut rows = Vec::new();
    for i in 0..9 {
        for j in 0..9 {
            for k in 0..3 {
                rows.push([i as f64, j as f64, k as f64]);
            }
        }
    }
    for r in 0..60 {
        rows.push(rows[r]);
    }
    for r in 0..80 {
        let mut v = rows[r];
        v[0] += 1e-9 * (rng.next_f64() - 0.5);
        rows.push(v);
    }
    let n = rows.len();
    let x = Array2::from_shape_fn((n, 3), |(i, j)| rows[i][j]);
    for (sigma, m, chunk, threads) in [
        (1.5, 200, CHUNK, 2),
        (0.8, 300, 37, 3),
        (3.0, 150, 16, 1),
        (0.4, n, 100, 2),
    ] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let o = opts(Selection::Greedy, Some(m));
        let (a, b) = pool.install(|| {
            (
                select_chunked(x.view(), &gauss(sigma), &o, chunk).unwrap(),
                select_chunked(x.view(), &gauss(sigma), &off(o), chunk).unwrap(),
            )
        });
        assert_eq!(a.indices, b.indices, "sigma {sigma}");
        assert_eq!(a.factor, b.factor);
        assert_eq!(a.residuals, b.residuals);
        assert_eq!(a.residual_max, b.residual_max);
        assert_eq!(a.residual_mean, b.residual_mean);
        assert_eq!(a.stop, b.stop);
    }
    let o = opts(Selection::Greedy, Some(3));
    let a = select_chunked(x.view(), &KernelSpec::Linear, &o, 64).unwrap();
    let b = select_chunked(x.view(), &KernelSpec::Linear, &off(o), 64).unwrap();
    assert_eq!(a.indices, b.indices);
    assert_eq!(a.factor, b.factor);
}

#[test]
fn seeded_variants_reproduce_and_depend_on_the_seed() {
    let x = data(60, 2, 3);
    let k = gauss(0.5);
    for sel in [Selection::RpCholesky, Selection::Uniform] {
        let a = run(
            &x,
            &k,
            SelectOptions {
                seed: 1,
                ..opts(sel, Some(15))
            },
            8,
        );
        let b = run(
            &x,
            &k,
            SelectOptions {
                seed: 1,
                ..opts(sel, Some(15))
            },
            8,
        );
        let c = run(
            &x,
            &k,
            SelectOptions {
                seed: 2,
                ..opts(sel, Some(15))
            },
            8,
        );
        assert_eq!(a.indices, b.indices);
        assert_eq!(a.factor, b.factor);
        assert_ne!(a.indices, c.indices, "{sel:?} ignores the seed");
    }
}

/// Franc's score with a full lookahead (the lookahead subspace is the whole residual
/// space): score_j = Σ_k R_jk² / R_jj with R the dense residual kernel.
#[test]
fn full_lookahead_matches_dense_score() {
    let n = 14;
    let x = data(n, 2, 5);
    let k = gauss(0.6);
    let kk = gram(&k, x.view()).unwrap();
    let s = run(&x, &k, opts(Selection::Lookahead { steps: n }, Some(6)), 3);
    for t in 0..s.indices.len() {
        let j = &s.indices[..t];
        // R = K - K_XJ K_J⁻¹ K_JX via columns of the residual kernel.
        let r = residual_kernel(&kk, j);
        let mut best = (f64::NEG_INFINITY, usize::MAX);
        let mut scores = vec![f64::NEG_INFINITY; n];
        for a in (0..n).filter(|a| !j.contains(a)) {
            if r[[a, a]] <= 1e-12 {
                continue;
            }
            let sc = (0..n).map(|b| r[[a, b]] * r[[a, b]]).sum::<f64>() / r[[a, a]];
            scores[a] = sc;
            if sc > best.0 {
                best = (sc, a);
            }
        }
        let picked = s.indices[t];
        assert!(
            best.0 - scores[picked] <= 1e-9 * best.0.abs(),
            "step {t}: picked {picked}, best {best:?}"
        );
    }
}

/// The residual kernel `K - K_XJ K_J⁻¹ K_JX`.
fn residual_kernel(kk: &Array2<f64>, j: &[usize]) -> Array2<f64> {
    let y = solved(kk, j);
    kk - &y.t().dot(&y)
}

/// The first RPCholesky pivot follows the diagonal: with the linear kernel, P(i) ∝ |x_i|².
#[test]
fn rpcholesky_samples_in_proportion_to_residual() {
    let x = ndarray::array![[1.0], [2.0], [0.0], [3.0]];
    let trials = 4000;
    let mut counts = [0usize; 4];
    for seed in 0..trials {
        let o = SelectOptions {
            seed,
            ..opts(Selection::RpCholesky, Some(1))
        };
        counts[run(&x, &KernelSpec::Linear, o, 2).indices[0]] += 1;
    }
    let p = [1.0 / 14.0, 4.0 / 14.0, 0.0, 9.0 / 14.0];
    for i in 0..4 {
        let expect = p[i] * trials as f64;
        let sd = (trials as f64 * p[i] * (1.0 - p[i])).sqrt();
        assert!(
            (counts[i] as f64 - expect).abs() <= 5.0 * sd + 1e-9,
            "{counts:?}"
        );
    }
    assert_eq!(counts[2], 0);
}

#[test]
fn uniform_first_pick_is_uniform_and_duplicates_are_skipped() {
    let x = data(5, 1, 9);
    let mut counts = [0usize; 5];
    let trials = 5000;
    for seed in 0..trials {
        let o = SelectOptions {
            seed,
            ..opts(Selection::Uniform, Some(1))
        };
        counts[run(&x, &gauss(1.0), o, 2).indices[0]] += 1;
    }
    let sd = (trials as f64 * 0.2 * 0.8).sqrt();
    assert!(
        counts
            .iter()
            .all(|&c| (c as f64 - 1000.0).abs() <= 5.0 * sd),
        "{counts:?}"
    );
    // Identical frames span a single direction.
    let same = Array2::from_elem((6, 2), 0.5);
    for sel in ALL {
        let s = run(&same, &gauss(1.0), opts(sel, None), 2);
        assert_eq!(s.indices.len(), 1, "{sel:?}");
        assert_eq!(s.stop, StopReason::Exhausted);
        assert!(s.residuals.iter().all(|&r| r == 0.0));
    }
}

#[test]
fn zero_diagonal_selects_nothing() {
    let x = Array2::<f64>::zeros((4, 2));
    let s = run(&x, &KernelSpec::Linear, opts(Selection::Greedy, None), 2);
    assert!(s.indices.is_empty());
    assert_eq!(s.stop, StopReason::Exhausted);
    assert_eq!(s.factor.shape(), &[4, 0]);
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let x = data(10, 2, 1);
    let k = gauss(1.0);
    let cases: Vec<(SelectOptions, &str)> = vec![
        (
            SelectOptions {
                n_basis: Some(0),
                ..Default::default()
            },
            "n_basis",
        ),
        (
            SelectOptions {
                n_basis: Some(11),
                ..Default::default()
            },
            "n_basis",
        ),
        (
            SelectOptions {
                fraction: Some(0.0),
                ..Default::default()
            },
            "fraction",
        ),
        (
            SelectOptions {
                fraction: Some(1.01),
                ..Default::default()
            },
            "fraction",
        ),
        (
            SelectOptions {
                fraction: Some(f64::NAN),
                ..Default::default()
            },
            "fraction",
        ),
        (
            SelectOptions {
                tol_max: Some(-1e-3),
                ..Default::default()
            },
            "tol",
        ),
        (
            SelectOptions {
                tol_mean: Some(f64::NAN),
                ..Default::default()
            },
            "tol_mean",
        ),
        (
            SelectOptions {
                selection: Selection::Lookahead { steps: 1 },
                ..Default::default()
            },
            "lookahead",
        ),
    ];
    for (o, name) in cases {
        match select(x.view(), &k, &o) {
            Err(GkpcaError::InvalidParameter { name: got, .. }) => assert_eq!(got, name),
            other => panic!("{name}: expected an error, got {other:?}"),
        }
    }
    let mut bad = x.clone();
    bad[[3, 1]] = f64::INFINITY;
    assert!(matches!(
        select(bad.view(), &k, &SelectOptions::default()),
        Err(GkpcaError::NonFinite { row: 3, col: 1, .. })
    ));
    assert!(
        select(
            Array2::<f64>::zeros((0, 2)).view(),
            &k,
            &SelectOptions::default()
        )
        .is_err()
    );
    assert!(
        select(
            x.view(),
            &KernelSpec::Gaussian { sigma: -1.0 },
            &SelectOptions::default()
        )
        .is_err()
    );
    let huge = Array2::from_elem((3, 1), 1e200);
    let poly = KernelSpec::polynomial(3, 1.0, 1.0).unwrap();
    assert!(matches!(
        select(huge.view(), &poly, &SelectOptions::default()),
        Err(GkpcaError::Numerical { .. })
    ));
}

#[test]
fn splitmix_below_is_in_range() {
    let mut r = SplitMix64::new(0);
    for n in 1..50u64 {
        for _ in 0..20 {
            assert!(r.below(n) < n);
        }
    }
}
