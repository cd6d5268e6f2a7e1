//! Model files shared with the Python package: [`Model`] reads and writes exactly the files that
//! `est.save(path)` / `gkpca.load(path)` use.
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
//! Loading checks the magic, the version, the header length, the JSON, every dtype, shape and
//! bound, the checksum, the finiteness of every float array and scalar, and the consistency of
//! the model's parts; any failure is a [`GkpcaError::Format`] that says what is wrong.
//!
//! The temporal windows (`windows`: [`stack_windows`], [`window_counts`],
//! [`denoise_windowed`]) and the file helpers ([`write_atomic`], [`crc32`]) are here too:
//! the engine is their one owner, and Python's `_windows.py` calls them through `_core`.

use std::fs;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use ndarray::{Array1, Array2, ArrayView2};
use serde_json::{Map, Value};

use crate::eigen::EigenSolver;
use crate::error::{GkpcaError, Result};
use crate::greedy::{Basis, GreedyKpca, GreedyOptions, SelectionRecord};
use crate::kernel::{Kernel, KernelSpec};
use crate::kpca::KernelPca;
use crate::parallel::with_threads;
use crate::pca::Pca;
use crate::preimage::{
    self, BasisCoordinates, Denoised, LearnedPreimage, Method, PreimageOptions, Start, Valid,
};
use crate::select::{Selection, StopReason};
use crate::validate::check_matrix;

/// The eight bytes every model file starts with.
pub const MAGIC: [u8; 8] = *b"GKPCAMDL";
/// The format version this crate writes, and the newest it reads (version 1 files, without
/// the header checksum, are still read).
pub const FORMAT_VERSION: u32 = 2;
/// The largest JSON header accepted, in bytes (64 MiB).
pub const MAX_HEADER_LEN: u64 = 64 << 20;
/// Length of the fixed prefix common to every version: magic, version, header length.
pub const PREFIX_LEN: usize = 20;

/// Where the JSON header starts in a file of format `version`: after the common prefix, and
/// from version 2 on after the header's CRC-32 too.
///
/// # Example
/// ```
/// assert_eq!(gkpca::model::header_offset(1), 20);
/// assert_eq!(gkpca::model::header_offset(2), 24);
/// ```
pub fn header_offset(version: u32) -> usize {
    if version >= 2 {
        PREFIX_LEN + 4
    } else {
        PREFIX_LEN
    }
}

/// A JSON value, as stored in a model file's header (re-exported from `serde_json`).
pub use serde_json::Value as JsonValue;

mod windows;
pub use windows::{WINDOW_CHUNK, denoise_windowed, stack_windows, window_counts};

/// An estimator's constructor parameters as stored in a model file (Python's `get_params()`):
/// an ordered map of names to JSON values. Parameters read from a file are kept verbatim, so a
/// file loaded and saved again in Rust loads in Python with the same parameters.
///
/// # Example
/// ```
/// use gkpca::model::{JsonValue, Params};
/// let mut p = Params::new();
/// p.set("n_jobs", 2);
/// assert_eq!(p.get("n_jobs"), Some(&JsonValue::from(2)));
/// assert_eq!(p.get("tol"), None);
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Params(Map<String, Value>);

impl Params {
    /// No parameters (the estimator's defaults apply).
    pub fn new() -> Self {
        Params(Map::new())
    }
    /// The value of parameter `name`, if stored.
    pub fn get(&self, name: &str) -> Option<&JsonValue> {
        self.0.get(name)
    }
    /// Stores `value` under `name`, returning the previous value.
    pub fn set(&mut self, name: &str, value: impl Into<JsonValue>) -> Option<JsonValue> {
        self.0.insert(name.to_owned(), value.into())
    }
    /// The parameters in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &JsonValue)> {
        self.0.iter().map(|(k, v)| (k.as_str(), v))
    }
}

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
/// finite number > 0 and `units` a string (each optional).
fn check_motion(m: &Value) -> Result<()> {
    let Value::Object(o) = m else {
        return Err(fmt_err("header field \"motion\" is not an object"));
    };
    if let Some(n) = o.get("joint_names")
        && !n.as_array().is_some_and(|a| a.iter().all(Value::is_string))
    {
        return Err(fmt_err("motion.joint_names is not a list of strings"));
    }
    if let Some(f) = o.get("fps")
        && !f.as_f64().is_some_and(|v| v.is_finite() && v > 0.0)
    {
        return Err(fmt_err(format!(
            "motion.fps must be a finite number > 0, got {f}"
        )));
    }
    if let Some(u) = o.get("units")
        && !u.is_string()
    {
        return Err(fmt_err(format!("motion.units is not a string: {u}")));
    }
    Ok(())
}

