"""Equilibria against exact solutions: twisted ring, clamped elastica (elliptic integrals), helix."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ellipe, ellipk

from dnarod.rod import ConvergenceError, solve
from dnarod.geometry import quat_distance, quat_from_axis_angle, quat_mul
from dnarod.rod import (BoundaryConditions, ClampedEnd, RodProblem, dna_model, helix_state, ring_energy_pN_nm,
                        ring_problem, ring_state)
from dnarod.rod.energy import energy_from_frames
from dnarod.rod.problem import RING_FRAME

L_EL = 50.0


@pytest.mark.parametrize("tw", [0.0, 0.6])
def test_twisted_ring_exact_energy_and_shape(tw):
    m = dna_model(100.0, a_over_c=2 / 3)
    sol = solve(ring_problem(m, tw), lambda s: ring_state(m, tw, s))
    E = ring_energy_pN_nm(m, tw)
    assert abs(sol.energies_pN_nm["total"] - E) < 1e-6 * E
    ex = ring_state(m, tw, sol.s_nm)
    assert np.abs(sol.r_nm - ex[0:3].T).max() < 1e-5 * 100
    assert np.isclose(sol.twist_turns(), tw, atol=1e-6)
    assert abs(sol.writhe_turns()) < 1e-5
    # bend/twist split of the exact formula
    assert np.isclose(sol.energies_pN_nm["twist"], float(m.C) * (2 * np.pi * tw) ** 2 / 200.0, rtol=1e-6, atol=1e-9)


def _elastica(mpar, nodes=None, adapt=True):
    m = dna_model(L_EL)
    A = float(m.A1)
    K, E = ellipk(mpar), ellipe(mpar)
    D = L_EL * (2 * E / K - 1)
    bc = BoundaryConditions(ClampedEnd([0, 0, 0], RING_FRAME), ClampedEnd([D, 0, 0], RING_FRAME))
    th_m = 2 * np.arcsin(np.sqrt(mpar))

    def guess(s):  # first clamped buckling mode with the linear-theory amplitude
        th = th_m * np.sin(2 * np.pi * s / L_EL)
        Y = np.zeros((13, len(s)))
        mid = 0.5 * (th[1:] + th[:-1])
        Y[0] = np.concatenate([[0], np.cumsum(np.diff(s) * np.cos(mid))])
        Y[1] = np.concatenate([[0], np.cumsum(np.diff(s) * np.sin(mid))])
        Y[3:7] = quat_mul(quat_from_axis_angle([0, 0, 1], th), RING_FRAME).T
        Y[7] = -4 * np.pi**2 * A / L_EL**2
        Y[12] = A * th_m * 2 * np.pi / L_EL * np.cos(2 * np.pi * s / L_EL)
        return Y

    kw = {} if nodes is None else {"nodes": nodes, "adapt": adapt}
    sol = solve(RodProblem(m, bc), guess, **kw)
    exact = {"P": 16 * K**2 * A / L_EL**2, "E": 32 * A * K * (E - (1 - mpar) * K) / L_EL,
             "ymid": np.sqrt(mpar) * L_EL / K, "A": A}
    return sol, exact


@pytest.mark.parametrize("mpar", [0.02, 0.5])
def test_clamped_elastica_against_elliptic_integrals(mpar):
    sol, ex = _elastica(mpar)
    N = sol.force_pN
    assert np.allclose(N[:, 0], -ex["P"], rtol=1e-6)  # compressive end load
    assert np.abs(N[:, 1:]).max() < 1e-8 * ex["P"]
    assert abs(sol.energies_pN_nm["total"] - ex["E"]) < 1e-6 * ex["E"]
    y = np.interp(L_EL / 2, sol.s_nm, sol.r_nm[:, 1])
    assert abs(abs(y) - ex["ymid"]) < 1e-4 * ex["ymid"]
    # small amplitude: the Euler load of a clamped-clamped strut
    if mpar < 0.05:
        assert abs(ex["P"] / (4 * np.pi**2 * ex["A"] / L_EL**2) - 1) < mpar


def test_mesh_convergence_order_is_four():
    errs = []
    ns = [9, 17, 33]
    for n in ns:
        sol, ex = _elastica(0.3, nodes=n, adapt=False)
        assert sol.nodes == n
        errs.append(abs(sol.energies_pN_nm["total"] - ex["E"]) / ex["E"])
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5) and np.all(orders < 4.6), orders


def test_energy_from_exported_frames_agrees():
    """Second-order finite-difference energy from the frames alone converges to the reported energy."""
    diffs = []
    for n in (65, 129):
        sol, ex = _elastica(0.5, nodes=n, adapt=False)
        fd = energy_from_frames(sol.problem.model, sol.s_nm, *sol.frames)
        diffs.append(abs(fd["total"] - sol.energies_pN_nm["total"]) / ex["E"])
    assert diffs[1] < 3e-4
    assert 3.5 < diffs[0] / diffs[1] < 4.5  # the finite-difference error is O(h^2)


def test_mesh_adapts_down_as_well_as_up():
    m = dna_model(100.0)
    sol = solve(ring_problem(m, 0.0), lambda s: ring_state(m, 0.0, s), nodes=801, tol=1e-5)
    assert sol.diagnostics["mesh_history"][0] == 801
    assert sol.nodes < 400


@pytest.mark.parametrize("end", ["free", "clamped"])
def test_intrinsic_curvature_and_twist_relax_to_exact_helix(end):
    k0, w0, L = 0.1, 0.3, 40.0
    m = dna_model(L, kappa1_0=k0, omega_0=w0)
    q0 = np.array([1.0, 0, 0, 0])
    if end == "free":
        bc = BoundaryConditions(ClampedEnd([0, 0, 0], q0), None)
        guess = None  # straight, unstressed rod
    else:
        ex_end = helix_state(q0, np.zeros(3), np.array([k0, 0, w0]), np.array([L]))
        bc = BoundaryConditions(ClampedEnd([0, 0, 0], q0), ClampedEnd(ex_end[0:3, 0], ex_end[3:7, 0]))

        def guess(s):  # a distorted helix
            Y = helix_state(q0, np.zeros(3), np.array([0.95 * k0, 0.005, 1.05 * w0]), s)
            return Y
    sol = solve(RodProblem(m, bc), guess, tol=1e-8)
    ex = helix_state(q0, np.zeros(3), np.array([k0, 0, w0]), sol.s_nm)
    assert np.abs(sol.r_nm - ex[0:3].T).max() < 1e-5 * L
    assert quat_distance(sol.quaternion, ex[3:7].T).max() < 1e-6
    assert sol.energies_pN_nm["total"] < 1e-12 * float(m.A1) / L
    assert np.abs(sol.force_pN).max() < 1e-6 and np.abs(sol.moment_pN_nm).max() < 1e-6


def test_non_convergence_raises_with_diagnostics():
    m = dna_model(50.0)
    # ends farther apart than the contour length: no solution exists
    bc = BoundaryConditions(ClampedEnd([0, 0, 0], [1, 0, 0, 0]), ClampedEnd([0, 0, 80.0], [1, 0, 0, 0]))
    with pytest.raises(ConvergenceError) as info:
        solve(RodProblem(m, bc), None, max_newton=8, max_nodes=200)
    err = info.value
    assert err.residual_history and err.mesh_nodes > 0
    assert "residual history" in str(err)
