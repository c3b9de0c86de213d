"""The error-controlled noise-off implicit relaxation (``simulate(..., adaptive=True)``, src/rodbd/implicit_adapt.rs)
against independent references: the explicit scheme at a small fixed step (a second algorithm) along the path,
the exact energy and clamp loads of a relaxed clamped arc, and the fixed large implicit step it must not copy."""

from __future__ import annotations

import numpy as np
import pytest
from shapes import clamped_arc

from dnarod.geometry import quat_to_matrix
from dnarod.rodbd import Clamp, RodModel, energy
from dnarod.rodbd.adaptive import DEFAULT_ATOL_NM
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.loops import perturbed_state
from dnarod.rodbd.theory import equilibrium_states

A = 205.8


def _rods():
    """A free isotropic rod and a rod clamped at its start with anisotropic bending and intrinsic curvature, both
    16 x 3.4 nm from a 298-K state (about 18 kT above their minimum)."""
    free = RodModel(n_segments=16, ds_nm=3.4, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
    x, q = equilibrium_states(free, 1, seed=1)
    kw = dict(n_segments=16, ds_nm=3.4, A1_pN_nm2=150.0, A2_pN_nm2=260.0, kappa0_per_nm=(0.05, -0.02, 0.0))
    y, p = (a[0] for a in equilibrium_states(RodModel(**kw), 1, seed=2))
    clamped = RodModel(**kw, clamp_start=Clamp(tuple(y[0]), tuple(p[0])))
    return [(free, (x[0], q[0])), (clamped, (y, p))]


@pytest.mark.parametrize("case", [0, 1], ids=["free", "clamped-anisotropic"])
def test_adaptive_path_follows_the_explicit_path_at_every_record(case):
    """Over ~1200 explicit limits (200 ns, the energy down by 99 %), records at 16 times from one limit on
    (log-spaced): every node within 0.03 nm (0.05 nm is the bench's PATH_TOLERANCE) and the energy within 1 % of
    the drop of the explicit path at 0.05 x its limit (whose own error, against 0.1 x, is ~0.002 nm), at the
    default atol_nm = 0.01 nm (measured free / clamped: 0.011 / 0.0078 nm, 0.44 % / 0.45 %, 30 / 31 steps up to
    272 / 415 x the limit); a tighter atol_nm (0.001) halves the node error (0.0054 / 0.0038 nm, 61 / 57 steps); and the energy falls monotonically. The tolerance is per step:
    the path error is the sum of the steps' errors (damped by the relaxation)."""
    model, start = _rods()[case]
    lim, kT = model.stability_limit_ns(), model.kT
    nrec = 1200
    ref = simulate(model, (20 * nrec + 0.5) * 0.05 * lim, dt_ns=0.05 * lim, record_every=20, start=start, threads=1,
                   noise=False)
    idx = np.unique(np.geomspace(1, nrec, 16).astype(int)) - 1
    times = ref.times_ns[idx]
    e_ref, x_ref = ref.energy_pN_nm[0, idx] / kT, ref.positions[0, idx]
    drop = float(energy(model, start[1])) / kT - e_ref[-1]
    assert drop > 15.0
    node = {}
    for atol in (DEFAULT_ATOL_NM, 0.001):
        r = simulate(model, times[-1], dt_ns=0.1 * lim, start=start, threads=1, noise=False, integrator="implicit",
                     adaptive=True, atol_nm=atol, record_times_ns=times)
        assert np.array_equal(r.times_ns, times)
        de = np.abs(r.energy_pN_nm[0] / kT - e_ref).max() / drop
        node[atol] = np.linalg.norm(r.positions[0] - x_ref, axis=-1).max()
        assert de < 0.01 and node[atol] < 0.03, (atol, de, node[atol], r.adaptive)
        assert np.all(np.diff(r.energy_pN_nm[0]) < 0)
        # the steps grow far beyond the explicit limit (the records alone would allow ~1200 / 16 x)
        assert r.adaptive["h_max_ns"][0] > 50 * lim and r.adaptive["accepted"][0] < 80
    assert node[0.001] < 0.8 * node[DEFAULT_ATOL_NM], node


def test_the_estimate_rejects_the_reflected_stiff_modes_of_a_large_first_step():
    """A first step of 100 x the explicit limit (one record there): the midpoint rule reflects the stiff modes
    (one fixed implicit step ends 8.5 kT above the explicit path's 2.04 kT, its nodes 0.88 nm off); the
    step-doubling estimate rejects it and relaxes through smaller steps (measured: 5 rejected, 12 accepted,
    0.009 nm, 2.05 kT)."""
    model, start = _rods()[0]
    lim, kT = model.stability_limit_ns(), model.kT
    t = 100 * lim
    ref = simulate(model, 2000.5 * 0.05 * lim, dt_ns=0.05 * lim, record_every=2000, start=start, threads=1, noise=False)
    fixed = simulate(model, 1.5 * t, dt_ns=t, record_every=1, start=start, threads=1, noise=False, integrator="implicit")
    r = simulate(model, t, dt_ns=t, start=start, threads=1, noise=False, integrator="implicit", adaptive=True,
                 record_times_ns=[t])
    e_ref = ref.energy_pN_nm[0, -1] / kT
    assert fixed.energy_pN_nm[0, -1] / kT > e_ref + 5.0
    assert r.adaptive["rejected"][0] >= 2 and r.adaptive["failed"][0] == 0 and r.adaptive["h_max_ns"][0] < 0.5 * t
    assert abs(r.energy_pN_nm[0, -1] / kT - e_ref) < 0.02
    assert np.linalg.norm(r.positions[0, -1] - ref.positions[0, -1], axis=-1).max() < 0.02


def test_clamped_arc_relaxes_adaptively_to_its_exact_energy_and_loads():
    """The perturbed clamped arc of test_rodbd_loops (exact energy A kappa^2 L / 2, clamp torques +-A kappa d1):
    relaxed over the same 20 000 explicit limits it reaches the exact energy to 1e-6 and the loads, as the
    explicit run of 40 000 steps does, in a few dozen steps (measured: 14, 1.4e-9); the record-interval mean of the loads is that of
    the last steps once relaxed."""
    model, x, q, q0, qe, kappa = clamped_arc(A, 12, 1.7, 0.08)
    e_exact = 0.5 * A * kappa**2 * model.length_nm
    xp, qp = perturbed_state(model, x, q, 0.05, 0.05, 2.0, seed=3)
    lim = model.stability_limit_ns()
    t_end = 40_000 * 0.5 * lim
    r = simulate(model, t_end, dt_ns=0.1 * lim, start=(xp, qp), noise=False, integrator="implicit", adaptive=True,
                 record_times_ns=[0.5 * t_end, 0.9 * t_end, t_end])
    assert r.energy_pN_nm[0, -1] == pytest.approx(e_exact, rel=1e-6)
    assert r.adaptive["accepted"][0] < 200
    f, tau = r.hand_force_pN[0, -1], r.hand_torque_pN_nm[0, -1]
    m0 = A * kappa * quat_to_matrix(q0)[:, 0]
    mL = A * kappa * quat_to_matrix(qe)[:, 0]
    assert np.abs(f).max() < 1e-5
    assert np.allclose(tau[0], m0, atol=1e-4) and np.allclose(tau[1], -mL, atol=1e-4)


def test_adaptive_runs_are_the_same_on_one_and_two_threads():
    model, (x, q) = _rods()[0]
    lim = model.stability_limit_ns()
    xs = np.stack([x, x + 1.0])
    kw = dict(dt_ns=0.1 * lim, start=(xs, np.stack([q, q])), trajectories=2, noise=False, integrator="implicit",
              adaptive=True, record_times_ns=[lim, 30 * lim])
    a, b = (simulate(model, 30 * lim, threads=t, **kw) for t in (1, 2))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.adaptive["accepted"], b.adaptive["accepted"])
    # a translated start relaxes the same way (translation invariance)
    assert np.allclose(a.positions[1] - 1.0, a.positions[0], atol=1e-9)
    # stacking and concatenating keep the step statistics (trajectories side by side; pieces summed)
    from dnarod.rodbd.dynamics import concatenate, stack

    st = stack([a, b])
    assert np.array_equal(st.adaptive["accepted"], np.concatenate([a.adaptive["accepted"], b.adaptive["accepted"]]))
    cat = concatenate([a, b])
    assert np.array_equal(cat.adaptive["rejected"], a.adaptive["rejected"] + b.adaptive["rejected"])
    assert np.array_equal(cat.adaptive["h_max_ns"], np.maximum(a.adaptive["h_max_ns"], b.adaptive["h_max_ns"]))


