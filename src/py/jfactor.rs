//! Bindings of the J-factor sampler (`crate::jfactor`): end frames of free discrete twisted chains.

use super::pool;
use crate::jfactor;
use numpy::{IntoPyArray, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("JFACTOR_BLOCK", jfactor::BLOCK)?;
    m.add_function(wrap_pyfunction!(jfactor_end_frames, m)?)
}

/// End frames of `count` free chains with per-step stiffness (n, 3) and intrinsic strains (n, 3):
/// (quaternions (count, 4) w first, positions (count, 3) nm).
#[pyfunction]
#[pyo3(signature = (stiffness, theta0, ds, count, seed, stream, threads))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn jfactor_end_frames<'py>(
    py: Python<'py>,
    stiffness: PyReadonlyArray2<'py, f64>,
    theta0: PyReadonlyArray2<'py, f64>,
    ds: f64,
    count: usize,
    seed: u64,
    stream: u64,
    threads: usize,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let k = stiffness.as_array();
    let t = theta0.as_array();
    if k.shape().len() != 2 || k.shape()[1] != 3 || k.shape() != t.shape() || k.shape()[0] < 1 {
        return Err(PyValueError::new_err("stiffness and theta0 must both have shape (n >= 1, 3)"));
    }
    if !(ds > 0.0) || k.iter().any(|v| !(v.is_finite() && *v > 0.0)) || t.iter().any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err("ds > 0, stiffness finite > 0 and theta0 finite are required"));
    }
    let n = k.shape()[0];
    let ch = jfactor::TwistedChain {
        k: (0..n).map(|j| [k[[j, 0]], k[[j, 1]], k[[j, 2]]]).collect(),
        theta0: (0..n).map(|j| [t[[j, 0]], t[[j, 1]], t[[j, 2]]]).collect(),
        ds,
    };
    let p = pool(threads)?;
    let (q, r) = py.detach(|| p.install(|| jfactor::end_frames(&ch, count, seed, stream)));
    Ok((q.into_pyarray(py).reshape([count, 4])?, r.into_pyarray(py).reshape([count, 3])?))
}
