"""Debye-Hueckel electrostatics of the Brownian rod (issue 12): energy against an independent NumPy sum of the
same point charges, forces = minus the gradient, and the thermal rod sampling exp(-(E_elastic + E_DH)/kT)
(against exact elastic samples reweighted by the DH Boltzmann factor)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.electrostatics import DebyeHuckel
from dnarod.rodbd.dynamics import electrostatic, simulate
from dnarod.rodbd.model import RodModel
from dnarod.rodbd.theory import equilibrium_states

KT = 4.1164


def _dh_energy_numpy(model: RodModel, x: np.ndarray, external=None) -> np.ndarray:
    """Independent DH energy (pN nm) of node sets x (..., N + 1, 3): each segment nq = clamp(ceil(2 ds /
    lambda_D), 2, 32) point charges of line_charge ds / nq at the midpoints of equal sub-segments, pairs at
    least exclude_nm apart in arclength (periodic on a ring), l_B q q exp(-r / lambda_D) / r below the cutoff."""
    dh = model.electrostatics
    ds, lam, lb = model.ds_nm, dh.debye_length_nm, dh.bjerrum_length_nm
    nq = int(min(32, max(2, math.ceil(2 * ds / lam))))
    qp = dh.line_charge * ds / nq
    t = (np.arange(nq) + 0.5) / nq
    x = np.asarray(x, float)
    pts = x[..., :-1, None, :] + t[:, None] * (x[..., 1:, None, :] - x[..., :-1, None, :])  # (..., N, nq, 3)
    n = model.n_segments
    arc = ((np.arange(n)[:, None] + t) * ds).ravel()
    pts = pts.reshape(x.shape[:-2] + (n * nq, 3))
    sep = np.abs(arc[:, None] - arc[None, :])
    if model.ring:
        sep = np.minimum(sep, n * ds - sep)
    i, j = np.nonzero((sep >= dh.exclude_nm) & (np.arange(n * nq)[:, None] > np.arange(n * nq)[None, :]))
    diff = pts[..., i, :] - pts[..., j, :]
    d = np.sqrt(np.einsum("...k,...k->...", diff, diff))
    cut = dh.cutoff_nm
    e = lb * qp * qp * np.where(d < cut, np.exp(-d / lam) / d, 0.0).sum(-1)
    if external is not None:
        y, qy = external
        r = np.linalg.norm(pts[..., :, None, :] - y, axis=-1)
        e = e + lb * qp * (np.where(r < cut, np.exp(-r / lam) / r, 0.0) * qy).sum((-1, -2))
    return e * model.kT


def test_energy_matches_numpy_and_forces_are_minus_gradient():
    rng = np.random.default_rng(3)
    x, _ = equilibrium_states(RodModel(n_segments=9, ds_nm=1.7, A1_pN_nm2=20.0, A2_pN_nm2=20.0,
                                       kappa0_per_nm=(0, 0, 0)), 1, seed=5)
    x = x[0]
    off = rng.normal(size=(5, 3))
    ext = (x[[1, 3, 5, 7, 8]] + 1.5 * off / np.linalg.norm(off, axis=1, keepdims=True), np.array([2.0, -1, 1, 3, -2]))
    for kw in ({}, {"external_charges": ext}, {"external_charges": ext, "self_interaction": False}):
        model = RodModel(n_segments=9, ds_nm=1.7, kappa0_per_nm=(0, 0, 0), electrostatics=DebyeHuckel(20.0), **kw)
        e, f = electrostatic(model, x)
        ref = _dh_energy_numpy(model, x, ext if "external_charges" in kw else None)
        if kw.get("self_interaction", True) is False:
            ref = ref - _dh_energy_numpy(model, x)
        assert e == pytest.approx(ref, rel=1e-11)
        assert abs(e) > 0.5 * KT  # the test sees the interaction
        h = 1e-5
        fd = np.zeros_like(x)
        for k in range(len(x)):
            for a in range(3):
                xp, xm = x.copy(), x.copy()
                xp[k, a] += h
                xm[k, a] -= h
                fd[k, a] = -(electrostatic(model, xp)[0] - electrostatic(model, xm)[0]) / (2 * h)
        assert np.abs(f - fd).max() < 1e-6 * np.abs(fd).max()


def test_ring_energy_matches_numpy_and_forces_are_minus_gradient():
    """On a closed ring the exclusion is periodic in arclength (the pairs across the closure are excluded like
    any other neighbours); node N is node 0, so its force is the sum of the two node entries."""
    from dnarod.rodbd.loops import ring_state

    model = RodModel(n_segments=14, ds_nm=1.7, kappa0_per_nm=(0, 0, 0), ring=True, electrostatics=DebyeHuckel(20.0))
    x, _ = ring_state(model, 0, out_of_plane_nm=0.8, seed=3)
    e, f = electrostatic(model, x)
    assert e == pytest.approx(_dh_energy_numpy(model, x), rel=1e-11)
    assert e > 1.0 * KT
    open_e = _dh_energy_numpy(RodModel(n_segments=14, ds_nm=1.7, kappa0_per_nm=(0, 0, 0),
                                       electrostatics=DebyeHuckel(20.0)), x)
    assert open_e > e  # the open-rod rule would count the pairs across the closure
    fr = f[:-1].copy()
    fr[0] += f[-1]
    h = 1e-5
    fd = np.zeros_like(fr)
    for k in range(len(fr)):
        for a in range(3):
            xp, xm = x.copy(), x.copy()
            xp[k, a] += h
            xm[k, a] -= h
            if k == 0:
                xp[-1], xm[-1] = xp[0], xm[0]
            fd[k, a] = -(electrostatic(model, xp)[0] - electrostatic(model, xm)[0]) / (2 * h)
    assert np.abs(fr - fd).max() < 1e-6 * np.abs(fd).max()


def test_bad_electrostatics_input_is_refused():
    dh = DebyeHuckel(20.0)
    with pytest.raises(ValueError, match="temperature_K"):
        RodModel(n_segments=12, electrostatics=DebyeHuckel(20.0, temperature_K=310.0))
    with pytest.raises(ValueError, match="external_charges need"):
        RodModel(n_segments=12, external_charges=(np.zeros((1, 3)), np.ones(1)))
    with pytest.raises(ValueError, match="external_charges must be finite"):
        RodModel(n_segments=12, electrostatics=dh, external_charges=(np.zeros((2, 3)), np.ones(3)))


def _reweighted(model: RodModel, count: int, seed: int) -> dict[str, tuple[float, float]]:
    """<R^2> (nm^2) and <E_DH> (kT) under exp(-(E_el + E_DH)/kT) from exact samples of the elastic rod weighted
    by exp(-E_DH/kT) (ratio estimator, delta-method standard errors)."""
    x, _ = equilibrium_states(model, count, seed=seed)
    e = _dh_energy_numpy(model, x) / model.kT
    w = np.exp(-(e - e.min()))
    r2 = ((x[:, -1] - x[:, 0]) ** 2).sum(-1)
    out = {}
    for name, o in (("r2", r2), ("e", e), ("r2_0", r2)):
        ww = np.ones_like(w) if name == "r2_0" else w
        mean = float((ww * o).sum() / ww.sum())
        se = float(np.sqrt(np.sum((ww * (o - mean)) ** 2)) / ww.sum())
        out[name] = (mean, se)
    return out


def test_thermal_rod_samples_the_boltzmann_weight_with_electrostatics():
    """Six 10-bp segments (l_p = 6.8 nm, so that non-neighbouring segments meet) at 10 mM, Manning charge: BD
    <R^2> and <E_DH> within 4 sigma (8 trajectories, batch means; plus the reference's error) of exact elastic
    samples reweighted by exp(-E_DH/kT); the electrostatics swells the chain by ~20 % (> 10 sigma)."""
    kw = dict(n_segments=6, ds_nm=3.4, A1_pN_nm2=KT * 6.8, A2_pN_nm2=KT * 6.8, C_pN_nm2=50.0, kappa0_per_nm=(0, 0, 0))
    model = RodModel(electrostatics=DebyeHuckel(10.0), **kw)
    ref = _reweighted(model, 20_000, seed=11)
    m = 8
    x0, q0 = equilibrium_states(model, m, seed=2)
    lim = model.stability_limit_ns()
    r = simulate(model, 30_000 * 0.05 * lim, dt_ns=0.05 * lim, record_every=20, trajectories=m, seed=6, start=(x0, q0))
    keep = slice(r.positions.shape[1] // 10, None)
    r2 = ((r.positions[:, keep, -1] - r.positions[:, keep, 0]) ** 2).sum(-1).mean(1)
    e = (r.electrostatic_energy_pN_nm[:, keep] / model.kT).mean(1)
    assert r.electrostatic_energy_pN_nm[0, -1] / model.kT == pytest.approx(
        _dh_energy_numpy(model, r.positions[0, -1]) / model.kT, rel=1e-10)
    for name, bd in (("r2", r2), ("e", e)):
        mean, se = bd.mean(), bd.std(ddof=1) / math.sqrt(m)
        rm, rse = ref[name]
        assert abs(mean - rm) < 4 * math.hypot(se, rse), (name, mean, se, rm, rse)
    r20, se0 = ref["r2_0"]
    assert ref["r2"][0] - r20 > 10 * math.hypot(ref["r2"][1], se0)


def test_same_result_on_one_and_two_threads_with_external_charges():
    """Seeded runs with the self-interaction and external charges are identical on 1 and 2 threads. The charges
    are kept >= 1.5 nm from the start nodes: a point charge a few tenths of a nm from the rod makes the explicit
    step locally unstable (its stiffness is not in the stability limit), and the run then depends on rounding
    (session 8: a 1e-14 change of the step sent one trajectory onto a charge at step 306)."""
    rng = np.random.default_rng(1)
    model = RodModel(n_segments=8, ds_nm=3.4, kappa0_per_nm=(0, 0, 0), electrostatics=DebyeHuckel(10.0))
    x0, q0 = equilibrium_states(model, 3, seed=2)
    r = rng.normal(scale=3.0, size=(400, 3))
    far = np.linalg.norm(r[:, None, :] - x0.reshape(-1, 3)[None], axis=-1).min(axis=1) >= 1.5
    r = r[far][:80]
    ext = (r, rng.choice([-1.0, 1.0], size=len(r)))
    model = RodModel(n_segments=8, ds_nm=3.4, kappa0_per_nm=(0, 0, 0), electrostatics=DebyeHuckel(10.0),
                     external_charges=ext)
    dt = 0.05 * model.stability_limit_ns()
    a, b = (simulate(model, 400 * dt, dt_ns=dt, record_every=100, trajectories=3, seed=4, start=(x0, q0), threads=t)
            for t in (1, 2))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.electrostatic_energy_pN_nm,
                                                                       b.electrostatic_energy_pN_nm)
    assert np.all(np.isfinite(a.electrostatic_energy_pN_nm))
