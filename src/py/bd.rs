//! Bindings of the bead-rod Brownian dynamics (`crate::bd`): the model object `BdModel`, built once per
//! `dnarod.wlc.bd.BeadRodModel` and holding the chain and integrator settings, with one method per run, and
//! the exact equilibrium start configurations.
//!
//! Every run returns a dict with per-trajectory `steps` (steps integrated) and `fallbacks` (steps redone
//! by substeps), from which the Python layer judges the time step, plus the run's own arrays.

use super::{bending, chain_elec, pool, positions_from, ElecArgs};
use crate::bd;
use numpy::{IntoPyArray, PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray3};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(wlc_configurations, m)?)?;
    m.add_function(wrap_pyfunction!(bead_mobility, m)?)?;
    m.add_class::<BdModel>()?;
    m.add("TRIAL_FAILED", bd::TrialOutcome::Failed.code())?;
    m.add("TRIAL_SUCCEEDED", bd::TrialOutcome::Succeeded.code())?;
    m.add("TRIAL_TIMED_OUT", bd::TrialOutcome::TimedOut.code())
}

/// Equilibrium configurations (count, N+1, 3) of the phantom chain with |R| > min_r, one stream per index.
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, seed, indices, min_r, threads))]
#[allow(clippy::too_many_arguments)]
fn wlc_configurations<'py>(
    py: Python<'py>, n_segments: usize, b: f64, law: u32, g: f64, seed: u64,
    indices: PyReadonlyArray1<'py, u64>, min_r: f64, threads: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let bend = bending(law, g)?;
    if min_r >= n_segments as f64 * b {
        return Err(PyValueError::new_err("min_r must be below the contour length"));
    }
    let idx = indices.as_slice()?.to_vec();
    let p = pool(threads)?;
    let confs: Vec<Vec<[f64; 3]>> = py.detach(|| {
        p.install(|| idx.par_iter().map(|&i| bd::equilibrium_configuration(n_segments, b, bend, seed, i, min_r)).collect())
    });
    let flat: Vec<f64> = confs.into_iter().flatten().flatten().collect();
    Ok(flat.into_pyarray(py))
}

/// (mobility kind 0 = freely draining / 1 = RPY, bead radius nm, viscosity pN ns/nm^2, noise 0 = Cholesky /
/// 1 = Lanczos, Lanczos tolerance, Lanczos iteration limit)
type HydroArgs = Option<(u32, f64, f64, u32, f64, usize)>;

fn hydro_of(h: HydroArgs, xi: f64) -> PyResult<bd::Hydro> {
    let Some((kind, a, eta, noise, tol, max_iter)) = h else { return Ok(bd::Hydro::free_draining(xi)) };
    let mobility = match kind {
        0 => crate::hydro::Mobility::FreeDraining { xi },
        1 if a > 0.0 && eta > 0.0 && a.is_finite() && eta.is_finite() => crate::hydro::Mobility::Rpy { a, eta },
        _ => return Err(PyValueError::new_err("hydro: kind 0 or 1 with finite positive radius and viscosity")),
    };
    let noise = match noise {
        0 => bd::Noise::Cholesky,
        1 => bd::Noise::Lanczos,
        _ => return Err(PyValueError::new_err(format!("unknown noise code {noise}"))),
    };
    if !(tol > 0.0 && tol < 1.0) || max_iter < 1 {
        return Err(PyValueError::new_err("hydro: 0 < lanczos tolerance < 1 and an iteration limit >= 1 are required"));
    }
    Ok(bd::Hydro { mobility, noise, lanczos_tol: tol, lanczos_max: max_iter })
}

/// The dense mobility matrix (3n x 3n, nm / (pN ns)) of the beads x (n, 3): RPY of radius a (nm) in
/// viscosity eta (pN ns / nm^2).
#[pyfunction]
#[pyo3(signature = (x, a, eta))]
fn bead_mobility<'py>(py: Python<'py>, x: numpy::PyReadonlyArray2<'py, f64>, a: f64, eta: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let arr = x.as_array();
    if arr.ncols() != 3 || !(a > 0.0 && eta > 0.0) {
        return Err(PyValueError::new_err("x must be (n, 3) and a, eta positive"));
    }
    let pts: Vec<[f64; 3]> = arr.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let d = 3 * pts.len();
    let mut m = vec![0.0; d * d];
    crate::hydro::Mobility::Rpy { a, eta }.dense(&pts, &mut m);
    Ok(m.into_pyarray(py))
}

