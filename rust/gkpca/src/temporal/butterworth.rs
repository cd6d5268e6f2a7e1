//! Zero-lag Butterworth low-pass filtering, as `scipy.signal.butter(order, cutoff, fs=fps,
//! output="sos")` followed by `scipy.signal.sosfiltfilt(sos, x, axis=0)`.
//!
//! The design follows scipy step by step: the analog prototype (`buttap`: no zeros, poles
//! `-exp(iπm/2N)`), the pre-warped low-pass transform (`lp2lp_zpk` at
//! `4 tan(π Wn / 2)`, `Wn = 2 cutoff / fps`), the bilinear transform (`bilinear_zpk`, fs = 2),
//! and scipy's `zpk2sos` with `pairing="nearest"` (poles nearest the unit circle in the last
//! section, each pole pair with its nearest zeros, an odd order padded with a pole and a zero
//! at the origin, the gain in the first section).
//!
//! The filtering is `sosfiltfilt` with its defaults: odd extension by
//! `padlen = 3 (2 n_sections + 1 - min(#b₂ = 0, #a₂ = 0))` samples at each end (9 for order
//! 2, so at least 10 frames are required), a forward pass started from the steady state
//! `sosfilt_zi(sos) · x[0]`, a backward pass started from `sosfilt_zi(sos) · y[last]`, and the
//! padding cut off again.

use std::f64::consts::PI;

use ndarray::{Array2, ArrayView2};

use super::padding::{check_fps, map_columns, odd_ext};
use crate::error::{GkpcaError, Result, invalid};

/// One second-order section `[b0, b1, b2, a0, a1, a2]` (a0 = 1), scipy's sos row.
pub type Sos = [f64; 6];

/// The highest filter order accepted.
pub const MAX_ORDER: usize = 16;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Cplx {
    re: f64,
    im: f64,
}

