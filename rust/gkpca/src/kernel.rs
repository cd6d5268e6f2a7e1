//! Kernel functions and kernel blocks.
//!
//! Every kernel here is a function of the dot product and the two squared norms, so a block
//! `K(A, B)` is one GEMM (`A·Bᵀ`, by faer) followed by an element-wise map. Row tiles of the
//! output are computed in parallel with rayon; each tile is computed sequentially, and the tile
//! partition does not depend on the thread count, so results are bit-identical for any number
//! of threads.

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use ndarray::{Array1, Array2, ArrayView2};
use rayon::prelude::*;

use crate::error::{Result, invalid};

/// Rows of the output computed together in one sequential GEMM.
pub(crate) const TILE: usize = 64;

/// A positive semi-definite kernel that depends on `x·y`, `|x|²` and `|y|²` only.
///
/// # Example
/// ```
/// use gkpca::{Kernel, KernelSpec};
/// let k = KernelSpec::gaussian(1.0).unwrap();
/// let v = k.eval(&[0.0, 0.0], &[1.0, 0.0]);
/// assert!((v - (-0.5f64).exp()).abs() < 1e-15);
/// ```
pub trait Kernel: Send + Sync {
    /// A short name ("gaussian", "linear", "polynomial").
    fn name(&self) -> &'static str;

    /// The kernel value from the dot product `dot = x·y` and the squared norms of `x` and `y`.
    fn eval_dot(&self, dot: f64, sq_x: f64, sq_y: f64) -> f64;

    /// Replaces each `dots[i] = x·y_i` by `k(x, y_i)` given `|x|²` and the `|y_i|²`; the same
    /// values as [`Kernel::eval_dot`] element by element (implementations may vectorise).
    ///
    /// # Example
    /// ```
    /// use gkpca::{Kernel, KernelSpec};
    /// let k = KernelSpec::gaussian(1.0).unwrap();
    /// let mut v = [0.0, 1.0];
    /// k.eval_dots(&mut v, 1.0, &[1.0, 1.0]);
    /// assert_eq!(v[1], 1.0);
    /// assert_eq!(v[0], k.eval_dot(0.0, 1.0, 1.0));
    /// ```
    fn eval_dots(&self, dots: &mut [f64], sq_x: f64, sq_y: &[f64]) {
        for (v, &sy) in dots.iter_mut().zip(sq_y) {
            *v = self.eval_dot(*v, sq_x, sy);
        }
    }

    /// `k(x, y)` for two vectors of equal length.
    fn eval(&self, x: &[f64], y: &[f64]) -> f64 {
        let dot = dot(x, y);
        self.eval_dot(dot, dot_self(x), dot_self(y))
    }

    /// `k(x, x)`.
    fn self_eval(&self, x: &[f64]) -> f64 {
        let s = dot_self(x);
        self.eval_dot(s, s, s)
    }
}

/// The kernels gkpca offers.
///
/// # Example
/// ```
/// use gkpca::{Kernel, KernelSpec};
/// let k = KernelSpec::polynomial(2, 1.0, 1.0).unwrap();
/// assert_eq!(k.eval(&[1.0], &[2.0]), 9.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum KernelSpec {
    /// `exp(-|x-y|² / (2σ²))` (the seed's eq. 5).
    Gaussian {
        /// Width σ > 0.
        sigma: f64,
    },
    /// `x·y`.
    Linear,
    /// `(γ x·y + c₀)^degree`.
    Polynomial {
        /// Degree ≥ 1.
        degree: u32,
        /// Scale γ > 0.
        gamma: f64,
        /// Offset c₀ ≥ 0.
        coef0: f64,
    },
}

