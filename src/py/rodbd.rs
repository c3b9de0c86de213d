//! Bindings of the Brownian Kirchhoff rod (`crate::rodbd`): the parameter object `RodBdModel`, built once per
//! `dnarod.rodbd.RodModel` (with the integrator settings) by `dnarod.rodbd.dynamics`, with the elastic
//! gradient (for tests against the NumPy reference) and the free-end run.

use super::{chain_elec, pool, ElecArgs};
use crate::rodbd::elec::{External, RodElec};
use crate::rodbd::hydro::RodHydro;
use crate::rodbd::{self, Quat, RodParams, StepError, V3};
use numpy::{IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RodBdModel>()
}

fn rows<const K: usize>(a: &PyReadonlyArray3<'_, f64>, n: usize, what: &str) -> PyResult<Vec<Vec<[f64; K]>>> {
    let v = a.as_array();
    let s = v.shape();
    if s[1] != n || s[2] != K {
        return Err(PyValueError::new_err(format!("{what} must have shape (m, {n}, {K}), got {s:?}")));
    }
    Ok((0..s[0]).map(|t| (0..n).map(|k| std::array::from_fn(|c| v[[t, k, c]])).collect()).collect())
}

/// RPY nodes: (bead radius nm, viscosity pN ns/nm^2, noise 0 Cholesky / 1 Lanczos, Lanczos tolerance, iteration limit).
type RodHydroArgs = Option<(f64, f64, u32, f64, usize)>;

fn rod_hydro(h: RodHydroArgs) -> PyResult<Option<RodHydro>> {
    let Some((a, eta, noise, tol, max)) = h else { return Ok(None) };
    if !(a.is_finite() && a > 0.0 && eta.is_finite() && eta > 0.0) {
        return Err(PyValueError::new_err(format!("hydro: bead radius and viscosity must be finite and > 0, got {a} nm and {eta}")));
    }
    let noise = match noise {
        0 => crate::bd::Noise::Cholesky,
        1 => crate::bd::Noise::Lanczos,
        _ => return Err(PyValueError::new_err("hydro: noise 0 (Cholesky) or 1 (Lanczos)")),
    };
    if !(tol > 0.0 && tol < 1.0) || max < 1 {
        return Err(PyValueError::new_err("hydro: 0 < lanczos tolerance < 1 and an iteration limit >= 1 are required"));
    }
    Ok(Some(RodHydro { a, eta, noise, lanczos_tol: tol, lanczos_max: max }))
}

/// The rod (nm, pN nm^2, kappa0 (N-1, 3) in nm^-1), kT (pN nm), node friction along and across the tangent
/// (pN ns/nm), segment spin friction (pN nm ns), dt (ns), the Fixman switch and the clamp frames (unit
/// quaternions or None; a clamped end node stays where the start puts it). dt above the explicit stability
/// limit is refused. Electrostatics (open rods): `elec` as `DebyeHuckel.chain_kernel_args` gives it, `elec_scale`
/// the model's k_B T (pN nm; kept when kt = 0), `self_interaction` (arclength exclusion `elec_exclude_nm`), external charges `ext_y` (M, 3) nm
/// with `ext_q` (M,) e. `hydro`: RPY hydrodynamic interactions between the nodes (`crate::rodbd::hydro`).
#[pyclass(name = "RodBdModel", module = "dnarod._core", frozen)]
struct RodBdModel {
    p: RodParams,
    /// The large-step integrator (`crate::rodbd::run_implicit`) instead of the explicit one.
    implicit: bool,
    /// Private, an experiment (issue 12): the implicit step's constraint rows (`crate::rodbd::run_implicit`).
    mid_rows: u8,
}