fn scheme_of(code: u32) -> PyResult<bd::Scheme> {
    match code {
        0 => Ok(bd::Scheme::Midpoint),
        1 => Ok(bd::Scheme::LeimkuhlerMatthews),
        2 => Ok(bd::Scheme::ErmakMcCammon),
        _ => Err(PyValueError::new_err(format!("unknown scheme code {code}"))),
    }
}

fn step_error(e: bd::StepError, traj: u64) -> PyErr {
    match e {
        bd::StepError::NonFinite { step } => {
            PyRuntimeError::new_err(format!("non-finite positions at step {step} of trajectory {traj}"))
        }
        bd::StepError::Constraint { step, residual } => PyRuntimeError::new_err(format!(
            "bond constraints not satisfied at step {step} of trajectory {traj} (relative residual {residual:.3e})"
        )),
    }
}

/// `run(index, start)` for every trajectory index with its start, in parallel on `threads` threads (0: all
/// cores) without the GIL. Results come in index order; the first failure in index order is raised as a
/// RuntimeError naming the step and trajectory.
fn trajectories<S: Send, T: Send>(py: Python<'_>, threads: usize, idx: &[u64], starts: Vec<S>,
                                  run: impl Fn(u64, S) -> Result<T, bd::StepError> + Sync) -> PyResult<Vec<T>> {
    if starts.len() != idx.len() {
        return Err(PyValueError::new_err("one start state per trajectory index is required"));
    }
    let p = pool(threads)?;
    let res: Vec<Result<T, (bd::StepError, u64)>> = py.detach(|| {
        p.install(|| idx.par_iter().zip(starts.into_par_iter()).map(|(&t, s)| run(t, s).map_err(|e| (e, t))).collect())
    });
    res.into_iter().map(|r| r.map_err(|(e, t)| step_error(e, t))).collect()
}

/// The dict of one run: `steps` and `fallbacks` per trajectory, then the run's own entries.
struct Packed<'py> {
    d: Bound<'py, PyDict>,
    beads: usize,
}

impl<'py> Packed<'py> {
    fn new(py: Python<'py>, n_segments: usize, steps: Vec<u64>, fallbacks: Vec<u64>) -> PyResult<Self> {
        let d = PyDict::new(py);
        d.set_item("steps", steps.into_pyarray(py))?;
        d.set_item("fallbacks", fallbacks.into_pyarray(py))?;
        Ok(Packed { d, beads: n_segments + 1 })
    }

    fn set(&self, key: &str, value: impl IntoPyObject<'py>) -> PyResult<()> {
        self.d.set_item(key, value)
    }

    /// `count` configurations (count, N+1, 3) from their flattened coordinates.
    fn configurations(&self, key: &str, flat: Vec<f64>, count: usize) -> PyResult<()> {
        self.d.set_item(key, flat.into_pyarray(self.d.py()).reshape([count, self.beads, 3])?)
    }
}

fn flat(x: Vec<[f64; 3]>) -> impl Iterator<Item = f64> {
    x.into_iter().flatten()
}

/// The bead-rod chain and its integrator (lengths nm, kt pN nm, xi pN ns/nm, dt ns), built once by
/// `BeadRodModel.kernel`; each method runs independent trajectories (indices select the random streams).
#[pyclass(name = "BdModel", module = "dnarod._core", frozen)]
struct BdModel {
    p: bd::BdParams,
}

