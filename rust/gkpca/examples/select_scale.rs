//! Times blocked against step-by-step greedy selection on synthetic motion-like data and checks
//! that both select the same frames.
//!
//! `cargo run --release --example select_scale -- [N] [M] [d]`

use std::time::Instant;

use gkpca::KernelSpec;
use gkpca::select::{SelectOptions, select_blocking};
use ndarray::Array2;

/// User + system CPU seconds of this process so far (Linux), for timings on a busy machine.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let ticks: f64 = fields.get(11..13).map_or(0.0, |f| {
        f.iter().filter_map(|v| v.parse::<f64>().ok()).sum()
    });
    ticks / 100.0
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("a number"))
        .collect();
    let n = args.first().copied().unwrap_or(20_000);
    let m = args.get(1).copied().unwrap_or(1000);
    let d = args.get(2).copied().unwrap_or(90);
    let plain = std::env::var_os("PLAIN").is_some();
    let mut s = 0x1234_5678u64;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let w: Vec<f64> = (0..6 * d).map(|_| rnd() * 2.0 - 1.0).collect();
    let mut x = Array2::<f64>::zeros((n, d));
    for i in 0..n {
        let t = rnd() * std::f64::consts::TAU;
        let ph = [
            t.sin(),
            (2.0 * t).sin(),
            (3.0 * t).sin(),
            t.cos(),
            (2.0 * t).cos(),
            (3.0 * t).cos(),
        ];
        for j in 0..d {
            let v: f64 = (0..6).map(|k| ph[k] * w[k * d + j]).sum();
            x[[i, j]] = v.tanh() + 0.05 * (rnd() - 0.5);
        }
    }
    let k = KernelSpec::gaussian(2.0).unwrap();
    let opts = SelectOptions {
        n_basis: Some(m),
        fraction: None,
        ..Default::default()
    };
    let t0 = Instant::now();
    let c0 = cpu_seconds();
    let a = select_blocking(x.view(), &k, &opts, true).unwrap();
    let (ta, ca) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
    println!(
        "blocked: {ta:.3} s ({ca:.2} CPU s), {} frames, max residual {:.3e}",
        a.indices.len(),
        a.residual_max.last().unwrap()
    );
    if plain {
        let t0 = Instant::now();
        let c0 = cpu_seconds();
        let b = select_blocking(x.view(), &k, &opts, false).unwrap();
        let (tb, cb) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
        println!(
            "step-by-step: {tb:.3} s ({cb:.2} CPU s); identical: {}",
            a.indices == b.indices && a.factor == b.factor && a.residuals == b.residuals
        );
    }
}
