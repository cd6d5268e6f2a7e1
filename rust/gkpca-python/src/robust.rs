//! Bindings of the gap filling and spike detection (`gkpca::robust`): conversion, GIL release
//! through `compute`, errors only.

use std::sync::Arc;

use gkpca::robust::{
    self, ChooseOptions, CompleteOptions, FillOptions, KernelFill, Loss, MotionPrior, PcaFill,
    PriorOptions,
};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;

use crate::greedy::PyGreedyKpca;
use crate::{PyKernelPca, PyPca, PyRes, compute, owned2};

/// One gap's choice: (first column, end column, first frame, end frame, whole frames,
/// method, weights per candidate, hidden runs, chosen hidden RMSE, hidden RMSE per
/// candidate).
type Choice = (
    usize,
    usize,
    usize,
    usize,
    bool,
    &'static str,
    Vec<f64>,
    usize,
    f64,
    Vec<f64>,
);

type Filled<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<bool>>,
    Bound<'py, PyArray2<bool>>,
    Bound<'py, PyArray2<f64>>,
    usize,
    Vec<Choice>,
);

/// The training motion's dynamics for runs of whole missing frames
/// (`gkpca::robust::MotionPrior`).
#[pyclass(module = "gkpca._core", name = "MotionPrior", frozen)]
pub(crate) struct PyMotionPrior {
    inner: Arc<MotionPrior>,
}

#[pymethods]
impl PyMotionPrior {
    /// Fits the prior on `poses` (frames x values, in time order); `None` options take
    /// `PriorOptions::default()`.
    #[staticmethod]
    #[pyo3(signature = (poses, variance=None, max_lag=None))]
    fn fit(
        py: Python<'_>,
        poses: PyReadonlyArray2<'_, f64>,
        variance: Option<f64>,
        max_lag: Option<usize>,
    ) -> PyRes<Self> {
        let x = owned2(&poses);
        let d = PriorOptions::default();
        let opts = PriorOptions {
            variance: variance.unwrap_or(d.variance),
            max_lag: max_lag.unwrap_or(d.max_lag),
        };
        let inner = compute(py, None, || MotionPrior::fit(x.view(), &opts))?;
        Ok(PyMotionPrior {
            inner: Arc::new(inner),
        })
    }

    /// Rebuilds a prior from its arrays (mean, axes, autocov) and its number of frames, as
    /// stored in a model file.
    #[staticmethod]
    fn from_parts(
        mean: PyReadonlyArray1<'_, f64>,
        axes: PyReadonlyArray2<'_, f64>,
        autocov: PyReadonlyArray3<'_, f64>,
        frames: usize,
    ) -> PyRes<Self> {
        let inner = MotionPrior::from_parts(
            crate::owned1(&mean),
            owned2(&axes),
            autocov.as_array().to_owned(),
            frames,
        )?;
        Ok(PyMotionPrior {
            inner: Arc::new(inner),
        })
    }

    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_owned().into_pyarray(py)
    }
    #[getter]
    fn axes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.axes().to_owned().into_pyarray(py)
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

