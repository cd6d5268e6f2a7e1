//! Bindings of the engine's model-file container (`gkpca::model::format::ModelFile`), the one
//! reader and writer of the format: Python's `gkpca._io` maps estimators to and from
//! `(header JSON, {name: ndarray})` and calls these for the bytes. Conversion and errors only;
//! the file IO runs with the GIL released.

use std::path::PathBuf;

use gkpca::GkpcaError;
use gkpca::model::format::{ArrayData, ModelFile};
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::PyRes;

/// The header JSON and the arrays (a dict in storage order) of a checked file.
fn to_py(py: Python<'_>, file: ModelFile) -> PyResult<(String, Bound<'_, PyDict>)> {
    let header = file.header_json();
    let arrays = PyDict::new(py);
    for (name, a) in file.into_arrays() {
        match a {
            ArrayData::F64(a) => arrays.set_item(name, a.into_pyarray(py))?,
            ArrayData::I64(a) => arrays.set_item(name, a.into_pyarray(py))?,
        }
    }
    Ok((header, arrays))
}

/// Copies a dict of float64 / int64 arrays (any shape, native byte order) into the engine's.
fn from_py(arrays: &Bound<'_, PyDict>) -> PyRes<Vec<(String, ArrayData)>> {
    let mut out = Vec::with_capacity(arrays.len());
    for (k, v) in arrays.iter() {
        let name: String = k
            .extract()
            .map_err(|_| GkpcaError::Format(format!("array name {k} is not a string")))?;
        let a = if let Ok(a) = v.extract::<PyReadonlyArrayDyn<'_, f64>>() {
            ArrayData::F64(a.as_array().to_owned())
        } else if let Ok(a) = v.extract::<PyReadonlyArrayDyn<'_, i64>>() {
            ArrayData::I64(a.as_array().to_owned())
        } else {
            return Err(GkpcaError::Format(format!(
                "array {name:?} is not a float64 or int64 ndarray in native byte order"
            ))
            .into());
        };
        out.push((name, a));
    }
    Ok(out)
}

fn checked(header_json: &str, arrays: &Bound<'_, PyDict>) -> PyRes<ModelFile> {
    Ok(ModelFile::from_json(header_json, from_py(arrays)?)?)
}

/// Reads and checks the model file at `path`: `(header JSON, {name: array})`.
#[pyfunction]
fn read_model_file(py: Python<'_>, path: PathBuf) -> PyResult<(String, Bound<'_, PyDict>)> {
    let file = py
        .detach(|| ModelFile::read(&path))
        .map_err(crate::PyGkpcaErr::from)?;
    to_py(py, file)
}

/// Checks the bytes of a model file (`source` names it in errors).
#[pyfunction]
#[pyo3(signature = (blob, source="<bytes>"))]
fn decode_model_file<'py>(
    py: Python<'py>,
    blob: &[u8],
    source: &str,
) -> PyResult<(String, Bound<'py, PyDict>)> {
    let file = py
        .detach(|| ModelFile::from_bytes(blob))
        .map_err(|e| crate::PyGkpcaErr::from(gkpca::model::format::name_source(source, e)))?;
    to_py(py, file)
}

/// Checks a header and arrays and writes them to `path` atomically.
#[pyfunction]
fn write_model_file(
    py: Python<'_>,
    path: PathBuf,
    header_json: &str,
    arrays: &Bound<'_, PyDict>,
) -> PyRes<()> {
    let file = checked(header_json, arrays)?;
    Ok(py.detach(|| file.write(&path))?)
}

/// Checks a header and arrays and returns the bytes of the model file.
#[pyfunction]
fn encode_model_file<'py>(
    py: Python<'py>,
    header_json: &str,
    arrays: &Bound<'py, PyDict>,
) -> PyRes<Bound<'py, PyBytes>> {
    let file = checked(header_json, arrays)?;
    let bytes = py.detach(|| file.to_bytes())?;
    Ok(PyBytes::new(py, &bytes))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_model_file, m)?)?;
    m.add_function(wrap_pyfunction!(decode_model_file, m)?)?;
    m.add_function(wrap_pyfunction!(write_model_file, m)?)?;
    m.add_function(wrap_pyfunction!(encode_model_file, m)?)?;
    Ok(())
}