#[pymethods]
impl RodBdModel {
    #[new]
    #[pyo3(signature = (n_segments, ds, k, kappa0, kt, xi_par, xi_perp, spin_friction, dt, metric=true, clamp_start=None, clamp_end=None, ring=false, end_force=[0.0; 3], end_torque=[0.0; 3], elec=None, elec_scale=0.0, self_interaction=true, ext_y=None, ext_q=None, elec_exclude_nm=0.0, hydro=None, implicit=false, _mid_rows=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(n_segments: usize, ds: f64, k: [f64; 3], kappa0: PyReadonlyArray2<'_, f64>, kt: f64, xi_par: f64, xi_perp: f64,
           spin_friction: f64, dt: f64, metric: bool, clamp_start: Option<[f64; 4]>, clamp_end: Option<[f64; 4]>, ring: bool, end_force: [f64; 3], end_torque: [f64; 3],
           elec: ElecArgs, elec_scale: f64, self_interaction: bool, ext_y: Option<PyReadonlyArray2<'_, f64>>,
           ext_q: Option<PyReadonlyArray1<'_, f64>>, elec_exclude_nm: f64, hydro: RodHydroArgs, implicit: bool, _mid_rows: u8) -> PyResult<Self> {
        let hydro = rod_hydro(hydro)?;
        let chain = chain_elec(elec)?;
        let external = match (ext_y, ext_q) {
            (None, None) => None,
            (Some(y), Some(qy)) => {
                let (y, qy) = (y.as_array(), qy.as_slice()?.to_vec());
                if y.shape()[1] != 3 || y.shape()[0] != qy.len() || y.iter().chain(qy.iter()).any(|v| !v.is_finite()) {
                    return Err(PyValueError::new_err("ext_y (M, 3) and ext_q (M,) must be finite with the same M"));
                }
                Some(External { y: (0..qy.len()).map(|k| [y[[k, 0]], y[[k, 1]], y[[k, 2]]]).collect(), qy })
            }
            _ => return Err(PyValueError::new_err("ext_y and ext_q go together")),
        };
        let elec = match chain {
            None => None,
            Some(chain) => {
                if !(elec_exclude_nm.is_finite() && elec_exclude_nm >= 0.0) {
                    return Err(PyValueError::new_err(format!("elec_exclude_nm must be finite and >= 0, got {elec_exclude_nm}")));
                }
                if !(elec_scale.is_finite() && elec_scale > 0.0) {
                    return Err(PyValueError::new_err(format!("elec_scale (kT in pN nm) must be > 0, got {elec_scale}")));
                }
                let period_nm = if ring { n_segments as f64 * ds } else { 0.0 };
                Some(RodElec { chain, self_interaction, external, scale: elec_scale, exclude_nm: elec_exclude_nm, period_nm, ds })
            }
        };
        if (end_force != [0.0; 3] || end_torque != [0.0; 3]) && (ring || clamp_end.is_some()) {
            return Err(PyValueError::new_err("end_force / end_torque need a free end (no clamp_end, no ring)"));
        }
        if end_force.iter().chain(end_torque.iter()).any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err("end_force and end_torque must be finite"));
        }
        if n_segments < 2 || [ds, xi_par, xi_perp, spin_friction, dt, k[0], k[1], k[2]].iter().any(|v| !(v.is_finite() && *v > 0.0))
            || !(kt.is_finite() && kt >= 0.0) {
            return Err(PyValueError::new_err("n_segments >= 2, finite positive ds, k, xi_par, xi_perp, spin_friction, dt and kt >= 0 are required"));
        }
        for c in [clamp_start, clamp_end].iter().flatten() {
            let nq = c.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !((nq - 1.0).abs() < 1e-9) {
                return Err(PyValueError::new_err(format!("clamp frames must be unit quaternions, got norm {nq}")));
            }
        }
        if ring && (clamp_start.is_some() || clamp_end.is_some() || n_segments < 3) {
            return Err(PyValueError::new_err("a ring has no clamps and at least 3 segments"));
        }
        let nj = if ring { n_segments } else { n_segments - 1 };
        let a = kappa0.as_array();
        if a.shape() != [nj, 3] {
            return Err(PyValueError::new_err(format!("kappa0 must have shape ({nj}, 3)")));
        }
        let kappa0 = (0..nj).map(|j| [a[[j, 0]], a[[j, 1]], a[[j, 2]]]).collect();
        let p = RodParams { n_segments, ds, k, kappa0, kt, xi_par, xi_perp, spin_friction, dt, metric, clamp: [clamp_start, clamp_end], ring, end_force, end_torque, elec, hydro };
        let lim = p.stability_limit();
        if implicit && ring {
            return Err(PyValueError::new_err("the implicit integrator handles open rods (free or clamped ends), not rings"));
        }
        if implicit && p.hydro.is_some() {
            return Err(PyValueError::new_err("the implicit integrator has the local (free-draining) drag only; use the explicit one with hydrodynamics"));
        }
        if !implicit && dt > lim {
            return Err(PyValueError::new_err(format!(
                "dt_ns = {dt:.4e} exceeds the explicit stability limit {lim:.4e} ns (bending xi ds^3/(8 A), twist Lambda ds/(2 C))")));
        }
        if _mid_rows > 13 {
            return Err(PyValueError::new_err(format!("_mid_rows = {_mid_rows}: 0 (start rows), 1 to 10 (midpoint rows), 11 (split), 12 (split, the cheap node solve), 13 (12 in the Strang order) only")));
        }
        Ok(RodBdModel { p, implicit, mid_rows: _mid_rows })
    }

    #[getter]
    fn stability_limit_ns(&self) -> f64 {
        self.p.stability_limit()
    }

    /// (energy pN nm, torques (N, 3) pN nm, node forces (N + 1, 3) pN, clamp torques (2, 3) pN nm) of frames q (N, 4).
    fn elastic<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.p.n_segments;
        let a = q.as_array();
        if a.shape() != [n, 4] {
            return Err(PyValueError::new_err(format!("q must have shape ({n}, 4)")));
        }
        let qs: Vec<Quat> = (0..n).map(|j| [a[[j, 0]], a[[j, 1]], a[[j, 2]], a[[j, 3]]]).collect();
        let (mut tau, mut f, mut de) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n]);
        let mut ct = [[0.0; 3]; 2];
        let e = rodbd::elastic(&self.p, &qs, &mut tau, &mut f, &mut de, &mut ct);
        let t = tau.into_iter().flatten().collect::<Vec<f64>>().into_pyarray(py).reshape([n, 3])?;
        let ff = f.into_iter().flatten().collect::<Vec<f64>>().into_pyarray(py).reshape([n + 1, 3])?;
        let c = ct.into_iter().flatten().collect::<Vec<f64>>().into_pyarray(py).reshape([2, 3])?;
        Ok((e, t, ff, c).into_pyobject(py)?.into_any())
    }

    /// (electrostatic energy pN nm, node forces (N + 1, 3) pN) of nodes x (N + 1, 3); (0, zeros) without.
    fn electrostatic<'py>(&self, py: Python<'py>, x: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.p.n_segments;
        let a = x.as_array();
        if a.shape() != [n + 1, 3] {
            return Err(PyValueError::new_err(format!("x must have shape ({}, 3)", n + 1)));
        }
        let xs: Vec<V3> = (0..=n).map(|k| [a[[k, 0]], a[[k, 1]], a[[k, 2]]]).collect();
        let (mut f, mut tmp) = (vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n + 1]);
        let e = self.p.elec.as_ref().map_or(0.0, |el| el.add_forces(&xs, &mut f, &mut tmp));
        let ff = f.into_iter().flatten().collect::<Vec<f64>>().into_pyarray(py).reshape([n + 1, 3])?;
        Ok((e, ff).into_pyobject(py)?.into_any())
    }

    /// Free-end runs of `steps` steps from (x0 (m, N+1, 3), q0 (m, N, 4)), one stream per index, recording
    /// positions, frames and the elastic energy every `record_every` steps; in parallel over trajectories on
    /// `threads` threads (0: all cores), identical for any thread count.
    #[pyo3(signature = (steps, record_every, seed, indices, x0, q0, threads, chunk=0))]
    #[allow(clippy::too_many_arguments)]
    fn run<'py>(&self, py: Python<'py>, steps: u64, record_every: u64, seed: u64, indices: PyReadonlyArray1<'py, u64>,
                x0: PyReadonlyArray3<'py, f64>, q0: PyReadonlyArray3<'py, f64>, threads: usize, chunk: u64)
                -> PyResult<Bound<'py, PyDict>> {
        if record_every < 1 || steps < record_every {
            return Err(PyValueError::new_err("need 1 <= record_every <= steps"));
        }
        let n = self.p.n_segments;
        let idx = indices.as_slice()?.to_vec();
        let xs: Vec<Vec<V3>> = rows::<3>(&x0, n + 1, "x0")?;
        let qs: Vec<Vec<Quat>> = rows::<4>(&q0, n, "q0")?;
        if xs.len() != idx.len() || qs.len() != idx.len() {
            return Err(PyValueError::new_err("one start (x0, q0) per trajectory index is required"));
        }
        let pl = pool(threads)?;
        let p = &self.p;
        let (implicit, mid_rows) = (self.implicit, self.mid_rows);
        let res: Vec<Result<rodbd::Run, (StepError, u64)>> = py.detach(|| {
            pl.install(|| {
                idx.par_iter().zip(xs.into_par_iter().zip(qs.into_par_iter()))
                    .map(|(&t, (x, q))| {
                        let r = if implicit { rodbd::run_implicit(p, x, q, steps, record_every, seed, t, chunk, mid_rows) }
                                else { rodbd::run(p, x, q, steps, record_every, seed, t, chunk) };
                        r.map_err(|e| (e, t))
                    })
                    .collect()
            })
        });
        let (m, nrec) = (idx.len(), (steps / record_every) as usize);
        let mut rec = Records::default();
        for r in res {
            let r = r.map_err(|(e, t)| match e {
                StepError::NonFinite { step } => PyRuntimeError::new_err(format!(
                    "non-finite state at step {step} of trajectory {t} (dt_ns = {:.4e}, stability limit {:.4e} ns)", p.dt, p.stability_limit())),
                StepError::Constraint { step, residual } if implicit => PyRuntimeError::new_err(format!(
                    "the implicit step's iteration did not converge at step {step} of trajectory {t}, also in {} substeps \
                     (largest change / bond residual {residual:.3e}; dt_ns = {:.4e}, explicit stability limit {:.4e} ns): \
                     use a smaller dt_ns or integrator='explicit' (nearly taut clamped rods and segments of ~10 bp need it)",
                    8, p.dt, p.stability_limit())),
                StepError::Constraint { step, residual } => PyRuntimeError::new_err(format!(
                    "bond-length projection failed at step {step} of trajectory {t} (residual {residual:.3e}; dt_ns = {:.4e}, stability limit {:.4e} ns)",
                    p.dt, p.stability_limit())),
                StepError::Frame { step, segment, residual } => PyRuntimeError::new_err(format!(
                    "frame {segment} left its bond at step {step} of trajectory {t} (residual {residual:.3e}; dt_ns = {:.4e}, stability limit {:.4e} ns)",
                    p.dt, p.stability_limit())),
            })?;
            rec.push(r);
        }
        rec.into_dict(py, [m, nrec, n], self.p.elec.is_some())
    }

    /// Noise-off relaxations (kT = 0, implicit model) of the starts (x0 (m, N+1, 3), q0 (m, N, 4)) with the
    /// error-controlled step (`crate::rodbd::relax_adaptive`), recorded at `times` (ns, increasing); in parallel
    /// over the starts. Returns the records as `run` does plus the controller's counts per start.
    #[pyo3(signature = (times, x0, q0, atol_nm, rtol, h0, h_max, h_min, max_trials, threads))]
    #[allow(clippy::too_many_arguments)]
    fn relax<'py>(&self, py: Python<'py>, times: PyReadonlyArray1<'py, f64>, x0: PyReadonlyArray3<'py, f64>, q0: PyReadonlyArray3<'py, f64>,
                  atol_nm: f64, rtol: f64, h0: f64, h_max: f64, h_min: f64, max_trials: u64, threads: usize) -> PyResult<Bound<'py, PyDict>> {
        let p = &self.p;
        if !self.implicit || p.kt != 0.0 {
            return Err(PyValueError::new_err("the adaptive relaxation needs the implicit model with the noise off (kT = 0)"));
        }
        let ts = times.as_slice()?.to_vec();
        if ts.is_empty() || ts.iter().any(|t| !(t.is_finite() && *t > 0.0)) || ts.windows(2).any(|w| w[1] <= w[0]) {
            return Err(PyValueError::new_err("times must be finite, > 0 and increasing"));
        }
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(atol_nm) && ok(rtol) && atol_nm + rtol > 0.0 && h0 > 0.0 && h0.is_finite() && h_max >= h0 && h_min > 0.0 && h_min < h0) {
            return Err(PyValueError::new_err("need atol_nm, rtol >= 0 (not both 0) and 0 < h_min < h0 <= h_max"));
        }
        let n = p.n_segments;
        let xs: Vec<Vec<V3>> = rows::<3>(&x0, n + 1, "x0")?;
        let qs: Vec<Vec<Quat>> = rows::<4>(&q0, n, "q0")?;
        if xs.len() != qs.len() {
            return Err(PyValueError::new_err("one start (x0, q0) per trajectory is required"));
        }
        let ap = rodbd::AdaptParams { atol_nm, rtol, h0, h_max, h_min, max_trials };
        let pl = pool(threads)?;
        let res: Vec<Result<rodbd::AdaptRun, StepError>> = py.detach(|| {
            pl.install(|| xs.into_par_iter().zip(qs.into_par_iter()).map(|(x, q)| rodbd::relax_adaptive(p, x, q, &ts, &ap)).collect())
        });
        let (m, nrec) = (res.len(), ts.len());
        let mut rec = Records::default();
        let (mut acc, mut rej, mut fail, mut hlo, mut hhi) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (t, r) in res.into_iter().enumerate() {
            let a = r.map_err(|e| PyRuntimeError::new_err(format!(
                "the adaptive relaxation of start {t} stopped: {} (atol_nm = {atol_nm:e}, rtol = {rtol:e}, smallest step {h_min:.3e} ns, \
                 at most {max_trials} trials): loosen atol_nm / rtol or use a fixed dt_ns",
                match e {
                    StepError::Constraint { step, residual } if residual.is_nan() => format!("{step} trial steps did not reach the last record"),
                    StepError::Constraint { step, residual } => format!("the step fell below h_min at trial {step} (scaled error or residual {residual:.3e})"),
                    StepError::NonFinite { step } => format!("non-finite state at trial {step} with the step below h_min"),
                    StepError::Frame { step, segment, residual } => format!("frame {segment} left its bond at trial {step} (residual {residual:.3e}) with the step below h_min"),
                })))?;
            rec.push(a.run);
            acc.push(a.accepted);
            rej.push(a.rejected);
            fail.push(a.failed);
            hlo.push(a.h_min);
            hhi.push(a.h_max);
        }
        let d = rec.into_dict(py, [m, nrec, n], p.elec.is_some())?;
        d.set_item("accepted", acc.into_pyarray(py))?;
        d.set_item("rejected", rej.into_pyarray(py))?;
        d.set_item("failed", fail.into_pyarray(py))?;
        d.set_item("h_min", hlo.into_pyarray(py))?;
        d.set_item("h_max", hhi.into_pyarray(py))?;
        Ok(d)
    }
}

