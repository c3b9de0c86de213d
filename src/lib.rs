//! dnarod._core: the hot loops of dnarod (see python/dnarod for the documented public API).
//!
//! Functions here validate only what could crash or hang the kernel; the Python layer validates user
//! input and gives the error messages.

mod bd;
mod chain;
mod chain_elec;
mod elec;
mod pivot;
mod rng;
mod rod;
mod sampling;

use chain::{Bending, Law};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
            PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use rayon::prelude::*;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

type ElecArgs = Option<(usize, f64, f64, f64, f64, usize)>;

fn chain_elec(e: ElecArgs) -> PyResult<Option<chain_elec::ChainElec>> {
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

fn pool(threads: usize) -> PyResult<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if threads > 0 {
        b = b.num_threads(threads);
    }
    b.build().map_err(|e| PyValueError::new_err(format!("cannot start thread pool: {e}")))
}

fn bending(law: u32, g: f64) -> PyResult<Bending> {
    let law = Law::from_code(law).ok_or_else(|| PyValueError::new_err(format!("unknown bending law code {law}")))?;
    if !(g.is_finite() && g >= 0.0) {
        return Err(PyValueError::new_err(format!("bending stiffness g must be finite and >= 0, got {g}")));
    }
    Ok(Bending { law, g })
}

/// Direct (exact) sampling of `count` phantom chains; returns summed statistics.
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, count, seed, first_block, r_max, nbins, radii, gyration, ncorr, threads))]
#[allow(clippy::too_many_arguments)]
fn direct_sample<'py>(
    py: Python<'py>,
    n_segments: usize,
    b: f64,
    law: u32,
    g: f64,
    count: usize,
    seed: u64,
    first_block: u64,
    r_max: f64,
    nbins: usize,
    radii: PyReadonlyArray1<'py, f64>,
    gyration: bool,
    ncorr: usize,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    if n_segments < 1 || nbins < 1 || !(r_max > 0.0) {
        return Err(PyValueError::new_err("n_segments >= 1, nbins >= 1 and r_max > 0 are required"));
    }
    let job = sampling::DirectJob {
        n_segments,
        b,
        bending: bending(law, g)?,
        r_max,
        nbins,
        radii: radii.as_slice()?.to_vec(),
        gyration,
        ncorr: ncorr.min(n_segments),
    };
    let p = pool(threads)?;
    let blocks = py.detach(|| p.install(|| sampling::direct(&job, seed, first_block, count)));
    let nb = blocks.len();
    let mut hist = vec![0u64; nbins];
    let mut within = vec![0u64; job.radii.len()];
    let mut n = 0u64;
    let mut f = vec![0.0f64; nb * 6];
    let mut corr = vec![0.0f64; nb * job.ncorr];
    for (i, b) in blocks.iter().enumerate() {
        n += b.n;
        hist.iter_mut().zip(&b.hist).for_each(|(a, x)| *a += x);
        within.iter_mut().zip(&b.within).for_each(|(a, x)| *a += x);
        f[i * 6..(i + 1) * 6].copy_from_slice(&[b.s_r2, b.s_r4, b.s_cos, b.s_cos2, b.s_rg2, b.s_rg4]);
        corr[i * job.ncorr..(i + 1) * job.ncorr].copy_from_slice(&b.s_corr);
    }
    let d = PyDict::new(py);
    d.set_item("n", n)?;
    d.set_item("hist", hist.into_pyarray(py))?;
    d.set_item("within", within.into_pyarray(py))?;
    // per-block sums, columns: r2, r4, cos, cos2, rg2, rg4
    d.set_item("block_sums", f.into_pyarray(py).reshape([nb, 6])?)?;
    d.set_item("block_corr", corr.into_pyarray(py).reshape([nb, job.ncorr])?)?;
    Ok(d)
}

/// Number of chain blocks `direct_sample` uses for `count` chains (for resuming chunked runs).
#[pyfunction]
fn direct_blocks(count: usize) -> usize {
    count.div_ceil(sampling::BLOCK)
}

/// Split-chain estimator: pair counts with |R| < radius for batches `first_batch..first_batch+n_batches`.
/// Returns an array (n_batches, n_radii) of counts out of halves^2 pairs each.
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, head, halves, radii, seed, first_batch, n_batches, threads))]
#[allow(clippy::too_many_arguments)]
fn split_counts<'py>(
    py: Python<'py>,
    n_segments: usize,
    b: f64,
    law: u32,
    g: f64,
    head: usize,
    halves: usize,
    radii: PyReadonlyArray1<'py, f64>,
    seed: u64,
    first_batch: u64,
    n_batches: usize,
    threads: usize,
) -> PyResult<Bound<'py, PyArray1<u64>>> {
    if head < 1 || head > n_segments || halves < 1 {
        return Err(PyValueError::new_err("1 <= head <= n_segments and halves >= 1 are required"));
    }
    let radii = radii.as_slice()?.to_vec();
    if radii.is_empty() || radii.iter().any(|r| !(*r > 0.0)) {
        return Err(PyValueError::new_err("radii must be non-empty and positive"));
    }
    let job = sampling::SplitJob { n_segments, b, bending: bending(law, g)?, head, radii, halves };
    let p = pool(threads)?;
    let out: Vec<u64> = py.detach(|| {
        p.install(|| {
            (0..n_batches).flat_map(|i| sampling::split_batch(&job, seed, first_batch + i as u64)).collect()
        })
    });
    Ok(out.into_pyarray(py))
}

