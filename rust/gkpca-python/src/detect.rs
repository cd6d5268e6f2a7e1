//! Bindings of the spike detector (`gkpca::robust::detect`): conversion, GIL release through
//! `compute`, errors only.

use gkpca::robust::{self, RobustOptions};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::{PyRes, compute, owned2};

/// The detector's result as returned to Python: flags per value, score per frame and joint,
/// passes.
type Detected<'py> = (Bound<'py, PyArray2<bool>>, Bound<'py, PyArray2<f64>>, usize);

/// Flags the spikes of a motion (frames × values, NaN = missing): (outliers, score, n_passes),
/// the flags per value and the score per frame and joint (noise radii). `parents`: the rig's
/// parent of every joint (-1: none), when known.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (x, noise_std, threshold=None, rigid_threshold=None, length_threshold=None, group=None, n_jobs=None, parents=None))]
fn detect_outliers<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    noise_std: PyReadonlyArray1<'py, f64>,
    threshold: Option<f64>,
    rigid_threshold: Option<f64>,
    length_threshold: Option<f64>,
    group: Option<usize>,
    n_jobs: Option<usize>,
    parents: Option<Vec<i64>>,
) -> PyRes<Detected<'py>> {
    let x = owned2(&x);
    let thresholds = [threshold, rigid_threshold, length_threshold];
    let r = robust_options(noise_std.as_array().to_vec(), thresholds, group, parents);
    let d = compute(py, n_jobs, || robust::detect(x.view(), &r))?;
    Ok((
        d.outliers.into_pyarray(py),
        d.score.into_pyarray(py),
        d.n_passes,
    ))
}

/// The engine's [`RobustOptions`] for `noise_std` with the thresholds (`threshold`,
/// `rigid_threshold`, `length_threshold`), the group and the rig's parents (a negative
/// parent: none) that are given; the rest keep the engine's defaults.
pub(crate) fn robust_options(
    noise_std: Vec<f64>,
    [threshold, rigid_threshold, length_threshold]: [Option<f64>; 3],
    group: Option<usize>,
    parents: Option<Vec<i64>>,
) -> RobustOptions {
    let mut r = RobustOptions::new(noise_std);
    for (field, v) in [
        (&mut r.threshold, threshold),
        (&mut r.rigid_threshold, rigid_threshold),
        (&mut r.length_threshold, length_threshold),
    ] {
        if let Some(v) = v {
            *field = v;
        }
    }
    r.group = group.unwrap_or(r.group);
    r.parents = parents.map(|ps| ps.into_iter().map(|p| usize::try_from(p).ok()).collect());
    r
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(detect_outliers, m)?)?;
    Ok(())
}