impl KernelSpec {
    /// A Gaussian kernel of width `sigma`, in [`SIGMA_MIN`, `SIGMA_MAX`] (so that `2 sigma^2`
    /// is a normal, finite number).
    ///
    /// # Example
    /// ```
    /// assert!(gkpca::KernelSpec::gaussian(0.0).is_err());
    /// assert!(gkpca::KernelSpec::gaussian(1e-300).is_err()); // 2 sigma^2 underflows
    /// assert!(gkpca::KernelSpec::gaussian(1e300).is_err()); // 2 sigma^2 overflows
    /// ```
    pub fn gaussian(sigma: f64) -> Result<Self> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(invalid(
                "sigma",
                format!("must be finite and > 0, got {sigma}"),
            ));
        }
        if !(SIGMA_MIN..=SIGMA_MAX).contains(&sigma) {
            return Err(invalid(
                "sigma",
                format!(
                    "must be in [{SIGMA_MIN:e}, {SIGMA_MAX:e}] (2 sigma^2 must be a normal \
                     number), got {sigma:e}; rescale the data"
                ),
            ));
        }
        Ok(KernelSpec::Gaussian { sigma })
    }

    /// A polynomial kernel `(gamma x·y + coef0)^degree`.
    ///
    /// # Example
    /// ```
    /// assert!(gkpca::KernelSpec::polynomial(0, 1.0, 0.0).is_err());
    /// ```
    pub fn polynomial(degree: u32, gamma: f64, coef0: f64) -> Result<Self> {
        if degree < 1 {
            return Err(invalid("degree", "must be >= 1"));
        }
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(invalid(
                "gamma",
                format!("must be finite and > 0, got {gamma}"),
            ));
        }
        if !(coef0.is_finite() && coef0 >= 0.0) {
            return Err(invalid(
                "coef0",
                format!("must be finite and >= 0, got {coef0}"),
            ));
        }
        Ok(KernelSpec::Polynomial {
            degree,
            gamma,
            coef0,
        })
    }

    /// Builds a kernel from its name ("gaussian" or "rbf", "linear", "polynomial" or "poly") and
    /// parameters; parameters the kernel does not use are ignored.
    ///
    /// # Example
    /// ```
    /// use gkpca::KernelSpec;
    /// assert_eq!(KernelSpec::from_name("rbf", 2.0, 3, 1.0, 1.0).unwrap(), KernelSpec::Gaussian { sigma: 2.0 });
    /// assert!(KernelSpec::from_name("sigmoid", 1.0, 3, 1.0, 1.0).is_err());
    /// ```
    pub fn from_name(name: &str, sigma: f64, degree: u32, gamma: f64, coef0: f64) -> Result<Self> {
        match name {
            "gaussian" | "rbf" => KernelSpec::gaussian(sigma),
            "linear" => Ok(KernelSpec::Linear),
            "polynomial" | "poly" => KernelSpec::polynomial(degree, gamma, coef0),
            other => Err(invalid(
                "kernel",
                format!(
                    "unknown kernel {other:?}; expected \"gaussian\", \"linear\" or \"polynomial\""
                ),
            )),
        }
    }

    /// Re-checks the parameters of a spec built directly from its variant.
    ///
    /// # Example
    /// ```
    /// use gkpca::KernelSpec;
    /// assert!(KernelSpec::Gaussian { sigma: f64::NAN }.validated().is_err());
    /// ```
    pub fn validated(self) -> Result<Self> {
        match self {
            KernelSpec::Gaussian { sigma } => KernelSpec::gaussian(sigma),
            KernelSpec::Linear => Ok(self),
            KernelSpec::Polynomial {
                degree,
                gamma,
                coef0,
            } => KernelSpec::polynomial(degree, gamma, coef0),
        }
    }
}

