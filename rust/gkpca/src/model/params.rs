//! An estimator's stored parameters ([`Params`], Python's `get_params()`) and the mapping of
//! the engine's options and kernels to and from them and the header's scalars.

use serde_json::{Map, Value};

use super::format::fmt_err;
use crate::eigen::EigenSolver;
use crate::error::Result;
use crate::kernel::{Kernel, KernelSpec};
use crate::preimage::PreimageOptions;

/// A JSON value, as stored in a model file's header (re-exported from `serde_json`).
pub use serde_json::Value as JsonValue;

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
pub struct Params(pub(crate) Map<String, Value>);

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

/// A stored integer `>= 1` (`what` names it in the error), or `default` when absent or null.
pub(crate) fn positive_int(v: Option<&Value>, what: &str, default: usize) -> Result<usize> {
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
pub(crate) fn nonneg_number(v: Option<&Value>, what: &str, default: f64) -> Result<f64> {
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

/// The `kernel_params` scalar of a kernel model.
pub(crate) fn kernel_params_json(k: &KernelSpec) -> Value {
    let (name, sigma, degree, gamma, coef0) = kernel_fields(k);
    serde_json::json!({
        "kernel": name, "sigma": sigma, "degree": degree, "gamma": gamma, "coef0": coef0,
    })
}

/// The parameters every kernel model stores: `n_components`, the kernel's (`kernel`,
/// `sigma`, `degree`, `gamma`, `coef0`), `eigen_solver`, `n_jobs` (null: all cores) and the
/// pre-image settings (`max_iter`, `tol_key` — `tol` or `preimage_tol` —, `init`, and
/// `preimage_lambda` and `n_neighbors` where they differ from Python's defaults, the
/// parameters files saved before them did not have).
pub(crate) fn kernel_model_params(
    n_components: usize,
    kernel: &KernelSpec,
    eigen_solver: EigenSolver,
    preimage: &PreimageOptions,
    tol_key: &str,
) -> Params {
    let mut p = Params::new();
    let (name, sigma, degree, gamma, coef0) = kernel_fields(kernel);
    p.set("n_components", n_components);
    p.set("kernel", name);
    p.set("sigma", sigma);
    p.set("degree", degree);
    p.set("gamma", gamma);
    p.set("coef0", coef0);
    p.set("eigen_solver", solver_name(eigen_solver));
    p.set("n_jobs", Value::Null);
    p.set("max_iter", preimage.max_iter);
    p.set(tol_key, preimage.tol);
    p.set("init", preimage.init.name());
    let d = PreimageOptions::default();
    if preimage.lambda != d.lambda {
        p.set("preimage_lambda", preimage.lambda);
    }
    if preimage.n_neighbors != d.n_neighbors {
        p.set("n_neighbors", preimage.n_neighbors);
    }
    p
}

/// The scalar `name`, a finite number.
pub(crate) fn scalar_f64(s: &Map<String, Value>, name: &str) -> Result<f64> {
    s.get(name)
        .and_then(Value::as_f64)
        .filter(|v| v.is_finite())
        .ok_or_else(|| fmt_err(format!("scalar {name} is missing or not a finite number")))
}

/// The scalar `name`, a string.
pub(crate) fn scalar_str<'a>(s: &'a Map<String, Value>, name: &str) -> Result<&'a str> {
    s.get(name)
        .and_then(Value::as_str)
        .ok_or_else(|| fmt_err(format!("scalar {name} is missing or not a string")))
}

/// The kernel stored in the scalar `kernel_params` (Python's defaults for missing fields).
pub(crate) fn kernel_from_scalars(s: &Map<String, Value>) -> Result<KernelSpec> {
    let kp = s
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
            Some(v) => v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| fmt_err(format!("kernel_params.{key} is not a finite number: {v}"))),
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
