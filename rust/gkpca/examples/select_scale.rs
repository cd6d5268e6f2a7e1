//! Times blocked against step-by-step greedy selection on synthetic motion-like data and checks
//! that both select the same frames.
//!
//! `cargo run --release --example select_scale -- [N] [M] [d]`

use std::time::Instant;

use gkpca::KernelSpec;
use gkpca::select::{Blocking, SelectOptions, select};

#[path = "common/motion.rs"]
mod common;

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
    let x = common::motion_from_state(n, d, 0x1234_5678);
    let k = KernelSpec::gaussian(2.0).unwrap();
    let opts = SelectOptions {
        n_basis: Some(m),
        fraction: None,
        ..Default::default()
    };
    // One selection, with its wall and CPU seconds.
    let timed = |blocking: Blocking| {
        let t0 = Instant::now();
        let c0 = cpu_seconds();
        let sel = select(x.view(), &k, &SelectOptions { blocking, ..opts }).unwrap();
        (sel, t0.elapsed().as_secs_f64(), cpu_seconds() - c0)
    };
    let (a, ta, ca) = timed(Blocking::Auto);
    println!(
        "blocked: {ta:.3} s ({ca:.2} CPU s), {} frames, max residual {:.3e}",
        a.indices.len(),
        a.residual_max.last().unwrap()
    );
    if plain {
        let (b, tb, cb) = timed(Blocking::Off);
        println!(
            "step-by-step: {tb:.3} s ({cb:.2} CPU s); identical: {}",
            a.indices == b.indices && a.factor == b.factor && a.residuals == b.residuals
        );
    }
}
