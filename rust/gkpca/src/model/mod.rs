//! Model files: the engine is the only reader and writer of the format, for Rust and Python
//! alike (`gkpca.save` / `gkpca.load` call [`format::ModelFile`] through `gkpca._core`).
//!
//! - [`format`]: the container, generic over the estimator ([`format::ModelFile`]: the
//!   header and named `<f8` / `<i8` arrays; every load-time check; [`write_atomic`],
//!   [`crc32`]);
//! - `params`: an estimator's stored parameters ([`Params`]) and the mapping of kernels and
//!   pre-image options to and from them;
//! - this module: [`Model`], the three estimators the engine de-noises with (PCA, kernel PCA,
//!   greedy kernel PCA) mapped to and from a [`format::ModelFile`];
//! - `windows`: the temporal windows.
//!
//! # The format (version 2)
//!
//! One versioned, documented, non-executable format. All integers are little-endian:
//!
//! | offset   | size | content                                                        |
//! |----------|------|----------------------------------------------------------------|
//! | 0        | 8    | magic `b"GKPCAMDL"`                                            |
//! | 8        | 4    | `u32` format version ([`FORMAT_VERSION`])                      |
//! | 12       | 8    | `u64` length `H` of the JSON header (at most [`MAX_HEADER_LEN`]) |
//! | 20       | 4    | `u32` CRC-32 of the `H` header bytes                           |
//! | 24       | `H`  | the JSON header, UTF-8                                         |
//! | 24 + `H` | ...  | the data section: the arrays' raw bytes                        |
//!
//! Version 1 files, the same without the header checksum (the header at 20), are still read.
//!
//! The header is a JSON object with the keys
//!
//! - `"format"`: `"gkpca-model"`;
//! - `"gkpca_version"`: the version of the writer (informative);
//! - `"estimator"`: `"PCADenoiser"`, `"KernelPCADenoiser"` or `"GreedyKernelPCADenoiser"`;
//! - `"params"`: the estimator's constructor parameters (Python's `get_params()`);
//! - `"scalars"`: fitted scalars (for kernel models `kernel_params`, an object with `kernel`,
//!   `sigma`, `degree`, `gamma`, `coef0`; `k_mean` for kernel PCA; `basis`, `stop` and `seed`
//!   for greedy kernel PCA; `window`, the frames per sample, for every estimator, 1 when
//!   missing; `preimage_sigma` and `preimage_alpha` with a learned pre-image);
//! - `"arrays"`: name → `{"dtype": "<f8" | "<i8", "shape": [...], "offset": n}`, the offset
//!   relative to the start of the data section and a multiple of 8, C order;
//! - `"data_nbytes"`: the length of the data section; `"data_crc32"`: its CRC-32 (zlib's);
//! - `"motion"` (optional): the skeleton the model was fitted on, `{"joint_names": [...],
//!   "fps": f, "units": "cm"}` (each optional), kept as read ([`Model::motion`]).
//!
//! The arrays, in the order of their offsets, tile the data section: each starts where the
//! previous one ends (rounded up to 8 bytes), with no gap or overlap. A file holding a learned
//! pre-image must say `"preimage": "learned"` in its parameters, and every file
//! `"n_components"`.
//!
//! The arrays are `mean`, `components`, `explained_variance` (PCA); `x_train`, `alpha`,
//! `eigenvalues`, `col_mean` (kernel PCA); `x_basis`, `alpha`, `eigenvalues`, `mean_coef`,
//! `basis_indices` (`<i8`), `residual_mean`, `residual_max` (greedy kernel PCA), plus
//! `preimage_beta`, `preimage_coef`, `preimage_mean` for a learned pre-image. Readers ignore
//! header keys and arrays they do not know; anything that changes the meaning of a file bumps
//! the version, and a reader refuses a version newer than its own.
//!
//! Loading ([`format::ModelFile::from_bytes`]) checks the magic, the version, the header
//! length, both checksums, the JSON and its fields, every dtype, shape and bound, the tiling,
//! the finiteness of every float array, the `motion` entry, the scalars the format names
//! (`window`, `kernel_params`, ...) and the learned pre-image's parameter; [`Model`] adds the
//! consistency of its parts. Any failure is a [`GkpcaError::Format`] that names the field or
//! array (and, from a path, the file).
//!
//! The temporal windows (`windows`: [`stack_windows`], [`window_counts`],
//! [`denoise_windowed`]) are here too: the engine is their one owner, and Python's
//! `_windows.py` calls them through `_core`.

use std::path::Path;

use ndarray::ArrayView2;
use serde_json::{Map, Value};

use crate::error::{GkpcaError, Result};
use crate::greedy::{Basis, GreedyKpca, GreedyOptions, SelectionRecord};
use crate::kpca::KernelPca;
use crate::parallel::with_threads;
use crate::pca::Pca;
use crate::preimage::{
    self, BasisCoordinates, Denoised, LearnedPreimage, Method, PreimageOptions, Start, Valid,
};
use crate::select::{Selection, StopReason};
use crate::validate::check_matrix;

pub mod format;
mod params;
mod windows;

