//! Bindings of the reduced-set selection (`greedy_select`) and the GKPCA model
//! (`GreedyKpcaModel`). Conversion, GIL release and error mapping only.

use gkpca::EigenSolver;
use gkpca::greedy::{Basis, GreedyKpca, SelectionRecord};
use gkpca::select::{Blocking, SelectOptions, Selection, StopReason, select};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{PyRes, compute, kernel_model_pymethods, kernel_spec, owned1, owned2};

#[allow(clippy::too_many_arguments)]
fn select_options(
    selection: &str,
    lookahead: usize,
    n_basis: Option<usize>,
    fraction: Option<f64>,
    tol: Option<f64>,
    tol_mean: Option<f64>,
    seed: u64,
) -> PyRes<SelectOptions> {
    Ok(SelectOptions {
        selection: Selection::parse(selection, lookahead)?,
        n_basis,
        fraction,
        tol_max: tol,
        tol_mean,
        seed,
        blocking: Blocking::Auto,
    })
}

/// The engine's cap on the basis size for `n` frames (`SelectOptions::count_limit`): `n_basis`,
/// else `round(fraction · n)` clamped to `1..=n`. Python's distributed selection asks here
/// instead of re-deriving the rule.
#[pyfunction]
#[pyo3(signature = (n, n_basis=None, fraction=None))]
pub fn select_count_limit(n: usize, n_basis: Option<usize>, fraction: Option<f64>) -> PyRes<usize> {
    let o = select_options("greedy", 10, n_basis, fraction, None, None, 0)?;
    Ok(o.count_limit(n)?)
}

/// The engine's stopping rule after the `steps`-th step of a greedy selection over `n`
/// frames (`ValidSelectOptions::stop_after`): "tol", "tol_mean", "count" or None to go on.
/// Python's distributed selection asks here instead of re-deriving the rules.
#[pyfunction]
#[pyo3(signature = (n, steps, residual_max, residual_mean, n_basis=None, fraction=None, tol=None, tol_mean=None))]
#[allow(clippy::too_many_arguments)]
pub fn select_stop(
    n: usize,
    steps: usize,
    residual_max: f64,
    residual_mean: f64,
    n_basis: Option<usize>,
    fraction: Option<f64>,
    tol: Option<f64>,
    tol_mean: Option<f64>,
) -> PyRes<Option<&'static str>> {
    let o = select_options("greedy", 10, n_basis, fraction, tol, tol_mean, 0)?.validate(n)?;
    Ok(o.stop_after(steps, residual_max, residual_mean)
        .map(|r| r.name()))
}

/// Reduced-set selection; returns a dict with `indices` (selection order), `residual_mean`,
/// `residual_max` (per step), `residuals` (final, per frame), `stop` and, if asked, `factor`.
/// `blocked=False` runs greedy step by step (the reference; bit-identical, slower).
#[pyfunction]
#[pyo3(signature = (x, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0, selection="greedy", lookahead=10, n_basis=None, fraction=None, tol=None, tol_mean=None, seed=0, return_factor=false, n_jobs=None, blocked=true))]
#[allow(clippy::too_many_arguments)]
fn greedy_select<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    kernel: &str,
    sigma: f64,
    degree: u32,
    gamma: f64,
    coef0: f64,
    selection: &str,
    lookahead: usize,
    n_basis: Option<usize>,
    fraction: Option<f64>,
    tol: Option<f64>,
    tol_mean: Option<f64>,
    seed: u64,
    return_factor: bool,
    n_jobs: Option<usize>,
    blocked: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
    let opts = SelectOptions {
        blocking: if blocked {
            Blocking::Auto
        } else {
            Blocking::Off
        },
        ..select_options(selection, lookahead, n_basis, fraction, tol, tol_mean, seed)?
    };
    let x = owned2(&x);
    let s = compute(py, n_jobs, || select(x.view(), &spec, &opts))?;
    let out = PyDict::new(py);
    let idx: Vec<i64> = s.indices.iter().map(|&i| i as i64).collect();
    out.set_item("indices", idx.into_pyarray(py))?;
    out.set_item("residual_mean", s.residual_mean.into_pyarray(py))?;
    out.set_item("residual_max", s.residual_max.into_pyarray(py))?;
    out.set_item("residuals", s.residuals.into_pyarray(py))?;
    out.set_item("stop", s.stop.name())?;
    if return_factor {
        out.set_item("factor", s.factor.into_pyarray(py))?;
    }
    Ok(out)
}

