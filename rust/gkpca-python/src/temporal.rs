//! Bindings of the temporal filters (`gkpca::temporal`) and the noise estimator
//! (`gkpca::noise`): conversion, GIL release through `compute`, errors only.

use gkpca::temporal::{
    self, RtsOptions, WienerFilter, WienerSmoother, WinterOptions,
    winter::winter_analysis as analysis,
};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{PyRes, compute, owned1, owned2};

/// Zero-lag Butterworth low-pass along the frames (scipy's butter + sosfiltfilt).
#[pyfunction]
#[pyo3(signature = (x, fps, cutoff, order=2, n_jobs=None))]
fn butterworth<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    fps: f64,
    cutoff: f64,
    order: usize,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let x = owned2(&x);
    let y = compute(py, n_jobs, || {
        temporal::filtfilt(x.view(), fps, cutoff, order)
    })?;
    Ok(y.into_pyarray(py))
}

/// Second-order sections of a digital Butterworth low-pass (scipy's butter, output="sos").
#[pyfunction]
#[pyo3(signature = (order, cutoff, fps))]
fn butter_sos<'py>(
    py: Python<'py>,
    order: usize,
    cutoff: f64,
    fps: f64,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let sos = temporal::butter_sos(order, cutoff, fps)?;
    let flat: Vec<f64> = sos.iter().flatten().copied().collect();
    let arr = ndarray::Array2::from_shape_vec((sos.len(), 6), flat)
        .expect("six coefficients per section");
    Ok(arr.into_pyarray(py))
}

/// Winter's residual analysis: (cutoff, dict of grid, residual, intercept, slope).
#[pyfunction]
#[pyo3(signature = (x, fps, order=2, n_grid=100, fit_from=0.5, n_jobs=None))]
fn winter_analysis<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    fps: f64,
    order: usize,
    n_grid: usize,
    fit_from: f64,
    n_jobs: Option<usize>,
) -> PyResult<(f64, Bound<'py, PyDict>)> {
    let x = owned2(&x);
    let opts = WinterOptions {
        order,
        n_grid,
        fit_from,
    };
    let a = compute(py, n_jobs, || analysis(x.view(), fps, &opts))?;
    let info = PyDict::new(py);
    info.set_item("grid", a.grid.into_pyarray(py))?;
    info.set_item("residual", a.residual.into_pyarray(py))?;
    info.set_item("intercept", a.intercept)?;
    info.set_item("slope", a.slope)?;
    Ok((a.cutoff, info))
}

/// Savitzky–Golay smoothing along the frames (scipy's savgol_filter, mode "interp").
#[pyfunction]
#[pyo3(signature = (x, window_length, polyorder, n_jobs=None))]
fn savgol<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    window_length: usize,
    polyorder: usize,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let x = owned2(&x);
    let y = compute(py, n_jobs, || {
        temporal::savgol(x.view(), window_length, polyorder)
    })?;
    Ok(y.into_pyarray(py))
}

/// Gaussian smoothing along the frames (scipy.ndimage.gaussian_filter1d, mode "reflect").
#[pyfunction]
#[pyo3(signature = (x, sigma, n_jobs=None))]
fn gaussian<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    sigma: f64,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let x = owned2(&x);
    let y = compute(py, n_jobs, || temporal::gaussian(x.view(), sigma))?;
    Ok(y.into_pyarray(py))
}

/// Rauch–Tung–Striebel smoothing (constant-velocity Kalman model) along the frames.
#[pyfunction]
#[pyo3(signature = (x, fps, noise_std=None, process_std=None, cutoff=None, n_jobs=None))]
#[allow(clippy::too_many_arguments)]
fn rts_smooth<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    fps: f64,
    noise_std: Option<Vec<f64>>,
    process_std: Option<Vec<f64>>,
    cutoff: Option<f64>,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let x = owned2(&x);
    let opts = RtsOptions {
        noise_std,
        process_std,
        cutoff,
    };
    let y = compute(py, n_jobs, || temporal::rts_smooth(x.view(), fps, &opts))?;
    Ok(y.into_pyarray(py))
}

/// One value per coordinate of the motion `x`, computed by the engine's `f` without the GIL.
fn per_coordinate<'py>(
    py: Python<'py>,
    x: &PyReadonlyArray2<'py, f64>,
    n_jobs: Option<usize>,
    f: impl FnOnce(ndarray::ArrayView2<'_, f64>) -> gkpca::Result<ndarray::Array1<f64>> + Send,
) -> PyRes<Bound<'py, PyArray1<f64>>> {
    let x = owned2(x);
    Ok(compute(py, n_jobs, || f(x.view()))?.into_pyarray(py))
}

/// Per-coordinate noise std of a motion (pooled high-frequency estimate).
#[pyfunction]
#[pyo3(signature = (x, fps, n_jobs=None))]
fn estimate_noise<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    fps: f64,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray1<f64>>> {
    per_coordinate(py, &x, n_jobs, |x| gkpca::noise::estimate_noise(x, fps))
}

/// Per-coordinate raw (unpooled) noise std: MAD of the 4th difference over √70.
#[pyfunction]
#[pyo3(signature = (x, n_jobs=None))]
fn raw_noise<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray1<f64>>> {
    per_coordinate(py, &x, n_jobs, gkpca::noise::raw_noise)
}