impl Kernel for KernelSpec {
    fn name(&self) -> &'static str {
        match self {
            KernelSpec::Gaussian { .. } => "gaussian",
            KernelSpec::Linear => "linear",
            KernelSpec::Polynomial { .. } => "polynomial",
        }
    }

    #[inline]
    fn eval_dot(&self, dot: f64, sq_x: f64, sq_y: f64) -> f64 {
        match *self {
            KernelSpec::Gaussian { sigma } => {
                let d2 = (sq_x + sq_y - 2.0 * dot).max(0.0);
                crate::fastexp::exp_nonpos(d2 * gaussian_scale(sigma))
            }
            KernelSpec::Linear => dot,
            KernelSpec::Polynomial {
                degree,
                gamma,
                coef0,
            } => (gamma * dot + coef0).powi(degree as i32),
        }
    }

    #[inline]
    fn eval_dots(&self, dots: &mut [f64], sq_x: f64, sq_y: &[f64]) {
        // One loop per kernel, so that the Gaussian's loop (branch-free exp) vectorises.
        match *self {
            KernelSpec::Gaussian { sigma } => gaussian_map(dots, sq_x, sq_y, sigma),
            KernelSpec::Linear => {}
            _ => {
                for (v, &sy) in dots.iter_mut().zip(sq_y) {
                    *v = self.eval_dot(*v, sq_x, sy);
                }
            }
        }
    }
}

/// `-1 / (2σ²)`: the Gaussian's exponent is `d² · gaussian_scale(σ)` (a multiply, not a divide).
#[inline(always)]
fn gaussian_scale(sigma: f64) -> f64 {
    -1.0 / (2.0 * sigma * sigma)
}

/// `dots[i] ← exp(-max(|x|² + |y_i|² - 2 dots[i], 0) / (2σ²))`, element by element exactly as
/// [`Kernel::eval_dot`]; compiled for the widest SIMD the CPU offers (the same IEEE operations
/// in every path, the exponential's fused multiply-adds exactly rounded, so every path gives
/// the same bits).
fn gaussian_map(dots: &mut [f64], sq_x: f64, sq_y: &[f64], sigma: f64) {
    #[inline(always)]
    fn map(dots: &mut [f64], sq_x: f64, sq_y: &[f64], sigma: f64) {
        let scale = gaussian_scale(sigma);
        for (v, &sy) in dots.iter_mut().zip(sq_y) {
            let d2 = (sq_x + sy - 2.0 * *v).max(0.0);
            *v = crate::fastexp::exp_nonpos(d2 * scale);
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,fma")]
        fn map_avx512(dots: &mut [f64], sq_x: f64, sq_y: &[f64], sigma: f64) {
            map(dots, sq_x, sq_y, sigma)
        }
        #[target_feature(enable = "avx2,fma")]
        fn map_avx2(dots: &mut [f64], sq_x: f64, sq_y: &[f64], sigma: f64) {
            map(dots, sq_x, sq_y, sigma)
        }
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX-512F and FMA (checked just above).
            return unsafe { map_avx512(dots, sq_x, sq_y, sigma) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return unsafe { map_avx2(dots, sq_x, sq_y, sigma) };
        }
    }
    map(dots, sq_x, sq_y, sigma)
}

#[inline]
pub(crate) fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

#[inline]
pub(crate) fn dot_self(x: &[f64]) -> f64 {
    dot(x, x)
}

/// Squared Euclidean norm of every row.
///
/// # Example
/// ```
/// use ndarray::array;
/// let n = gkpca::kernel::row_sq_norms(array![[3.0, 4.0]].view());
/// assert_eq!(n[0], 25.0);
/// ```
pub fn row_sq_norms(x: ArrayView2<'_, f64>) -> Array1<f64> {
    x.rows().into_iter().map(|r| r.dot(&r)).collect()
}

/// A row-major matrix borrowed as a flat slice with its shape; the unit kernel code works on.
#[derive(Clone, Copy)]
pub(crate) struct Rows<'a> {
    pub data: &'a [f64],
    pub n: usize,
    pub d: usize,
    pub sq: &'a [f64],
}

impl<'a> Rows<'a> {
    pub fn mat(&self) -> MatRef<'a, f64> {
        MatRef::from_row_major_slice(self.data, self.n, self.d)
    }
    pub fn sub(&self, r0: usize, r1: usize) -> Rows<'a> {
        Rows {
            data: &self.data[r0 * self.d..r1 * self.d],
            n: r1 - r0,
            d: self.d,
            sq: &self.sq[r0..r1],
        }
    }
}

