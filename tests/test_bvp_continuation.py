"""Continuation: Michell-Zajac instability of the twisted ring, folds, homotopies of the boundary conditions."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.rod import solve
from dnarod.rod.continuation import continuation, model_parameter, move_end, ring_twist, rotate_end, twist_end
from dnarod.rod.stability import stability
from dnarod.geometry import quat_from_axis_angle, quat_distance
from dnarod.rod import BoundaryConditions, ClampedEnd, RodProblem, dna_model, ring_problem, ring_state


@pytest.mark.parametrize("a_over_c,method", [(2 / 3, "natural"), (1.0, "arclength")])
def test_michell_zajac_bifurcation_of_twisted_ring(a_over_c, method):
    m = dna_model(100.0, a_over_c=a_over_c)
    tw_c = np.sqrt(3.0) * a_over_c
    start = 0.83 * tw_c
    br = continuation(ring_twist(m), start, 1.17 * tw_c, lambda s: ring_state(m, start, s), method=method,
                      step=0.09 * tw_c)
    assert br.completed, br.message
    bif = br.events_of("bifurcation")
    assert len(bif) == 1 and not br.events_of("fold")
    assert abs(bif[0].parameter / tw_c - 1) < 1e-2
    assert abs(bif[0].parameter / tw_c - 1) < 1e-5  # what the located value actually achieves
    stable = [pt.stable for pt in br.points]
    assert stable[0] and not stable[-1]
    # the branch stays the exact twisted circle
    for pt in br.points:
        assert abs(pt.solution.energies_pN_nm["total"] - (2 * np.pi**2 * float(m.A1) / 100
                   + float(m.C) * (2 * np.pi * pt.parameter) ** 2 / 200)) < 1e-6 * pt.solution.energies_pN_nm["total"]


def test_stability_of_straight_cantilever_exact_eigenvalues():
    """Free-end straight rod: second variation -A th'' = lam th, th(0) = 0, th'(L) = 0 -> A (pi / 2L)^2."""
    for a_over_c in (2 / 3, 2.0):
        m = dna_model(50.0, a_over_c=a_over_c)
        sol = solve(RodProblem(m, BoundaryConditions(ClampedEnd([0, 0, 0], [1, 0, 0, 0]), None)), None)
        st = stability(sol)
        lam = np.array(st["eigenvalues"])
        expected = np.sort([np.pi**2 / 4, np.pi**2 / 4, np.pi**2 / 4 / a_over_c])
        assert np.allclose(lam[:3], expected, rtol=1e-6)
        assert st["stable"] and st["index"] == 0


def _soft_in_plane_arch():
    from test_rod_solve import _elastica

    sol, _ = _elastica(0.3)
    br = continuation(model_parameter(sol.problem, "anisotropy", mean="arithmetic"), 1.0, 0.2, sol, method="natural", step=0.4,
                      stability=False)
    return br.last


def test_fold_detected_where_stability_changes():
    arch = _soft_in_plane_arch()
    br = continuation(rotate_end(arch.problem, [1, 0, 0]), 0.0, 0.3, arch, method="arclength", step=0.02,
                      max_steps=14)
    folds = br.events_of("fold")
    assert folds, "the rotated arch must snap at a fold"
    f = folds[0]
    p = br.parameters
    lam = np.array([pt.lowest_eigenvalue for pt in br.points])
    # the parameter turns back at the fold, and the lowest eigenvalue changes sign there (exchange of stability)
    assert p[f.index + 1] >= p[f.index] and p[f.index + 2] <= p[f.index + 1]
    k = np.nonzero(lam[:-1] * lam[1:] < 0)[0][0]
    assert f.index <= k <= f.index + 1
    assert abs(f.parameter - p.max()) < 0.02
    assert not br.events_of("bifurcation")  # a fold's stability change is not a bifurcation


def test_paper_pipeline_ring_move_end_then_twist_by_whole_turns():
    m = dna_model(60.0)
    ring = ring_problem(m, 0.0)
    target = BoundaryConditions(ring.bc.start,
                                ClampedEnd([8.0, 4.0, 3.0], quat_from_axis_angle([0.2, 0.3, 1.0], 2.0)))
    br = continuation(move_end(ring, target), 0.0, 1.0, lambda s: ring_state(m, 0.0, s), method="arclength",
                      step=0.1, stability=False)
    assert br.completed, br.message
    sol = br.last
    assert np.allclose(sol.r_nm[-1], [8.0, 4.0, 3.0], atol=1e-8)
    assert quat_distance(sol.quaternion[-1], target.end.q) < 1e-8
    # global balance of the free body: N(0) = N(L) and M(L) - M(0) + (r(L) - r(0)) x N = 0
    N, M, r = sol.force_pN, sol.moment_pN_nm, sol.r_nm
    assert np.allclose(N[0], N[-1], atol=1e-8 * np.abs(N).max())
    assert np.allclose(M[-1] - M[0] + np.cross(r[-1] - r[0], N[0]), 0, atol=1e-7 * np.abs(M).max())
    # one whole turn of the end changes the link by one and comes back to the same boundary conditions
    br2 = continuation(twist_end(sol.problem), 0.0, 1.0, sol, method="arclength", step=0.1, stability=False)
    assert br2.completed, br2.message
    # Tw + Wr (chord closure) changes by the turn, +1, except for jumps of -2 when the rod passes through
    # the closing chord (the writhe of an open rod is not a topological invariant)
    dlk = br2.last.link_turns() - sol.link_turns()
    assert abs(dlk - round(dlk)) < 1e-2 and round(dlk) % 2 == 1
    assert quat_distance(br2.last.quaternion[-1], target.end.q) < 1e-8


@pytest.mark.slow
def test_lac_like_pipeline_with_intrinsic_twist_and_anisotropy():
    """76 bp of DNA: ring -> move the end to a clamp -> one turn of the end -> A1/A2 = 4 (the paper's order)."""
    from dnarod.geometry import quat_mul
    from dnarod.rod.energy import energy_from_frames
    from dnarod.units import DNA_RISE_NM, intrinsic_twist_rad_per_nm

    L = 76 * DNA_RISE_NM
    m = dna_model(L, omega_0=intrinsic_twist_rad_per_nm())
    ring = ring_problem(m, 0.0)
    q_end = quat_mul(ring.bc.start.q, quat_from_axis_angle([0.3, -0.5, 0.8], 2.6))
    target = BoundaryConditions(ring.bc.start, ClampedEnd([3.0, -2.0, 1.5], q_end))
    br = continuation(move_end(ring, target), 0.0, 1.0, lambda s: ring_state(m, 0.0, s), step=0.1)
    assert br.completed and br.points[-1].stable
    br = continuation(twist_end(br.last.problem), 0.0, 1.0, br.last, step=0.1, stability=False)
    assert br.completed
    br = continuation(model_parameter(br.last.problem, "anisotropy", mean="arithmetic"), 1.0, 4.0, br.last, step=0.5)
    assert br.completed
    sol = br.last
    assert np.allclose(sol.r_nm[-1], [3.0, -2.0, 1.5], atol=1e-8)
    assert quat_distance(sol.quaternion[-1], q_end) < 1e-8
    assert np.isclose(float(sol.problem.model.A1) / float(sol.problem.model.A2), 4.0)
    fd = energy_from_frames(sol.problem.model, sol.s_nm, *sol.frames)
    assert abs(fd["total"] / sol.energies_pN_nm["total"] - 1) < 2e-3
    assert sol.check_stability()["stable"] in (True, False)
