//! Thin PyO3 bindings of the gkpca engine, module `gkpca._core`.
//!
//! Conversion between NumPy and ndarray, GIL release around the compute (inputs are copied into
//! owned arrays first), and mapping of engine errors onto Python exceptions. No algorithm here.

use gkpca::{
    EigenSolver, GkpcaError, KernelPca, KernelSpec, KpcaOptions, Pca, PreimageOptions, Start,
    parallel::with_threads, preimage::Valid,
};
use ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod detect;
mod greedy;
mod model_file;
mod preimages;
mod robust;
mod shard;
mod temporal;
mod windows;

pyo3::create_exception!(
    _core,
    InputError,
    PyValueError,
    "Bad input to the gkpca engine: a parameter, shape or value (NaN/Inf) it cannot accept."
);
pyo3::create_exception!(
    _core,
    NumericalError,
    PyRuntimeError,
    "A numerical failure inside the gkpca engine."
);

/// Engine error crossing the boundary (newtype for the orphan rule, as polars does).
pub(crate) struct PyGkpcaErr(GkpcaError);

impl From<GkpcaError> for PyGkpcaErr {
    fn from(e: GkpcaError) -> Self {
        PyGkpcaErr(e)
    }
}

impl From<PyGkpcaErr> for PyErr {
    fn from(e: PyGkpcaErr) -> PyErr {
        let msg = e.0.to_string();
        match e.0 {
            GkpcaError::Io { .. } => PyOSError::new_err(msg),
            ref err if err.is_input_error() => InputError::new_err(msg),
            _ => NumericalError::new_err(msg),
        }
    }
}

pub(crate) type PyRes<T> = Result<T, PyGkpcaErr>;

/// Runs engine work with the GIL released, on `n_jobs` threads, under the memory ceiling of
/// `GKPCA_MEMORY_LIMIT`.
pub(crate) fn compute<T: Send>(
    py: Python<'_>,
    n_jobs: Option<usize>,
    f: impl FnOnce() -> gkpca::Result<T> + Send,
) -> PyRes<T> {
    gkpca::memory::set_limit(memory_limit_from_env());
    Ok(py.detach(|| with_threads(n_jobs, f))??)
}

/// `GKPCA_MEMORY_LIMIT` (bytes; a number ≥ 0), the ceiling that replaces the measured
/// available memory in the engine's size guards (`gkpca::memory`); read here, at the
/// boundary, before every engine call (the engine reads no environment). `None` when unset or
/// not a number.
fn memory_limit_from_env() -> Option<u64> {
    std::env::var("GKPCA_MEMORY_LIMIT")
        .ok()
        .and_then(|s| s.trim().parse::<f64>().ok())
        .filter(|v| v.is_finite() && *v >= 0.0)
        .map(|v| (v as u64).max(1))
}

pub(crate) fn owned2(x: &PyReadonlyArray2<'_, f64>) -> Array2<f64> {
    x.as_array().as_standard_layout().into_owned()
}

pub(crate) fn owned1(x: &PyReadonlyArray1<'_, f64>) -> Array1<f64> {
    x.as_array().to_owned()
}

pub(crate) fn kernel_spec(
    kernel: &str,
    sigma: f64,
    degree: u32,
    gamma: f64,
    coef0: f64,
) -> PyRes<KernelSpec> {
    Ok(KernelSpec::from_name(kernel, sigma, degree, gamma, coef0)?)
}

/// The kernel block K(A, B).
#[pyfunction]
#[pyo3(signature = (a, b, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0, n_jobs=None))]
#[allow(clippy::too_many_arguments)]
fn kernel_block<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    kernel: &str,
    sigma: f64,
    degree: u32,
    gamma: f64,
    coef0: f64,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
    let (a, b) = (owned2(&a), owned2(&b));
    let k = compute(py, n_jobs, || {
        gkpca::kernel::kernel_block(&spec, a.view(), b.view())
    })?;
    Ok(k.into_pyarray(py))
}

/// The symmetric kernel matrix K(X, X).
#[pyfunction]
#[pyo3(signature = (x, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0, n_jobs=None))]
#[allow(clippy::too_many_arguments)]
fn gram<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    kernel: &str,
    sigma: f64,
    degree: u32,
    gamma: f64,
    coef0: f64,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
    let x = owned2(&x);
    let k = compute(py, n_jobs, || gkpca::kernel::gram(&spec, x.view()))?;
    Ok(k.into_pyarray(py))
}

