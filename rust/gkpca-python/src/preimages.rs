//! Bindings of the further pre-images (`gkpca::preimages`, `gkpca::preimage_learned`): the
//! classes `BasisCoordinates` and `LearnedPreimageModel`, and the generic bodies of the kernel
//! model methods `basis_coordinates`, `learn_preimage` and `denoise_with` (generated for every
//! kernel model class by `kernel_model_pymethods!`). Conversion, GIL release, errors only.

use gkpca::GkpcaError;
use gkpca::preimage_learned::{LearnedOptions, LearnedPreimage};
use gkpca::preimages::{
    self, BasisCoordinates, Coordinates, FixedPointOptions, KwokTsangOptions, Start,
};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{PyRes, compute, denoised_to_py, owned1, owned2};

fn invalid(name: &'static str, reason: impl Into<String>) -> GkpcaError {
    GkpcaError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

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

pub(crate) fn basis_coordinates<P: Coordinates + Sync>(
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

pub(crate) fn learn_preimage<P: Coordinates + Sync>(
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
    };
    let inner = compute(py, n_jobs, || match coords {
        Some(c) if n_components.is_none_or(|k| k == c.inner.n_components()) => {
            LearnedPreimage::fit_coords(model, &c.inner, &opts)
        }
        _ => LearnedPreimage::fit(model, &opts),
    })?;
    Ok(PyLearnedPreimage { inner })
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(crate) fn denoise_with<'py, P: Coordinates + Sync>(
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
    let x = owned2(&x);
    let coords = coords.map(|c| &c.inner);
    let d = match preimage {
        "fixed-point" => {
            let opts = FixedPointOptions {
                max_iter,
                tol,
                start: Start::parse(init).map_err(crate::PyGkpcaErr::from)?,
                lambda: lam,
                n_neighbors,
                n_components,
            };
            compute(py, n_jobs, || {
                preimages::fixed_point(model, x.view(), &opts, coords)
            })?
        }
        "kwok-tsang" => {
            let opts = KwokTsangOptions {
                n_neighbors,
                n_components,
            };
            compute(py, n_jobs, || {
                preimages::kwok_tsang(model, x.view(), &opts, coords)
            })?
        }
        "learned" => {
            let Some(l) = learned else {
                return Err(crate::PyGkpcaErr::from(invalid(
                    "learned",
                    "preimage=\"learned\" needs the learned pre-image (learn_preimage)",
                ))
                .into());
            };
            compute(py, n_jobs, || l.inner.denoise(model, x.view()))?
        }
        other => {
            return Err(crate::PyGkpcaErr::from(invalid(
                "preimage",
                format!(
                    "unknown pre-image {other:?}; expected \"fixed-point\", \"learned\" or \
                     \"kwok-tsang\""
                ),
            ))
            .into());
        }
    };
    denoised_to_py(py, d)
}

/// Adds the pre-image classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBasisCoordinates>()?;
    m.add_class::<PyLearnedPreimage>()?;
    Ok(())
}