/// `out = K(a, b)` (row-major `a.n × b.n`), sequentially: one GEMM then the kernel map.
pub(crate) fn block_seq<K: Kernel + ?Sized>(kernel: &K, a: Rows<'_>, b: Rows<'_>, out: &mut [f64]) {
    debug_assert_eq!(out.len(), a.n * b.n);
    if a.n == 0 || b.n == 0 {
        return;
    }
    let dst = MatMut::from_row_major_slice_mut(out, a.n, b.n);
    matmul(
        dst,
        Accum::Replace,
        a.mat(),
        b.mat().transpose(),
        1.0,
        Par::Seq,
    );
    for (i, row) in out.chunks_exact_mut(b.n).enumerate() {
        kernel.eval_dots(row, a.sq[i], b.sq);
    }
}

/// `K(a, b)` in parallel over row tiles of the output.
pub(crate) fn block_par<K: Kernel + ?Sized>(kernel: &K, a: Rows<'_>, b: Rows<'_>) -> Array2<f64> {
    let mut out = vec![0.0; a.n * b.n];
    if b.n > 0 {
        out.par_chunks_mut(TILE * b.n)
            .enumerate()
            .for_each(|(t, chunk)| {
                let r0 = t * TILE;
                let r1 = r0 + chunk.len() / b.n;
                block_seq(kernel, a.sub(r0, r1), b, chunk);
            });
    }
    Array2::from_shape_vec((a.n, b.n), out).expect("shape matches buffer")
}

/// The kernel block `K(A, B)` with `K[i, j] = k(a_i, b_j)`, as GEMM work, in parallel.
///
/// Squared distances are clamped at 0 before the Gaussian's exponential.
///
/// # Example
/// ```
/// use gkpca::{kernel::kernel_block, KernelSpec};
/// use ndarray::array;
/// let a = array![[0.0, 0.0], [1.0, 1.0]];
/// let b = array![[0.0, 0.0]];
/// let k = kernel_block(&KernelSpec::Linear, a.view(), b.view()).unwrap();
/// assert_eq!(k.shape(), &[2, 1]);
/// ```
pub fn kernel_block<K: Kernel + ?Sized>(
    kernel: &K,
    a: ArrayView2<'_, f64>,
    b: ArrayView2<'_, f64>,
) -> Result<Array2<f64>> {
    crate::validate::check_matrix("a", a)?;
    crate::validate::check_features("b", b, a.ncols())?;
    let a = a.as_standard_layout();
    let b = b.as_standard_layout();
    let (sa, sb) = (row_sq_norms(a.view()), row_sq_norms(b.view()));
    Ok(block_par(
        kernel,
        rows(&a, sa.as_slice().expect("contiguous")),
        rows(&b, sb.as_slice().expect("contiguous")),
    ))
}

pub(crate) fn rows<'a, S: ndarray::Data<Elem = f64>>(
    x: &'a ndarray::ArrayBase<S, ndarray::Ix2>,
    sq: &'a [f64],
) -> Rows<'a> {
    Rows {
        data: x.as_slice().expect("standard layout"),
        n: x.nrows(),
        d: x.ncols(),
        sq,
    }
}

