//! Symmetric positive definite solves with faer's Cholesky factorisation (`L Lᵀ`), for the
//! engine's regressions: the learned pre-image and the Wiener smoother.

use faer::{
    Mat, Par,
    dyn_stack::{MemBuffer, MemStack},
    linalg::cholesky::llt::{factor, solve},
};

/// Solves `a x = rhs` in place (`rhs` becomes `x`, one column per right-hand side) for a
/// symmetric positive definite `a`, which is overwritten by its factor; `false` when `a` is
/// not positive definite (then `rhs` is untouched). Sequential, so results do not depend on
/// the thread count.
///
/// # Example
/// ```
/// use faer::Mat;
/// let a = Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 4.0 } else { 1.0 });
/// let mut b = Mat::<f64>::from_fn(2, 1, |i, _| [5.0, 5.0][i]);
/// assert!(gkpca::spd::solve_in_place(a, &mut b));
/// assert!((b[(0, 0)] - 1.0).abs() < 1e-12 && (b[(1, 0)] - 1.0).abs() < 1e-12);
/// let not = Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 2.0 });
/// assert!(!gkpca::spd::solve_in_place(not, &mut b));
/// ```
pub fn solve_in_place(mut a: Mat<f64>, rhs: &mut Mat<f64>) -> bool {
    let (n, k) = (a.nrows(), rhs.ncols());
    let par = Par::Seq;
    let mut buf = MemBuffer::new(factor::cholesky_in_place_scratch::<f64>(
        n,
        par,
        Default::default(),
    ));
    let factored = factor::cholesky_in_place(
        a.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    );
    if factored.is_err() {
        return false;
    }
    let mut sbuf = MemBuffer::new(solve::solve_in_place_scratch::<f64>(n, k, par));
    solve::solve_in_place(a.as_ref(), rhs.as_mut(), par, MemStack::new(&mut sbuf));
    true
}