impl Cplx {
    fn new(re: f64, im: f64) -> Self {
        Cplx { re, im }
    }
    fn real(re: f64) -> Self {
        Cplx { re, im: 0.0 }
    }
    fn add(self, o: Cplx) -> Cplx {
        Cplx::new(self.re + o.re, self.im + o.im)
    }
    fn sub(self, o: Cplx) -> Cplx {
        Cplx::new(self.re - o.re, self.im - o.im)
    }
    fn mul(self, o: Cplx) -> Cplx {
        Cplx::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
    fn div(self, o: Cplx) -> Cplx {
        let d = o.re * o.re + o.im * o.im;
        Cplx::new(
            (self.re * o.re + self.im * o.im) / d,
            (self.im * o.re - self.re * o.im) / d,
        )
    }
    fn scale(self, s: f64) -> Cplx {
        Cplx::new(self.re * s, self.im * s)
    }
    fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
    fn is_real(self) -> bool {
        self.im == 0.0
    }
}

/// Checks the order and the cutoff against the Nyquist frequency.
fn check_design(order: usize, cutoff: f64, fps: f64) -> Result<()> {
    check_fps(fps)?;
    if order == 0 || order > MAX_ORDER {
        return Err(invalid(
            "order",
            format!("must be in [1, {MAX_ORDER}], got {order}"),
        ));
    }
    let nyquist = fps / 2.0;
    if !(cutoff.is_finite() && cutoff > 0.0) {
        return Err(invalid(
            "cutoff",
            format!("must be finite and > 0 (Hz), got {cutoff}"),
        ));
    }
    if cutoff >= nyquist {
        return Err(invalid(
            "cutoff",
            format!("must be below the Nyquist frequency fps/2 = {nyquist} Hz, got {cutoff} Hz"),
        ));
    }
    Ok(())
}

/// Index of the "worst" pole: the one closest to the unit circle (first on ties, as
/// `np.argmin`).
fn idx_worst(p: &[Cplx]) -> usize {
    let mut best = 0;
    let mut best_v = f64::INFINITY;
    for (i, z) in p.iter().enumerate() {
        let v = (1.0 - z.abs()).abs();
        if v < best_v {
            best_v = v;
            best = i;
        }
    }
    best
}

#[derive(Clone, Copy, PartialEq)]
enum Which {
    Real,
    Complex,
    Any,
}

/// Index in `fro` of the element nearest `to` among the real, complex or any ones
/// (`_nearest_real_complex_idx`; stable order on ties).
fn nearest_idx(fro: &[Cplx], to: Cplx, which: Which) -> Option<usize> {
    let mut order: Vec<usize> = (0..fro.len()).collect();
    order.sort_by(|&a, &b| fro[a].sub(to).abs().total_cmp(&fro[b].sub(to).abs()));
    order.into_iter().find(|&i| match which {
        Which::Any => true,
        Which::Real => fro[i].is_real(),
        Which::Complex => !fro[i].is_real(),
    })
}

/// Coefficients of the monic polynomial with the given roots (`np.poly`), real part.
fn poly(roots: &[Cplx]) -> Vec<f64> {
    let mut c = vec![Cplx::real(1.0)];
    for &r in roots {
        let mut next = vec![Cplx::real(0.0); c.len() + 1];
        for (i, &ci) in c.iter().enumerate() {
            next[i] = next[i].add(ci);
            next[i + 1] = next[i + 1].sub(ci.mul(r));
        }
        c = next;
    }
    c.into_iter().map(|v| v.re).collect()
}

/// `_single_zpksos(z, p, 1)`: one section from up to two zeros and poles.
fn single_sos(z: &[Cplx], p: &[Cplx]) -> Sos {
    let b = poly(z);
    let a = poly(p);
    let mut s = [0.0; 6];
    s[3 - b.len()..3].copy_from_slice(&b);
    s[6 - a.len()..6].copy_from_slice(&a);
    s
}

/// `_cplxreal`: the complex elements with positive imaginary part (one of each conjugate
/// pair) followed by the real ones, each sorted by real part.
fn cplxreal(z: &[Cplx]) -> Vec<Cplx> {
    let tol = 100.0 * f64::EPSILON;
    let mut z = z.to_vec();
    z.sort_by(|a, b| {
        a.re.total_cmp(&b.re)
            .then(a.im.abs().total_cmp(&b.im.abs()))
    });
    let is_real = |c: &Cplx| c.im.abs() <= tol * c.abs();
    let mut out: Vec<Cplx> = z
        .iter()
        .filter(|c| !is_real(c) && c.im > 0.0)
        .copied()
        .collect();
    out.extend(z.iter().filter(|c| is_real(c)).map(|c| Cplx::real(c.re)));
    out
}

/// scipy's `zpk2sos(z, p, k, pairing="nearest")` for a digital filter.
fn zpk2sos(z: &[Cplx], p: &[Cplx], k: f64) -> Result<Vec<Sos>> {
    let (mut z, mut p) = (z.to_vec(), p.to_vec());
    while p.len() < z.len() {
        p.push(Cplx::real(0.0));
    }
    while z.len() < p.len() {
        z.push(Cplx::real(0.0));
    }
    let n_sections = p.len().div_ceil(2);
    if !p.len().is_multiple_of(2) {
        p.push(Cplx::real(0.0));
        z.push(Cplx::real(0.0));
    }
    let mut z = cplxreal(&z);
    let mut p = cplxreal(&p);
    let fail = || GkpcaError::Numerical {
        stage: "Butterworth design (zpk2sos)",
        reason: "could not pair the poles and zeros".into(),
    };
    let mut sos = vec![[0.0; 6]; n_sections];
    for si in (0..n_sections).rev() {
        let p1 = p.remove(idx_worst(&p));
        let n_real_p = p.iter().filter(|c| c.is_real()).count();
        if p1.is_real() && n_real_p == 0 {
            // Last remaining real pole.
            let zi = nearest_idx(&z, p1, Which::Real).ok_or_else(fail)?;
            let z1 = z.remove(zi);
            sos[si] = single_sos(&[z1, Cplx::real(0.0)], &[p1, Cplx::real(0.0)]);
        } else if p.len() + 1 == z.len()
            && !p1.is_real()
            && n_real_p == 1
            && z.iter().filter(|c| c.is_real()).count() == 1
        {
            // One real pole and one real zero left: pair with a complex zero.
            let zi = nearest_idx(&z, p1, Which::Complex).ok_or_else(fail)?;
            let z1 = z.remove(zi);
            sos[si] = single_sos(
                &[z1, Cplx::new(z1.re, -z1.im)],
                &[p1, Cplx::new(p1.re, -p1.im)],
            );
        } else {
            let p2 = if p1.is_real() {
                let reals: Vec<usize> = (0..p.len()).filter(|&i| p[i].is_real()).collect();
                let sub: Vec<Cplx> = reals.iter().map(|&i| p[i]).collect();
                p.remove(reals[idx_worst(&sub)])
            } else {
                Cplx::new(p1.re, -p1.im)
            };
            if z.is_empty() {
                sos[si] = single_sos(&[], &[p1, p2]);
            } else {
                let zi = nearest_idx(&z, p1, Which::Any).ok_or_else(fail)?;
                let z1 = z.remove(zi);
                if !z1.is_real() {
                    sos[si] = single_sos(&[z1, Cplx::new(z1.re, -z1.im)], &[p1, p2]);
                } else if z.is_empty() {
                    sos[si] = single_sos(&[z1], &[p1, p2]);
                } else {
                    let zi = nearest_idx(&z, p1, Which::Real).ok_or_else(fail)?;
                    let z2 = z.remove(zi);
                    sos[si] = single_sos(&[z1, z2], &[p1, p2]);
                }
            }
        }
    }
    for v in sos[0][..3].iter_mut() {
        *v *= k;
    }
    Ok(sos)
}

/// The second-order sections of a digital Butterworth low-pass of `order` with the cutoff
/// `cutoff` Hz at `fps` samples per second: `scipy.signal.butter(order, cutoff, fs=fps,
/// output="sos")`.
///
/// # Example
/// ```
/// let sos = gkpca::temporal::butter_sos(2, 6.0, 120.0)?;
/// assert_eq!(sos.len(), 1);
/// // Unit gain at DC.
/// let s = sos[0];
/// assert!(((s[0] + s[1] + s[2]) / (s[3] + s[4] + s[5]) - 1.0).abs() < 1e-12);
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn butter_sos(order: usize, cutoff: f64, fps: f64) -> Result<Vec<Sos>> {
    check_design(order, cutoff, fps)?;
    let n = order as i64;
    let wn = 2.0 * cutoff / fps;
    // Pre-warping with scipy's fs = 2 convention.
    let warped = 4.0 * (PI * wn / 2.0).tan();
    // buttap: poles -exp(iπm/(2N)), m = -N+1, -N+3, ..., N-1 (m = 0 gives exactly -1).
    let poles: Vec<Cplx> = (0..n)
        .map(|i| {
            let m = -n + 1 + 2 * i;
            let theta = PI * m as f64 / (2 * n) as f64;
            Cplx::new(-theta.cos(), -theta.sin())
        })
        .collect();
    // lp2lp_zpk: scale by the warped frequency; the gain is wo^degree.
    let poles: Vec<Cplx> = poles.into_iter().map(|p| p.scale(warped)).collect();
    let k = warped.powi(order as i32);
    // bilinear_zpk with fs = 2 (fs2 = 4): zeros at -1 for the degree.
    let fs2 = Cplx::real(4.0);
    let pz: Vec<Cplx> = poles.iter().map(|&p| fs2.add(p).div(fs2.sub(p))).collect();
    let zz = vec![Cplx::real(-1.0); order];
    let prod = poles
        .iter()
        .fold(Cplx::real(1.0), |acc, &p| acc.mul(fs2.sub(p)));
    let kz = k * Cplx::real(1.0).div(prod).re;
    zpk2sos(&zz, &pz, kz)
}

/// `sosfilt_zi(sos)`: the steady-state initial conditions of every section for a unit step.
fn sosfilt_zi(sos: &[Sos]) -> Result<Vec<[f64; 2]>> {
    let mut scale = 1.0;
    let mut out = Vec::with_capacity(sos.len());
    for s in sos {
        let (b, a) = (&s[..3], &s[3..]);
        let b_in = [b[1] - a[1] * b[0], b[2] - a[2] * b[0]];
        let den = a[0] + a[1] + a[2];
        if den == 0.0 || !den.is_finite() {
            return Err(GkpcaError::Numerical {
                stage: "sosfilt_zi",
                reason: "a section has a pole at z = 1".into(),
            });
        }
        // Solve (I - Aᵀ) zi = B for the 2 × 2 companion matrix.
        let zi0 = (b_in[0] + b_in[1]) / den;
        let zi1 = b_in[1] - a[2] * zi0;
        out.push([scale * zi0, scale * zi1]);
        scale *= (b[0] + b[1] + b[2]) / den;
    }
    Ok(out)
}

/// The default padding of `sosfiltfilt`: `3 (2 n_sections + 1 - min(#b₂ = 0, #a₂ = 0))`.
///
/// # Example
/// ```
/// let sos = gkpca::temporal::butter_sos(2, 6.0, 120.0)?;
/// assert_eq!(gkpca::temporal::butterworth::padlen(&sos), 9);
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn padlen(sos: &[Sos]) -> usize {
    let bz = sos.iter().filter(|s| s[2] == 0.0).count();
    let az = sos.iter().filter(|s| s[5] == 0.0).count();
    3 * (2 * sos.len() + 1 - bz.min(az))
}

/// Runs the cascade over `x` in place (direct form II transposed, as scipy's `sosfilt`),
/// from the states `zi` (consumed).
fn sosfilt_inplace(sos: &[Sos], zi: &mut [[f64; 2]], x: &mut [f64]) {
    for v in x.iter_mut() {
        let mut cur = *v;
        for (s, z) in sos.iter().zip(zi.iter_mut()) {
            let new = s[0] * cur + z[0];
            z[0] = s[1] * cur - s[4] * new + z[1];
            z[1] = s[2] * cur - s[5] * new;
            cur = new;
        }
        *v = cur;
    }
}

/// Forward-backward filtering of one signal, `scipy.signal.sosfiltfilt(sos, x)` with the
/// default odd padding; `zi` from `sosfilt_zi`. Writes into `out` (same length as `x`).
pub(crate) fn sosfiltfilt_column(
    sos: &[Sos],
    zi: &[[f64; 2]],
    x: &[f64],
    out: &mut [f64],
) -> Result<()> {
    let edge = padlen(sos);
    if x.len() <= edge {
        return Err(invalid(
            "X",
            format!(
                "zero-lag filtering pads {edge} frames at each end (scipy's padlen) and needs \
                 more than {edge} frames, got {}",
                x.len()
            ),
        ));
    }
    let mut ext = odd_ext(x, edge)?;
    let x0 = ext[0];
    let mut state: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * x0, z[1] * x0]).collect();
    sosfilt_inplace(sos, &mut state, &mut ext);
    ext.reverse();
    let y0 = ext[0];
    let mut state: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * y0, z[1] * y0]).collect();
    sosfilt_inplace(sos, &mut state, &mut ext);
    ext.reverse();
    out.copy_from_slice(&ext[edge..edge + x.len()]);
    Ok(())
}