/// The symmetric kernel matrix `K(X, X)`.
///
/// Only the lower triangle is computed (tiles in parallel), then mirrored, so the result is
/// exactly symmetric; the diagonal is `k(x_i, x_i)` evaluated directly (exactly 1 for the
/// Gaussian).
///
/// # Example
/// ```
/// use gkpca::{kernel::gram, KernelSpec};
/// use ndarray::array;
/// let x = array![[0.0], [1.0], [3.0]];
/// let k = gram(&KernelSpec::gaussian(1.0).unwrap(), x.view()).unwrap();
/// assert_eq!(k[[0, 0]], 1.0);
/// assert_eq!(k[[0, 2]], k[[2, 0]]);
/// ```
pub fn gram<K: Kernel + ?Sized>(kernel: &K, x: ArrayView2<'_, f64>) -> Result<Array2<f64>> {
    crate::validate::check_matrix("x", x)?;
    let n = x.nrows();
    crate::memory::check(
        "x",
        &format!("the {n} x {n} kernel matrix and its tiles"),
        crate::memory::f64s(n, n, 1.5),
        "pass fewer rows",
    )?;
    let x = x.as_standard_layout();
    let sq = row_sq_norms(x.view());
    Ok(gram_rows(
        kernel,
        rows(&x, sq.as_slice().expect("contiguous")),
    ))
}

/// The smallest Gaussian width accepted (`2 sigma^2` stays a normal number).
pub const SIGMA_MIN: f64 = 1e-150;
/// The largest Gaussian width accepted (`2 sigma^2` stays finite).
pub const SIGMA_MAX: f64 = 1e150;

pub(crate) fn gram_rows<K: Kernel + ?Sized>(kernel: &K, x: Rows<'_>) -> Array2<f64> {
    let n = x.n;
    let n_tiles = n.div_ceil(TILE);
    let bounds = |t: usize| (t * TILE, ((t + 1) * TILE).min(n));
    // Phase 1: for every row tile, its lower part K[r0..r1, 0..r1] (one GEMM per tile).
    let lower: Vec<Vec<f64>> = (0..n_tiles)
        .into_par_iter()
        .map(|t| {
            let (r0, r1) = bounds(t);
            let mut tmp = vec![0.0; (r1 - r0) * r1];
            block_seq(kernel, x.sub(r0, r1), x.sub(0, r1), &mut tmp);
            tmp
        })
        .collect();
    // Phase 2: assemble each row tile from its own lower part and, above the diagonal, the
    // transposed blocks of the tiles below it; the diagonal is evaluated directly.
    let mut out = vec![0.0; n * n];
    out.par_chunks_mut(TILE * n)
        .enumerate()
        .for_each(|(t, chunk)| {
            let (r0, r1) = bounds(t);
            let own = &lower[t];
            for (i, row) in chunk.chunks_exact_mut(n).enumerate() {
                row[..r1].copy_from_slice(&own[i * r1..(i + 1) * r1]);
                let gi = r0 + i;
                row[gi] = kernel.self_eval(&x.data[gi * x.d..(gi + 1) * x.d]);
                for j in (gi + 1)..r1 {
                    row[j] = own[(j - r0) * r1 + gi];
                }
            }
            for (u, below) in lower.iter().enumerate().skip(t + 1) {
                let (c0, c1) = bounds(u);
                let w = c1; // row length of tile u's lower part
                for (i, row) in chunk.chunks_exact_mut(n).enumerate() {
                    let gi = r0 + i;
                    for j in c0..c1 {
                        row[j] = below[(j - c0) * w + gi];
                    }
                }
            }
        });
    Array2::from_shape_vec((n, n), out).expect("shape matches buffer")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vectorised Gaussian map gives the bits of `eval_dot`, element by element.
    #[test]
    fn gaussian_map_matches_eval_dot() {
        let k = KernelSpec::gaussian(0.9).unwrap();
        let n = 1037;
        let sq_y: Vec<f64> = (0..n).map(|i| (i % 29) as f64 * 0.37).collect();
        let dots: Vec<f64> = (0..n)
            .map(|i| ((i * 7919) % 1000) as f64 * 0.013 - 3.0)
            .collect();
        for sq_x in [0.0, 0.5, 4.0, 700.0] {
            let mut v = dots.clone();
            k.eval_dots(&mut v, sq_x, &sq_y);
            for i in 0..n {
                assert_eq!(v[i].to_bits(), k.eval_dot(dots[i], sq_x, sq_y[i]).to_bits());
            }
        }
    }
}
