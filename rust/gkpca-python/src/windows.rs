//! Bindings of the engine's temporal windows (`gkpca::model::{denoise_windowed,
//! stack_windows, window_counts}`): Python's `gkpca._windows` calls these instead of
//! re-implementing them. Conversion and errors only; `denoise_windowed` calls back into
//! Python for every chunk of windows (the callback releases the GIL itself when it runs the
//! engine).

use gkpca::model::{self, WINDOW_CHUNK};
use gkpca::{Denoised, GkpcaError};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::{PyGkpcaErr, PyRes};

/// The windows of `window` consecutive frames of `a`, one per row.
#[pyfunction]
fn stack_windows<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    window: usize,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    Ok(model::stack_windows(a.as_array(), window)?.into_pyarray(py))
}

/// How many of the windows of `window` frames contain each of the `n` frames.
#[pyfunction]
fn window_counts(py: Python<'_>, n: usize, window: usize) -> PyRes<Bound<'_, PyArray1<f64>>> {
    Ok(model::window_counts(n, window)?.into_pyarray(py))
}

/// De-noises the motion `a` window by window: `denoise_rows(W)` maps each chunk of at most
/// `chunk` windows to `(Z, info)` with `Z` of `W`'s shape; returns the motion with the
/// overlaps averaged and the `info` of every chunk.
#[pyfunction]
fn denoise_windowed<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    window: usize,
    denoise_rows: Bound<'py, PyAny>,
    chunk: usize,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyList>)> {
    let infos = PyList::empty(py);
    let mut failure: Option<PyErr> = None;
    let result = model::denoise_windowed(a.as_array(), window, chunk, |w| {
        let call = || -> PyResult<Denoised> {
            let out = denoise_rows.call1((w.to_owned().into_pyarray(py),))?;
            let (z, info): (Bound<'py, PyAny>, Bound<'py, PyAny>) = out.extract()?;
            infos.append(info)?;
            let z = z.cast_into::<PyArray2<f64>>()?;
            let poses = z.readonly().as_array().to_owned();
            let mut d = Denoised::exact(ndarray::Array2::zeros((0, poses.ncols())));
            d.poses = poses;
            Ok(d)
        };
        call().map_err(|e| {
            failure = Some(e);
            GkpcaError::Numerical {
                stage: "de-noising windows",
                reason: "the Python callback failed".into(),
            }
        })
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let d = result.map_err(PyGkpcaErr::from)?;
    Ok((d.poses.into_pyarray(py), infos))
}

/// Adds the window functions and `WINDOW_CHUNK` to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("WINDOW_CHUNK", WINDOW_CHUNK)?;
    m.add_function(wrap_pyfunction!(stack_windows, m)?)?;
    m.add_function(wrap_pyfunction!(window_counts, m)?)?;
    m.add_function(wrap_pyfunction!(denoise_windowed, m)?)?;
    Ok(())
}