pub use format::{
    FORMAT_VERSION, MAGIC, MAX_HEADER_LEN, PREFIX_LEN, crc32, header_offset, write_atomic,
};
use format::{ModelFile, check_motion, fmt_err, name_source};
pub use params::{JsonValue, Params};
use params::{
    kernel_from_scalars, kernel_model_params, kernel_params_json, nonneg_number, positive_int,
    scalar_f64, scalar_str,
};
pub use windows::{WINDOW_CHUNK, denoise_windowed, stack_windows, window_counts};

/// A fitted model of any kind, as stored in a model file, with the estimator parameters that
/// go with it (the pre-image settings among them).
///
/// # Example
/// ```
/// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, Model, PreimageOptions};
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((30, 2), |(i, j)| ((i * 7 + j * 3) % 11) as f64 / 5.0);
/// let opts = KpcaOptions { n_components: 4, eigen_solver: EigenSolver::Dense };
/// let kpca = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
/// let model = Model::kernel_pca(kpca, &opts, &PreimageOptions::default());
/// let again = Model::from_bytes(&model.to_bytes().unwrap()).unwrap();
/// assert_eq!(again.estimator(), "KernelPCADenoiser");
/// let a = model.denoise(x.view()).unwrap().poses;
/// let b = again.denoise(x.view()).unwrap().poses;
/// assert_eq!(a, b);
/// ```
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Model {
    /// Linear PCA (Python's `PCADenoiser`).
    Pca {
        /// The fitted model.
        model: Pca,
        /// The estimator's parameters.
        params: Params,
        /// Frames per sample (the temporal window, 1: single frames).
        window: usize,
        /// The skeleton the model was fitted on (the header's `motion`), if stored.
        motion: Option<JsonValue>,
    },
    /// Kernel PCA with the fixed-point pre-image (Python's `KernelPCADenoiser`).
    KernelPca {
        /// The fitted model.
        model: KernelPca,
        /// The estimator's parameters (`max_iter`, `tol`, `init`, `n_jobs`, ...).
        params: Params,
        /// Frames per sample (the temporal window, 1: single frames).
        window: usize,
        /// The learned pre-image (`preimage="learned"`), when stored.
        learned: Option<LearnedPreimage>,
        /// The skeleton the model was fitted on (the header's `motion`), if stored.
        motion: Option<JsonValue>,
    },
    /// Greedy (reduced-set) kernel PCA (Python's `GreedyKernelPCADenoiser`).
    GreedyKpca {
        /// The fitted model.
        model: GreedyKpca,
        /// The estimator's parameters (`max_iter`, `preimage_tol`, `init`, `n_jobs`, ...).
        params: Params,
        /// The seed the selection used.
        seed: u64,
        /// Frames per sample (the temporal window, 1: single frames).
        window: usize,
        /// The learned pre-image (`preimage="learned"`), when stored.
        learned: Option<LearnedPreimage>,
        /// The skeleton the model was fitted on (the header's `motion`), if stored.
        motion: Option<JsonValue>,
    },
}

/// Checks a header `motion` entry: an object whose `joint_names` is a list of strings, `fps` a
impl Model {
    /// Wraps a fitted PCA (parameters: `n_components`).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// assert_eq!(gkpca::Model::pca(p).estimator(), "PCADenoiser");
    /// ```
    pub fn pca(model: Pca) -> Model {
        let mut params = Params::new();
        params.set("n_components", model.n_components());
        Model::Pca {
            model,
            params,
            window: 1,
            motion: None,
        }
    }

    /// Wraps a fitted kernel PCA with the options it was fitted with and the pre-image settings
    /// to store (`n_jobs` is stored as `null`, all cores; change it with [`Model::params_mut`]).
    /// `preimage.n_components` is not stored: a loaded model de-noises with every axis kept.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, Model, PreimageOptions};
    /// use ndarray::array;
    /// let x = array![[0.0], [1.0], [3.0]];
    /// let opts = KpcaOptions { n_components: 2, eigen_solver: EigenSolver::Dense };
    /// let m = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// let pre = PreimageOptions { max_iter: 40, ..Default::default() };
    /// let model = Model::kernel_pca(m, &opts, &pre);
    /// assert_eq!(model.preimage_options().unwrap().max_iter, 40);
    /// ```
    pub fn kernel_pca(
        model: KernelPca,
        opts: &crate::KpcaOptions,
        preimage: &PreimageOptions,
    ) -> Model {
        let params = kernel_model_params(
            opts.n_components,
            model.kernel(),
            opts.eigen_solver,
            preimage,
            "tol",
        );
        Model::KernelPca {
            model,
            params,
            window: 1,
            learned: None,
            motion: None,
        }
    }