/// Per coordinate, clean motion's high-frequency content over its content at two frame
/// steps (`gkpca::noise::floor_ratio`).
#[pyfunction]
#[pyo3(signature = (clean, fps, n_jobs=None))]
fn noise_floor_ratio<'py>(
    py: Python<'py>,
    clean: PyReadonlyArray2<'py, f64>,
    fps: f64,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray1<f64>>> {
    per_coordinate(py, &clean, n_jobs, |x| gkpca::noise::floor_ratio(x, fps))
}

/// A NumPy vector returned to Python.
type Vector<'py> = Bound<'py, PyArray1<f64>>;

/// Per-coordinate noise std of `x`, plain and beyond the high frequencies of clean motion
/// of the same kind (`gkpca::noise::noise_and_excess`), in that order.
#[pyfunction]
#[pyo3(signature = (x, fps, ratio, n_jobs=None))]
fn noise_and_excess<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    fps: f64,
    ratio: PyReadonlyArray1<'py, f64>,
    n_jobs: Option<usize>,
) -> PyRes<(Vector<'py>, Vector<'py>)> {
    let (x, ratio) = (owned2(&x), owned1(&ratio));
    let (plain, excess) = compute(py, n_jobs, || {
        gkpca::noise::noise_and_excess(x.view(), fps, ratio.view())
    })?;
    Ok((plain.into_pyarray(py), excess.into_pyarray(py)))
}

/// A clean motion's mean and lagged covariances, and the multichannel Wiener smoother built
/// on them (`gkpca::temporal::wiener::WienerSmoother`).
#[pyclass(module = "gkpca._core", name = "WienerSmoother", frozen)]
pub(crate) struct PyWienerSmoother {
    inner: WienerSmoother,
}

#[pymethods]
impl PyWienerSmoother {
    /// Fits the mean and lagged covariances (lags `0..=max_lag`) of `poses` (frames x
    /// values, in time order).
    #[staticmethod]
    #[pyo3(signature = (poses, max_lag=6))]
    fn fit(py: Python<'_>, poses: PyReadonlyArray2<'_, f64>, max_lag: usize) -> PyRes<Self> {
        let x = owned2(&poses);
        let inner = compute(py, None, || WienerSmoother::fit(x.view(), max_lag))?;
        Ok(PyWienerSmoother { inner })
    }

    /// Rebuilds a smoother from its arrays (mean, autocov) and its number of frames, as
    /// stored in a model file.
    #[staticmethod]
    fn from_parts(
        mean: PyReadonlyArray1<'_, f64>,
        autocov: PyReadonlyArray3<'_, f64>,
        frames: usize,
    ) -> PyRes<Self> {
        let inner =
            WienerSmoother::from_parts(owned1(&mean), autocov.as_array().to_owned(), frames)?;
        Ok(PyWienerSmoother { inner })
    }

    /// `x` smoothed: every frame estimated from the `2 half_window + 1` frames around it,
    /// for the noise std of every coordinate.
    fn smooth<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f64>,
        noise_std: PyReadonlyArray1<'py, f64>,
        half_window: usize,
    ) -> PyRes<Bound<'py, PyArray2<f64>>> {
        let (x, sd) = (owned2(&x), owned1(&noise_std));
        let inner = &self.inner;
        let y = compute(py, None, || inner.smooth(x.view(), sd.view(), half_window))?;
        Ok(y.into_pyarray(py))
    }

    /// The filter for the noise std of every coordinate and half window, to apply to
    /// several motions.
    fn filter(
        &self,
        py: Python<'_>,
        noise_std: PyReadonlyArray1<'_, f64>,
        half_window: usize,
    ) -> PyRes<PyWienerFilter> {
        let sd = owned1(&noise_std);
        let inner = &self.inner;
        let f = compute(py, None, || inner.filter(sd.view(), half_window))?;
        Ok(PyWienerFilter { inner: f })
    }

    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_owned().into_pyarray(py)
    }
    #[getter]
    fn autocov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        self.inner.autocov().to_owned().into_pyarray(py)
    }
    #[getter]
    fn frames(&self) -> usize {
        self.inner.frames()
    }
}

/// A Wiener filter for one noise and half window (`gkpca::temporal::wiener::WienerFilter`).
#[pyclass(module = "gkpca._core", name = "WienerFilter", frozen)]
pub(crate) struct PyWienerFilter {
    inner: WienerFilter,
}

#[pymethods]
impl PyWienerFilter {
    /// `x` (frames x values, in time order) filtered, frames outside the take mirrored.
    fn apply<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f64>,
    ) -> PyRes<Bound<'py, PyArray2<f64>>> {
        let x = owned2(&x);
        let inner = &self.inner;
        let y = compute(py, None, || inner.apply(x.view()))?;
        Ok(y.into_pyarray(py))
    }

    #[getter]
    fn coef<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.coef().to_owned().into_pyarray(py)
    }
    #[getter]
    fn half_window(&self) -> usize {
        self.inner.half_window()
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyWienerSmoother>()?;
    m.add_class::<PyWienerFilter>()?;
    m.add_function(wrap_pyfunction!(butterworth, m)?)?;
    m.add_function(wrap_pyfunction!(butter_sos, m)?)?;
    m.add_function(wrap_pyfunction!(winter_analysis, m)?)?;
    m.add_function(wrap_pyfunction!(savgol, m)?)?;
    m.add_function(wrap_pyfunction!(gaussian, m)?)?;
    m.add_function(wrap_pyfunction!(rts_smooth, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_noise, m)?)?;
    m.add_function(wrap_pyfunction!(raw_noise, m)?)?;
    m.add_function(wrap_pyfunction!(noise_floor_ratio, m)?)?;
    m.add_function(wrap_pyfunction!(noise_and_excess, m)?)?;
    Ok(())
}
