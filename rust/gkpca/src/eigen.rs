//! Top-k eigenpairs of symmetric matrices with faer: a dense self-adjoint eigendecomposition,
//! a thick-restart block Krylov solver built on GEMM (the default when k is much smaller than
//! n), or faer's partial single-vector Krylov–Schur (Lanczos) solver. The iterative solvers
//! log their matrix-product counts at the `debug` level of the `log` crate.

mod block;

use faer::{
    Col, Mat, MatMut, MatRef, Par,
    diag::Diag,
    dyn_stack::{MemBuffer, MemStack, StackReq},
    linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch},
    matrix_free::LinOp,
    matrix_free::eigen::{
        PartialEigenParams, partial_self_adjoint_eigen, partial_self_adjoint_eigen_scratch,
    },
};
use ndarray::{Array1, Array2, ArrayView2};
use rayon::prelude::*;

use crate::error::{GkpcaError, Result, invalid};

/// Which eigensolver computes the top eigenpairs.
///
/// # Example
/// ```
/// use gkpca::EigenSolver;
/// assert_eq!(EigenSolver::Auto.resolve(5000, 32), EigenSolver::Block);
/// assert_eq!(EigenSolver::Auto.resolve(300, 32), EigenSolver::Dense);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EigenSolver {
    /// Dense for small matrices or many components, block Krylov otherwise.
    Auto,
    /// Full dense self-adjoint eigendecomposition, O(n³).
    Dense,
    /// faer's partial single-vector Krylov–Schur solver for the k largest eigenpairs; one
    /// matrix-vector product (a full pass over the matrix) per Krylov vector.
    Lanczos,
    /// Thick-restart block Krylov: products with blocks of 16–64 vectors as GEMMs, full
    /// reorthogonalisation, Rayleigh–Ritz; residuals at most 1e-10 of the largest eigenvalue.
    Block,
}

impl EigenSolver {
    /// The concrete solver `Auto` picks for an `n × n` matrix and `k` eigenpairs: block Krylov
    /// when `n > 600` and `10·k < n`, dense otherwise.
    pub fn resolve(self, n: usize, k: usize) -> EigenSolver {
        match self {
            EigenSolver::Auto if n > 600 && 10 * k < n => EigenSolver::Block,
            EigenSolver::Auto => EigenSolver::Dense,
            other => other,
        }
    }

    /// Parses "auto", "dense", "block" or "lanczos" (also "arpack").
    ///
    /// # Example
    /// ```
    /// assert!(gkpca::EigenSolver::parse("qr").is_err());
    /// ```
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(EigenSolver::Auto),
            "dense" => Ok(EigenSolver::Dense),
            "lanczos" | "arpack" => Ok(EigenSolver::Lanczos),
            "block" => Ok(EigenSolver::Block),
            other => Err(invalid(
                "eigen_solver",
                format!(
                    "unknown solver {other:?}; expected \"auto\", \"dense\", \"block\" or \"lanczos\""
                ),
            )),
        }
    }
}

/// The `k` largest eigenpairs of the symmetric matrix `a`, eigenvalues descending, eigenvectors
/// as the columns of the returned `n × k` matrix, each with its largest-magnitude entry positive
/// (a deterministic sign convention).
///
/// Block Krylov and Lanczos fall back to the dense solver when they do not converge on all `k`
/// pairs.
///
/// # Example
/// ```
/// use gkpca::{eigen::top_eigenpairs, EigenSolver};
/// use ndarray::array;
/// let a = array![[2.0, 0.0], [0.0, 1.0]];
/// let (vals, vecs) = top_eigenpairs(a.view(), 1, EigenSolver::Dense).unwrap();
/// assert!((vals[0] - 2.0).abs() < 1e-12);
/// assert!((vecs[[0, 0]] - 1.0).abs() < 1e-12);
/// ```
pub fn top_eigenpairs(
    a: ArrayView2<'_, f64>,
    k: usize,
    solver: EigenSolver,
) -> Result<(Array1<f64>, Array2<f64>)> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(GkpcaError::ShapeMismatch {
            what: "a",
            expected: "a square matrix".into(),
            got: format!("({}, {})", a.nrows(), a.ncols()),
        });
    }
    let k = k.min(n);
    if k == 0 {
        return Ok((Array1::zeros(0), Array2::zeros((n, 0))));
    }
    if solver.resolve(n, k) == EigenSolver::Dense {
        crate::memory::check(
            "a",
            &format!("the dense eigen-solve of a {n} x {n} matrix"),
            crate::memory::f64s(n, n, 2.0),
            "ask for fewer components or use a smaller matrix",
        )?;
    }
    let mut a = a.as_standard_layout();
    // max |a_ij| in one parallel pass (NaN propagates through `f64::max` only as "not
    // finite", so finiteness is checked on the same pass).
    let amax = a
        .as_slice()
        .expect("standard layout")
        .par_chunks(1 << 16)
        .map(|c| {
            c.iter().fold(0.0f64, |m, v| {
                if v.is_finite() {
                    m.max(v.abs())
                } else {
                    f64::INFINITY
                }
            })
        })
        .reduce(|| 0.0, f64::max);
    if !amax.is_finite() {
        return Err(GkpcaError::Numerical {
            stage: "eigendecomposition",
            reason: "the matrix holds non-finite values".into(),
        });
    }
    // Rescale by an exact power of two when the entries are far from 1, so that tiny
    // (subnormal) or huge entries do not stall the solver; eigenvalues are scaled back.
    let shift = if amax > 0.0 && !(1e-100..=1e100).contains(&amax) {
        -(amax.log2().floor() as i32)
    } else {
        0
    };
    if shift != 0 {
        a = a.mapv(|v| scale_pow2(v, shift)).into();
    }
    // Symmetric, so the row-major buffer read as column-major is the same matrix.
    let m = MatRef::from_column_major_slice(a.as_slice().expect("contiguous"), n, n);
    let (mut vals, mut vecs) = match solver.resolve(n, k) {
        EigenSolver::Lanczos => match lanczos(m, k) {
            Some(pair) => pair,
            None => dense(m, k)?,
        },
        EigenSolver::Block => match block::block_krylov(m, k) {
            Some(pair) => pair,
            None => dense(m, k)?,
        },
        _ => dense(m, k)?,
    };
    // Sort descending (Lanczos returns by magnitude).
    let mut order: Vec<usize> = (0..vals.len()).collect();
    order.sort_by(|&i, &j| vals[j].total_cmp(&vals[i]).then(i.cmp(&j)));
    vals = order.iter().map(|&i| scale_pow2(vals[i], -shift)).collect();
    vecs = Array2::from_shape_fn((n, k), |(r, c)| vecs[[r, order[c]]]);
    fix_signs(&mut vecs);
    Ok((vals, vecs))
}