/// Completes a motion with NaN for missing values: (poses, filled, outliers, weights,
/// n_outer, choices). `model` is a KernelPcaModel, GreedyKpcaModel or PcaModel; `noise_std`
/// turns the spike detection on (`parents`: the rig's parent of every joint, -1: none);
/// `choose` picks every gap's fill by cross-validation on the take
/// (`gkpca::robust::complete_chosen`; `choices` is empty without it), among `candidates`
/// (names; given: implies `choose`); `prior` (a `MotionPrior`) adds the candidate `prior`
/// for runs of whole frames. An option left `None` takes the engine's
/// default: `lam`, `max_iter`, `tol` from `FillOptions::default()`, `window`, `max_outer`,
/// `outer_tol` (its `tol`), `fill_weight`, `margin`, `smooth` from `CompleteOptions::default()`,
/// `loss`, `reweight` and the thresholds from `RobustOptions::new`.
#[pyfunction]
#[pyo3(signature = (model, x, n_components=None, window=None, lam=None, max_iter=None, tol=None, max_outer=None, outer_tol=None, fill_weight=None, margin=None, smooth=None, noise_std=None, loss=None, threshold=None, group=None, rigid_threshold=None, length_threshold=None, n_jobs=None, reweight=None, choose=false, candidates=None, parents=None, prior=None))]
#[allow(clippy::too_many_arguments)]
fn fill_gaps<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    x: PyReadonlyArray2<'py, f64>,
    n_components: Option<usize>,
    window: Option<usize>,
    lam: Option<f64>,
    max_iter: Option<usize>,
    tol: Option<f64>,
    max_outer: Option<usize>,
    outer_tol: Option<f64>,
    fill_weight: Option<f64>,
    margin: Option<usize>,
    smooth: Option<f64>,
    noise_std: Option<PyReadonlyArray1<'py, f64>>,
    loss: Option<&str>,
    threshold: Option<f64>,
    group: Option<usize>,
    rigid_threshold: Option<f64>,
    length_threshold: Option<f64>,
    n_jobs: Option<usize>,
    reweight: Option<bool>,
    choose: bool,
    candidates: Option<Vec<String>>,
    parents: Option<Vec<i64>>,
    prior: Option<PyRef<'py, PyMotionPrior>>,
) -> PyResult<Filled<'py>> {
    let base = ChooseOptions {
        prior: prior.map(|p| Arc::clone(&p.inner)),
        ..ChooseOptions::default()
    };
    let copts = match candidates {
        None => choose.then_some(base),
        Some(names) => Some(ChooseOptions {
            candidates: Some(
                names
                    .iter()
                    .map(|n| robust::Candidate::parse(n))
                    .collect::<gkpca::Result<Vec<_>>>()
                    .map_err(crate::PyGkpcaErr::from)?,
            ),
            ..base
        }),
    };
    let x = owned2(&x);
    let robust = match noise_std {
        None => None,
        Some(s) => {
            let thresholds = [threshold, rigid_threshold, length_threshold];
            let mut r =
                crate::detect::robust_options(s.as_array().to_vec(), thresholds, group, parents);
            if let Some(loss) = loss {
                r.loss = Loss::parse(loss).map_err(crate::PyGkpcaErr::from)?;
            }
            r.reweight = reweight.unwrap_or(r.reweight);
            Some(r)
        }
    };
    let d = CompleteOptions::default();
    let opts = CompleteOptions {
        window: window.unwrap_or(d.window),
        max_outer: max_outer.unwrap_or(d.max_outer),
        tol: outer_tol.unwrap_or(d.tol),
        fill_weight: fill_weight.unwrap_or(d.fill_weight),
        margin: margin.unwrap_or(d.margin),
        smooth: smooth.unwrap_or(d.smooth),
        robust,
    };
    let f = FillOptions::default();
    let fopts = FillOptions {
        n_components,
        lambda: lam.unwrap_or(f.lambda),
        max_iter: max_iter.unwrap_or(f.max_iter),
        tol: tol.unwrap_or(f.tol),
    };
    let run = |f: &dyn robust::RowFill| match &copts {
        Some(c) => robust::complete_chosen(f, x.view(), &opts, c),
        None => robust::complete(f, x.view(), &opts).map(|completed| robust::Chosen {
            completed,
            choices: Vec::new(),
        }),
    };
    let out: PyRes<robust::Chosen> = if let Ok(m) = model.cast::<PyKernelPca>() {
        let m = &m.get().inner;
        compute(py, n_jobs, || {
            let f = KernelFill::kpca(m, &fopts)?;
            run(&f)
        })
    } else if let Ok(m) = model.cast::<PyGreedyKpca>() {
        let m = &m.get().inner;
        compute(py, n_jobs, || {
            let f = KernelFill::greedy(m, &fopts)?;
            run(&f)
        })
    } else if let Ok(m) = model.cast::<PyPca>() {
        let m = &m.get().inner;
        compute(py, n_jobs, || {
            let f = PcaFill::new(m, n_components)?;
            run(&f)
        })
    } else {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "model must be a KernelPcaModel, GreedyKpcaModel or PcaModel",
        ));
    };
    let robust::Chosen {
        completed: c,
        choices,
    } = out?;
    let choices = choices
        .iter()
        .map(|g| {
            (
                g.cols.0,
                g.cols.1,
                g.frames.0,
                g.frames.1,
                g.whole,
                g.method(),
                g.weights.clone(),
                g.n_hidden,
                g.chosen_rmse,
                g.cv_rmse.clone(),
            )
        })
        .collect();
    Ok((
        c.poses.into_pyarray(py),
        c.filled.into_pyarray(py),
        c.outliers.into_pyarray(py),
        c.weights.into_pyarray(py),
        c.n_outer,
        choices,
    ))
}

/// Linear interpolation along frames across the NaN of every column (constant at the ends).
#[pyfunction]
#[pyo3(signature = (x, n_jobs=None))]
fn interpolate_gaps<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    n_jobs: Option<usize>,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    let x = owned2(&x);
    Ok(compute(py, n_jobs, || robust::interpolate(x.view()))?.into_pyarray(py))
}

/// The names of the gap-fill candidates, in the engine's order (`Candidate::ALL`: the order
/// of a choice's weights and candidate errors).
#[pyfunction]
fn fill_candidates() -> Vec<&'static str> {
    robust::Candidate::ALL.iter().map(|c| c.name()).collect()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMotionPrior>()?;
    m.add_function(wrap_pyfunction!(fill_gaps, m)?)?;
    m.add_function(wrap_pyfunction!(fill_candidates, m)?)?;
    m.add_function(wrap_pyfunction!(interpolate_gaps, m)?)?;
    Ok(())
}