/// Pivot Metropolis MC of `n_chains` independent Markov chains (chain indices first_chain..).
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, n_chains, equil_moves, records, moves_per_record, d0, target, ev_diameter, seed, first_chain, threads, elec=None))]
#[allow(clippy::too_many_arguments)]
fn pivot_run<'py>(
    py: Python<'py>,
    n_segments: usize,
    b: f64,
    law: u32,
    g: f64,
    n_chains: usize,
    equil_moves: usize,
    records: usize,
    moves_per_record: usize,
    d0: f64,
    target: f64,
    ev_diameter: f64,
    seed: u64,
    first_chain: u64,
    threads: usize,
    elec: ElecArgs,
) -> PyResult<Bound<'py, PyDict>> {
    if n_segments < 1 || moves_per_record < 1 {
        return Err(PyValueError::new_err("n_segments >= 1 and moves_per_record >= 1 are required"));
    }
    if ev_diameter >= b {
        return Err(PyValueError::new_err("excluded-volume diameter must be smaller than the segment length"));
    }
    let job = pivot::PivotJob {
        n_segments,
        b,
        bending: bending(law, g)?,
        equil_moves,
        records,
        moves_per_record,
        d0,
        target,
        ev_diameter,
        elec: chain_elec(elec)?,
    };
    let p = pool(threads)?;
    let chains = py.detach(|| p.install(|| pivot::run(&job, seed, first_chain, n_chains)));
    let mut r = Vec::with_capacity(n_chains * records);
    let mut mc = Vec::with_capacity(n_chains * records);
    let mut acc = Vec::with_capacity(n_chains);
    let mut dfin = Vec::with_capacity(n_chains);
    let mut ov = 0u64;
    let mut fin: Vec<f64> = Vec::with_capacity(n_chains * (n_segments + 1) * 3);
    for c in chains {
        fin.extend(c.final_positions.iter().flatten().copied());
        r.extend_from_slice(&c.r);
        mc.extend_from_slice(&c.mean_cos);
        acc.push(c.acceptance);
        dfin.push(c.d_final);
        ov += c.overlaps_seen;
    }
    let d = PyDict::new(py);
    d.set_item("r", r.into_pyarray(py).reshape([n_chains, records])?)?;
    d.set_item("mean_cos", mc.into_pyarray(py).reshape([n_chains, records])?)?;
    d.set_item("acceptance", acc.into_pyarray(py))?;
    d.set_item("d_final", dfin.into_pyarray(py))?;
    d.set_item("overlaps_rejected", ov)?;
    d.set_item("final_positions", fin.into_pyarray(py).reshape([n_chains, n_segments + 1, 3])?)?;
    Ok(d)
}

/// True when two non-adjacent segments of the polyline `x` (shape (n+1, 3)) are closer than `diameter`.
#[pyfunction]
fn polyline_overlaps(x: PyReadonlyArray1<'_, f64>, diameter: f64) -> PyResult<bool> {
    let s = x.as_slice()?;
    if s.len() % 3 != 0 || s.len() < 6 {
        return Err(PyValueError::new_err("x must hold at least two points of 3 coordinates"));
    }
    let pts: Vec<[f64; 3]> = s.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(pivot::has_overlap(&pts, diameter))
}

