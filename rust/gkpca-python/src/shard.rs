//! Bindings of the distributed selection's shard (`SelectShard`, `combine_stats`) and of the
//! subset fit on a selection made elsewhere (`GreedyKpcaModel.fit_subset`, in greedy.rs).
//! Conversion, GIL release and error mapping only.

use gkpca::select::RANK_RTOL;
use gkpca::select::shard::{ChunkStats, PivotRow, SHARD_CHUNK, Shard, combine};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{PyGkpcaErr, PyRes, compute, kernel_spec, owned2};

/// Chunk statistics as four arrays: max, argmax (int64; -1 for an empty chunk), sum, wsum.
type StatArrays<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
);

fn stats_to_py<'py>(py: Python<'py>, s: &[ChunkStats]) -> StatArrays<'py> {
    (
        s.iter().map(|c| c.max).collect::<Vec<_>>().into_pyarray(py),
        s.iter()
            .map(|c| {
                if c.argmax == usize::MAX {
                    -1
                } else {
                    c.argmax as i64
                }
            })
            .collect::<Vec<_>>()
            .into_pyarray(py),
        s.iter().map(|c| c.sum).collect::<Vec<_>>().into_pyarray(py),
        s.iter()
            .map(|c| c.wsum)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )
}

fn pivot_to_py<'py>(py: Python<'py>, p: PivotRow) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("index", p.index)?;
    d.set_item("x", p.x.into_pyarray(py))?;
    d.set_item("sq", p.sq)?;
    d.set_item("factor", p.factor.into_pyarray(py))?;
    d.set_item("residual", p.residual)?;
    Ok(d)
}

/// Rows `start..start + n` of a distributed greedy selection (see `gkpca::select::shard`).
#[pyclass(module = "gkpca._core", name = "SelectShard")]
pub struct PySelectShard {
    inner: Shard,
}

#[pymethods]
impl PySelectShard {
    #[new]
    #[pyo3(signature = (x, start, capacity, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        x: PyReadonlyArray2<'_, f64>,
        start: usize,
        capacity: usize,
        kernel: &str,
        sigma: f64,
        degree: u32,
        gamma: f64,
        coef0: f64,
    ) -> PyRes<Self> {
        let spec = kernel_spec(kernel, sigma, degree, gamma, coef0)?;
        let x = owned2(&x);
        let inner = compute(py, None, move || {
            Shard::new(x.view(), start, &spec, capacity)
        })?;
        Ok(PySelectShard { inner })
    }

    /// Largest initial residual of the shard's rows.
    fn diag_max(&self) -> f64 {
        self.inner.diag_max()
    }

    /// Sets the global rank tolerance.
    fn set_rank_tol(&mut self, rank_tol: f64) {
        self.inner.set_rank_tol(rank_tol)
    }

    /// Chunk statistics (max, argmax, sum, wsum) after the last step.
    fn stats<'py>(&self, py: Python<'py>) -> StatArrays<'py> {
        stats_to_py(py, &self.inner.stats())
    }

    /// The row of global index `i` as a dict: index, x, sq, factor, residual.
    fn row<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let p = self.inner.row(i).map_err(PyGkpcaErr::from)?;
        pivot_to_py(py, p)
    }

    /// One step with the pivot row (a dict as given by `row`); returns the chunk statistics.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        index: usize,
        x: PyReadonlyArray1<'py, f64>,
        sq: f64,
        factor: PyReadonlyArray1<'py, f64>,
        residual: f64,
    ) -> PyRes<StatArrays<'py>> {
        let p = PivotRow {
            index,
            x: x.as_array().to_vec(),
            sq,
            factor: factor.as_array().to_vec(),
            residual,
        };
        let inner = &mut self.inner;
        let s = compute(py, None, move || inner.step(&p))?;
        Ok(stats_to_py(py, &s))
    }

    /// The shard's residuals.
    fn residuals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.residuals().to_vec().into_pyarray(py)
    }

    /// The shard's factor rows, n × t.
    fn factor<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.factor().into_pyarray(py)
    }

    /// Bytes held by the shard (poses, residuals, reserved factor).
    fn memory_bytes(&self) -> usize {
        self.inner.memory_bytes()
    }

    #[getter]
    fn start(&self) -> usize {
        self.inner.start()
    }

    #[getter]
    fn n_rows(&self) -> usize {
        self.inner.len()
    }

    #[getter]
    fn n_steps(&self) -> usize {
        self.inner.steps()
    }
}

/// Combines chunk statistics given in global chunk order: (max, argmax, sum, wsum).
#[pyfunction]
fn combine_stats(
    max: PyReadonlyArray1<'_, f64>,
    argmax: PyReadonlyArray1<'_, i64>,
    sum: PyReadonlyArray1<'_, f64>,
    wsum: PyReadonlyArray1<'_, f64>,
) -> (f64, i64, f64, f64) {
    let (a, b, c, d) = (
        max.as_array(),
        argmax.as_array(),
        sum.as_array(),
        wsum.as_array(),
    );
    let parts: Vec<ChunkStats> = (0..a.len().min(b.len()).min(c.len()).min(d.len()))
        .map(|i| ChunkStats {
            max: a[i],
            argmax: if b[i] < 0 { usize::MAX } else { b[i] as usize },
            sum: c[i],
            wsum: d[i],
        })
        .collect();
    let s = combine(&parts);
    let am = if s.argmax == usize::MAX {
        -1
    } else {
        s.argmax as i64
    };
    (s.max, am, s.sum, s.wsum)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySelectShard>()?;
    m.add_function(wrap_pyfunction!(combine_stats, m)?)?;
    m.add("SHARD_CHUNK", SHARD_CHUNK)?;
    m.add("RANK_RTOL", RANK_RTOL)?;
    Ok(())
}
