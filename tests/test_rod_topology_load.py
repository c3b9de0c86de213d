"""Calugareanu-White on a non-planar closed rod equilibrium; the external-load hook against beam theory."""

from __future__ import annotations

import numpy as np

from dnarod.rod import solve
from dnarod.rod.continuation import continuation, family_from_setter, model_parameter
from dnarod.geometry import linking_number
from dnarod.rod import (BoundaryConditions, ClampedEnd, DistributedForce, RodProblem, dna_model, ring_problem,
                        ring_state)


def test_calugareanu_white_on_nonplanar_ring():
    """A ring with one turn of closed twist, made non-planar by intrinsic curvature: Lk = Tw + Wr = 1."""
    L = 100.0
    m = dna_model(L, kappa1_0=lambda s: 0.06 * np.sin(4 * np.pi * s / L),
                  kappa2_0=lambda s: 0.06 * np.cos(6 * np.pi * s / L))
    m0 = dna_model(L)
    br = continuation(model_parameter(ring_problem(m, 1.0), "intrinsic_curvature_scale"), 0.0, 1.0,
                      lambda s: ring_state(m0, 1.0, s), step=0.25, stability=False)
    assert br.completed, br.message
    sol = br.last
    wr, tw = sol.writhe_turns(), sol.twist_turns()
    assert abs(wr) > 0.1  # really non-planar
    r, d1 = sol.r_nm, sol.frames[0]
    lk = linking_number(r, r + 0.01 * d1)   # Gauss linking number of the centreline and the d1 ribbon edge
    assert abs(lk - 1.0) < 1e-6
    assert abs(tw + wr - lk) < 1e-4


def _cantilever(f_pN_per_nm, with_jacobian=True):
    L = 50.0
    m = dna_model(L)

    def force(s, r):
        return np.tile([f_pN_per_nm, 0.0, 0.0], (len(s), 1))

    def jac(s, r):
        return np.zeros((len(s), 3, len(s), 3))

    load = DistributedForce(force, jac if with_jacobian else None,
                            energy=lambda s, r: -float(np.trapezoid(f_pN_per_nm * r[:, 0], s)), name="uniform")
    bc = BoundaryConditions(ClampedEnd([0, 0, 0], [1, 0, 0, 0]), None)
    return RodProblem(m.replace(external_force=load), bc), m, L


def test_uniform_load_on_cantilever_matches_beam_theory():
    f = 2e-4
    prob, m, L = _cantilever(f)
    sol = solve(prob, None)
    A = float(m.A1)
    w_tip = f * L**4 / (8 * A)              # Euler-Bernoulli, small deflection
    assert abs(sol.r_nm[-1, 0] / w_tip - 1) < 5e-3
    # the clamp carries the whole load: N(0) = -f L (force the support exerts), and the free end none
    assert np.allclose(sol.force_pN[0], [f * L, 0, 0], rtol=1e-6, atol=1e-12)
    assert np.allclose(sol.force_pN[-1], 0, atol=1e-10)
    # load energy reported; equilibrium of a linear spring: elastic energy = -1/2 load energy
    assert abs(sol.energies_pN_nm["bend"] / (-0.5 * sol.energies_pN_nm["external"]) - 1) < 1e-2
    # finite-difference load Jacobian (no analytic one given) gives the same solution
    prob2, _, _ = _cantilever(f, with_jacobian=False)
    sol2 = solve(prob2, None, nodes=17, max_nodes=65)
    assert abs(sol2.r_nm[-1, 0] - sol.r_nm[-1, 0]) < 1e-4 * w_tip + 1e-6


def test_continuation_in_a_load_parameter():
    """The hook the electrostatics work needs: a family that changes the load."""
    prob, m, L = _cantilever(0.0)

    def setter(p, f):
        return _cantilever(f)[0]

    br = continuation(family_from_setter(prob, setter), 0.0, 1e-3, None, method="natural", step=2.5e-4)
    assert br.completed and len(br.points) == 5
    tips = np.array([pt.solution.r_nm[-1, 0] for pt in br.points])
    assert np.all(np.diff(tips) > 0)
    assert all(pt.stable for pt in br.points)
