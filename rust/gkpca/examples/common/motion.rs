//! Synthetic motion-like data shared by the examples and the benchmarks (not a target itself:
//! included with `#[path]`).

use ndarray::Array2;

/// Smooth motion-like data: `n` frames of `d` values from three latent phases, plus noise,
/// from a xorshift stream started at `state` (non-zero).
pub fn motion_from_state(n: usize, d: usize, state: u64) -> Array2<f64> {
    let mut s = state;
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
    x
}