/// A prepared zero-lag filter: its sections and steady-state initial conditions.
#[derive(Clone, Debug)]
pub(crate) struct ZeroLag {
    pub(crate) sos: Vec<Sos>,
    zi: Vec<[f64; 2]>,
}

impl ZeroLag {
    pub(crate) fn new(order: usize, cutoff: f64, fps: f64) -> Result<Self> {
        let sos = butter_sos(order, cutoff, fps)?;
        let zi = sosfilt_zi(&sos)?;
        Ok(ZeroLag { sos, zi })
    }
    pub(crate) fn apply(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        sosfiltfilt_column(&self.sos, &self.zi, x, out)
    }
}

/// Applies given second-order sections forward and backward along the frames of `x`,
/// `scipy.signal.sosfiltfilt(sos, x, axis=0)` with its default padding.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// let sos = gkpca::temporal::butter_sos(4, 10.0, 100.0)?;
/// let x = Array2::from_elem((50, 3), 2.5);
/// let y = gkpca::temporal::butterworth::sosfiltfilt(x.view(), &sos)?;
/// assert!(y.iter().all(|v| (v - 2.5).abs() < 1e-12));
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn sosfiltfilt(x: ArrayView2<'_, f64>, sos: &[Sos]) -> Result<Array2<f64>> {
    if sos.is_empty() {
        return Err(GkpcaError::Empty {
            what: "sos",
            reason: "at least one second-order section is required".into(),
        });
    }
    if let Some(i) = sos
        .iter()
        .position(|s| s.iter().any(|v| !v.is_finite()) || s[3] != 1.0)
    {
        return Err(invalid(
            "sos",
            format!("section {i} must be finite with a0 = 1, got {:?}", sos[i]),
        ));
    }
    let zi = sosfilt_zi(sos)?;
    map_columns("X", x, |_, c, o| sosfiltfilt_column(sos, &zi, c, o))
}

