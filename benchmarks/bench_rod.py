"""Rod BVP: dnarod's collocation solver against scipy.integrate.solve_bvp on the same continuation path.

Path: a 60 nm DNA loop whose end has been moved away from the closed ring (as in the paper's pipeline),
then twisted by a whole turn about its tangent in equal natural-continuation steps. Both solvers integrate
the same dimensionless 13-state system (``dnarod.rod.equations.rhs_local``, NumPy, vectorised over nodes)
with the same boundary conditions, start from the same solution and warm-start every step from their own
previous one. solve_bvp gets no Jacobian (it differences the right-hand side and boundary conditions);
dnarod uses its compiled kernels (``src/rod/``: residual, analytic Jacobian, block LU) when the extension
has them and its refine/coarsen mesh. Building each step's problem is left out of both timings. Equal
accuracy is checked: the energies along the path must agree to the stated tolerance (the note gives the
largest difference).
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from scipy.integrate import solve_bvp

from dnarod.geometry import quat_from_axis_angle
from dnarod.rod import (BoundaryConditions, ClampedEnd, RodSolution, SolverOptions, dna_model, ring_problem,
                        ring_state, solve)
from dnarod.rod.continuation import continuation, move_end, twist_end
from dnarod.rod.discretisation import RodDiscretisation
from dnarod.rod.equations import rhs_local


def _setup():
    m = dna_model(60.0)
    ring = ring_problem(m, 0.0)
    target = BoundaryConditions(ring.bc.start, ClampedEnd([8.0, 4.0, 3.0], quat_from_axis_angle([0.2, 0.3, 1.0], 2.0)))
    br = continuation(move_end(ring, target), 0.0, 1.0, lambda s: ring_state(m, 0.0, s), stability=False, step=0.1)
    base = br.last
    return base, solve


def _scipy_path(base, family, ps, tol):
    x = base.scaled_mesh.copy()
    y = base.scaled_state.copy()
    times, energies, nodes = [], [], []
    for p in ps:
        prob = family(p)
        d = RodDiscretisation(prob, x)
        model = prob.model
        L, A = model.length_nm, model.bending_scale()

        def fun(xx, yy):
            return rhs_local(yy, model.rigidities(xx * L) / A, model.intrinsic_strains(xx * L) * L)

        def bc(ya, yb, d=d):
            return np.concatenate([ya[0:3] - d.r0, ya[3:7] - d.q0, yb[0:3] - d.r1, d.Vq1 @ yb[3:7]])

        t0 = time.perf_counter()
        res = solve_bvp(fun, bc, x, y, tol=tol, max_nodes=20000)
        times.append(time.perf_counter() - t0)
        if not res.success:
            raise RuntimeError(f"solve_bvp failed at p = {p}: {res.message}")
        x, y = res.x, res.y
        # energy by the same Simpson rule with the collocation midpoints
        sol = RodSolution.from_scaled(prob, RodDiscretisation(prob, x), y, {})
        energies.append(sol.energy_kT)
        nodes.append(len(x))
    return times, energies, nodes


def _dnarod_path(base, family, ps, tol, solve):
    opts = SolverOptions(tol=tol)
    sol = base
    times, energies, nodes = [], [], []
    for p in ps:
        prob = family(p)   # built outside the timed region, as for solve_bvp
        t0 = time.perf_counter()
        sol = solve(prob, sol, opts)
        times.append(time.perf_counter() - t0)
        energies.append(sol.energy_kT)
        nodes.append(sol.nodes)
    return times, energies, nodes


def _first_accurate(path, ladder, ref, target, repeats=3):
    """Run ``path(tol)`` from the loosest tolerance down until the energy error is below ``target``.

    The accepted tolerance is timed ``repeats`` times and the fastest pass kept (the machine is shared).
    """
    for tol in ladder:
        ts, es, ns = path(tol)
        err = float(np.max(np.abs(np.array(es) - ref) / ref))
        if err <= target:
            break
    for _ in range(repeats - 1):
        ts2, _, _ = path(tol)
        if sum(ts2) < sum(ts):
            ts = ts2
    return tol, ts, err, ns


def run(quick: bool) -> list[dict]:
    base, solve = _setup()
    family = twist_end(base.problem)
    steps = 10 if quick else 40
    ps = np.linspace(0.0, 1.0, steps + 1)[1:]
    # equal accuracy: each solver at the loosest tolerance of its ladder whose energies along the path are
    # within `target` of a tight reference (both converge to the same continuum solution)
    target = 2e-7
    _, ref, _ = _dnarod_path(base, family, ps, 1e-10, solve)
    ref = np.array(ref)
    tol_s, ts, err_s, ns = _first_accurate(lambda tol: _scipy_path(base, family, ps, tol), (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6),
                                          ref, target)
    tol_d, td, err_d, nd = _first_accurate(lambda tol: _dnarod_path(base, family, ps, tol, solve),
                                          (1e-5, 3e-6, 1e-6, 1e-7, 1e-8), ref, target)
    note = (f"{steps} natural steps of a 1-turn end rotation of a 60 nm loop; energy error <= {target:g}: "
            f"solve_bvp tol {tol_s:g} (err {err_s:.1e}, {min(ns)}-{max(ns)} nodes), "
            f"dnarod tol {tol_d:g} (err {err_d:.1e}, {min(nd)}-{max(nd)} nodes)")
    mean_s, mean_d = 1e3 * statistics.mean(ts), 1e3 * statistics.mean(td)
    med_s, med_d = 1e3 * statistics.median(ts), 1e3 * statistics.median(td)
    return [
        {"name": "rod_continuation_step", "unit": "ms/step", "baseline": mean_s, "value": mean_d,
         "ratio": mean_s / mean_d, "goal": ">= 10x", "note": note},
        {"name": "rod_newton_solve_median", "unit": "ms/solve", "baseline": med_s, "value": med_d,
         "ratio": med_s / med_d, "goal": ">= 10x", "note": "median over the same solves"},
    ]


if __name__ == "__main__":
    for r in run(quick=True):
        print(r)