    /// Wraps a fitted greedy kernel PCA with the options it was fitted with and the pre-image
    /// settings to store (as [`Model::kernel_pca`]). Saving needs the model's selection record
    /// (every model from [`GreedyKpca::fit`] has one).
    ///
    /// # Example
    /// ```
    /// use gkpca::greedy::{GreedyKpca, GreedyOptions};
    /// use gkpca::{KernelSpec, Model, PreimageOptions};
    /// use ndarray::Array2;
    /// let x = Array2::from_shape_fn((40, 2), |(i, j)| ((i * 5 + j) % 9) as f64 / 4.0);
    /// let opts = GreedyOptions { n_components: 3, ..Default::default() };
    /// let g = GreedyKpca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
    /// let model = Model::greedy_kpca(g, &opts, &PreimageOptions::default());
    /// let back = Model::from_bytes(&model.to_bytes().unwrap()).unwrap();
    /// assert_eq!(back.estimator(), "GreedyKernelPCADenoiser");
    /// ```
    pub fn greedy_kpca(
        model: GreedyKpca,
        opts: &GreedyOptions,
        preimage: &PreimageOptions,
    ) -> Model {
        let s = &opts.select;
        let mut params = kernel_model_params(
            opts.n_components,
            model.kernel(),
            opts.eigen_solver,
            preimage,
            "preimage_tol",
        );
        params.set("fraction", s.fraction);
        params.set("n_basis", s.n_basis);
        params.set("tol", s.tol_max);
        params.set("tol_mean", s.tol_mean);
        params.set("selection", s.selection.name());
        let depth = match s.selection {
            Selection::Lookahead { steps } => steps,
            _ => 10,
        };
        params.set("lookahead", depth);
        params.set("basis", opts.basis.name());
        params.set("random_state", s.seed);
        Model::GreedyKpca {
            model,
            params,
            seed: s.seed,
            window: 1,
            learned: None,
            motion: None,
        }
    }

