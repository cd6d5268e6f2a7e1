//! Reduced-set selection: greedy (Franc & Hlavac 2003, the seed's eqs. 6-10), greedy with a
//! p-step lookahead (Franc's `greedyappx`), randomly pivoted Cholesky, and a uniform subset,
//! through one entry point, [`select`].
//!
//! Every variant builds the same object: an incremental pivoted Cholesky factor `G` (N × M,
//! column `t` belongs to the `t`-th selected frame) with `K ≈ G Gᵀ`, and the per-frame residuals
//! `d_i = k(x_i, x_i) - |G_i|² = |Φ(x_i) - PΦ(x_i)|²`, the squared feature-space distance of
//! frame `i` to the span of the selected images. The N × N kernel matrix is never formed:
//! memory is `O(N·M)`, time `O(N·M·(d + M))`. Indices, factor and residual curves are
//! bit-identical for any number of threads.
//!
//! A frame is *selectable* while it is not selected and its residual exceeds
//! [`RANK_RTOL`]` · max_i k(x_i, x_i)`; when no frame is selectable the span is exhausted and
//! selection stops (this guards the division by `√d_p`).
//!
//! The parts, one responsibility each:
//! - `options`: [`Selection`], [`SelectOptions`] and [`Blocking`], checked once into a
//!   [`ValidSelectOptions`];
//! - `stop`: [`StopReason`] and the stopping rules, applied after every step by every path;
//! - `plain`: the factor's state and one step over all rows (shared by every path);
//! - `pivot`: the rules that choose each step's frame, and the step-by-step loop;
//! - `blocked`: greedy in blocks of steps (the default for [`Selection::Greedy`]; the same
//!   bits, faster), with its register-tiled catch-up kernels in `fill`;
//! - [`shard`]: the per-row half of a greedy step for rows held by several processes.

use ndarray::{Array1, Array2, ArrayView2, ShapeBuilder};

use crate::error::Result;
use crate::kernel::{self, KernelSpec};
use crate::validate::check_matrix;

mod blocked;
mod fill;
mod options;
mod pivot;
mod plain;
pub mod shard;
mod stop;
#[cfg(test)]
mod tests;

pub use options::{Blocking, SelectOptions, Selection, ValidSelectOptions};
pub use stop::StopReason;

/// Relative residual below which a frame counts as already in the span of the selected images.
pub const RANK_RTOL: f64 = 1e-12;

/// Rows processed together, sequentially, by one task.
pub(crate) const CHUNK: usize = 2048;

/// The result of [`select`].
#[derive(Debug, Clone)]
pub struct Selected {
    /// Selected frame indices, in selection order.
    pub indices: Vec<usize>,
    /// Mean residual ε_MS after each step (`indices.len()` values).
    pub residual_mean: Vec<f64>,
    /// Largest residual after each step.
    pub residual_max: Vec<f64>,
    /// The final residual `|Φ(x_i) - PΦ(x_i)|²` of every frame (0 for selected frames).
    pub residuals: Array1<f64>,
    /// The pivoted Cholesky factor `G`, N × M in column-major layout, `G Gᵀ ≈ K`; its rows at
    /// `indices` form the lower-triangular Cholesky factor of `K_J` (exact zeros above the
    /// diagonal).
    pub factor: Array2<f64>,
    /// Why selection stopped.
    pub stop: StopReason,
}

/// Selects a reduced set of the rows of `x` (N frames × d values) whose feature-space span
/// represents all frames.
///
/// # Errors
/// Empty or non-finite `x`, invalid kernel or options (see [`SelectOptions::validate`]),
/// kernel values that overflow, or a factor that does not fit in memory.
///
/// # Example
/// ```
/// use gkpca::select::{select, SelectOptions};
/// use gkpca::KernelSpec;
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((50, 2), |(i, j)| ((i * (j + 3)) % 7) as f64 / 3.0);
/// let opts = SelectOptions { n_basis: Some(10), ..Default::default() };
/// let s = select(x.view(), &KernelSpec::gaussian(1.0).unwrap(), &opts).unwrap();
/// assert_eq!(s.indices[0], 0); // all residuals start at 1: the lowest index wins
/// assert!(s.residual_mean.windows(2).all(|w| w[1] <= w[0]));
/// assert_eq!(s.factor.shape(), &[50, s.indices.len()]);
/// ```
pub fn select(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
) -> Result<Selected> {
    select_chunked(x, kernel, opts, CHUNK)
}

/// [`select`] with an explicit row-chunk size (tests use small chunks to exercise the
/// parallel partition; the mean-residual curve's sums follow the chunks).
fn select_chunked(
    x: ArrayView2<'_, f64>,
    kernel: &KernelSpec,
    opts: &SelectOptions,
    chunk: usize,
) -> Result<Selected> {
    check_matrix("x", x)?;
    let kernel = kernel.validated()?;
    let n = x.nrows();
    let opts = opts.validate(n)?;
    let rules = stop::Rules::new(&opts, n);
    let x = x.as_standard_layout();
    let sq = kernel::row_sq_norms(x.view());
    let prob = plain::Problem {
        kern: &kernel,
        x: kernel::rows(&x, sq.as_slice().expect("contiguous")),
        chunk: chunk.max(1),
    };
    let mut st = plain::State::new(&prob, rules.count)?;
    let mut out = Selected {
        indices: Vec::with_capacity(rules.count),
        residual_mean: Vec::with_capacity(rules.count),
        residual_max: Vec::with_capacity(rules.count),
        residuals: Array1::zeros(0),
        factor: Array2::zeros((0, 0)),
        stop: StopReason::Exhausted,
    };
    match (opts.selection, opts.blocking) {
        (Selection::Greedy, Blocking::Auto) => {
            let sizes = blocked::Sizes::auto(n, rules.count);
            blocked::greedy(&prob, &mut st, &rules, sizes, &mut out);
        }
        (Selection::Greedy, Blocking::Sizes { active, steps }) => {
            let sizes = blocked::Sizes { active, steps };
            blocked::greedy(&prob, &mut st, &rules, sizes, &mut out);
        }
        (selection, _) => {
            let mut pivots = pivot::Pivots::new(selection, n, opts.seed);
            pivot::run(&prob, &mut st, &mut pivots, &rules, &mut out);
        }
    }
    let m = st.t;
    st.cols.truncate(n * m);
    out.factor = Array2::from_shape_vec((n, m).f(), st.cols).expect("factor buffer matches");
    out.residuals = Array1::from(st.d);
    Ok(out)
}