def test_bad_adaptive_options_are_refused():
    model, start = _rods()[0]
    lim = model.stability_limit_ns()
    kw = dict(dt_ns=lim, start=start, noise=False, integrator="implicit", adaptive=True)
    with pytest.raises(ValueError, match="noise=False"):
        simulate(model, 10 * lim, **{**kw, "noise": True})
    with pytest.raises(ValueError, match="integrator='implicit'"):
        simulate(model, 10 * lim, **{**kw, "integrator": "explicit"})
    with pytest.raises(ValueError, match="atol_nm"):
        simulate(model, 10 * lim, atol_nm=-0.1, **kw)
    with pytest.raises(ValueError, match="rtol"):
        simulate(model, 10 * lim, rtol=float("nan"), **kw)
    with pytest.raises(ValueError, match="both 0"):
        simulate(model, 10 * lim, atol_nm=0.0, rtol=0.0, **kw)
    for bad in ([2 * lim, lim], [0.0, lim], [lim, 20 * lim], []):
        with pytest.raises(ValueError, match="record_times_ns"):
            simulate(model, 10 * lim, record_times_ns=bad, **kw)
    with pytest.raises(ValueError, match="adaptive=True only"):
        simulate(model, 10 * lim, dt_ns=0.5 * lim, start=start, noise=False, atol_nm=0.01)