fn positions_from(a: &PyReadonlyArray3<'_, f64>, n_segments: usize) -> PyResult<Vec<Vec<[f64; 3]>>> {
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

fn scheme_of(code: u32) -> PyResult<bd::Scheme> {
    match code {
        0 => Ok(bd::Scheme::Midpoint),
        1 => Ok(bd::Scheme::LeimkuhlerMatthews),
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

/// Brownian dynamics equilibrium runs of independent trajectories (indices select the random streams).
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, kt, xi, dt, metric, scheme, steps, record_every, seed, indices, x0, keep_positions, threads, chunk=0, elec=None))]
#[allow(clippy::too_many_arguments)]
fn bd_equilibrium<'py>(
    py: Python<'py>, n_segments: usize, b: f64, law: u32, g: f64, kt: f64, xi: f64, dt: f64, metric: bool,
    scheme: u32, steps: u64, record_every: u64, seed: u64, indices: PyReadonlyArray1<'py, u64>,
    x0: PyReadonlyArray3<'py, f64>, keep_positions: bool, threads: usize, chunk: u64, elec: ElecArgs,
) -> PyResult<Bound<'py, PyDict>> {
    let el = chain_elec(elec)?;
    let bend = bending(law, g)?;
    let sch = scheme_of(scheme)?;
    if record_every < 1 || steps < record_every {
        return Err(PyValueError::new_err("need 1 <= record_every <= steps"));
    }
    let idx = indices.as_slice()?.to_vec();
    let starts = positions_from(&x0, n_segments)?;
    if starts.len() != idx.len() {
        return Err(PyValueError::new_err("one initial configuration per trajectory index is required"));
    }
    let p = pool(threads)?;
    let res: Vec<Result<bd::EquilibriumTrace, (bd::StepError, u64)>> = py.detach(|| {
        p.install(|| {
            idx.par_iter().zip(starts.into_par_iter()).map(|(&t, x)| {
                let prm = bd::BdParams { n_segments, b, bending: bend, kt, xi, dt, metric, scheme: sch, elec: el };
                bd::run_equilibrium(prm, x, steps, record_every, seed, t, chunk, keep_positions).map_err(|e| (e, t))
            }).collect()
        })
    });
    let nt = idx.len();
    let nrec = (steps / record_every) as usize;
    let (mut r, mut mc, mut cm, mut pos, mut err, mut last) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut fb = Vec::new();
    for item in res {
        let tr = item.map_err(|(e, t)| step_error(e, t))?;
        r.extend(tr.r);
        mc.extend(tr.mean_cos);
        cm.extend(tr.com.iter().flatten().copied());
        pos.extend(tr.positions.iter().flatten().copied());
        err.push(tr.max_bond_error);
        fb.push(tr.fallbacks);
        last.extend(tr.last.iter().flatten().copied());
    }
    let d = PyDict::new(py);
    d.set_item("r", r.into_pyarray(py).reshape([nt, nrec])?)?;
    d.set_item("mean_cos", mc.into_pyarray(py).reshape([nt, nrec])?)?;
    d.set_item("com", cm.into_pyarray(py).reshape([nt, nrec, 3])?)?;
    if keep_positions {
        d.set_item("positions", pos.into_pyarray(py).reshape([nt, nrec, n_segments + 1, 3])?)?;
    }
    d.set_item("max_bond_error", err.into_pyarray(py))?;
    d.set_item("last", last.into_pyarray(py).reshape([nt, n_segments + 1, 3])?)?;
    d.set_item("fallbacks", fb.into_pyarray(py))?;
    Ok(d)
}