    /// The Python estimator's class name: `"PCADenoiser"`, `"KernelPCADenoiser"` or
    /// `"GreedyKernelPCADenoiser"`.
    pub fn estimator(&self) -> &'static str {
        match self {
            Model::Pca { .. } => "PCADenoiser",
            Model::KernelPca { .. } => "KernelPCADenoiser",
            Model::GreedyKpca { .. } => "GreedyKernelPCADenoiser",
        }
    }

    /// The estimator's parameters.
    pub fn params(&self) -> &Params {
        match self {
            Model::Pca { params, .. }
            | Model::KernelPca { params, .. }
            | Model::GreedyKpca { params, .. } => params,
        }
    }

    /// The estimator's parameters, to change (for example `n_jobs` or `max_iter`).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// let mut m = gkpca::Model::pca(p);
    /// m.params_mut().set("n_components", 1);
    /// assert_eq!(m.params().get("n_components"), Some(&gkpca::model::JsonValue::from(1)));
    /// ```
    pub fn params_mut(&mut self) -> &mut Params {
        match self {
            Model::Pca { params, .. }
            | Model::KernelPca { params, .. }
            | Model::GreedyKpca { params, .. } => params,
        }
    }

    /// Number of values per pose (frame) the model expects: the fitted sample size divided
    /// by the [`Model::window`].
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// assert_eq!(gkpca::Model::pca(p).n_features(), 2);
    /// ```
    pub fn n_features(&self) -> usize {
        let width = match self {
            Model::Pca { model, .. } => model.mean().len(),
            Model::KernelPca { model, .. } => model.n_features(),
            Model::GreedyKpca { model, .. } => model.n_features(),
        };
        width / self.window()
    }

    /// Frames per sample: the temporal window the model was fitted with (Python's
    /// `window_`; 1 for single frames). A windowed model de-noises every run of `window`
    /// consecutive frames and averages each frame's copies (see [`denoise_windowed`]).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// assert_eq!(gkpca::Model::pca(p).window(), 1);
    /// ```
    pub fn window(&self) -> usize {
        match self {
            Model::Pca { window, .. }
            | Model::KernelPca { window, .. }
            | Model::GreedyKpca { window, .. } => *window,
        }
    }

    /// Declares the model's samples windows of `window` frames (the model must have been
    /// fitted on such windows, `window · d` values each); stored in the file's scalars.
    ///
    /// # Errors
    /// `window` 0 or not dividing the model's sample size.
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// // PCA of 2-frame windows of a 1-value motion
    /// let w = array![[0.0, 1.0], [1.0, 2.0], [2.0, 3.5], [3.5, 4.0]];
    /// let mut m = gkpca::Model::pca(gkpca::Pca::fit(w.view(), 1).unwrap());
    /// m.set_window(2).unwrap();
    /// assert_eq!((m.window(), m.n_features()), (2, 1));
    /// assert!(m.set_window(3).is_err());
    /// ```
    pub fn set_window(&mut self, window: usize) -> Result<()> {
        let width = self.n_features() * self.window();
        if window == 0 || !width.is_multiple_of(window) {
            return Err(GkpcaError::InvalidParameter {
                name: "window",
                reason: format!(
                    "must be >= 1 and divide the model's {width} values per sample, got {window}"
                ),
            });
        }
        match self {
            Model::Pca { window: w, .. }
            | Model::KernelPca { window: w, .. }
            | Model::GreedyKpca { window: w, .. } => *w = window,
        }
        self.params_mut().set("window", window);
        Ok(())
    }

    /// Stores a learned pre-image with a kernel model and sets `preimage` to `"learned"`
    /// (`None`: removes it and sets `"fixed-point"`).
    ///
    /// # Errors
    /// A PCA model, or a regression to another pose size than the model's samples.
    pub fn set_learned_preimage(&mut self, learned: Option<LearnedPreimage>) -> Result<()> {
        let width = self.n_features() * self.window();
        if let Some(l) = &learned
            && l.mean().len() != width
        {
            return Err(GkpcaError::ShapeMismatch {
                what: "learned pre-image",
                expected: format!("{width} values per sample"),
                got: format!("{}", l.mean().len()),
            });
        }
        let name = if learned.is_some() {
            "learned"
        } else {
            "fixed-point"
        };
        match self {
            Model::Pca { .. } => {
                return Err(GkpcaError::InvalidParameter {
                    name: "learned",
                    reason: "PCA models have no pre-image".into(),
                });
            }
            Model::KernelPca { learned: l, .. } | Model::GreedyKpca { learned: l, .. } => {
                *l = learned
            }
        }
        self.params_mut().set("preimage", name);
        Ok(())
    }

    /// The skeleton the model was fitted on, as stored in the header's `motion` entry
    /// (`joint_names`, `fps`, `units`), if any.
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// let mut m = gkpca::Model::pca(p);
    /// assert!(m.motion().is_none());
    /// m.set_motion(Some(serde_json::json!({"joint_names": ["a"], "fps": 120.0}))).unwrap();
    /// let back = gkpca::Model::from_bytes(&m.to_bytes().unwrap()).unwrap();
    /// assert_eq!(back.motion().unwrap()["fps"], 120.0);
    /// ```
    pub fn motion(&self) -> Option<&JsonValue> {
        match self {
            Model::Pca { motion, .. }
            | Model::KernelPca { motion, .. }
            | Model::GreedyKpca { motion, .. } => motion.as_ref(),
        }
    }

    /// Sets the skeleton description stored in the header's `motion` entry.
    ///
    /// # Errors
    /// A value that is not an object of `joint_names` (strings), `fps` (finite, > 0) and
    /// `units` (a string), each optional.
    pub fn set_motion(&mut self, value: Option<JsonValue>) -> Result<()> {
        if let Some(v) = &value {
            check_motion(v)?;
        }
        match self {
            Model::Pca { motion, .. }
            | Model::KernelPca { motion, .. }
            | Model::GreedyKpca { motion, .. } => *motion = value,
        }
        Ok(())
    }

    /// The learned pre-image stored with a kernel model (`preimage="learned"`), if any.
    pub fn learned_preimage(&self) -> Option<&LearnedPreimage> {
        match self {
            Model::Pca { .. } => None,
            Model::KernelPca { learned, .. } | Model::GreedyKpca { learned, .. } => {
                learned.as_ref()
            }
        }
    }

    /// The pre-image method and its settings stored in the parameters (Python's
    /// `preimage`, `preimage_lambda`, `n_neighbors`, `init`, `max_iter`, `tol`), with
    /// Python's defaults for missing ones: the plan [`Model::denoise`] follows.
    ///
    /// # Errors
    /// A stored value Python would reject (an unknown pre-image or start, a negative
    /// `preimage_lambda`, `n_neighbors` 0), or `preimage="learned"` without the stored
    /// regression.
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// let mut m = gkpca::Model::pca(p);
    /// assert_eq!(m.preimage_method().unwrap().0, gkpca::Method::FixedPoint);
    /// m.params_mut().set("preimage", "magic");
    /// assert!(m.preimage_method().unwrap_err().to_string().contains("preimage"));
    /// ```
    pub fn preimage_method(&self) -> Result<(Method, Valid<PreimageOptions>)> {
        let opts = self.preimage_options()?;
        let method = match self.params().get("preimage") {
            None | Some(Value::Null) => Method::FixedPoint,
            Some(Value::String(s)) => {
                Method::parse(s).map_err(|_| GkpcaError::InvalidParameter {
                    name: "preimage",
                    reason: format!(
                        "the model was saved with preimage={s:?}; gkpca::Model implements \
                     \"fixed-point\", \"learned\" and \"kwok-tsang\""
                    ),
                })?
            }
            Some(v) => {
                return Err(fmt_err(format!(
                    "parameter preimage must be a string, got {v}"
                )));
            }
        };
        if method == Method::Learned
            && !matches!(self, Model::Pca { .. })
            && self.learned_preimage().is_none()
        {
            return Err(fmt_err(
                "parameter preimage is \"learned\" but the file holds no learned \
                 pre-image (arrays preimage_beta, preimage_coef, preimage_mean)",
            ));
        }
        Ok((method, opts))
    }

    /// The pre-image settings stored in the parameters, with Python's defaults for missing
    /// ones (`max_iter` 500, `tol` — `preimage_tol` for greedy models — 1e-7, `init`
    /// "input", `preimage_lambda` 0, `n_neighbors` 10); `n_components` is `None` (every axis
    /// kept), as in Python's `denoise`.
    ///
    /// # Errors
    /// A stored value Python would reject (e.g. `max_iter` 0 or a float, a negative `tol`).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// assert_eq!(gkpca::Model::pca(p).preimage_options().unwrap().max_iter, 500);
    /// ```
    pub fn preimage_options(&self) -> Result<Valid<PreimageOptions>> {
        let p = self.params();
        let d = PreimageOptions::default();
        let (max_iter, tol) = self.iteration_params()?;
        let init = match p.get("init") {
            None | Some(Value::Null) => d.init,
            Some(Value::String(s)) => Start::parse(s).map_err(|_| {
                fmt_err(format!(
                    "parameter init is {s:?}; expected \"input\", \"nearest\" or \"kwok-tsang\""
                ))
            })?,
            Some(v) => return Err(fmt_err(format!("parameter init must be a string, got {v}"))),
        };
        PreimageOptions {
            max_iter,
            tol,
            init,
            lambda: nonneg_number(p.get("preimage_lambda"), "parameter preimage_lambda", 0.0)?,
            n_neighbors: positive_int(
                p.get("n_neighbors"),
                "parameter n_neighbors",
                d.n_neighbors,
            )?,
            n_components: None,
        }
        .validate()
    }

    /// The stored `max_iter` and `tol` (`preimage_tol` for greedy models), Python's defaults
    /// when missing: the settings loading checks (the others are checked when de-noising).
    fn iteration_params(&self) -> Result<(usize, f64)> {
        let p = self.params();
        let tol_key = match self {
            Model::GreedyKpca { .. } => "preimage_tol",
            _ => "tol",
        };
        let d = PreimageOptions::default();
        let max_iter = positive_int(p.get("max_iter"), "parameter max_iter", d.max_iter)?;
        let tol = nonneg_number(p.get(tol_key), &format!("parameter {tol_key}"), d.tol)?;
        Ok((max_iter, tol))
    }

    /// Checks that the stored settings are ones [`Model::denoise`] implements: every
    /// temporal window, and the pre-images `"fixed-point"` (with any `preimage_lambda` and
    /// `init` "input", "nearest" or "kwok-tsang"), `"learned"` (from the regression stored in
    /// the file) and `"kwok-tsang"` — Python's settings (see [`Model::preimage_method`]). A
    /// setting this crate does not know fails by name instead of computing something else.
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let p = gkpca::Pca::fit(array![[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]].view(), 1).unwrap();
    /// let mut m = gkpca::Model::pca(p);
    /// assert!(m.check_supported().is_ok());
    /// m.params_mut().set("preimage", "spline");
    /// assert!(m.check_supported().unwrap_err().to_string().contains("preimage"));
    /// ```
    pub fn check_supported(&self) -> Result<()> {
        self.preimage_method().map(|_| ())
    }

    /// The thread count stored in `n_jobs`: `None` (rayon's current pool) for `null` or -1,
    /// otherwise the count.
    ///
    /// # Errors
    /// A value Python would reject (0, -2, a float, a string).
    pub fn n_jobs(&self) -> Result<Option<usize>> {
        match self.params().get("n_jobs") {
            None | Some(Value::Null) => Ok(None),
            Some(v) if v.as_i64() == Some(-1) => Ok(None),
            Some(v) => v
                .as_u64()
                .filter(|&n| n >= 1)
                .and_then(|n| usize::try_from(n).ok())
                .map(Some)
                .ok_or_else(|| {
                    fmt_err(format!(
                        "parameter n_jobs must be null, -1 or an integer >= 1, got {v}"
                    ))
                }),
        }
    }

    /// De-noises the frames (rows) of `x` with the stored settings
    /// ([`Model::preimage_method`], on [`Model::n_jobs`] threads, window by window with the
    /// overlaps averaged when [`Model::window`] > 1): the same computation as Python's
    /// `est.denoise(x)`.
    ///
    /// For PCA the reconstruction is exact: `n_iter` is 0, `converged` true and
    /// `feature_distance` 0 for every pose. With a window the diagnostics are per window
    /// (`n - window + 1` of them), the poses per frame.
    ///
    /// # Errors
    /// `x` empty, non-finite, with a feature count unlike the model's or fewer frames than the
    /// window; invalid stored settings; a polynomial kernel (no pre-image).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1], [3.0, 2.9]];
    /// let m = gkpca::Model::pca(gkpca::Pca::fit(x.view(), 1).unwrap());
    /// let z = m.denoise(x.view()).unwrap();
    /// assert_eq!(z.poses.shape(), x.shape());
    /// ```
    pub fn denoise(&self, x: ArrayView2<'_, f64>) -> Result<Denoised> {
        let (method, opts) = match self {
            Model::Pca { .. } => (Method::FixedPoint, self.preimage_options()?),
            _ => self.preimage_method()?,
        };
        self.denoise_method(x, method, &opts, self.n_jobs()?)
    }

    /// [`Model::denoise`] with the fixed point and explicit settings and thread count
    /// (ignored by PCA, except `n_jobs`).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1], [3.0, 2.9]];
    /// let m = gkpca::Model::pca(gkpca::Pca::fit(x.view(), 1).unwrap());
    /// let opts = gkpca::PreimageOptions::default().validate().unwrap();
    /// assert!(m.denoise_with(x.view(), &opts, Some(0)).is_err()); // n_jobs must be >= 1
    /// ```
    pub fn denoise_with(
        &self,
        x: ArrayView2<'_, f64>,
        opts: &Valid<PreimageOptions>,
        n_jobs: Option<usize>,
    ) -> Result<Denoised> {
        self.denoise_method(x, Method::FixedPoint, opts, n_jobs)
    }

    /// [`Model::denoise`] with an explicit method, settings and thread count.
    ///
    /// # Example
    /// ```
    /// use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, Method, Model, PreimageOptions};
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 0.3], [2.0, 0.1], [3.0, 0.4], [4.0, 0.0]];
    /// let opts = KpcaOptions { n_components: 3, eigen_solver: EigenSolver::Dense };
    /// let k = KernelPca::fit(x.view(), KernelSpec::gaussian(1.5).unwrap(), opts).unwrap();
    /// let m = Model::kernel_pca(k, &opts, &PreimageOptions::default());
    /// let o = PreimageOptions { n_neighbors: 3, ..Default::default() }.validate().unwrap();
    /// let z = m.denoise_method(x.view(), Method::KwokTsang, &o, None).unwrap();
    /// assert_eq!(z.poses.shape(), x.shape());
    /// ```
    ///
    /// # Errors
    /// As [`Model::denoise`]; [`Method::Learned`] on a model without a learned pre-image.
    pub fn denoise_method(
        &self,
        x: ArrayView2<'_, f64>,
        method: Method,
        opts: &Valid<PreimageOptions>,
        n_jobs: Option<usize>,
    ) -> Result<Denoised> {
        check_matrix("x", x)?;
        let w = self.window();
        if w > 1 && x.ncols() != self.n_features() {
            return Err(GkpcaError::ShapeMismatch {
                what: "x",
                expected: format!("{} values per frame", self.n_features()),
                got: format!("{} values", x.ncols()),
            });
        }
        let out = with_threads(n_jobs, || {
            let coords = self.coordinates_for(method, opts)?;
            denoise_windowed(x, w, WINDOW_CHUNK, |rows| {
                self.denoise_samples(rows, method, opts, coords.as_ref())
            })
        })??;
        if let Some(i) = out.poses.iter().position(|v| !v.is_finite()) {
            let d = out.poses.ncols().max(1);
            return Err(GkpcaError::Numerical {
                stage: "de-noising",
                reason: format!(
                    "the output holds a non-finite value at row {}, column {} (the model's \
                     values overflow)",
                    i / d,
                    i % d
                ),
            });
        }
        Ok(out)
    }

    /// The basis coordinates the Kwok–Tsang pre-image or start needs (once per call).
    fn coordinates_for(
        &self,
        method: Method,
        opts: &PreimageOptions,
    ) -> Result<Option<BasisCoordinates>> {
        if !preimage::needs_coordinates(method, opts) {
            return Ok(None);
        }
        Ok(match self {
            Model::KernelPca { model, .. } => Some(BasisCoordinates::compute(model, None)?),
            Model::GreedyKpca { model, .. } => Some(BasisCoordinates::compute(model, None)?),
            Model::Pca { .. } => None,
        })
    }

    /// De-noises samples (windows, or frames) of the model's width.
    fn denoise_samples(
        &self,
        x: ArrayView2<'_, f64>,
        method: Method,
        opts: &Valid<PreimageOptions>,
        coords: Option<&BasisCoordinates>,
    ) -> Result<Denoised> {
        match self {
            Model::Pca { model, .. } => Ok(Denoised::exact(model.denoise(x)?)),
            Model::KernelPca { model, learned, .. } => {
                preimage::denoise(model, x, method, opts, learned.as_ref(), coords)
            }
            Model::GreedyKpca { model, learned, .. } => {
                preimage::denoise(model, x, method, opts, learned.as_ref(), coords)
            }
        }
    }

    /// Reads a model file (any estimator). Errors name the file.
    ///
    /// # Errors
    /// [`GkpcaError::Io`] when the file cannot be read; [`GkpcaError::Format`] when it is not
    /// a valid model file (truncated, tampered with, of a future version, inconsistent).
    ///
    /// # Example
    /// ```
    /// let dir = std::env::temp_dir().join(format!("gkpca-doc-load-{}", std::process::id()));
    /// std::fs::create_dir_all(&dir).unwrap();
    /// let path = dir.join("bad.gkpca");
    /// std::fs::write(&path, b"GKPCAMDL").unwrap();
    /// let err = gkpca::Model::load(&path).unwrap_err();
    /// assert!(err.to_string().contains("truncated"));
    /// # std::fs::remove_dir_all(&dir).unwrap();
    /// ```
    pub fn load(path: impl AsRef<Path>) -> Result<Model> {
        let path = path.as_ref();
        let file = ModelFile::read(path)?;
        Model::from_file(file).map_err(|e| name_source(&path.display().to_string(), e))
    }

    /// Writes the model to `path` atomically (a temporary file in the same folder, then a
    /// rename): readers never see a partial file.
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1], [3.0, 2.9]];
    /// let m = gkpca::Model::pca(gkpca::Pca::fit(x.view(), 1).unwrap());
    /// let dir = std::env::temp_dir().join(format!("gkpca-doc-save-{}", std::process::id()));
    /// std::fs::create_dir_all(&dir).unwrap();
    /// m.save(dir.join("pca.gkpca")).unwrap();
    /// let back = gkpca::Model::load(dir.join("pca.gkpca")).unwrap();
    /// assert_eq!(back.n_features(), 2);
    /// # std::fs::remove_dir_all(&dir).unwrap();
    /// ```
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.to_file()?.write(path)
    }

    /// The bytes of the model file.
    ///
    /// # Errors
    /// A greedy model without its selection record (see [`GreedyKpca::from_parts`]).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1]];
    /// let m = gkpca::Model::pca(gkpca::Pca::fit(x.view(), 1).unwrap());
    /// assert_eq!(&m.to_bytes().unwrap()[..8], b"GKPCAMDL");
    /// ```
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        self.to_file()?.to_bytes()
    }

    /// The model as a [`ModelFile`]: the estimator's name, parameters, scalars, arrays and
    /// `motion`.
    ///
    /// # Errors
    /// A greedy model without its selection record (see [`GreedyKpca::from_parts`]).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1]];
    /// let m = gkpca::Model::pca(gkpca::Pca::fit(x.view(), 1).unwrap());
    /// let f = m.to_file().unwrap();
    /// assert_eq!(f.arrays()[0].0, "mean");
    /// assert_eq!(f.scalars()["window"], 1);
    /// ```
    pub fn to_file(&self) -> Result<ModelFile> {
        let mut f = ModelFile::new(self.estimator());
        *f.params_mut() = self.params().0.clone();
        let scalars = match self {
            Model::Pca { model, .. } => {
                f.push("mean", model.mean().to_owned())?;
                f.push("components", model.components().to_owned())?;
                f.push("explained_variance", model.explained_variance().to_owned())?;
                Map::new()
            }
            Model::KernelPca { model, .. } => {
                f.push("x_train", model.x_train().to_owned())?;
                f.push("alpha", model.alpha().to_owned())?;
                f.push("eigenvalues", model.eigenvalues().to_owned())?;
                f.push("col_mean", model.col_mean().to_owned())?;
                let mut m = Map::new();
                m.insert("k_mean".into(), model.k_mean().into());
                m.insert("kernel_params".into(), kernel_params_json(model.kernel()));
                m
            }
            Model::GreedyKpca { model, seed, .. } => {
                let rec = model.selection().ok_or_else(|| {
                    fmt_err(
                        "cannot save a greedy kernel PCA model without its selection record \
                         (basis indices and residual curves)",
                    )
                })?;
                f.push("x_basis", model.basis_x().to_owned())?;
                f.push("alpha", model.alpha().to_owned())?;
                f.push("eigenvalues", model.eigenvalues().to_owned())?;
                f.push("mean_coef", model.mean_coef().to_owned())?;
                let idx: Vec<i64> = rec.indices.iter().map(|&i| i as i64).collect();
                f.push("basis_indices", idx)?;
                f.push(
                    "residual_mean",
                    ndarray::Array1::from(rec.residual_mean.clone()),
                )?;
                f.push(
                    "residual_max",
                    ndarray::Array1::from(rec.residual_max.clone()),
                )?;
                let mut m = Map::new();
                m.insert("kernel_params".into(), kernel_params_json(model.kernel()));
                m.insert("basis".into(), model.basis_kind().name().into());
                m.insert("stop".into(), rec.stop.name().into());
                m.insert("seed".into(), (*seed).into());
                m
            }
        };
        *f.scalars_mut() = scalars;
        f.scalars_mut()
            .insert("window".into(), Value::from(self.window()));
        if let Some(l) = self.learned_preimage() {
            f.push("preimage_beta", l.beta().to_owned())?;
            f.push("preimage_coef", l.coef().to_owned())?;
            f.push("preimage_mean", l.mean().to_owned())?;
            f.scalars_mut()
                .insert("preimage_sigma".into(), Value::from(l.sigma()));
            f.scalars_mut()
                .insert("preimage_alpha".into(), Value::from(l.alpha()));
        }
        f.set_motion(self.motion().cloned())?;
        Ok(f)
    }

    /// Parses the bytes of a model file, with every check listed in the [module
    /// docs](crate::model).
    ///
    /// # Example
    /// ```
    /// let mut blob = b"GKPCAMDL".to_vec();
    /// blob.extend_from_slice(&9u32.to_le_bytes());
    /// blob.extend_from_slice(&2u64.to_le_bytes());
    /// blob.extend_from_slice(b"{}");
    /// let err = gkpca::Model::from_bytes(&blob).unwrap_err();
    /// assert!(err.to_string().contains("newer"));
    /// ```
    pub fn from_bytes(bytes: &[u8]) -> Result<Model> {
        Model::from_file(ModelFile::from_bytes(bytes)?)
    }

    /// The model stored in a checked [`ModelFile`] (any of the three estimators), with the
    /// model's own checks (shapes that agree, a window that divides the samples, settings that
    /// parse).
    ///
    /// # Example
    /// ```
    /// use ndarray::array;
    /// let x = array![[0.0, 0.0], [1.0, 1.0], [2.0, 2.1]];
    /// let f = gkpca::Model::pca(gkpca::Pca::fit(x.view(), 1).unwrap()).to_file().unwrap();
    /// assert_eq!(gkpca::Model::from_file(f).unwrap().n_features(), 2);
    /// let other = gkpca::model::format::ModelFile::new("MotionDenoiser");
    /// assert!(gkpca::Model::from_file(other).is_err());
    /// ```
    pub fn from_file(file: ModelFile) -> Result<Model> {
        let inconsistent = |e: GkpcaError| match e {
            GkpcaError::Format(m) => fmt_err(format!("inconsistent contents: {m}")),
            other => fmt_err(format!("inconsistent contents: {other}")),
        };
        let scalars = file.scalars();
        let window = positive_int(scalars.get("window"), "scalar window", 1)?;
        let motion = file.motion().cloned();
        let params = Params(file.params().clone());
        if params.get("n_components").is_none() {
            return Err(fmt_err("parameter n_components is missing"));
        }
        // the container checked that these arrays come with preimage="learned", and only then
        let learned = if file.array("preimage_coef").is_some() {
            Some(
                LearnedPreimage::from_parts(
                    file.f64_2("preimage_beta")?,
                    file.f64_2("preimage_coef")?,
                    file.f64_1("preimage_mean")?,
                    scalar_f64(scalars, "preimage_sigma")?,
                    scalar_f64(scalars, "preimage_alpha")?,
                )
                .map_err(inconsistent)?,
            )
        } else {
            None
        };
        let model = match file.estimator() {
            "PCADenoiser" => {
                let model = Pca::from_parts(
                    file.f64_1("mean")?,
                    file.f64_2("components")?,
                    file.f64_1("explained_variance")?,
                )
                .map_err(inconsistent)?;
                Model::Pca {
                    model,
                    params,
                    window,
                    motion,
                }
            }
            "KernelPCADenoiser" => {
                let kernel = kernel_from_scalars(scalars)?;
                let k_mean = scalar_f64(scalars, "k_mean")?;
                let model = KernelPca::from_parts(
                    kernel,
                    file.f64_2("x_train")?,
                    file.f64_2("alpha")?,
                    file.f64_1("eigenvalues")?,
                    file.f64_1("col_mean")?,
                    k_mean,
                )
                .map_err(inconsistent)?;
                Model::KernelPca {
                    model,
                    params,
                    window,
                    learned,
                    motion,
                }
            }
            "GreedyKernelPCADenoiser" => {
                let kernel = kernel_from_scalars(scalars)?;
                let basis = Basis::parse(scalar_str(scalars, "basis")?)
                    .map_err(|e| fmt_err(format!("scalar basis: {e}")))?;
                let stop = StopReason::parse(scalar_str(scalars, "stop")?)
                    .map_err(|e| fmt_err(format!("scalar stop: {e}")))?;
                let seed = scalars.get("seed").and_then(Value::as_u64).ok_or_else(|| {
                    fmt_err("scalar seed is missing or not an integer in 0..2^64")
                })?;
                let raw_idx = file.i64_1("basis_indices")?;
                let indices = raw_idx
                    .iter()
                    .map(|&i| usize::try_from(i))
                    .collect::<std::result::Result<Vec<_>, _>>()
                    .map_err(|_| fmt_err("array basis_indices holds a negative index"))?;
                let record = SelectionRecord {
                    indices,
                    residual_mean: file.f64_1("residual_mean")?.to_vec(),
                    residual_max: file.f64_1("residual_max")?.to_vec(),
                    stop,
                };
                let model = GreedyKpca::from_parts(
                    kernel,
                    basis,
                    file.f64_2("x_basis")?,
                    file.f64_2("alpha")?,
                    file.f64_1("eigenvalues")?,
                    file.f64_1("mean_coef")?,
                    Some(record),
                )
                .map_err(inconsistent)?;
                Model::GreedyKpca {
                    model,
                    params,
                    seed,
                    window,
                    learned,
                    motion,
                }
            }
            other => return Err(fmt_err(format!("unknown estimator {other:?}"))),
        };
        let width = match &model {
            Model::Pca { model, .. } => model.mean().len(),
            Model::KernelPca { model, .. } => model.n_features(),
            Model::GreedyKpca { model, .. } => model.n_features(),
        };
        if !width.is_multiple_of(window) {
            return Err(fmt_err(format!(
                "inconsistent contents: samples of {width} values are not windows of {window} \
                 frames"
            )));
        }
        if let Some(l) = model.learned_preimage()
            && l.mean().len() != width
        {
            return Err(fmt_err(format!(
                "inconsistent contents: the learned pre-image maps to {} values, the model's \
                 samples have {width}",
                l.mean().len()
            )));
        }
        if !matches!(model, Model::Pca { .. }) {
            model.n_jobs()?;
            // Settings this crate does not know (another pre-image) are reported when
            // de-noising, not here: the model itself is valid.
            model.iteration_params()?;
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::EigenSolver;
    use crate::kernel::KernelSpec;

    #[test]
    fn params_from_json_are_checked() {
        let x = ndarray::array![[0.0, 0.0], [1.0, 0.5], [2.0, 0.1]];
        let opts = crate::KpcaOptions {
            n_components: 2,
            eigen_solver: EigenSolver::Dense,
        };
        let k = KernelPca::fit(x.view(), KernelSpec::gaussian(1.0).unwrap(), opts).unwrap();
        let mut m = Model::kernel_pca(k, &opts, &PreimageOptions::default());
        m.params_mut().set("max_iter", 2.5);
        assert!(
            m.preimage_options()
                .unwrap_err()
                .to_string()
                .contains("max_iter")
        );
        m.params_mut().set("max_iter", 3);
        m.params_mut().set("n_jobs", 0);
        assert!(m.n_jobs().is_err());
        m.params_mut().set("n_jobs", -1);
        assert_eq!(m.n_jobs().unwrap(), None);
        m.params_mut().set("init", "nearest");
        assert_eq!(m.preimage_options().unwrap().init, Start::Nearest);
    }
}

/// The crate README's examples, compiled and run as doctests.
#[doc = include_str!("../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
