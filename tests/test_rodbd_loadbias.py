"""The clamp-load estimator's momentum balance (issue 12, the 2-bp load bias of the implicit step; docs/rod_bd.md,
"Clamped ends and the loads on them").

Per step, the force the rod exerts on the two clamps (elastic force on each fixed node plus its bond's tension
mu u / dt) sums to minus the friction force of the free nodes, -(1/dt) sum_k Xi_k(x_n) (x_{n+1} - x_n)_k with the
friction Xi_k of the step's start, plus the noise (and, in the explicit step, its drift terms): the node rows of
the step summed over the free nodes, the internal forces cancelling. At 0 K this holds exactly; the thermal mean
of its right-hand side is what the hands' imbalance measures (nonzero at finite T with the anisotropic,
tangent-dependent drag: docs/rod_bd.md)."""

import numpy as np
import pytest

from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution


@pytest.fixture(scope="module")
def loop4():
    """The lac U loop at 4 bp per segment (N = 19, mu = 4) and its BVP start (not a discrete equilibrium)."""
    sol = lac_solution("U", 4.0)
    return sol, {d: model_of_solution(sol, 4, drag=d) for d in ("anisotropic", "isotropic")}


def _friction_force(model, positions: np.ndarray, dt_ns: float) -> np.ndarray:
    """-(1/dt) sum over the free nodes of Xi_k(x_n) dx_k for consecutive records (pN), Xi_k = xi_perp (I - t t)
    + xi_par t t with the node tangent t_k along x_{k+1} - x_{k-1} (both ends clamped: nodes 1..N-1 are free)."""
    xpar, xperp = model.bead_friction_par_perp
    t = positions[:, 2:] - positions[:, :-2]
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    dx = positions[1:, 1:-1] - positions[:-1, 1:-1]
    t = t[:-1]
    xi_dx = xperp * dx + (xpar - xperp) * t * np.sum(t * dx, axis=-1, keepdims=True)
    return -xi_dx.sum(axis=1) / dt_ns


@pytest.mark.parametrize("drag", ["anisotropic", "isotropic"])
@pytest.mark.parametrize("integrator,fraction,tol", [("explicit", 0.5, 1e-9), ("implicit", 30.0, 1e-4)])
def test_hand_loads_sum_to_minus_the_friction_force_of_the_free_nodes(loop4, drag, integrator, fraction, tol):
    sol, models = loop4
    model = models[drag]
    dt = fraction * model.stability_limit_ns()
    r = simulate(model, 40 * dt, dt_ns=dt, start=state_of_solution(model, sol), noise=False, integrator=integrator,
                 record_every=1)
    # record i: the state after step i + 1 and the loads of that step; step i + 2 goes from record i to i + 1
    f = r.hand_force_pN[0]
    imbalance = f[1:, 0] + f[1:, 1]
    expected = _friction_force(model, r.positions[0], dt)
    scale = np.abs(f).max()
    assert scale > 1.0 and np.abs(imbalance).max() > 0.1 * scale, "the start is far from equilibrium (a real test)"
    err = np.abs(imbalance - expected).max()
    # explicit: exact to rounding (measured 3e-13); implicit: to its iteration's tolerance (measured 1.2e-5; the
    # friction of the step's end instead of its start is off by 3e-3)
    assert err < tol * scale, f"{integrator} ({drag}): hand sum off the friction force by {err:.3g} pN (scale {scale:.3g})"