#[pymethods]
impl BdModel {
    #[new]
    #[pyo3(signature = (n_segments, b, law, g, kt, xi, dt, metric, scheme, elec=None, hydro=None, ev=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(n_segments: usize, b: f64, law: u32, g: f64, kt: f64, xi: f64, dt: f64, metric: bool, scheme: u32,
           elec: ElecArgs, hydro: HydroArgs, ev: Option<(f64, f64)>) -> PyResult<Self> {
        if let Some((sigma, eps)) = ev {
            if !(sigma > 0.0 && sigma < b && eps > 0.0 && eps.is_finite()) {
                return Err(PyValueError::new_err("ev: 0 < sigma < b and a finite positive eps are required"));
            }
        }
        if n_segments < 1 || [b, kt, xi, dt].iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(PyValueError::new_err("n_segments >= 1 and finite positive b, kt, xi and dt are required"));
        }
        let p = bd::BdParams { n_segments, b, bending: bending(law, g)?, kt, xi, dt, metric, scheme: scheme_of(scheme)?,
                               elec: chain_elec(elec)?, hydro: hydro_of(hydro, xi)?,
                               ev: ev.map(|(sigma, eps)| bd::ExcludedVolume { sigma, eps }) };
        Ok(BdModel { p })
    }

    /// Number of segments N (configurations have N + 1 beads).
    #[getter]
    fn n_segments(&self) -> usize {
        self.p.n_segments
    }

    /// Equilibrium runs of `steps` steps from x0 (one configuration per index), recording |R|, the mean
    /// joint cosine and the centre of mass (and with `keep_positions` every bead) every `record_every`
    /// steps; `chunk` numbers the pieces of a trajectory run in several calls (each its own stream).
    #[pyo3(signature = (steps, record_every, seed, indices, x0, keep_positions, threads, chunk=0))]
    #[allow(clippy::too_many_arguments)]
    fn equilibrium<'py>(&self, py: Python<'py>, steps: u64, record_every: u64, seed: u64, indices: PyReadonlyArray1<'py, u64>,
                        x0: PyReadonlyArray3<'py, f64>, keep_positions: bool, threads: usize, chunk: u64)
                        -> PyResult<Bound<'py, PyDict>> {
        if record_every < 1 || steps < record_every {
            return Err(PyValueError::new_err("need 1 <= record_every <= steps"));
        }
        let n = self.p.n_segments;
        let idx = indices.as_slice()?;
        let starts = positions_from(&x0, n)?;
        let runs = trajectories(py, threads, idx, starts, |t, x| {
            bd::run_equilibrium(self.p, x, steps, record_every, seed, t, chunk, keep_positions)
        })?;
        let (nt, nrec) = (idx.len(), (steps / record_every) as usize);
        let (mut r, mut mc, mut cm, mut pos, mut err, mut last, mut fb) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut nfb, mut lit) = (Vec::new(), Vec::new());
        for tr in runs {
            nfb.push(tr.noise_fallbacks);
            lit.push(tr.lanczos_iterations);
            r.extend(tr.r);
            mc.extend(tr.mean_cos);
            cm.extend(tr.com.into_iter().flatten());
            pos.extend(flat(tr.positions));
            err.push(tr.max_bond_error);
            fb.push(tr.fallbacks);
            last.extend(flat(tr.last));
        }
        let d = Packed::new(py, n, vec![steps; nt], fb)?;
        d.set("r", r.into_pyarray(py).reshape([nt, nrec])?)?;
        d.set("mean_cos", mc.into_pyarray(py).reshape([nt, nrec])?)?;
        d.set("com", cm.into_pyarray(py).reshape([nt, nrec, 3])?)?;
        if keep_positions {
            d.set("positions", pos.into_pyarray(py).reshape([nt, nrec, n + 1, 3])?)?;
        }
        d.set("max_bond_error", err.into_pyarray(py))?;
        d.set("noise_fallbacks", nfb.into_pyarray(py))?;
        d.set("lanczos_iterations", lit.into_pyarray(py))?;
        d.configurations("last", last, nt)?;
        Ok(d.d)
    }

    /// First-passage times (in steps, `steps`) to |R| <= a_reac from x0, censored at max_steps
    /// (`censored`); `bridge` adds the Brownian-bridge test between steps.
    #[pyo3(signature = (a_reac, max_steps, seed, indices, x0, threads, bridge=true))]
    #[allow(clippy::too_many_arguments)]
    fn first_passage<'py>(&self, py: Python<'py>, a_reac: f64, max_steps: u64, seed: u64, indices: PyReadonlyArray1<'py, u64>,
                          x0: PyReadonlyArray3<'py, f64>, threads: usize, bridge: bool) -> PyResult<Bound<'py, PyDict>> {
        let idx = indices.as_slice()?;
        let starts = positions_from(&x0, self.p.n_segments)?;
        let runs = trajectories(py, threads, idx, starts, |t, x| {
            bd::run_first_passage(self.p, x, a_reac, max_steps, seed, t, bridge)
        })?;
        let cen: Vec<bool> = runs.iter().map(|f| f.censored).collect();
        let err: Vec<f64> = runs.iter().map(|f| f.max_bond_error).collect();
        let d = Packed::new(py, self.p.n_segments, runs.iter().map(|f| f.steps).collect(),
                            runs.iter().map(|f| f.fallbacks).collect())?;
        d.set("censored", cen.into_pyarray(py))?;
        d.set("max_bond_error", err.into_pyarray(py))?;
        Ok(d.d)
    }

    /// Forward flux sampling stage 0: crossings of R = lambda0 from above in equilibrium runs of `steps`
    /// from x0, and the states (`configurations`, `noise`) just after the first `keep` crossings of each
    /// run (`owner`: the run's position in `indices`).
    #[pyo3(signature = (lambda0, steps, keep, seed, indices, x0, threads))]
    #[allow(clippy::too_many_arguments)]
    fn ffs_flux<'py>(&self, py: Python<'py>, lambda0: f64, steps: u64, keep: usize, seed: u64,
                     indices: PyReadonlyArray1<'py, u64>, x0: PyReadonlyArray3<'py, f64>, threads: usize)
                     -> PyResult<Bound<'py, PyDict>> {
        let idx = indices.as_slice()?;
        let starts = positions_from(&x0, self.p.n_segments)?;
        let runs = trajectories(py, threads, idx, starts, |t, x| bd::ffs_flux(self.p, x, lambda0, steps, keep, seed, t))?;
        let (mut cross, mut owner, mut confs, mut noise, mut fb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (k, run) in runs.into_iter().enumerate() {
            cross.push(run.crossings);
            fb.push(run.fallbacks);
            for s in run.states {
                owner.push(k as u64);
                confs.extend(flat(s.positions));
                noise.extend(flat(s.noise));
            }
        }
        let nconf = owner.len();
        let d = Packed::new(py, self.p.n_segments, vec![steps; idx.len()], fb)?;
        d.set("crossings", cross.into_pyarray(py))?;
        d.set("owner", owner.into_pyarray(py))?;
        d.configurations("configurations", confs, nconf)?;
        d.configurations("noise", noise, nconf)?;
        Ok(d.d)
    }

    /// Forward flux sampling trials of stage `stage` from the states (x0, noise0), one per trial index,
    /// until R <= r_success, R > r_fail or max_steps: `outcome` (TRIAL_SUCCEEDED, TRIAL_FAILED,
    /// TRIAL_TIMED_OUT), `steps` and the final states (`final`, `final_noise`).
    #[pyo3(signature = (r_success, r_fail, max_steps, seed, stage, indices, x0, noise0, threads, bridge=false))]
    #[allow(clippy::too_many_arguments)]
    fn ffs_trials<'py>(&self, py: Python<'py>, r_success: f64, r_fail: f64, max_steps: u64, seed: u64, stage: u64,
                       indices: PyReadonlyArray1<'py, u64>, x0: PyReadonlyArray3<'py, f64>, noise0: PyReadonlyArray3<'py, f64>,
                       threads: usize, bridge: bool) -> PyResult<Bound<'py, PyDict>> {
        let idx = indices.as_slice()?;
        let n = self.p.n_segments;
        let (xs, zs) = (positions_from(&x0, n)?, positions_from(&noise0, n)?);
        if xs.len() != zs.len() {
            return Err(PyValueError::new_err("one start state (positions and noise) per trial index is required"));
        }
        let starts: Vec<bd::State> = xs.into_iter().zip(zs).map(|(positions, noise)| bd::State { positions, noise }).collect();
        let runs = trajectories(py, threads, idx, starts, |t, s| {
            bd::ffs_trial(self.p, s, r_success, r_fail, max_steps, seed, stage, t, bridge)
        })?;
        let (mut out, mut st, mut fin, mut fnoise, mut fb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for tr in runs {
            out.push(tr.outcome.code());
            st.push(tr.steps);
            fb.push(tr.fallbacks);
            fin.extend(flat(tr.end.positions));
            fnoise.extend(flat(tr.end.noise));
        }
        let d = Packed::new(py, n, st, fb)?;
        d.set("outcome", out.into_pyarray(py))?;
        d.configurations("final", fin, idx.len())?;
        d.configurations("final_noise", fnoise, idx.len())?;
        Ok(d.d)
    }
}