/// `v · 2^e`, exact while the result is normal, for exponents beyond one `f64`'s range.
fn scale_pow2(mut v: f64, mut e: i32) -> f64 {
    while e != 0 {
        let step = e.clamp(-1000, 1000);
        v *= 2f64.powi(step);
        e -= step;
    }
    v
}

fn dense(m: MatRef<'_, f64>, k: usize) -> Result<(Array1<f64>, Array2<f64>)> {
    let n = m.nrows();
    let par = Par::Seq;
    let mut u = Mat::<f64>::zeros(n, n);
    let mut s = Diag::<f64>::zeros(n);
    let mut buf = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        par,
        Default::default(),
    ));
    self_adjoint_evd(
        m,
        s.as_mut(),
        Some(u.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|e| GkpcaError::Numerical {
        stage: "dense eigendecomposition",
        reason: format!("{e:?}"),
    })?;
    // Ascending order: the top k are the last k.
    let vals = Array1::from_shape_fn(k, |c| s[n - 1 - c]);
    let vecs = Array2::from_shape_fn((n, k), |(r, c)| u[(r, n - 1 - c)]);
    Ok((vals, vecs))
}

/// A symmetric matrix as a Krylov operator whose products run in parallel over fixed row
/// blocks (each block one sequential GEMM), so results do not depend on the thread count.
#[derive(Debug)]
struct BlockedSym<'a> {
    m: MatRef<'a, f64>,
    count: std::sync::atomic::AtomicUsize,
}

impl LinOp<f64> for BlockedSym<'_> {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        self.m.nrows()
    }
    fn ncols(&self) -> usize {
        self.m.ncols()
    }
    fn apply(
        &self,
        mut out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        _par: Par,
        _stack: &mut MemStack,
    ) {
        self.count
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        out.copy_from(block::mul_rows(self.m, rhs));
    }
    fn conj_apply(
        &self,
        out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        self.apply(out, rhs, par, stack)
    }
}

fn lanczos(m: MatRef<'_, f64>, k: usize) -> Option<(Array1<f64>, Array2<f64>)> {
    let n = m.nrows();
    let op = BlockedSym {
        m,
        count: Default::default(),
    };
    let par = Par::Seq;
    let params = PartialEigenParams {
        min_dim: (2 * k).max(32).min(n),
        max_dim: (4 * k).max(64).min(n),
        ..Default::default()
    };
    // A fixed, deterministic start vector that is not the constant vector (the null vector of
    // a centred kernel matrix).
    let mut rng = block::Stream::new();
    let v0 = Col::<f64>::from_fn(n, |_| rng.next());
    let norm = v0.norm_l2();
    let v0 = v0 * faer::Scale(1.0 / norm);
    let mut vecs = Mat::<f64>::zeros(n, k);
    let mut vals = vec![0.0; k];
    let mut buf = MemBuffer::new(partial_self_adjoint_eigen_scratch::<f64>(
        &m, k, par, params,
    ));
    let info = partial_self_adjoint_eigen(
        vecs.as_mut(),
        &mut vals,
        &op,
        v0.as_ref(),
        f64::EPSILON * 128.0,
        par,
        MemStack::new(&mut buf),
        params,
    );
    log::debug!(
        "lanczos: n={n} k={k} products={}",
        op.count.load(std::sync::atomic::Ordering::Relaxed)
    );
    if info.n_converged_eigen < k || vals.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let vals = Array1::from(vals);
    let vecs = Array2::from_shape_fn((n, k), |(r, c)| vecs[(r, c)]);
    Some((vals, vecs))
}

/// Flips each column so that its largest-magnitude entry (first on ties) is positive.
pub(crate) fn fix_signs(vecs: &mut Array2<f64>) {
    for mut col in vecs.columns_mut() {
        let mut best = 0.0f64;
        for &v in col.iter() {
            if v.abs() > best.abs() {
                best = v;
            }
        }
        if best < 0.0 {
            col.mapv_inplace(|v| -v);
        }
    }
}