def test_taut_twisted_rod_keeps_its_nodes_and_relaxes_to_the_uniform_twist():
    """Both ends clamped at the distance N ds (taut: every node frozen, as the fixed-step run does), the end clamp
    turned by 0.6 rad about the axis: the frames spin to the uniform twist, E = C 0.6^2 / (2 N ds) (measured to
    3e-10 relative in 18 steps; before the taut test the run made 10^6 rejected trials)."""
    n, ds = 8, 3.4
    x = np.zeros((n + 1, 3))
    x[:, 2] = ds * np.arange(n + 1)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    model = RodModel(n_segments=n, ds_nm=ds, kappa0_per_nm=(0.0, 0.0, 0.0), clamp_start=Clamp(tuple(x[0]), (1.0, 0.0, 0.0, 0.0)),
                     clamp_end=Clamp(tuple(x[-1]), (np.cos(0.3), 0.0, 0.0, np.sin(0.3))))
    lim = model.stability_limit_ns()
    r = simulate(model, 1000 * lim, dt_ns=0.1 * lim, start=(x, q), noise=False, integrator="implicit", adaptive=True,
                 record_times_ns=[1000 * lim])
    assert np.array_equal(r.positions[0, -1], x)
    assert r.energy_pN_nm[0, -1] == pytest.approx(model.C_pN_nm2 * 0.6**2 / (2 * n * ds), rel=1e-8)
    assert r.adaptive["accepted"][0] < 100


def test_adaptive_run_records_the_end_by_default_and_refuses_a_non_finite_start():
    """Without record_times_ns one record at the end (a grid of records would cut every step to the grid); a
    NaN in the start is refused up front (it passed the bond check, NaN > tol being False)."""
    model, start = _rods()[0]
    lim = model.stability_limit_ns()
    r = simulate(model, 200 * lim, dt_ns=0.1 * lim, start=start, noise=False, integrator="implicit", adaptive=True)
    assert r.times_ns.tolist() == [pytest.approx(200 * lim)] and r.adaptive["h_max_ns"][0] > 10 * lim
    x, q = (np.array(a, dtype=float) for a in start)
    x[..., 2, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        simulate(model, 10 * lim, dt_ns=lim, start=(x, q), noise=False, integrator="implicit", adaptive=True)
    with pytest.raises(ValueError, match="1-D"):
        simulate(model, 10 * lim, dt_ns=lim, start=start, noise=False, integrator="implicit", adaptive=True,
                 record_times_ns=[[lim, 2 * lim]])
    with pytest.raises(ValueError, match="max_step_ns"):
        simulate(model, 10 * lim, dt_ns=lim, start=start, noise=False, integrator="implicit", adaptive=True,
                 max_step_ns=-1.0)