/// Converts de-noising output into (poses, diagnostics dict).
pub(crate) fn denoised_to_py<'py>(
    py: Python<'py>,
    d: gkpca::Denoised,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
    let info = PyDict::new(py);
    let n_iter: Vec<i64> = d.n_iter.iter().map(|&v| v as i64).collect();
    info.set_item("n_iter", n_iter.into_pyarray(py))?;
    info.set_item("converged", d.converged.into_pyarray(py))?;
    info.set_item("restarted", d.restarted.into_pyarray(py))?;
    info.set_item("flagged", d.flagged.into_pyarray(py))?;
    info.set_item("feature_distance", d.feature_distance.into_pyarray(py))?;
    Ok((d.poses.into_pyarray(py), info))
}

/// The engine's validated pre-image options from the binding's arguments.
pub(crate) fn preimage_options(
    max_iter: usize,
    tol: f64,
    init: &str,
    lambda: f64,
    n_neighbors: usize,
    n_components: Option<usize>,
) -> PyRes<Valid<PreimageOptions>> {
    Ok(PreimageOptions {
        max_iter,
        tol,
        init: Start::parse(init)?,
        lambda,
        n_neighbors,
        n_components,
    }
    .validate()?)
}

/// Generates the `#[pymethods]` block of a kernel model class: the class's own items
/// (`$own`) plus the methods every kernel model shares (projection, expansion, feature-space
/// error, de-noising and the common getters), all delegating to the engine.
macro_rules! kernel_model_pymethods {
    ($ty:ty, { $($own:tt)* }) => {
        #[pymethods]
        impl $ty {
            $($own)*

        /// Coordinates on the first `n_components` axes.
        #[pyo3(signature = (x, n_components=None, n_jobs=None))]
        fn transform<'py>(
            &self,
            py: Python<'py>,
            x: PyReadonlyArray2<'py, f64>,
            n_components: Option<usize>,
            n_jobs: Option<usize>,
        ) -> PyRes<Bound<'py, PyArray2<f64>>> {
            let x = crate::owned2(&x);
            let b = crate::compute(py, n_jobs, || {
                self.inner.transform_k(x.view(), n_components)
            })?;
            Ok(b.into_pyarray(py))
        }

        /// Expansion coefficients γ of the projected points over the training images.
        #[pyo3(signature = (x, n_components=None, n_jobs=None))]
        fn gamma<'py>(
            &self,
            py: Python<'py>,
            x: PyReadonlyArray2<'py, f64>,
            n_components: Option<usize>,
            n_jobs: Option<usize>,
        ) -> PyRes<Bound<'py, PyArray2<f64>>> {
            let x = crate::owned2(&x);
            let g = crate::compute(py, n_jobs, || self.inner.gamma(x.view(), n_components))?;
            Ok(g.into_pyarray(py))
        }

        /// Feature-space reconstruction error |Φ(x) - PΦ(x)|² per row.
        #[pyo3(signature = (x, n_components=None, n_jobs=None))]
        fn feature_space_error<'py>(
            &self,
            py: Python<'py>,
            x: PyReadonlyArray2<'py, f64>,
            n_components: Option<usize>,
            n_jobs: Option<usize>,
        ) -> PyRes<Bound<'py, PyArray1<f64>>> {
            let x = crate::owned2(&x);
            let e = crate::compute(py, n_jobs, || {
                self.inner.feature_space_error(x.view(), n_components)
            })?;
            Ok(e.into_pyarray(py))
        }

        /// De-noises the rows of `x`; returns (poses, diagnostics).
        #[pyo3(signature = (x, max_iter=500, tol=1e-7, init="input", n_components=None, n_jobs=None))]
        #[allow(clippy::too_many_arguments, clippy::type_complexity)]
        fn denoise<'py>(
            &self,
            py: Python<'py>,
            x: PyReadonlyArray2<'py, f64>,
            max_iter: usize,
            tol: f64,
            init: &str,
            n_components: Option<usize>,
            n_jobs: Option<usize>,
        ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
            let d = gkpca::PreimageOptions::default();
            let opts = crate::preimage_options(
                max_iter, tol, init, d.lambda, d.n_neighbors, n_components,
            )?;
            let x = crate::owned2(&x);
            let d = crate::compute(py, n_jobs, || {
                gkpca::preimage::fixed_point::denoise(&self.inner, x.view(), &opts, None)
            })?;
            crate::denoised_to_py(py, d)
        }

        /// Coordinates of the basis frames on the first `n_components` axes, and their
        /// feature-space residuals (for the Kwok–Tsang pre-image and start).
        #[pyo3(signature = (n_components=None, n_jobs=None))]
        fn basis_coordinates(
            &self,
            py: Python<'_>,
            n_components: Option<usize>,
            n_jobs: Option<usize>,
        ) -> PyRes<crate::preimages::PyBasisCoordinates> {
            crate::preimages::basis_coordinates(py, &self.inner, n_components, n_jobs)
        }

        /// Learns the kernel ridge regression pre-image on the basis frames.
        #[pyo3(signature = (sigma=None, alpha=1e-4, n_components=None, coords=None, n_jobs=None))]
        fn learn_preimage(
            &self,
            py: Python<'_>,
            sigma: Option<f64>,
            alpha: f64,
            n_components: Option<usize>,
            coords: Option<PyRef<'_, crate::preimages::PyBasisCoordinates>>,
            n_jobs: Option<usize>,
        ) -> PyRes<crate::preimages::PyLearnedPreimage> {
            crate::preimages::learn_preimage(
                py, &self.inner, sigma, alpha, n_components, coords.as_deref(), n_jobs,
            )
        }

        /// De-noises the rows of `x` with the pre-image `preimage` ("fixed-point" with the
        /// penalty `lam` and start `init`, "kwok-tsang", "learned"); returns (poses, diagnostics).
        #[pyo3(signature = (x, preimage="fixed-point", max_iter=500, tol=1e-7, init="input", lam=0.0, n_neighbors=10, n_components=None, learned=None, coords=None, n_jobs=None))]
        #[allow(clippy::too_many_arguments, clippy::type_complexity)]
        fn denoise_with<'py>(
            &self,
            py: Python<'py>,
            x: PyReadonlyArray2<'py, f64>,
            preimage: &str,
            max_iter: usize,
            tol: f64,
            init: &str,
            lam: f64,
            n_neighbors: usize,
            n_components: Option<usize>,
            learned: Option<PyRef<'py, crate::preimages::PyLearnedPreimage>>,
            coords: Option<PyRef<'py, crate::preimages::PyBasisCoordinates>>,
            n_jobs: Option<usize>,
        ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
            crate::preimages::denoise_with(
                py, &self.inner, x, preimage, max_iter, tol, init, lam, n_neighbors,
                n_components, learned.as_deref(), coords.as_deref(), n_jobs,
            )
        }

        /// The fixed-point pre-image of the feature-space points `gamma` (n × M expansion
        /// coefficients over the basis frames), started at the rows of `x`; returns (poses,
        /// diagnostics).
        #[pyo3(signature = (x, gamma, max_iter=500, tol=1e-7, init="input", lam=0.0, n_jobs=None))]
        #[allow(clippy::too_many_arguments, clippy::type_complexity)]
        fn preimage_from_gamma<'py>(
            &self,
            py: Python<'py>,
            x: PyReadonlyArray2<'py, f64>,
            gamma: PyReadonlyArray2<'py, f64>,
            max_iter: usize,
            tol: f64,
            init: &str,
            lam: f64,
            n_jobs: Option<usize>,
        ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
            crate::preimages::fixed_point_from_gamma(
                py, &self.inner, x, gamma, max_iter, tol, init, lam, n_jobs,
            )
        }

        #[getter]
        fn alpha<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
            self.inner.alpha().to_owned().into_pyarray(py)
        }
        #[getter]
        fn eigenvalues<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
            self.inner.eigenvalues().to_owned().into_pyarray(py)
        }
        #[getter]
        fn n_components(&self) -> usize {
            self.inner.n_components()
        }
        }
    };
}
pub(crate) use kernel_model_pymethods;

