//! The Python bindings of `dnarod._core`, one file per domain: exact sampling and pivot MC (`sampling`),
//! Brownian dynamics (`bd`), electrostatics (`elec`) and the rod BVP kernels (`rod`). This file holds the
//! input conversions they share.
//!
//! Functions here validate only what could crash or hang the kernel; the Python layer validates user
//! input and gives the error messages.

mod bd;
mod elec;
mod jfactor;
mod rod;
mod rodbd;
mod sampling;

use crate::chain::{Bending, Law};
use crate::chain_elec;
use numpy::PyReadonlyArray3;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// Registers every function and class of the extension in the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    sampling::register(m)?;
    bd::register(m)?;
    elec::register(m)?;
    rodbd::register(m)?;
    jfactor::register(m)?;
    rod::register(m)
}

/// The chain electrostatics as `DebyeHuckel.chain_kernel_args` gives them: (nq, q_point, kappa, cutoff,
/// lb, exclude), or None without electrostatics.
pub(super) type ElecArgs = Option<(usize, f64, f64, f64, f64, usize)>;

pub(super) fn chain_elec(e: ElecArgs) -> PyResult<Option<chain_elec::ChainElec>> {
    match e {
        None => Ok(None),
        Some((nq, q_point, kappa, cutoff, lb, exclude)) => {
            if nq < 1 || !(kappa >= 0.0) || !(cutoff > 0.0) || !(lb > 0.0) || !q_point.is_finite() {
                return Err(PyValueError::new_err("electrostatics needs nq >= 1, kappa >= 0, cutoff > 0, lb > 0"));
            }
            Ok(Some(chain_elec::ChainElec { nq, q_point, kappa, cutoff, lb, exclude }))
        }
    }
}

pub(super) fn pool(threads: usize) -> PyResult<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if threads > 0 {
        b = b.num_threads(threads);
    }
    b.build().map_err(|e| PyValueError::new_err(format!("cannot start thread pool: {e}")))
}

pub(super) fn bending(law: u32, g: f64) -> PyResult<Bending> {
    let law = Law::from_code(law).ok_or_else(|| PyValueError::new_err(format!("unknown bending law code {law}")))?;
    if !(g.is_finite() && g >= 0.0) {
        return Err(PyValueError::new_err(format!("bending stiffness g must be finite and >= 0, got {g}")));
    }
    Ok(Bending { law, g })
}


/// Configurations (count, n_segments + 1, 3) -> one Vec of points each.
pub(super) fn positions_from(a: &PyReadonlyArray3<'_, f64>, n_segments: usize) -> PyResult<Vec<Vec<[f64; 3]>>> {
    let arr = a.as_array();
    let shape = arr.shape();
    if shape.len() != 3 || shape[1] != n_segments + 1 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!("initial positions must have shape (n, {}, 3), got {:?}", n_segments + 1, shape)));
    }
    let v = a.as_array();
    Ok((0..shape[0])
        .map(|t| (0..=n_segments).map(|k| [v[[t, k, 0]], v[[t, k, 1]], v[[t, k, 2]]]).collect())
        .collect())
}