fn fmt_err(msg: impl Into<String>) -> GkpcaError {
    GkpcaError::Format(msg.into())
}

/// A stored integer `>= 1` (`what` names it in the error), or `default` when absent or null.
fn positive_int(v: Option<&Value>, what: &str, default: usize) -> Result<usize> {
    match v {
        None | Some(Value::Null) => Ok(default),
        Some(v) => v
            .as_u64()
            .filter(|&n| n >= 1)
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| fmt_err(format!("{what} must be an integer >= 1, got {v}"))),
    }
}

/// A stored finite number `>= 0` (`what` names it in the error), or `default` when absent or
/// null.
fn nonneg_number(v: Option<&Value>, what: &str, default: f64) -> Result<f64> {
    match v {
        None | Some(Value::Null) => Ok(default),
        Some(v) => v
            .as_f64()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| fmt_err(format!("{what} must be a finite number >= 0, got {v}"))),
    }
}

fn solver_name(s: EigenSolver) -> &'static str {
    match s {
        EigenSolver::Auto => "auto",
        EigenSolver::Dense => "dense",
        EigenSolver::Lanczos => "lanczos",
        EigenSolver::Block => "block",
    }
}

/// `(name, sigma, degree, gamma, coef0)`; parameters the kernel does not use get Python's
/// defaults.
fn kernel_fields(k: &KernelSpec) -> (&'static str, f64, u32, f64, f64) {
    match *k {
        KernelSpec::Gaussian { sigma } => ("gaussian", sigma, 3, 1.0, 1.0),
        KernelSpec::Polynomial {
            degree,
            gamma,
            coef0,
        } => ("polynomial", 1.0, degree, gamma, coef0),
        _ => (k.name(), 1.0, 3, 1.0, 1.0),
    }
}

fn kernel_params_json(k: &KernelSpec) -> Value {
    let (name, sigma, degree, gamma, coef0) = kernel_fields(k);
    serde_json::json!({
        "kernel": name, "sigma": sigma, "degree": degree, "gamma": gamma, "coef0": coef0,
    })
}

/// `preimage_lambda` and `n_neighbors` where they differ from Python's defaults (the
/// parameters files saved before them did not have).
fn set_method_params(p: &mut Params, o: &PreimageOptions) {
    let d = PreimageOptions::default();
    if o.lambda != d.lambda {
        p.set("preimage_lambda", o.lambda);
    }
    if o.n_neighbors != d.n_neighbors {
        p.set("n_neighbors", o.n_neighbors);
    }
}