/// A fitted kernel PCA model (engine object behind `gkpca.KernelPCADenoiser`).
#[pyclass(module = "gkpca._core", name = "KernelPcaModel", frozen)]
struct PyKernelPca {
    inner: KernelPca,
}

kernel_model_pymethods!(PyKernelPca, {
    /// Fits kernel PCA on the rows of `x`.
    #[staticmethod]
    #[pyo3(signature = (x, n_components, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0, eigen_solver="auto", n_jobs=None))]
    #[allow(clippy::too_many_arguments)]
    fn fit(
        py: Python<'_>,
        x: PyReadonlyArray2<'_, f64>,
        n_components: usize,
        kernel: &str,
        sigma: f64,
        degree: u32,
        gamma: f64,
        coef0: f64,
        eigen_solver: &str,
        n_jobs: Option<usize>,
    ) -> PyRes<Self> {
        let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
        let opts = KpcaOptions {
            n_components,
            eigen_solver: EigenSolver::parse(eigen_solver)?,
        };
        let x = owned2(&x);
        let inner = compute(py, n_jobs, || KernelPca::fit(x.view(), spec, opts))?;
        Ok(PyKernelPca { inner })
    }

    /// Rebuilds a model from its arrays.
    #[staticmethod]
    #[pyo3(signature = (x_train, alpha, eigenvalues, col_mean, k_mean, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        x_train: PyReadonlyArray2<'_, f64>,
        alpha: PyReadonlyArray2<'_, f64>,
        eigenvalues: PyReadonlyArray1<'_, f64>,
        col_mean: PyReadonlyArray1<'_, f64>,
        k_mean: f64,
        kernel: &str,
        sigma: f64,
        degree: u32,
        gamma: f64,
        coef0: f64,
    ) -> PyRes<Self> {
        let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
        let inner = KernelPca::from_parts(
            spec,
            owned2(&x_train),
            owned2(&alpha),
            owned1(&eigenvalues),
            owned1(&col_mean),
            k_mean,
        )?;
        Ok(PyKernelPca { inner })
    }

    #[getter]
    fn x_train<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.x_train().to_owned().into_pyarray(py)
    }
    #[getter]
    fn col_mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.col_mean().to_owned().into_pyarray(py)
    }
    #[getter]
    fn k_mean(&self) -> f64 {
        self.inner.k_mean()
    }
});

