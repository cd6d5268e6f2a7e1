//! Bindings of the pre-images (`gkpca::preimage`): the classes `BasisCoordinates` and
//! `LearnedPreimageModel`, the generic bodies of the kernel model methods
//! `basis_coordinates`, `learn_preimage` and `denoise_with` (generated for every kernel model
//! class by `kernel_model_pymethods!`), and the names of the methods and starts. Conversion,
//! GIL release, errors only: the method is parsed by the engine (`Method::parse`).

use gkpca::preimage::{
    self, BasisCoordinates, LearnedOptions, LearnedPreimage, Method, Projector, Start,
};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{PyRes, compute, denoised_to_py, owned1, owned2};

/// Coordinates of a model's basis frames on its principal axes and their feature-space
/// residuals (what the Kwok–Tsang pre-image searches).
#[pyclass(module = "gkpca._core", name = "BasisCoordinates", frozen)]
pub(crate) struct PyBasisCoordinates {
    pub(crate) inner: BasisCoordinates,
}

#[pymethods]
impl PyBasisCoordinates {
    /// β of the basis frames, M × k.
    #[getter]
    fn beta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.beta().to_owned().into_pyarray(py)
    }
    /// |Φ(b_i) - PΦ(b_i)|² per basis frame.
    #[getter]
    fn residual<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.residual().to_owned().into_pyarray(py)
    }
    #[getter]
    fn n_components(&self) -> usize {
        self.inner.n_components()
    }
}

/// A learned (kernel ridge regression) pre-image: coordinates β → poses.
#[pyclass(module = "gkpca._core", name = "LearnedPreimageModel", frozen)]
pub(crate) struct PyLearnedPreimage {
    pub(crate) inner: LearnedPreimage,
}

#[pymethods]
impl PyLearnedPreimage {
    /// Rebuilds a learned pre-image from its arrays.
    #[staticmethod]
    fn from_parts(
        beta: PyReadonlyArray2<'_, f64>,
        coef: PyReadonlyArray2<'_, f64>,
        mean: PyReadonlyArray1<'_, f64>,
        sigma: f64,
        alpha: f64,
    ) -> PyRes<Self> {
        let inner =
            LearnedPreimage::from_parts(owned2(&beta), owned2(&coef), owned1(&mean), sigma, alpha)?;
        Ok(PyLearnedPreimage { inner })
    }

    /// Poses predicted from coordinates `beta` (n × k).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        beta: PyReadonlyArray2<'py, f64>,
    ) -> PyRes<Bound<'py, PyArray2<f64>>> {
        let b = owned2(&beta);
        let z = compute(py, None, || self.inner.predict(b.view()))?;
        Ok(z.into_pyarray(py))
    }

    #[getter]
    fn beta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.beta().to_owned().into_pyarray(py)
    }
    #[getter]
    fn coef<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.coef().to_owned().into_pyarray(py)
    }
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_owned().into_pyarray(py)
    }
    #[getter]
    fn sigma(&self) -> f64 {
        self.inner.sigma()
    }
    #[getter]
    fn alpha(&self) -> f64 {
        self.inner.alpha()
    }
    #[getter]
    fn n_components(&self) -> usize {
        self.inner.n_components()
    }
}

pub(crate) fn basis_coordinates<P: Projector>(
    py: Python<'_>,
    model: &P,
    n_components: Option<usize>,
    n_jobs: Option<usize>,
) -> PyRes<PyBasisCoordinates> {
    let inner = compute(py, n_jobs, || {
        BasisCoordinates::compute(model, n_components)
    })?;
    Ok(PyBasisCoordinates { inner })
}

pub(crate) fn learn_preimage<P: Projector>(
    py: Python<'_>,
    model: &P,
    sigma: Option<f64>,
    alpha: f64,
    n_components: Option<usize>,
    coords: Option<&PyBasisCoordinates>,
    n_jobs: Option<usize>,
) -> PyRes<PyLearnedPreimage> {
    let opts = LearnedOptions {
        sigma,
        alpha,
        n_components,
    }
    .validate()?;
    let coords = coords
        .map(|c| &c.inner)
        .filter(|c| n_components.is_none_or(|k| k == c.n_components()));
    let inner = compute(py, n_jobs, || {
        LearnedPreimage::fit_coords(model, coords, &opts)
    })?;
    Ok(PyLearnedPreimage { inner })
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(crate) fn denoise_with<'py, P: Projector>(
    py: Python<'py>,
    model: &P,
    x: PyReadonlyArray2<'py, f64>,
    preimage: &str,
    max_iter: usize,
    tol: f64,
    init: &str,
    lam: f64,
    n_neighbors: usize,
    n_components: Option<usize>,
    learned: Option<&PyLearnedPreimage>,
    coords: Option<&PyBasisCoordinates>,
    n_jobs: Option<usize>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
    let method = Method::parse(preimage).map_err(crate::PyGkpcaErr::from)?;
    let opts = crate::preimage_options(max_iter, tol, init, lam, n_neighbors, n_components)?;
    let x = owned2(&x);
    let (learned, coords) = (learned.map(|l| &l.inner), coords.map(|c| &c.inner));
    let d = compute(py, n_jobs, || {
        preimage::denoise(model, x.view(), method, &opts, learned, coords)
    })?;
    denoised_to_py(py, d)
}

/// The fixed-point pre-image of given expansions `gamma` (one row per pose of `x`, one column
/// per basis frame), started at `x` (`gkpca::preimage::fixed_point::from_expansion`).
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(crate) fn fixed_point_from_gamma<'py, P: Projector>(
    py: Python<'py>,
    model: &P,
    x: PyReadonlyArray2<'py, f64>,
    gamma: PyReadonlyArray2<'py, f64>,
    max_iter: usize,
    tol: f64,
    init: &str,
    lam: f64,
    n_jobs: Option<usize>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
    let n_neighbors = gkpca::PreimageOptions::default().n_neighbors;
    let opts = crate::preimage_options(max_iter, tol, init, lam, n_neighbors, None)?;
    let (x, gamma) = (owned2(&x), owned2(&gamma));
    let d = compute(py, n_jobs, || {
        preimage::fixed_point::from_expansion(model, x.view(), gamma.view(), &opts)
    })?;
    denoised_to_py(py, d)
}

/// The pre-image methods' names, as the engine parses them (Python's `preimage` choices).
#[pyfunction]
fn preimage_methods() -> Vec<&'static str> {
    Method::ALL.iter().map(|m| m.name()).collect()
}

/// The fixed point's starts' names, as the engine parses them (Python's `init` choices).
#[pyfunction]
fn preimage_starts() -> Vec<&'static str> {
    Start::ALL.iter().map(|s| s.name()).collect()
}

/// Adds the pre-image classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBasisCoordinates>()?;
    m.add_class::<PyLearnedPreimage>()?;
    m.add_function(wrap_pyfunction!(preimage_methods, m)?)?;
    m.add_function(wrap_pyfunction!(preimage_starts, m)?)?;
    Ok(())
}