/// First-passage times (in steps) to |R| <= a_reac; censored at max_steps.
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, kt, xi, dt, metric, scheme, a_reac, max_steps, seed, indices, x0, threads, elec=None, bridge=true))]
#[allow(clippy::too_many_arguments)]
fn bd_first_passage<'py>(
    py: Python<'py>, n_segments: usize, b: f64, law: u32, g: f64, kt: f64, xi: f64, dt: f64, metric: bool,
    scheme: u32, a_reac: f64, max_steps: u64, seed: u64, indices: PyReadonlyArray1<'py, u64>, x0: PyReadonlyArray3<'py, f64>,
    threads: usize, elec: ElecArgs, bridge: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let el = chain_elec(elec)?;
    let bend = bending(law, g)?;
    let sch = scheme_of(scheme)?;
    let idx = indices.as_slice()?.to_vec();
    let starts = positions_from(&x0, n_segments)?;
    if starts.len() != idx.len() {
        return Err(PyValueError::new_err("one initial configuration per trajectory index is required"));
    }
    let p = pool(threads)?;
    let res: Vec<Result<(u64, bool, f64, u64), (bd::StepError, u64)>> = py.detach(|| {
        p.install(|| {
            idx.par_iter().zip(starts.into_par_iter()).map(|(&t, x)| {
                let prm = bd::BdParams { n_segments, b, bending: bend, kt, xi, dt, metric, scheme: sch, elec: el };
                bd::run_first_passage(prm, x, a_reac, max_steps, seed, t, bridge).map_err(|e| (e, t))
            }).collect()
        })
    });
    let (mut st, mut cen, mut err, mut fb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for item in res {
        let (s, c, e, f) = item.map_err(|(e, t)| step_error(e, t))?;
        st.push(s);
        cen.push(c);
        err.push(e);
        fb.push(f);
    }
    let d = PyDict::new(py);
    d.set_item("steps", st.into_pyarray(py))?;
    d.set_item("censored", cen.into_pyarray(py))?;
    d.set_item("max_bond_error", err.into_pyarray(py))?;
    d.set_item("fallbacks", fb.into_pyarray(py))?;
    Ok(d)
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

/// Forward flux sampling stage 0: crossings of R = lambda0 from above in equilibrium runs.
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, kt, xi, dt, metric, scheme, lambda0, steps, keep, seed, indices, x0, threads, elec=None))]
#[allow(clippy::too_many_arguments)]
fn bd_ffs_flux<'py>(
    py: Python<'py>, n_segments: usize, b: f64, law: u32, g: f64, kt: f64, xi: f64, dt: f64, metric: bool,
    scheme: u32, lambda0: f64, steps: u64, keep: usize, seed: u64, indices: PyReadonlyArray1<'py, u64>,
    x0: PyReadonlyArray3<'py, f64>, threads: usize, elec: ElecArgs,
) -> PyResult<Bound<'py, PyDict>> {
    let el = chain_elec(elec)?;
    let bend = bending(law, g)?;
    let sch = scheme_of(scheme)?;
    let idx = indices.as_slice()?.to_vec();
    let starts = positions_from(&x0, n_segments)?;
    let p = pool(threads)?;
    let res: Vec<Result<(u64, Vec<bd::State>, u64), (bd::StepError, u64)>> = py.detach(|| {
        p.install(|| {
            idx.par_iter().zip(starts.into_par_iter()).map(|(&t, x)| {
                let prm = bd::BdParams { n_segments, b, bending: bend, kt, xi, dt, metric, scheme: sch, elec: el };
                bd::ffs_flux(prm, x, lambda0, steps, keep, seed, t).map_err(|e| (e, t))
            }).collect()
        })
    });
    let (mut cross, mut owner, mut confs, mut noise, mut fb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), 0u64);
    for (k, item) in res.into_iter().enumerate() {
        let (c, stored, f) = item.map_err(|(e, t)| step_error(e, t))?;
        cross.push(c);
        fb += f;
        for (x, z) in stored {
            owner.push(k as u64);
            confs.extend(x.into_iter().flatten());
            noise.extend(z.into_iter().flatten());
        }
    }
    let nconf = owner.len();
    let d = PyDict::new(py);
    d.set_item("crossings", cross.into_pyarray(py))?;
    d.set_item("owner", owner.into_pyarray(py))?;
    d.set_item("configurations", confs.into_pyarray(py).reshape([nconf, n_segments + 1, 3])?)?;
    d.set_item("noise", noise.into_pyarray(py).reshape([nconf, n_segments + 1, 3])?)?;
    d.set_item("fallbacks", fb)?;
    Ok(d)
}

/// Forward flux sampling trials from configurations x0 (one per trial index).
#[pyfunction]
#[pyo3(signature = (n_segments, b, law, g, kt, xi, dt, metric, scheme, r_success, r_fail, max_steps, seed, stage, indices, x0, noise0, threads, elec=None, bridge=false))]
#[allow(clippy::too_many_arguments)]
fn bd_ffs_trials<'py>(
    py: Python<'py>, n_segments: usize, b: f64, law: u32, g: f64, kt: f64, xi: f64, dt: f64, metric: bool,
    scheme: u32, r_success: f64, r_fail: f64, max_steps: u64, seed: u64, stage: u64,
    indices: PyReadonlyArray1<'py, u64>, x0: PyReadonlyArray3<'py, f64>, noise0: PyReadonlyArray3<'py, f64>,
    threads: usize, elec: ElecArgs, bridge: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let el = chain_elec(elec)?;
    let bend = bending(law, g)?;
    let sch = scheme_of(scheme)?;
    let idx = indices.as_slice()?.to_vec();
    let starts = positions_from(&x0, n_segments)?;
    let noises = positions_from(&noise0, n_segments)?;
    if starts.len() != idx.len() || noises.len() != idx.len() {
        return Err(PyValueError::new_err("one start state (positions and noise) per trial index is required"));
    }
    let p = pool(threads)?;
    type Trial = (u8, u64, bd::State, u64);
    let res: Vec<Result<Trial, (bd::StepError, u64)>> = py.detach(|| {
        p.install(|| {
            idx.par_iter().zip(starts.into_par_iter().zip(noises.into_par_iter())).map(|(&t, (x, z))| {
                let prm = bd::BdParams { n_segments, b, bending: bend, kt, xi, dt, metric, scheme: sch, elec: el };
                bd::ffs_trial(prm, x, z, r_success, r_fail, max_steps, seed, stage, t, bridge).map_err(|e| (e, t))
            }).collect()
        })
    });
    let (mut out, mut st, mut fin, mut fnoise, mut fb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), 0u64);
    for item in res {
        let (o, s, (x, z), f) = item.map_err(|(e, t)| step_error(e, t))?;
        out.push(o);
        st.push(s);
        fin.extend(x.into_iter().flatten());
        fnoise.extend(z.into_iter().flatten());
        fb += f;
    }
    let n = idx.len();
    let d = PyDict::new(py);
    d.set_item("outcome", out.into_pyarray(py))?;
    d.set_item("steps", st.into_pyarray(py))?;
    d.set_item("final", fin.into_pyarray(py).reshape([n, n_segments + 1, 3])?)?;
    d.set_item("final_noise", fnoise.into_pyarray(py).reshape([n, n_segments + 1, 3])?)?;
    d.set_item("fallbacks", fb)?;
    Ok(d)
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

