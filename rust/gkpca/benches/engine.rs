//! Criterion micro-benchmarks of the engine's hot paths: a kernel block, greedy selection steps
//! (blocked and step by step) and one fixed-point batch of the pre-image.
//!
//! `cargo bench -p gkpca --bench engine` (add `-- <filter>` to run a subset).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use gkpca::select::{Blocking, SelectOptions, select};
use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
use ndarray::Array2;
use std::hint::black_box;

#[path = "../examples/common/motion.rs"]
mod common;

/// Smooth motion-like data: `n` frames of `d` values, one stream per `seed`.
fn motion(n: usize, d: usize, seed: u64) -> Array2<f64> {
    common::motion_from_state(n, d, seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
}

fn kernel_block(c: &mut Criterion) {
    let x = motion(4840, 90, 1);
    let a = motion(256, 90, 2);
    let k = KernelSpec::gaussian(2.0).unwrap();
    let mut g = c.benchmark_group("kernel_block");
    g.throughput(Throughput::Elements((256 * 4840) as u64));
    g.bench_function("gaussian 256x4840 d=90", |b| {
        b.iter(|| gkpca::kernel::kernel_block(&k, black_box(a.view()), x.view()).unwrap())
    });
    g.finish();
}

fn selection(c: &mut Criterion) {
    let k = KernelSpec::gaussian(2.0).unwrap();
    let mut g = c.benchmark_group("select");
    g.sample_size(10);
    for (n, m) in [(20_000usize, 200usize)] {
        let x = motion(n, 90, 3);
        let o = SelectOptions {
            n_basis: Some(m),
            fraction: None,
            ..Default::default()
        };
        // Time per run of m steps; Throughput counts steps.
        g.throughput(Throughput::Elements(m as u64));
        for (name, blocking) in [("blocked", Blocking::Auto), ("step-by-step", Blocking::Off)] {
            let o = SelectOptions { blocking, ..o };
            g.bench_with_input(
                BenchmarkId::new(name, format!("N={n} M={m}")),
                &x,
                |b, x| b.iter(|| select(black_box(x.view()), &k, &o).unwrap()),
            );
        }
    }
    g.finish();
}

fn fixed_point(c: &mut Criterion) {
    let x = motion(1500, 90, 4);
    let k = KernelSpec::gaussian(2.0).unwrap();
    let opts = KpcaOptions {
        n_components: 32,
        eigen_solver: EigenSolver::Auto,
    };
    let model = KernelPca::fit(x.view(), k, opts).unwrap();
    let noisy = motion(64, 90, 5).mapv(|v| v * 0.9 + 0.05);
    let p = PreimageOptions::default().validate().unwrap();
    let mut g = c.benchmark_group("preimage");
    g.throughput(Throughput::Elements(64));
    g.bench_function("fixed point, 64 poses, 1500 training", |b| {
        b.iter(|| {
            gkpca::preimage::fixed_point::denoise(&model, black_box(noisy.view()), &p, None)
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, kernel_block, selection, fixed_point);
criterion_main!(benches);
