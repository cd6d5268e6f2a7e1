//! Pre-images: from a point projected in feature space back to a pose.
//!
//! One file per method, over the same [`Projector`] models (implemented by
//! [`KernelPca`](crate::KernelPca) and [`GreedyKpca`](crate::greedy::GreedyKpca) in their own
//! files, so no file here imports a model type), the same fixed batches of rows in parallel
//! (results do not depend on the thread count) and the same per-pose diagnostics
//! ([`Denoised`]):
//!
//! - [`fixed_point`]: Mika et al.'s iteration with the penalty λ of Abrahamsen & Hansen (the
//!   seed's method at λ = 0), started at the input, the nearest basis frame or Kwok–Tsang;
//! - [`kwok_tsang`]: the distance-based pre-image of Kwok & Tsang (2004);
//! - [`learned`]: the learned (kernel ridge regression) pre-image of Bakır et al. (2004).
//!
//! Shared machinery: the [`Projector`] trait, batches, input and axis checks, the
//! feature-space distance (`common`); the basis frames' coordinates ([`BasisCoordinates`]);
//! the settings, checked once ([`PreimageOptions`] → [`Valid`]), and the method and start
//! parsed from their names ([`Method`], [`Start`]). [`denoise`] runs a [`Method`].
//!
//! # Example
//! ```
//! use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
//! use gkpca::preimage::{self, Method};
//! use ndarray::Array2;
//! let x = Array2::from_shape_fn((40, 2), |(i, j)| {
//!     let t = i as f64 / 6.0;
//!     if j == 0 { t.cos() } else { t.sin() }
//! });
//! let opts = KpcaOptions { n_components: 4, eigen_solver: EigenSolver::Auto };
//! let m = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
//! let o = PreimageOptions::default().validate().unwrap();
//! let method = Method::parse("kwok-tsang").unwrap();
//! let out = preimage::denoise(&m, x.view(), method, &o, None, None).unwrap();
//! assert_eq!(out.poses.shape(), x.shape());
//! ```

mod common;
mod coordinates;
pub mod fixed_point;
pub mod kwok_tsang;
pub mod learned;
mod options;

use ndarray::ArrayView2;

use crate::error::{Result, invalid};

pub use common::{Denoised, Expansion, Projector};
pub(crate) use common::{feature_residual, resolve_k};
pub use coordinates::BasisCoordinates;
pub use fixed_point::COLLAPSE_RTOL;
pub use learned::{LearnedOptions, LearnedPreimage};
pub use options::{Method, PreimageOptions, Start, Valid};

/// Whether `method` with `opts` needs the [`BasisCoordinates`] (Kwok–Tsang, or its start).
///
/// # Example
/// ```
/// use gkpca::preimage::{Method, Start, needs_coordinates};
/// let o = gkpca::PreimageOptions { init: Start::KwokTsang, ..Default::default() };
/// assert!(needs_coordinates(Method::FixedPoint, &o));
/// assert!(!needs_coordinates(Method::Learned, &o));
/// ```
pub fn needs_coordinates(method: Method, opts: &PreimageOptions) -> bool {
    match method {
        Method::KwokTsang => true,
        Method::FixedPoint => opts.init == Start::KwokTsang,
        Method::Learned => false,
    }
}

/// De-noises every row of `x` with `method`: projection onto the model's principal axes,
/// then the pre-image. `learned` is the regression [`Method::Learned`] needs; `coords` the
/// basis coordinates of the Kwok–Tsang pre-image or start (computed when `None`).
///
/// # Errors
/// Feature count unlike fit's, non-finite input, too many axes, a kernel without a pre-image
/// (polynomial), or [`Method::Learned`] without `learned`.
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, PreimageOptions};
/// use gkpca::preimage::{self, Method};
/// use ndarray::array;
/// let x = array![[0.0, 0.0], [1.0, 0.2], [2.0, 0.1], [3.0, 0.0]];
/// let opts = KpcaOptions { n_components: 3, eigen_solver: EigenSolver::Dense };
/// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// let o = PreimageOptions::default().validate().unwrap();
/// let d = preimage::denoise(&m, x.view(), Method::FixedPoint, &o, None, None).unwrap();
/// assert!(d.poses.iter().all(|v| v.is_finite()));
/// assert!(preimage::denoise(&m, x.view(), Method::Learned, &o, None, None).is_err());
/// ```
pub fn denoise<P: Projector + ?Sized>(
    model: &P,
    x: ArrayView2<'_, f64>,
    method: Method,
    opts: &Valid<PreimageOptions>,
    learned: Option<&LearnedPreimage>,
    coords: Option<&BasisCoordinates>,
) -> Result<Denoised> {
    match method {
        Method::FixedPoint => fixed_point::denoise(model, x, opts, coords),
        Method::KwokTsang => kwok_tsang::denoise(model, x, opts, coords),
        Method::Learned => match learned {
            Some(l) => l.denoise(model, x),
            None => Err(invalid(
                "preimage",
                "\"learned\" needs a learned pre-image, and there is none",
            )),
        },
    }
}