/// Zero-lag Butterworth low-pass of every column of `x` (frames × dims): `order`, `cutoff`
/// in Hz, `fps` frames per second. Equal to `scipy.signal.sosfiltfilt(scipy.signal.butter(
/// order, cutoff, fs=fps, output="sos"), x, axis=0)`. The effective (forward-backward)
/// response is the Butterworth magnitude squared: -6 dB at the cutoff, no phase lag.
///
/// Errors: `order` outside `[1, 16]`, `cutoff` not in `(0, fps/2)`, `fps` not > 0, too few
/// frames for the padding (order 2: at least 10), an empty or non-finite `x`.
///
/// # Example
/// ```
/// use ndarray::Array2;
/// // A slow sine plus a fast one: the 6 Hz low-pass keeps the first, removes the second.
/// let fps = 120.0;
/// let x = Array2::from_shape_fn((600, 1), |(i, _)| {
///     let t = i as f64 / fps;
///     (std::f64::consts::TAU * 1.0 * t).sin() + 0.3 * (std::f64::consts::TAU * 30.0 * t).sin()
/// });
/// let y = gkpca::temporal::filtfilt(x.view(), fps, 6.0, 2)?;
/// let mid = 300;
/// let slow = (std::f64::consts::TAU * mid as f64 / fps).sin();
/// assert!((y[[mid, 0]] - slow).abs() < 0.02);
/// # Ok::<(), gkpca::GkpcaError>(())
/// ```
pub fn filtfilt(
    x: ArrayView2<'_, f64>,
    fps: f64,
    cutoff: f64,
    order: usize,
) -> Result<Array2<f64>> {
    let f = ZeroLag::new(order, cutoff, fps)?;
    map_columns("X", x, |_, c, o| f.apply(c, o))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order2_matches_closed_form() {
        // Order-2 digital Butterworth by the textbook bilinear formula with pre-warping.
        let (fc, fs) = (6.0, 120.0);
        let sos = butter_sos(2, fc, fs).unwrap();
        let c = 1.0 / (PI * fc / fs).tan();
        let r2 = 2f64.sqrt();
        let a0 = 1.0 + r2 * c + c * c;
        let b = [1.0 / a0, 2.0 / a0, 1.0 / a0];
        let a = [1.0, 2.0 * (1.0 - c * c) / a0, (1.0 - r2 * c + c * c) / a0];
        for i in 0..3 {
            assert!((sos[0][i] - b[i]).abs() < 1e-14, "{:?} vs {:?}", sos[0], b);
            assert!(
                (sos[0][3 + i] - a[i]).abs() < 1e-14,
                "{:?} vs {:?}",
                sos[0],
                a
            );
        }
    }

    #[test]
    fn every_order_has_unit_dc_gain() {
        for order in 1..=MAX_ORDER {
            let sos = butter_sos(order, 7.5, 120.0).unwrap();
            assert_eq!(sos.len(), order.div_ceil(2));
            let g: f64 = sos
                .iter()
                .map(|s| (s[0] + s[1] + s[2]) / (s[3] + s[4] + s[5]))
                .product();
            assert!((g - 1.0).abs() < 1e-9, "order {order}: gain {g}");
        }
    }

    #[test]
    fn bad_design_is_an_error() {
        assert!(butter_sos(2, 60.0, 120.0).is_err());
        assert!(butter_sos(2, 0.0, 120.0).is_err());
        assert!(butter_sos(0, 5.0, 120.0).is_err());
        assert!(butter_sos(2, 5.0, f64::NAN).is_err());
        let e = butter_sos(2, 70.0, 120.0).unwrap_err();
        assert!(e.to_string().contains("Nyquist"), "{e}");
    }

    #[test]
    fn too_few_frames_is_an_error() {
        let x = Array2::<f64>::zeros((9, 2));
        let e = filtfilt(x.view(), 120.0, 6.0, 2).unwrap_err();
        assert!(e.to_string().contains("more than 9 frames"), "{e}");
        let x = Array2::<f64>::zeros((10, 2));
        assert!(filtfilt(x.view(), 120.0, 6.0, 2).is_ok());
    }
}