// --- rod BVP (src/rod.rs) ------------------------------------------------------------------------------

/// States (13, M) -> one array per node; `m` fixes the node count when given.
fn rod_states(a: &PyReadonlyArray2<'_, f64>, name: &str, m: Option<usize>) -> PyResult<Vec<rod::State>> {
    let v = a.as_array();
    if v.nrows() != rod::NS || m.is_some_and(|m| v.ncols() != m) {
        let want = m.map_or("M".to_string(), |m| m.to_string());
        return Err(PyValueError::new_err(format!("{name} must have shape (13, {want}), got {:?}", v.shape())));
    }
    Ok((0..v.ncols()).map(|j| std::array::from_fn(|c| v[[c, j]])).collect())
}

/// Rigidities and intrinsic strains (3, m) each -> one material per point; rigidities must be > 0.
fn rod_materials(b: &PyReadonlyArray2<'_, f64>, u0: &PyReadonlyArray2<'_, f64>, bname: &str, uname: &str, m: usize)
                 -> PyResult<Vec<rod::Material>> {
    let (bv, uv) = (b.as_array(), u0.as_array());
    for (v, name) in [(&bv, bname), (&uv, uname)] {
        if v.shape() != [3, m] {
            return Err(PyValueError::new_err(format!("{name} must have shape (3, {m}), got {:?}", v.shape())));
        }
    }
    if bv.iter().any(|x| !(*x > 0.0 && x.is_finite())) {
        return Err(PyValueError::new_err(format!("{bname} (dimensionless rigidities) must be finite and > 0")));
    }
    Ok((0..m).map(|j| rod::Material { b: std::array::from_fn(|c| bv[[c, j]]), u0: std::array::from_fn(|c| uv[[c, j]]) })
        .collect())
}

/// Nodal states y (13, M) with their materials b, u0 (3, M) each: the inputs of the pointwise rod kernels.
type PointInputs = (Vec<rod::State>, Vec<rod::Material>);

fn rod_point_inputs(y: &PyReadonlyArray2<'_, f64>, b: &PyReadonlyArray2<'_, f64>, u0: &PyReadonlyArray2<'_, f64>)
                    -> PyResult<PointInputs> {
    let ys = rod_states(y, "y", None)?;
    let mats = rod_materials(b, u0, "b", "u0", ys.len())?;
    Ok((ys, mats))
}

fn rod_steps(h: &PyReadonlyArray1<'_, f64>, m: usize) -> PyResult<Vec<f64>> {
    let v = h.as_array();
    if v.len() != m || v.iter().any(|x| !(*x > 0.0 && x.is_finite())) {
        return Err(PyValueError::new_err(format!("h must hold {m} finite positive interval lengths, got {} values", v.len())));
    }
    Ok(v.to_vec())
}

fn rod_load(g: &Option<PyReadonlyArray2<'_, f64>>, m: usize) -> PyResult<Option<Vec<[f64; 3]>>> {
    match g {
        None => Ok(None),
        Some(a) => {
            let v = a.as_array();
            if v.shape() != [3, m] {
                return Err(PyValueError::new_err(format!("g (scaled load) must have shape (3, {m}), got {:?}", v.shape())));
            }
            Ok(Some((0..m).map(|j| std::array::from_fn(|c| v[[c, j]])).collect()))
        }
    }
}

fn states_array<'py>(py: Python<'py>, s: &[rod::State]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = s.len();
    let mut out = vec![0.0f64; rod::NS * m];
    for (j, y) in s.iter().enumerate() {
        for c in 0..rod::NS {
            out[c * m + j] = y[c];
        }
    }
    out.into_pyarray(py).reshape([rod::NS, m])
}

fn mats_array<'py>(py: Python<'py>, s: &[rod::Mat]) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let flat: Vec<f64> = s.iter().flat_map(|a| a.iter().flatten().copied()).collect();
    flat.into_pyarray(py).reshape([s.len(), rod::NS, rod::NS])
}

/// Node and midpoint inputs of the collocation kernels, validated.
struct RodMesh {
    y: Vec<rod::State>,
    nodes: Vec<rod::Material>,
    mids: Vec<rod::Material>,
    h: Vec<f64>,
}

