//! # gkpca
//!
//! The engine of gkpca: de-noising human motion capture with (greedy) kernel PCA, after
//! Tangkuampien & Suter (ICPR 2006). Pure Rust, no Python: use it from any Rust program.
//!
//! - [`kernel`]: Gaussian, linear and polynomial kernels; kernel blocks as GEMM work.
//! - [`kpca`]: kernel PCA fit, projection and the expansion over the training images.
//! - [`preimage`]: pre-images, one file per method: the fixed point of Mika et al. (1999)
//!   with the input-space penalty λ, Kwok–Tsang, the learned (kernel ridge regression) one;
//!   parallel over poses.
//! - [`pca`]: linear PCA, the baseline de-noiser.
//! - [`eigen`]: top-k eigenpairs with faer: dense, block Krylov (GEMM-based) or Lanczos.
//! - [`spd`]: symmetric positive definite solves with faer's Cholesky.
//! - [`error`]: the error type; bad input never panics.
//! - [`temporal`]: zero-lag Butterworth (Winter's cutoff), Savitzky–Golay, Gaussian and RTS
//!   smoothing along frames, and a multichannel Wiener smoother with a clean motion's lagged
//!   covariances; [`noise`]: the noise level of a motion from its high frequencies.
//! - [`memory`]: size guards before the large allocations, against the memory available.
//! - [`model`]: model files, the format's one reader and writer for Rust and Python
//!   ([`model::format::ModelFile`]) and [`Model`]; [`npy`]: `.npy` matrices.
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
//! let model = KernelPca::fit(x.view(), KernelSpec::gaussian(0.8).unwrap(), opts).unwrap();
//! let o = PreimageOptions::default().validate().unwrap();
//! let out = preimage::denoise(&model, x.view(), Method::FixedPoint, &o, None, None).unwrap();
//! assert_eq!(out.poses.shape(), x.shape());
//! ```

pub mod eigen;
pub mod error;
pub mod fastexp;
pub mod kernel;
pub mod kpca;
pub mod memory;
pub mod model;
pub mod noise;
pub mod npy;
pub mod pca;
pub mod preimage;
pub mod robust;
pub mod validate;

pub use eigen::EigenSolver;
pub use error::{GkpcaError, Result};
pub use kernel::{Kernel, KernelSpec};
pub use kpca::{KernelPca, KpcaOptions};
pub use model::Model;
pub use pca::Pca;
pub use preimage::{Denoised, Method, PreimageOptions, Projector, Start};
pub mod greedy;
pub mod parallel;
pub mod select;
pub mod spd;
pub mod temporal;