fn set_kernel_params(p: &mut Params, k: &KernelSpec) {
    let (name, sigma, degree, gamma, coef0) = kernel_fields(k);
    p.set("kernel", name);
    p.set("sigma", sigma);
    p.set("degree", degree);
    p.set("gamma", gamma);
    p.set("coef0", coef0);
}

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
        let mut params = Params::new();
        params.set("n_components", opts.n_components);
        set_kernel_params(&mut params, model.kernel());
        params.set("max_iter", preimage.max_iter);
        params.set("tol", preimage.tol);
        params.set("init", preimage.init.name());
        set_method_params(&mut params, preimage);
        params.set("eigen_solver", solver_name(opts.eigen_solver));
        params.set("n_jobs", Value::Null);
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
        let mut params = Params::new();
        let s = &opts.select;
        params.set("n_components", opts.n_components);
        set_kernel_params(&mut params, model.kernel());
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
        params.set("max_iter", preimage.max_iter);
        params.set("preimage_tol", preimage.tol);
        params.set("init", preimage.init.name());
        set_method_params(&mut params, preimage);
        params.set("eigen_solver", solver_name(opts.eigen_solver));
        params.set("n_jobs", Value::Null);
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
        self.run(x, method, &opts, self.n_jobs()?)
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
        self.run(x, Method::FixedPoint, opts, n_jobs)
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
        self.run(x, method, opts, n_jobs)
    }

    fn run(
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
        let bytes = fs::read(path).map_err(|e| GkpcaError::Io {
            path: path.display().to_string(),
            reason: format!("cannot read model file: {e}"),
        })?;
        Model::from_bytes(&bytes).map_err(|e| match e {
            GkpcaError::Format(msg) => GkpcaError::Format(format!("{}: {msg}", path.display())),
            other => GkpcaError::Format(format!("{}: {other}", path.display())),
        })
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
        write_atomic(path.as_ref(), &self.to_bytes()?)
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
        let mut w = DataWriter::default();
        let scalars = match self {
            Model::Pca { model, .. } => {
                w.f64_1("mean", &model.mean().to_vec());
                w.f64_2("components", model.components());
                w.f64_1("explained_variance", &model.explained_variance().to_vec());
                Value::Object(Map::new())
            }
            Model::KernelPca { model, .. } => {
                w.f64_2("x_train", model.x_train());
                w.f64_2("alpha", model.alpha());
                w.f64_1("eigenvalues", &model.eigenvalues().to_vec());
                w.f64_1("col_mean", &model.col_mean().to_vec());
                serde_json::json!({
                    "k_mean": model.k_mean(),
                    "kernel_params": kernel_params_json(model.kernel()),
                })
            }
            Model::GreedyKpca { model, seed, .. } => {
                let rec = model.selection().ok_or_else(|| {
                    fmt_err(
                        "cannot save a greedy kernel PCA model without its selection record \
                         (basis indices and residual curves)",
                    )
                })?;
                w.f64_2("x_basis", model.basis_x());
                w.f64_2("alpha", model.alpha());
                w.f64_1("eigenvalues", &model.eigenvalues().to_vec());
                w.f64_1("mean_coef", &model.mean_coef().to_vec());
                let idx: Vec<i64> = rec.indices.iter().map(|&i| i as i64).collect();
                w.i64_1("basis_indices", &idx);
                w.f64_1("residual_mean", &rec.residual_mean);
                w.f64_1("residual_max", &rec.residual_max);
                serde_json::json!({
                    "kernel_params": kernel_params_json(model.kernel()),
                    "basis": model.basis_kind().name(),
                    "stop": rec.stop.name(),
                    "seed": seed,
                })
            }
        };
        let mut scalars = scalars;
        if let Value::Object(map) = &mut scalars {
            map.insert("window".into(), Value::from(self.window()));
            if let Some(l) = self.learned_preimage() {
                w.f64_2("preimage_beta", l.beta());
                w.f64_2("preimage_coef", l.coef());
                w.f64_1("preimage_mean", &l.mean().to_vec());
                map.insert("preimage_sigma".into(), Value::from(l.sigma()));
                map.insert("preimage_alpha".into(), Value::from(l.alpha()));
            }
        }
        let crc = crc32(&w.data);
        let mut header = serde_json::json!({
            "format": "gkpca-model",
            "gkpca_version": env!("CARGO_PKG_VERSION"),
            "estimator": self.estimator(),
            "params": Value::Object(self.params().0.clone()),
            "scalars": scalars,
            "arrays": Value::Object(w.meta),
            "data_nbytes": w.data.len(),
            "data_crc32": crc,
        });
        if let (Some(m), Value::Object(h)) = (self.motion(), &mut header) {
            h.insert("motion".into(), m.clone());
        }
        let hb = serde_json::to_vec(&header)
            .map_err(|e| fmt_err(format!("cannot encode the header: {e}")))?;
        let mut out = Vec::with_capacity(header_offset(FORMAT_VERSION) + hb.len() + w.data.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(hb.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32(&hb).to_le_bytes());
        out.extend_from_slice(&hb);
        out.extend_from_slice(&w.data);
        Ok(out)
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
        let file = RawFile::parse(bytes)?;
        let inconsistent = |e: GkpcaError| match e {
            GkpcaError::Format(m) => fmt_err(format!("inconsistent contents: {m}")),
            other => fmt_err(format!("inconsistent contents: {other}")),
        };
        let window = positive_int(file.scalars.get("window"), "scalar window", 1)?;
        let motion = file.motion.clone();
        if file.params.get("n_components").is_none() {
            return Err(fmt_err("parameter n_components is missing"));
        }
        let has_learned = ["preimage_beta", "preimage_coef", "preimage_mean"]
            .iter()
            .filter(|k| file.arrays.contains_key(**k))
            .count();
        let says_learned = file.params.get("preimage") == Some(&Value::from("learned"));
        if has_learned > 0 && !says_learned {
            return Err(fmt_err(
                "parameter preimage is missing or not \"learned\", but the file holds a learned \
                 pre-image",
            ));
        }
        if says_learned && has_learned < 3 {
            return Err(fmt_err(
                "parameter preimage is \"learned\", but the learned pre-image's arrays are \
                 missing",
            ));
        }
        let learned = if file.arrays.contains_key("preimage_coef") {
            Some(
                LearnedPreimage::from_parts(
                    file.f64_2("preimage_beta")?,
                    file.f64_2("preimage_coef")?,
                    file.f64_1("preimage_mean")?,
                    file.scalar_f64("preimage_sigma")?,
                    file.scalar_f64("preimage_alpha")?,
                )
                .map_err(inconsistent)?,
            )
        } else {
            None
        };
        // reported after the model's own checks, which name a wrong shape more precisely
        let tiling = file.check_tiling();
        let model = match file.estimator.as_str() {
            "PCADenoiser" => {
                let model = Pca::from_parts(
                    file.f64_1("mean")?,
                    file.f64_2("components")?,
                    file.f64_1("explained_variance")?,
                )
                .map_err(inconsistent)?;
                Model::Pca {
                    model,
                    params: file.params,
                    window,
                    motion,
                }
            }
            "KernelPCADenoiser" => {
                let kernel = file.kernel()?;
                let k_mean = file.scalar_f64("k_mean")?;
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
                    params: file.params,
                    window,
                    learned,
                    motion,
                }
            }
            "GreedyKernelPCADenoiser" => {
                let kernel = file.kernel()?;
                let basis = Basis::parse(file.scalar_str("basis")?)
                    .map_err(|e| fmt_err(format!("scalar basis: {e}")))?;
                let stop = StopReason::parse(file.scalar_str("stop")?)
                    .map_err(|e| fmt_err(format!("scalar stop: {e}")))?;
                let seed = file
                    .scalars
                    .get("seed")
                    .and_then(Value::as_u64)
                    .ok_or_else(|| {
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
                    params: file.params,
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
        tiling?;
        Ok(model)
    }
}

/// Accumulates the data section and the `arrays` header entry.
#[derive(Default)]
struct DataWriter {
    data: Vec<u8>,
    meta: Map<String, Value>,
}

impl DataWriter {
    fn push(
        &mut self,
        name: &str,
        dtype: &str,
        shape: &[usize],
        bytes: impl Iterator<Item = [u8; 8]>,
    ) {
        let offset = self.data.len();
        for b in bytes {
            self.data.extend_from_slice(&b);
        }
        self.meta.insert(
            name.to_owned(),
            serde_json::json!({ "dtype": dtype, "shape": shape, "offset": offset }),
        );
    }
    fn f64_1(&mut self, name: &str, v: &[f64]) {
        self.push(name, "<f8", &[v.len()], v.iter().map(|x| x.to_le_bytes()));
    }
    fn f64_2(&mut self, name: &str, a: ArrayView2<'_, f64>) {
        // `iter` walks in logical (C) order whatever the memory layout.
        self.push(name, "<f8", a.shape(), a.iter().map(|x| x.to_le_bytes()));
    }
    fn i64_1(&mut self, name: &str, v: &[i64]) {
        self.push(name, "<i8", &[v.len()], v.iter().map(|x| x.to_le_bytes()));
    }
}

/// One array's description in the header.
struct ArrayDesc {
    dtype: &'static str,
    shape: Vec<usize>,
    offset: usize,
}

/// A parsed and checked file, before its parts are assembled into a model.
struct RawFile<'a> {
    motion: Option<Value>,
    estimator: String,
    params: Params,
    scalars: Map<String, Value>,
    arrays: Map<String, Value>,
    data: &'a [u8],
}

impl<'a> RawFile<'a> {
    fn parse(bytes: &'a [u8]) -> Result<Self> {
        if bytes.len() < PREFIX_LEN {
            return Err(fmt_err(format!(
                "truncated ({} bytes; the fixed prefix alone is {PREFIX_LEN})",
                bytes.len()
            )));
        }
        if bytes[..8] != MAGIC {
            return Err(fmt_err("wrong magic bytes (not a gkpca model file)"));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version > FORMAT_VERSION {
            return Err(fmt_err(format!(
                "format version {version} is newer than this gkpca supports ({FORMAT_VERSION}); \
                 upgrade gkpca"
            )));
        }
        if version < 1 {
            return Err(fmt_err(format!("unknown format version {version}")));
        }
        let hlen = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
        let rest = (bytes.len() - PREFIX_LEN) as u64;
        if hlen > MAX_HEADER_LEN || hlen > rest {
            return Err(fmt_err(format!(
                "truncated or corrupt header (length {hlen}, file {} bytes)",
                bytes.len()
            )));
        }
        let start = header_offset(version);
        if bytes.len() < start {
            return Err(fmt_err(format!(
                "truncated ({} bytes; the fixed prefix alone is {start})",
                bytes.len()
            )));
        }
        let rest = (bytes.len() - start) as u64;
        if hlen > rest {
            return Err(fmt_err(format!(
                "truncated or corrupt header (length {hlen}, file {} bytes)",
                bytes.len()
            )));
        }
        let hend = start + hlen as usize;
        if version >= 2 {
            let stored = u32::from_le_bytes(bytes[20..24].try_into().expect("4 bytes"));
            if crc32(&bytes[start..hend]) != stored {
                return Err(fmt_err(
                    "header checksum mismatch (file corrupted or tampered with)",
                ));
            }
        }
        let header: Value = serde_json::from_slice(&bytes[start..hend])
            .map_err(|e| fmt_err(format!("header is not valid JSON ({e})")))?;
        let Value::Object(mut header) = header else {
            return Err(fmt_err("header is not a JSON object"));
        };
        let mut take_obj = |key: &str| -> Result<Map<String, Value>> {
            match header.remove(key) {
                Some(Value::Object(m)) => Ok(m),
                Some(_) => Err(fmt_err(format!("header field {key:?} is not an object"))),
                None => Err(fmt_err(format!("header misses the field {key:?}"))),
            }
        };
        let params = Params(take_obj("params")?);
        let scalars = take_obj("scalars")?;
        let arrays = take_obj("arrays")?;
        match header.get("format") {
            Some(Value::String(s)) if s == "gkpca-model" => {}
            Some(v) => {
                return Err(fmt_err(format!(
                    "header field \"format\" is {v}, not \"gkpca-model\""
                )));
            }
            None => return Err(fmt_err("header misses the field \"format\"")),
        }
        let estimator = match header.get("estimator") {
            Some(Value::String(s)) => s.clone(),
            _ => {
                return Err(fmt_err(
                    "header field \"estimator\" is missing or not a string",
                ));
            }
        };
        let int = |key: &str| -> Result<u64> {
            header.get(key).and_then(Value::as_u64).ok_or_else(|| {
                fmt_err(format!(
                    "header field {key:?} is missing or not a non-negative integer"
                ))
            })
        };
        let nbytes = int("data_nbytes")?;
        let crc = int("data_crc32")?;
        let data = &bytes[hend..];
        if data.len() as u64 != nbytes {
            return Err(fmt_err(format!(
                "data section has {} bytes, header says {nbytes} (truncated?)",
                data.len()
            )));
        }
        if u64::from(crc32(data)) != crc {
            return Err(fmt_err(
                "data checksum mismatch (file corrupted or tampered with)",
            ));
        }
        let motion = match header.get("motion") {
            None => None,
            Some(m) => {
                check_motion(m)?;
                Some(m.clone())
            }
        };
        let file = RawFile {
            motion,
            estimator,
            params,
            scalars,
            arrays,
            data,
        };
        // Every described array must be well-formed and finite, known to this reader or not
        // (that they tile the data section is checked once the model is assembled, so that a
        // wrong shape is reported as such first).
        for name in file.arrays.keys() {
            let d = file.desc(name)?;
            if d.dtype == "<f8" {
                file.decode_f64(name, &d)?;
            }
        }
        Ok(file)
    }

    /// The arrays, in the order of their offsets, tile the data section: each starts where
    /// the previous one ends, with no gap or overlap.
    fn check_tiling(&self) -> Result<()> {
        let mut sections = Vec::with_capacity(self.arrays.len());
        for name in self.arrays.keys() {
            let d = self.desc(name)?;
            sections.push((
                d.offset,
                8 * d.shape.iter().product::<usize>(),
                name.clone(),
            ));
        }
        sections.sort();
        let mut end = 0usize;
        for (offset, size, name) in &sections {
            if *offset != end {
                let what = if *offset < end {
                    "overlaps the previous array"
                } else {
                    "leaves a gap before it"
                };
                return Err(fmt_err(format!(
                    "array {name:?} at offset {offset} {what} (expected offset {end})"
                )));
            }
            end = offset + size;
        }
        if end != self.data.len() {
            return Err(fmt_err(format!(
                "the arrays end at byte {end} of the {}-byte data section",
                self.data.len()
            )));
        }
        Ok(())
    }

    fn desc(&self, name: &str) -> Result<ArrayDesc> {
        let m = self
            .arrays
            .get(name)
            .ok_or_else(|| fmt_err(format!("array {name:?} is missing")))?;
        let bad = || fmt_err(format!("array {name:?} has a malformed description {m}"));
        let dtype = match m.get("dtype").and_then(Value::as_str) {
            Some("<f8") => "<f8",
            Some("<i8") => "<i8",
            Some(other) => {
                return Err(fmt_err(format!(
                    "array {name:?} has dtype {other:?}; expected \"<f8\" or \"<i8\""
                )));
            }
            None => return Err(bad()),
        };
        let shape = m
            .get("shape")
            .and_then(Value::as_array)
            .ok_or_else(bad)?
            .iter()
            .map(|s| s.as_u64().and_then(|s| usize::try_from(s).ok()))
            .collect::<Option<Vec<usize>>>()
            .ok_or_else(|| fmt_err(format!("array {name:?}: bad shape in {m}")))?;
        let offset = m
            .get("offset")
            .and_then(Value::as_u64)
            .and_then(|o| usize::try_from(o).ok())
            .ok_or_else(|| fmt_err(format!("array {name:?}: bad offset in {m}")))?;
        if offset % 8 != 0 {
            return Err(fmt_err(format!(
                "array {name:?}: offset {offset} is not a multiple of 8"
            )));
        }
        let nbytes = shape
            .iter()
            .try_fold(8usize, |acc, &s| acc.checked_mul(s))
            .ok_or_else(|| fmt_err(format!("array {name:?}: shape {shape:?} is too large")))?;
        if offset
            .checked_add(nbytes)
            .is_none_or(|end| end > self.data.len())
        {
            return Err(fmt_err(format!(
                "array {name:?} (shape {shape:?}, offset {offset}) runs past the end of the data \
                 section ({} bytes)",
                self.data.len()
            )));
        }
        Ok(ArrayDesc {
            dtype,
            shape,
            offset,
        })
    }

    fn words(&self, d: &ArrayDesc) -> impl Iterator<Item = [u8; 8]> + '_ {
        let n: usize = d.shape.iter().product();
        self.data[d.offset..d.offset + 8 * n]
            .chunks_exact(8)
            .map(|c| c.try_into().expect("8 bytes"))
    }

    fn decode_f64(&self, name: &str, d: &ArrayDesc) -> Result<Vec<f64>> {
        let v: Vec<f64> = self.words(d).map(f64::from_le_bytes).collect();
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(fmt_err(format!(
                "array {name:?} holds a non-finite value ({}) at flat index {i}",
                v[i]
            )));
        }
        Ok(v)
    }

    fn typed(&self, name: &str, dtype: &str, ndim: usize) -> Result<ArrayDesc> {
        let d = self.desc(name)?;
        if d.dtype != dtype {
            return Err(fmt_err(format!(
                "array {name:?} has dtype {:?}; expected {dtype:?}",
                d.dtype
            )));
        }
        if d.shape.len() != ndim {
            return Err(fmt_err(format!(
                "array {name:?} has shape {:?}; expected {ndim} dimension(s)",
                d.shape
            )));
        }
        Ok(d)
    }

    fn f64_1(&self, name: &str) -> Result<Array1<f64>> {
        let d = self.typed(name, "<f8", 1)?;
        Ok(Array1::from(self.decode_f64(name, &d)?))
    }

    fn f64_2(&self, name: &str) -> Result<Array2<f64>> {
        let d = self.typed(name, "<f8", 2)?;
        let v = self.decode_f64(name, &d)?;
        Ok(Array2::from_shape_vec((d.shape[0], d.shape[1]), v).expect("size checked"))
    }

    fn i64_1(&self, name: &str) -> Result<Vec<i64>> {
        let d = self.typed(name, "<i8", 1)?;
        Ok(self.words(&d).map(i64::from_le_bytes).collect())
    }

    fn scalar_f64(&self, name: &str) -> Result<f64> {
        self.scalars
            .get(name)
            .and_then(Value::as_f64)
            .filter(|v| v.is_finite())
            .ok_or_else(|| fmt_err(format!("scalar {name} is missing or not a finite number")))
    }

    fn scalar_str(&self, name: &str) -> Result<&str> {
        self.scalars
            .get(name)
            .and_then(Value::as_str)
            .ok_or_else(|| fmt_err(format!("scalar {name} is missing or not a string")))
    }

    fn kernel(&self) -> Result<KernelSpec> {
        let kp = self
            .scalars
            .get("kernel_params")
            .and_then(Value::as_object)
            .ok_or_else(|| fmt_err("scalar kernel_params is missing or not an object"))?;
        let name = kp
            .get("kernel")
            .and_then(Value::as_str)
            .ok_or_else(|| fmt_err("kernel_params.kernel is missing or not a string"))?;
        let num = |key: &str, default: f64| -> Result<f64> {
            match kp.get(key) {
                None => Ok(default),
                Some(v) => v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                    fmt_err(format!("kernel_params.{key} is not a finite number: {v}"))
                }),
            }
        };
        let degree = match kp.get("degree") {
            None => 3,
            Some(v) => v
                .as_u64()
                .and_then(|d| u32::try_from(d).ok())
                .ok_or_else(|| fmt_err(format!("kernel_params.degree is not an integer: {v}")))?,
        };
        KernelSpec::from_name(
            name,
            num("sigma", 1.0)?,
            degree,
            num("gamma", 1.0)?,
            num("coef0", 1.0)?,
        )
        .map_err(|e| fmt_err(format!("kernel_params: {e}")))
    }
}