/// The records of several runs (one per trajectory), gathered for the dict of `run` and `relax`.
#[derive(Default)]
struct Records {
    pos: Vec<f64>, fr: Vec<f64>, en: Vec<f64>, ee: Vec<f64>, lx: Vec<f64>, lq: Vec<f64>, fb: Vec<u64>, nfb: Vec<u64>,
    hf: Vec<f64>, ht: Vec<f64>,
}

impl Records {
    fn push(&mut self, r: rodbd::Run) {
        self.pos.extend(r.positions.into_iter().flatten());
        self.fr.extend(r.frames.into_iter().flatten());
        self.en.extend(r.energy);
        self.ee.extend(r.elec_energy);
        self.lx.extend(r.last_x.into_iter().flatten());
        self.lq.extend(r.last_q.into_iter().flatten());
        self.fb.push(r.fallbacks);
        self.nfb.push(r.noise_fallbacks);
        self.hf.extend(r.hand_force.into_iter().flatten().flatten());
        self.ht.extend(r.hand_torque.into_iter().flatten().flatten());
    }

    /// The arrays for `[m trajectories, nrec records, n segments]` (elec_energy only with electrostatics).
    fn into_dict(self, py: Python<'_>, [m, nrec, n]: [usize; 3], elec: bool) -> PyResult<Bound<'_, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("positions", self.pos.into_pyarray(py).reshape([m, nrec, n + 1, 3])?)?;
        d.set_item("frames", self.fr.into_pyarray(py).reshape([m, nrec, n, 4])?)?;
        d.set_item("energy", self.en.into_pyarray(py).reshape([m, nrec])?)?;
        if elec {
            d.set_item("elec_energy", self.ee.into_pyarray(py).reshape([m, nrec])?)?;
        }
        d.set_item("last_positions", self.lx.into_pyarray(py).reshape([m, n + 1, 3])?)?;
        d.set_item("last_frames", self.lq.into_pyarray(py).reshape([m, n, 4])?)?;
        d.set_item("fallbacks", self.fb.into_pyarray(py))?;
        d.set_item("noise_fallbacks", self.nfb.into_pyarray(py))?;
        d.set_item("hand_force", self.hf.into_pyarray(py).reshape([m, nrec, 2, 3])?)?;
        d.set_item("hand_torque", self.ht.into_pyarray(py).reshape([m, nrec, 2, 3])?)?;
        Ok(d)
    }
}
