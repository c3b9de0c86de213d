//! Bindings of the point-charge Debye-Hueckel kernels (`crate::elec`) and of the chain's segment-segment
//! electrostatics (`crate::chain_elec`).

use super::{chain_elec, pool, positions_from, ElecArgs};
use crate::elec;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rayon::prelude::*;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dh_self, m)?)?;
    m.add_function(wrap_pyfunction!(dh_self_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(dh_external, m)?)?;
    m.add_function(wrap_pyfunction!(chain_elec_energy, m)?)
}

fn points_from(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<Vec<[f64; 3]>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(PyValueError::new_err(format!("{name} must have shape (n, 3), got {:?}", v.shape())));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

fn forces_array<'py>(py: Python<'py>, f: Vec<[f64; 3]>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = f.len();
    let flat: Vec<f64> = f.into_iter().flatten().collect();
    flat.into_pyarray(py).reshape([n, 3])
}

type SelfInputs = (Vec<[f64; 3]>, Vec<f64>, Option<Vec<f64>>);

fn self_inputs(x: &PyReadonlyArray2<'_, f64>, q: &PyReadonlyArray1<'_, f64>, s: &Option<PyReadonlyArray1<'_, f64>>)
               -> PyResult<SelfInputs> {
    let pts = points_from(x, "x")?;
    let qv = q.as_slice()?.to_vec();
    let sv = match s {
        Some(a) => Some(a.as_slice()?.to_vec()),
        None => None,
    };
    if qv.len() != pts.len() || sv.as_ref().is_some_and(|v| v.len() != pts.len()) {
        return Err(PyValueError::new_err("x, q (and s) must describe the same number of points"));
    }
    Ok((pts, qv, sv))
}

/// Screened Coulomb self-interaction of point charges: (energy, forces (M, 3)) in units of c q^2 / length.
#[pyfunction]
#[pyo3(signature = (x, q, s, s_exclude, kappa, cutoff, c, threads, period=0.0))]
#[allow(clippy::too_many_arguments)]
fn dh_self<'py>(
    py: Python<'py>, x: PyReadonlyArray2<'py, f64>, q: PyReadonlyArray1<'py, f64>, s: Option<PyReadonlyArray1<'py, f64>>,
    s_exclude: f64, kappa: f64, cutoff: f64, c: f64, threads: usize, period: f64,
) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
    let (pts, qv, sv) = self_inputs(&x, &q, &s)?;
    let p = pool(threads)?;
    let (e, f) = py.detach(|| {
        let pr = elec::Pairs { x: &pts, q: &qv, s: sv.as_deref(), s_exclude, period, kappa, cutoff, c };
        p.install(|| elec::self_energy_forces(&pr))
    });
    Ok((e, forces_array(py, f)?))
}

/// Dense Jacobian (3M, 3M) of the self-interaction forces with respect to the positions.
#[pyfunction]
#[pyo3(signature = (x, q, s, s_exclude, kappa, cutoff, c, threads, period=0.0))]
#[allow(clippy::too_many_arguments)]
fn dh_self_jacobian<'py>(
    py: Python<'py>, x: PyReadonlyArray2<'py, f64>, q: PyReadonlyArray1<'py, f64>, s: Option<PyReadonlyArray1<'py, f64>>,
    s_exclude: f64, kappa: f64, cutoff: f64, c: f64, threads: usize, period: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (pts, qv, sv) = self_inputs(&x, &q, &s)?;
    let m = pts.len();
    let p = pool(threads)?;
    let jac = py.detach(|| {
        let pr = elec::Pairs { x: &pts, q: &qv, s: sv.as_deref(), s_exclude, period, kappa, cutoff, c };
        p.install(|| elec::self_force_jacobian(&pr))
    });
    jac.into_pyarray(py).reshape([3 * m, 3 * m])
}

/// Interaction of charges (x, q) with fixed charges (y, qy): (energy, forces on x).
#[pyfunction]
#[pyo3(signature = (x, q, y, qy, kappa, cutoff, c, threads))]
#[allow(clippy::too_many_arguments)]
fn dh_external<'py>(
    py: Python<'py>, x: PyReadonlyArray2<'py, f64>, q: PyReadonlyArray1<'py, f64>, y: PyReadonlyArray2<'py, f64>,
    qy: PyReadonlyArray1<'py, f64>, kappa: f64, cutoff: f64, c: f64, threads: usize,
) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
    let xs = points_from(&x, "x")?;
    let ys = points_from(&y, "y")?;
    let qv = q.as_slice()?.to_vec();
    let qyv = qy.as_slice()?.to_vec();
    if qv.len() != xs.len() || qyv.len() != ys.len() {
        return Err(PyValueError::new_err("each set of points needs one charge per point"));
    }
    let p = pool(threads)?;
    let (e, f) = py.detach(|| p.install(|| elec::external_energy_forces(&xs, &qv, &ys, &qyv, kappa, cutoff, c)));
    Ok((e, forces_array(py, f)?))
}


/// Electrostatic energies (kT) of chain configurations x (count, N+1, 3).
#[pyfunction]
#[pyo3(signature = (x, elec, threads))]
fn chain_elec_energy<'py>(py: Python<'py>, x: PyReadonlyArray3<'py, f64>, elec: ElecArgs, threads: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let el = chain_elec(elec)?.ok_or_else(|| PyValueError::new_err("electrostatic parameters are required"))?;
    let n = x.as_array().shape()[1].saturating_sub(1);
    let confs = positions_from(&x, n)?;
    let p = pool(threads)?;
    let e: Vec<f64> = py.detach(|| p.install(|| confs.par_iter().map(|c| el.energy(c)).collect()));
    Ok(e.into_pyarray(py))
}