/// Writes `data` to `path` through a new temporary file in the same folder and a rename, so
/// readers never see a partial file; the temporary file is removed on failure.
///
/// # Example
/// ```
/// let dir = std::env::temp_dir().join(format!("gkpca-doc-atomic-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// gkpca::model::write_atomic(&dir.join("x.bin"), b"abc").unwrap();
/// assert_eq!(std::fs::read(dir.join("x.bin")).unwrap(), b"abc");
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let io = |e: std::io::Error, what: &str| GkpcaError::Io {
        path: path.display().to_string(),
        reason: format!("{what}: {e}"),
    };
    let name = path
        .file_name()
        .ok_or_else(|| GkpcaError::Io {
            path: path.display().to_string(),
            reason: "not a file path".into(),
        })?
        .to_string_lossy();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let tmp = dir.join(format!(
        ".{name}.{}.{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| io(e, "cannot create a temporary file"))?;
        f.write_all(data).map_err(|e| io(e, "cannot write"))?;
        f.sync_all().map_err(|e| io(e, "cannot sync"))?;
        drop(f);
        fs::rename(&tmp, path).map_err(|e| io(e, "cannot rename the temporary file"))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// CRC-32 of `data` (the IEEE polynomial, reflected: the checksum of zlib, PNG and Python's
/// `zlib.crc32`), table-driven.
///
/// # Example
/// ```
/// assert_eq!(gkpca::model::crc32(b"123456789"), 0xCBF4_3926);
/// assert_eq!(gkpca::model::crc32(b""), 0);
/// ```
pub fn crc32(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };
    let mut c = !0u32;
    for &b in data {
        c = TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_zlib() {
        // zlib.crc32(b"The quick brown fox jumps over the lazy dog") == 0x414FA339
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }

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
