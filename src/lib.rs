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
mod sampling;

use chain::{Bending, Law};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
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
    Ok(())
}