#[allow(clippy::too_many_arguments)]
fn rod_mesh(y: &PyReadonlyArray2<'_, f64>, b_n: &PyReadonlyArray2<'_, f64>, u0_n: &PyReadonlyArray2<'_, f64>,
            b_m: &PyReadonlyArray2<'_, f64>, u0_m: &PyReadonlyArray2<'_, f64>, h: &PyReadonlyArray1<'_, f64>) -> PyResult<RodMesh> {
    let y = rod_states(y, "y", None)?;
    let m = y.len();
    if m < 2 {
        return Err(PyValueError::new_err(format!("y needs at least 2 nodes, got {m}")));
    }
    Ok(RodMesh {
        nodes: rod_materials(b_n, u0_n, "b_n", "u0_n", m)?,
        mids: rod_materials(b_m, u0_m, "b_m", "u0_m", m - 1)?,
        h: rod_steps(h, m - 1)?,
        y,
    })
}

/// Local right-hand side (13, M) of states y (13, M) (no load); the NumPy reference is `rhs_local`.
#[pyfunction]
fn rod_rhs<'py>(py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b: PyReadonlyArray2<'py, f64>, u0: PyReadonlyArray2<'py, f64>)
                -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (ys, mats) = rod_point_inputs(&y, &b, &u0)?;
    let f: Vec<rod::State> = ys.iter().zip(&mats).map(|(s, m)| rod::rhs_point(s, m)).collect();
    states_array(py, &f)
}

/// Analytic Jacobian (M, 13, 13) of the local right-hand side; the NumPy reference is `jacobian_local`.
#[pyfunction]
fn rod_jacobian<'py>(py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b: PyReadonlyArray2<'py, f64>, u0: PyReadonlyArray2<'py, f64>)
                     -> PyResult<Bound<'py, PyArray3<f64>>> {
    let (ys, mats) = rod_point_inputs(&y, &b, &u0)?;
    let j: Vec<rod::Mat> = ys.iter().zip(&mats).map(|(s, m)| rod::jacobian_point(s, m)).collect();
    mats_array(py, &j)
}

/// Bend and twist energy densities (M,) each of states y (13, M); the NumPy reference is
/// `dnarod.rod.energy.energy_densities`.
#[pyfunction]
fn rod_energy_densities<'py>(py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b: PyReadonlyArray2<'py, f64>,
                             u0: PyReadonlyArray2<'py, f64>) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let (ys, mats) = rod_point_inputs(&y, &b, &u0)?;
    let (bend, twist): (Vec<f64>, Vec<f64>) = ys.iter().zip(&mats).map(|(s, m)| rod::energy_densities(s, m)).unzip();
    Ok((bend.into_pyarray(py), twist.into_pyarray(py)))
}