/// A fitted reduced-set kernel PCA model (engine object behind
/// `gkpca.GreedyKernelPCADenoiser`).
#[pyclass(module = "gkpca._core", name = "GreedyKpcaModel", frozen)]
pub(crate) struct PyGreedyKpca {
    pub(crate) inner: GreedyKpca,
}

kernel_model_pymethods!(PyGreedyKpca, {
    /// Selects basis frames among the rows of `x` and fits the axes. `n_components=None`
    /// keeps `min(default_components, M)` axes.
    #[staticmethod]
    #[pyo3(signature = (x, n_components=None, default_components=None, basis="subset", kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0, selection="greedy", lookahead=10, n_basis=None, fraction=None, tol=None, tol_mean=None, seed=0, eigen_solver="auto", n_jobs=None))]
    #[allow(clippy::too_many_arguments)]
    fn fit(
        py: Python<'_>,
        x: PyReadonlyArray2<'_, f64>,
        n_components: Option<usize>,
        default_components: Option<usize>,
        basis: &str,
        kernel: &str,
        sigma: f64,
        degree: u32,
        gamma: f64,
        coef0: f64,
        selection: &str,
        lookahead: usize,
        n_basis: Option<usize>,
        fraction: Option<f64>,
        tol: Option<f64>,
        tol_mean: Option<f64>,
        seed: u64,
        eigen_solver: &str,
        n_jobs: Option<usize>,
    ) -> PyRes<Self> {
        let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
        let basis = Basis::parse(basis)?;
        let solver = EigenSolver::parse(eigen_solver)?;
        let opts = select_options(selection, lookahead, n_basis, fraction, tol, tol_mean, seed)?;
        let x = owned2(&x);
        let inner = compute(py, n_jobs, || {
            let sel = select(x.view(), &spec, &opts)?;
            let k = n_components.unwrap_or_else(|| defaults(default_components, sel.indices.len()));
            GreedyKpca::from_selection(x.view(), spec, sel, basis, k, solver)
        })?;
        Ok(PyGreedyKpca { inner })
    }

    /// Fits the subset basis on frames selected elsewhere (the distributed selection): the
    /// basis frames in selection order and their selection record.
    #[staticmethod]
    #[pyo3(signature = (x_basis, indices, residual_mean, residual_max, stop, n_components, default_components=None, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0, eigen_solver="auto", n_jobs=None))]
    #[allow(clippy::too_many_arguments)]
    fn fit_subset(
        py: Python<'_>,
        x_basis: PyReadonlyArray2<'_, f64>,
        indices: PyReadonlyArray1<'_, i64>,
        residual_mean: PyReadonlyArray1<'_, f64>,
        residual_max: PyReadonlyArray1<'_, f64>,
        stop: &str,
        n_components: Option<usize>,
        default_components: Option<usize>,
        kernel: &str,
        sigma: f64,
        degree: u32,
        gamma: f64,
        coef0: f64,
        eigen_solver: &str,
        n_jobs: Option<usize>,
    ) -> PyRes<Self> {
        let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
        let solver = EigenSolver::parse(eigen_solver)?;
        let raw = indices.as_array();
        if raw.iter().any(|&v| v < 0) {
            return Err(gkpca::GkpcaError::Format("negative basis index".into()).into());
        }
        let record = SelectionRecord {
            indices: raw.iter().map(|&v| v as usize).collect(),
            residual_mean: residual_mean.as_array().to_vec(),
            residual_max: residual_max.as_array().to_vec(),
            stop: StopReason::parse(stop)?,
        };
        let xb = owned2(&x_basis);
        let m = xb.nrows();
        let k = n_components.unwrap_or_else(|| defaults(default_components, m));
        let inner = compute(py, n_jobs, move || {
            GreedyKpca::from_subset(xb.view(), spec, record, k, solver)
        })?;
        Ok(PyGreedyKpca { inner })
    }

    /// Rebuilds a model from its arrays.
    #[staticmethod]
    #[pyo3(signature = (x_basis, alpha, eigenvalues, mean_coef, basis="subset", indices=None, residual_mean=None, residual_max=None, stop="count", kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        py: Python<'_>,
        x_basis: PyReadonlyArray2<'_, f64>,
        alpha: PyReadonlyArray2<'_, f64>,
        eigenvalues: PyReadonlyArray1<'_, f64>,
        mean_coef: PyReadonlyArray1<'_, f64>,
        basis: &str,
        indices: Option<PyReadonlyArray1<'_, i64>>,
        residual_mean: Option<PyReadonlyArray1<'_, f64>>,
        residual_max: Option<PyReadonlyArray1<'_, f64>>,
        stop: &str,
        kernel: &str,
        sigma: f64,
        degree: u32,
        gamma: f64,
        coef0: f64,
    ) -> PyRes<Self> {
        let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
        let record = match (indices, residual_mean, residual_max) {
            (Some(i), Some(a), Some(b)) => {
                let raw = i.as_array();
                if raw.iter().any(|&v| v < 0) {
                    return Err(gkpca::GkpcaError::Format("negative basis index".into()).into());
                }
                Some(SelectionRecord {
                    indices: raw.iter().map(|&v| v as usize).collect(),
                    residual_mean: a.as_array().to_vec(),
                    residual_max: b.as_array().to_vec(),
                    stop: StopReason::parse(stop)?,
                })
            }
            _ => None,
        };
        let basis = Basis::parse(basis)?;
        let (xb, al, ev, mc) = (
            owned2(&x_basis),
            owned2(&alpha),
            owned1(&eigenvalues),
            owned1(&mean_coef),
        );
        // Computes K_B in parallel: through `compute`, like every engine call, so that it runs
        // without the GIL and on a pool that exists after fork.
        let inner = compute(py, None, move || {
            GreedyKpca::from_parts(spec, basis, xb, al, ev, mc, record)
        })?;
        Ok(PyGreedyKpca { inner })
    }

    /// The basis frames, M × d, in selection order.
    #[getter]
    fn x_basis<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.basis_x().to_owned().into_pyarray(py)
    }
    #[getter]
    fn mean_coef<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean_coef().to_owned().into_pyarray(py)
    }
    #[getter]
    fn n_basis(&self) -> usize {
        self.inner.n_basis()
    }
    #[getter]
    fn basis(&self) -> &'static str {
        self.inner.basis_kind().name()
    }
    /// Indices of the basis frames in the training set (selection order), or None.
    #[getter]
    fn basis_indices<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<i64>>> {
        self.inner.selection().map(|r| {
            let v: Vec<i64> = r.indices.iter().map(|&i| i as i64).collect();
            v.into_pyarray(py)
        })
    }
    #[getter]
    fn residual_mean<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner
            .selection()
            .map(|r| r.residual_mean.clone().into_pyarray(py))
    }
    #[getter]
    fn residual_max<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner
            .selection()
            .map(|r| r.residual_max.clone().into_pyarray(py))
    }
    #[getter]
    fn stop(&self) -> Option<&'static str> {
        self.inner.selection().map(|r| r.stop.name())
    }
});

/// Adds the greedy KPCA functions and classes to the module.
/// The axes kept for `n_components=None` among `m` basis frames: the engine's default
/// (`gkpca::kpca::default_components`), or `min(default, m)` for an explicit `default`.
fn defaults(default: Option<usize>, m: usize) -> usize {
    match default {
        Some(d) => d.min(m).max(1),
        None => gkpca::kpca::default_components(m),
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DEFAULT_COMPONENTS", gkpca::kpca::DEFAULT_COMPONENTS)?;
    m.add_class::<PyGreedyKpca>()?;
    m.add_function(wrap_pyfunction!(greedy_select, m)?)?;
    m.add_function(wrap_pyfunction!(select_count_limit, m)?)?;
    m.add_function(wrap_pyfunction!(select_stop, m)?)?;
    Ok(())
}