/// A fitted linear PCA model (engine object behind `gkpca.PCADenoiser`).
#[pyclass(module = "gkpca._core", name = "PcaModel", frozen)]
struct PyPca {
    inner: Pca,
}

#[pymethods]
impl PyPca {
    /// Fits PCA with `n_components` axes.
    #[staticmethod]
    fn fit(py: Python<'_>, x: PyReadonlyArray2<'_, f64>, n_components: usize) -> PyRes<Self> {
        let x = owned2(&x);
        let inner = compute(py, None, || Pca::fit(x.view(), n_components))?;
        Ok(PyPca { inner })
    }

    /// Rebuilds a model from its arrays.
    #[staticmethod]
    fn from_parts(
        mean: PyReadonlyArray1<'_, f64>,
        components: PyReadonlyArray2<'_, f64>,
        explained_variance: PyReadonlyArray1<'_, f64>,
    ) -> PyRes<Self> {
        let inner = Pca::from_parts(
            owned1(&mean),
            owned2(&components),
            owned1(&explained_variance),
        )?;
        Ok(PyPca { inner })
    }

    /// Coordinates on the axes.
    fn transform<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f64>,
    ) -> PyRes<Bound<'py, PyArray2<f64>>> {
        let x = owned2(&x);
        Ok(compute(py, None, || self.inner.transform(x.view()))?.into_pyarray(py))
    }

    /// Reconstruction from the top axes.
    fn denoise<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f64>,
    ) -> PyRes<Bound<'py, PyArray2<f64>>> {
        let x = owned2(&x);
        Ok(compute(py, None, || self.inner.denoise(x.view()))?.into_pyarray(py))
    }

    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_owned().into_pyarray(py)
    }
    #[getter]
    fn components<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.components().to_owned().into_pyarray(py)
    }
    #[getter]
    fn explained_variance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.explained_variance().to_owned().into_pyarray(py)
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("InputError", m.py().get_type::<InputError>())?;
    m.add("NumericalError", m.py().get_type::<NumericalError>())?;
    m.add_class::<PyKernelPca>()?;
    m.add_class::<PyPca>()?;
    m.add_function(wrap_pyfunction!(kernel_block, m)?)?;
    m.add_function(wrap_pyfunction!(gram, m)?)?;
    greedy::register(m)?;
    preimages::register(m)?;
    temporal::register(m)?;
    shard::register(m)?;
    windows::register(m)?;
    robust::register(m)?;
    model_file::register(m)?;
    detect::register(m)?;
    Ok(())
}