type Stages3<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// Collocation residual (13 M,) in the row order [bc(0) | intervals | bc(L)] with the stages F, Ym, Fm.
/// The end is free without `r1`/`vq1`, else clamped: r(L) = r1 and vq1 q(L) = 0.
#[pyfunction]
#[pyo3(signature = (y, b_n, u0_n, b_m, u0_m, h, r0, q0, r1=None, vq1=None, g=None))]
#[allow(clippy::too_many_arguments)]
fn rod_residual<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>, u0_n: PyReadonlyArray2<'py, f64>,
    b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>, h: PyReadonlyArray1<'py, f64>,
    r0: PyReadonlyArray1<'py, f64>, q0: PyReadonlyArray1<'py, f64>, r1: Option<PyReadonlyArray1<'py, f64>>,
    vq1: Option<PyReadonlyArray2<'py, f64>>, g: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Stages3<'py>)> {
    let mesh = rod_mesh(&y, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    let m = mesh.y.len();
    let g = rod_load(&g, m)?;
    let (r0, q0) = (r0.as_array(), q0.as_array());
    if r0.len() != 3 || q0.len() != 4 {
        return Err(PyValueError::new_err("r0 must have 3 and q0 4 components"));
    }
    let end = match (&r1, &vq1) {
        (None, None) => None,
        (Some(r), Some(v)) => {
            let (r, v) = (r.as_array(), v.as_array());
            if r.len() != 3 || v.shape() != [3, 4] {
                return Err(PyValueError::new_err("r1 must have 3 components and vq1 shape (3, 4)"));
            }
            Some((r, v))
        }
        _ => return Err(PyValueError::new_err("r1 and vq1 must be given together (clamped end) or both omitted (free end)")),
    };
    let st = rod::stages(&mesh.y, &mesh.nodes, &mesh.mids, &mesh.h, g.as_deref());
    let n = rod::NS * m;
    let mut res = vec![0.0f64; n];
    let (y0, y1) = (&mesh.y[0], &mesh.y[m - 1]);
    for c in 0..3 {
        res[c] = y0[c] - r0[c];
    }
    for c in 0..4 {
        res[3 + c] = y0[3 + c] - q0[c];
    }
    rod::interval_residual(&mesh.y, &st, &mesh.h, &mut res[7..n - 6]);
    let rb = &mut res[n - 6..];
    match end {
        None => rb.copy_from_slice(&y1[7..13]),
        Some((r, v)) => {
            for c in 0..3 {
                rb[c] = y1[c] - r[c];
                rb[3 + c] = (0..4).map(|k| v[[c, k]] * y1[3 + k]).sum();
            }
        }
    }
    Ok((res.into_pyarray(py), (states_array(py, &st.f)?, states_array(py, &st.ym)?, states_array(py, &st.fm)?)))
}

/// Stages F (13, M), Ym and Fm (13, M-1) of the compressed Hermite-Simpson scheme.
#[pyfunction]
#[pyo3(signature = (y, b_n, u0_n, b_m, u0_m, h, g=None))]
#[allow(clippy::too_many_arguments)]
fn rod_stages<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>, u0_n: PyReadonlyArray2<'py, f64>,
    b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>, h: PyReadonlyArray1<'py, f64>,
    g: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Stages3<'py>> {
    let mesh = rod_mesh(&y, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    let g = rod_load(&g, mesh.y.len())?;
    let st = rod::stages(&mesh.y, &mesh.nodes, &mesh.mids, &mesh.h, g.as_deref());
    Ok((states_array(py, &st.f)?, states_array(py, &st.ym)?, states_array(py, &st.fm)?))
}

fn rod_blocks_of(y: &PyReadonlyArray2<'_, f64>, ym: &PyReadonlyArray2<'_, f64>, b_n: &PyReadonlyArray2<'_, f64>,
                 u0_n: &PyReadonlyArray2<'_, f64>, b_m: &PyReadonlyArray2<'_, f64>, u0_m: &PyReadonlyArray2<'_, f64>,
                 h: &PyReadonlyArray1<'_, f64>) -> PyResult<rod::Blocks> {
    let mesh = rod_mesh(y, b_n, u0_n, b_m, u0_m, h)?;
    let ym = rod_states(ym, "ym", Some(mesh.y.len() - 1))?;
    Ok(rod::interval_blocks(&mesh.y, &ym, &mesh.nodes, &mesh.mids, &mesh.h))
}

/// Interval blocks A, B (M-1, 13, 13) and the nodal and midpoint Jacobians J (M, 13, 13), Jm (M-1, 13, 13).
#[pyfunction]
#[pyo3(signature = (y, ym, b_n, u0_n, b_m, u0_m, h))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn rod_blocks<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, ym: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>,
    u0_n: PyReadonlyArray2<'py, f64>, b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>,
    h: PyReadonlyArray1<'py, f64>,
) -> PyResult<(Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>)> {
    let bl = rod_blocks_of(&y, &ym, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    Ok((mats_array(py, &bl.a)?, mats_array(py, &bl.b)?, mats_array(py, &bl.j)?, mats_array(py, &bl.jm)?))
}

/// LU factorisation of the collocation Newton matrix (see `rod_factor`).
#[pyclass(name = "RodLU", module = "dnarod._core", frozen)]
struct RodLu {
    lu: rod::AbdLu,
}

#[pymethods]
impl RodLu {
    /// Order of the matrix (13 M).
    #[getter]
    fn n(&self) -> usize {
        self.lu.size()
    }

    /// Solution x of J x = b for b of shape (n,) or (n, k); x is node-major like the unknowns.
    fn solve<'py>(&self, py: Python<'py>, b: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.lu.size();
        let v = b.as_array();
        let shape = b.shape().to_vec();
        let k = match shape.as_slice() {
            [r] if *r == n => 1,
            [r, k] if *r == n => *k,
            _ => return Err(PyValueError::new_err(format!("b must have shape ({n},) or ({n}, k), got {shape:?}"))),
        };
        // a contiguous b is one copy; iterating a dynamic-rank view element by element is slow
        let mut buf: Vec<f64> = match b.as_slice() {
            Ok(sl) => sl.to_vec(),
            Err(_) => v.iter().copied().collect(),
        };
        if k == 1 {
            self.lu.solve_in_place(&mut buf, 1);
        } else {
            let lu = &self.lu;
            buf = py.detach(move || {
                lu.solve_in_place(&mut buf, k);
                buf
            });
        }
        if shape.len() == 1 {
            Ok(buf.into_pyarray(py).into_any())
        } else {
            Ok(buf.into_pyarray(py).reshape([n, k])?.into_any())
        }
    }
}

