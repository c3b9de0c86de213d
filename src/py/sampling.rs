//! Bindings of the exact samplers (`crate::sampling`) and of pivot Monte Carlo (`crate::pivot`).

use super::{bending, chain_elec, pool, ElecArgs};
use crate::{pivot, sampling};
use numpy::{IntoPyArray, PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("BLOCK", sampling::BLOCK)?;
    m.add_function(wrap_pyfunction!(direct_sample, m)?)?;
    m.add_function(wrap_pyfunction!(direct_blocks, m)?)?;
    m.add_function(wrap_pyfunction!(split_counts, m)?)?;
    m.add_function(wrap_pyfunction!(pivot_run, m)?)?;
    m.add_function(wrap_pyfunction!(polyline_overlaps, m)?)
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