fn bc_block<const R: usize>(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<[[f64; rod::NS]; R]> {
    let v = a.as_array();
    if v.shape() != [R, rod::NS] {
        return Err(PyValueError::new_err(format!("{name} must have shape ({R}, 13), got {:?}", v.shape())));
    }
    Ok(std::array::from_fn(|r| std::array::from_fn(|c| v[[r, c]])))
}

/// Interval blocks and the LU of the Newton matrix [ba; A_i B_i; bb]; returns (RodLU, Jm or None).
/// Raises RuntimeError when a pivot is exactly zero (as LAPACK gbtrf does).
#[pyfunction]
#[pyo3(signature = (y, ym, b_n, u0_n, b_m, u0_m, h, ba, bb, want_jm=false))]
#[allow(clippy::too_many_arguments)]
fn rod_factor<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, ym: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>,
    u0_n: PyReadonlyArray2<'py, f64>, b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>,
    h: PyReadonlyArray1<'py, f64>, ba: PyReadonlyArray2<'py, f64>, bb: PyReadonlyArray2<'py, f64>, want_jm: bool,
) -> PyResult<(RodLu, Option<Bound<'py, PyArray3<f64>>>)> {
    let mesh = rod_mesh(&y, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    let ym = rod_states(&ym, "ym", Some(mesh.y.len() - 1))?;
    let ba: [[f64; rod::NS]; 7] = bc_block(&ba, "ba")?;
    let bb: [[f64; rod::NS]; 6] = bc_block(&bb, "bb")?;
    let (lu, jm) = rod::factor_collocation(&mesh.y, &ym, &mesh.nodes, &mesh.mids, &mesh.h, &ba, &bb, want_jm)
        .map_err(|e| PyRuntimeError::new_err(format!("Factor is exactly singular (column {})", e.column)))?;
    let jm = if want_jm { Some(mats_array(py, &jm)?) } else { None };
    Ok((RodLu { lu }, jm))
}

/// Error estimate per interval (M-1,): h times the max defect of the cubic interpolant at s_i + h/4 and
/// s_i + 3h/4; b_t, u0_t (3, 2 (M-1)) hold the materials there (all s_i + h/4 first).
#[pyfunction]
#[pyo3(signature = (y, f, h, b_t, u0_t, g=None))]
fn rod_defect<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, f: PyReadonlyArray2<'py, f64>, h: PyReadonlyArray1<'py, f64>,
    b_t: PyReadonlyArray2<'py, f64>, u0_t: PyReadonlyArray2<'py, f64>, g: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let ys = rod_states(&y, "y", None)?;
    let m = ys.len();
    if m < 2 {
        return Err(PyValueError::new_err(format!("y needs at least 2 nodes, got {m}")));
    }
    let fs = rod_states(&f, "f", Some(m))?;
    let hs = rod_steps(&h, m - 1)?;
    let at = rod_materials(&b_t, &u0_t, "b_t", "u0_t", 2 * (m - 1))?;
    let g = rod_load(&g, m)?;
    Ok(rod::defect(&ys, &fs, &hs, &at, g.as_deref()).into_pyarray(py))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("BLOCK", sampling::BLOCK)?;
    m.add_function(wrap_pyfunction!(direct_sample, m)?)?;
    m.add_function(wrap_pyfunction!(direct_blocks, m)?)?;
    m.add_function(wrap_pyfunction!(split_counts, m)?)?;
    m.add_function(wrap_pyfunction!(pivot_run, m)?)?;
    m.add_function(wrap_pyfunction!(polyline_overlaps, m)?)?;
    m.add_function(wrap_pyfunction!(wlc_configurations, m)?)?;
    m.add_function(wrap_pyfunction!(bd_equilibrium, m)?)?;
    m.add_function(wrap_pyfunction!(bd_first_passage, m)?)?;
    m.add_function(wrap_pyfunction!(bd_ffs_flux, m)?)?;
    m.add_function(wrap_pyfunction!(bd_ffs_trials, m)?)?;
    m.add_function(wrap_pyfunction!(dh_self, m)?)?;
    m.add_function(wrap_pyfunction!(chain_elec_energy, m)?)?;
    m.add_function(wrap_pyfunction!(dh_self_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(dh_external, m)?)?;
    m.add_function(wrap_pyfunction!(rod_rhs, m)?)?;
    m.add_function(wrap_pyfunction!(rod_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(rod_energy_densities, m)?)?;
    m.add_function(wrap_pyfunction!(rod_stages, m)?)?;
    m.add_function(wrap_pyfunction!(rod_residual, m)?)?;
    m.add_function(wrap_pyfunction!(rod_blocks, m)?)?;
    m.add_function(wrap_pyfunction!(rod_factor, m)?)?;
    m.add_function(wrap_pyfunction!(rod_defect, m)?)?;
    m.add_class::<RodLu>()?;
    Ok(())
}
