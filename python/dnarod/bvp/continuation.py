"""Continuation of rod equilibria in a scalar parameter: natural and pseudo-arclength, folds, bifurcations.

A *family* is a function ``p -> RodProblem``; helpers build the usual ones (twist or move an end, change a
model parameter, anything through a setter). :func:`continuation` follows the branch from ``start`` to
``stop`` with an adaptive step, re-meshes between steps, reports the stability of every point, and marks

* ``fold``: the parameter turns back along the branch (pseudo-arclength only), located by a parabola through
  the three points around the turn;
* ``bifurcation``: the lowest eigenvalue of the constrained second variation changes sign where the branch
  does not fold, located by secant iteration on that eigenvalue.

The paper's pipeline (section 3) is: the exact ring (:func:`dnarod.rod.ring_problem`), :func:`move_end` to
the target positions and frames, :func:`twist_end` by whole turns to select the linking number, then
:func:`model_parameter` (A/C, anisotropy) and a custom family for the Debye length.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dnarod._blas import single_threaded_blas
from dnarod import _validate as V
from dnarod.bvp.collocation import (ConvergenceError, Discretisation, SolverOptions, estimate_error, newton,
                                    solve)
from dnarod.bvp.stability import stability as _stability
from dnarod.rod.model import BENDING_MEANS, split_bending_rigidity
from dnarod.rod.problem import BoundaryConditions, RodProblem
from dnarod.rod.solution import RodSolution

__all__ = ["switch_branch", "Branch", "BranchPoint", "BranchEvent", "continuation", "twist_end", "rotate_end", "move_end",
           "model_parameter", "family_from_setter", "ring_twist"]

Family = Callable[[float], RodProblem]


# --- families ---------------------------------------------------------------------------------------
def family_from_setter(problem: RodProblem, setter: Callable[[RodProblem, float], RodProblem]) -> Family:
    """``p -> setter(problem, p)``: the general hook (e.g. the Debye length of an electrostatic load)."""
    return lambda p: setter(problem, float(p))


def twist_end(problem: RodProblem, turns_per_unit: float = 1.0) -> Family:
    """Rotate the end at s = L about its own tangent by ``2 pi turns_per_unit p`` (p = 0: unchanged)."""
    if problem.bc.end is None:
        raise ValueError("twist_end needs a clamped end at s = L")

    def fam(p: float) -> RodProblem:
        end = problem.bc.end.rotated_about_tangent(2 * math.pi * turns_per_unit * float(p))
        return problem.replace(bc=BoundaryConditions(problem.bc.start, end))

    return fam


def rotate_end(problem: RodProblem, axis_body: Any, turns_per_unit: float = 1.0) -> Family:
    """Rotate the end frame at s = L about ``axis_body`` (in its own frame) by ``2 pi turns_per_unit p``."""
    if problem.bc.end is None:
        raise ValueError("rotate_end needs a clamped end at s = L")

    def fam(p: float) -> RodProblem:
        end = problem.bc.end.rotated_body(axis_body, 2 * math.pi * turns_per_unit * float(p))
        return problem.replace(bc=BoundaryConditions(problem.bc.start, end))

    return fam


def move_end(problem: RodProblem, target: BoundaryConditions, closed_at_start: bool = False) -> Family:
    """Homotopy of the boundary conditions to ``target``: positions linearly, frames by slerp (p in [0, 1]).

    The problem stops being a closed ring as soon as p > 0 (unless ``closed_at_start`` is kept for p = 0).
    """
    def fam(p: float) -> RodProblem:
        p = float(p)
        return problem.replace(bc=problem.bc.homotopy(target, p), closed=problem.closed and p == 0.0)

    return fam


def model_parameter(problem: RodProblem, name: str, mean: str = "arithmetic") -> Family:
    """Change one model parameter: a RodModel field (``C``, ``A1``, ``length_nm``...) or a derived one.

    Derived names: ``"A_over_C"`` (C = (A1 + A2) / 2 / p), ``"anisotropy"`` (A1/A2 = p at the fixed current
    ``mean`` of A1 and A2, split by :func:`dnarod.rod.model.split_bending_rigidity`; "arithmetic" by default
    here, the convention of the continuation families before the harmonic split existed, so that existing
    paths keep their numbers; the rod solve config passes its own ``mean``), ``"intrinsic_curvature_scale"``
    (kappa1_0 and kappa2_0 multiplied by p; callables and tables too).
    """
    m = problem.model
    fields = {"A1", "A2", "C", "kappa1_0", "kappa2_0", "omega_0", "length_nm", "temperature_K"}
    derived = {"A_over_C", "anisotropy", "intrinsic_curvature_scale"}
    V.choice("name", name, sorted(fields | derived))
    if name in ("A_over_C", "anisotropy"):
        if callable(m.A1) or callable(m.A2) or isinstance(m.A1, tuple) or isinstance(m.A2, tuple):
            raise ValueError(f"{name} continuation needs constant A1 and A2")
        Abar = 0.5 * (float(m.A1) + float(m.A2))
        V.choice("mean", mean, list(BENDING_MEANS))
        # the mean the anisotropy family holds fixed
        Akeep = Abar if mean == "arithmetic" else 2 * float(m.A1) * float(m.A2) / (float(m.A1) + float(m.A2))

    def scaled(prof: Any, p: float) -> Any:
        if callable(prof):
            return lambda s, f=prof: p * np.asarray(f(s))
        if isinstance(prof, tuple):
            return (prof[0], p * np.asarray(prof[1]))
        return p * float(prof)

    def fam(p: float) -> RodProblem:
        p = float(p)
        if name == "A_over_C":
            return problem.with_model(C=Abar / V.positive("A_over_C", p))
        if name == "anisotropy":
            A1, A2 = split_bending_rigidity(Akeep, p, mean)
            return problem.with_model(A1=A1, A2=A2)
        if name == "intrinsic_curvature_scale":
            return problem.with_model(kappa1_0=scaled(m.kappa1_0, p), kappa2_0=scaled(m.kappa2_0, p))
        return problem.with_model(**{name: p})

    return fam


def ring_twist(model: Any) -> Family:
    """The closed ring with imposed excess twist p (turns): ``p -> ring_problem(model, p)``."""
    from dnarod.rod.problem import ring_problem

    return lambda p: ring_problem(model, float(p))


def switch_branch(solution: RodSolution, problem: RodProblem, amplitude: float = 0.05,
                  options: SolverOptions | None = None) -> RodSolution:
    """Leave an unstable branch: perturb along the lowest second-variation mode and solve ``problem``.

    Parameters
    ----------
    solution : RodSolution
        A solution (typically just past a bifurcation, where the lowest eigenvalue is negative).
    problem : RodProblem
        The problem to solve from the perturbed state (often ``solution.problem``).
    amplitude : float
        Size of the perturbation, as a fraction of the rod length for positions (max-norm of the mode).
    """
    st = solution.check_stability()
    if st is None:
        raise ValueError("switch_branch needs a solution produced by the solver")
    mode = st["lowest_mode"]
    Z = solution.scaled_state + V.positive("amplitude", amplitude) * mode / np.max(np.abs(mode[0:7]))
    Z[3:7] /= np.linalg.norm(Z[3:7], axis=0)
    disc = Discretisation(solution.problem, solution.scaled_mesh)
    guess = RodSolution.from_scaled(solution.problem, disc, Z, {})
    return solve(problem, guess, options)


# --- branch -----------------------------------------------------------------------------------------
@dataclass
class BranchPoint:
    parameter: float
    solution: RodSolution
    stable: bool | None = None
    lowest_eigenvalue: float | None = None


@dataclass
class BranchEvent:
    """A fold or bifurcation between points ``index`` and ``index + 1`` at ``parameter`` (located value)."""

    kind: str
    parameter: float
    index: int
    located: bool
    solution: RodSolution | None = None
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class Branch:
    """Points along a continuation path, with detected events."""

    points: list[BranchPoint] = field(default_factory=list)
    events: list[BranchEvent] = field(default_factory=list)
    parameter_name: str = "p"
    completed: bool = True
    message: str = ""

    @property
    def parameters(self) -> np.ndarray:
        return np.array([pt.parameter for pt in self.points])

    @property
    def solutions(self) -> list[RodSolution]:
        return [pt.solution for pt in self.points]

    @property
    def energies_kT(self) -> np.ndarray:
        return np.array([pt.solution.energy_kT for pt in self.points])

    @property
    def last(self) -> RodSolution:
        return self.points[-1].solution

    def events_of(self, kind: str) -> list[BranchEvent]:
        return [e for e in self.events if e.kind == kind]

    def save_hdf5(self, path: Any, command: str = "") -> Any:
        """All points in one file: group ``branch`` (attributes ``parameter_name``, ``events_json``) and
        datasets ``parameters``, ``energies_kT``; ``branch/point_NNN`` with the datasets of docs/rod_solution_format.md plus ``parameter``."""
        import json

        from dnarod.io import write_hdf5

        groups: dict[str, dict[str, Any]] = {"branch": {
            "parameter_name": self.parameter_name, "completed": bool(self.completed), "message": self.message,
            "parameters": self.parameters, "energies_kT": self.energies_kT,
            "events_json": json.dumps([{"kind": e.kind, "parameter": e.parameter, "index": e.index,
                                        "located": e.located} for e in self.events])}}
        for k, pt in enumerate(self.points):
            g = dict(pt.solution._datasets())
            g["parameter"] = float(pt.parameter)
            g["energy_kT"] = float(pt.solution.energy_kT)
            if pt.stable is not None:
                g["stable"] = bool(pt.stable)
                g["lowest_eigenvalue"] = float(pt.lowest_eigenvalue)
            g["parameters_json"] = json.dumps(pt.solution.problem.parameters() if pt.solution.problem else {})
            groups[f"branch/point_{k:03d}"] = g
        return write_hdf5(path, groups, attrs={"command": command})

    def summary(self) -> list[dict[str, Any]]:
        return [{"parameter": pt.parameter, "energy_kT": pt.solution.energy_kT, "stable": pt.stable,
                 "lowest_eigenvalue": pt.lowest_eigenvalue, "mesh_nodes": pt.solution.nodes} for pt in self.points]


# --- driver -----------------------------------------------------------------------------------------
def _point(p: float, sol: RodSolution, with_stability: bool) -> BranchPoint:
    sol.diagnostics["parameter"] = p
    if with_stability:
        st = _stability(sol)
        return BranchPoint(p, sol, st["stable"], st["lowest_eigenvalue"])
    return BranchPoint(p, sol)


def _on_mesh(sol: RodSolution, s: np.ndarray) -> np.ndarray:
    disc = Discretisation(sol.problem, sol.scaled_mesh)
    Y = disc.interpolant(sol.scaled_state)(s)
    Y[3:7] /= np.linalg.norm(Y[3:7], axis=0)
    return Y


def _locate_bifurcation(family: Family, a: BranchPoint, b: BranchPoint, opts: SolverOptions,
                        max_iter: int = 14) -> tuple[float, RodSolution | None, bool]:
    """Secant (Illinois) iteration on the lowest eigenvalue between two bracketing points.

    The Newton matrix is singular at the bifurcation itself, so the iteration stops as soon as the
    eigenvalue is small compared with the bracket (the secant estimate is then accurate to O(lambda^2)).
    """
    pa, fa, sa = a.parameter, a.lowest_eigenvalue, a.solution
    pb, fb, sb = b.parameter, b.lowest_eigenvalue, b.solution
    scale = max(abs(fa), abs(fb))
    side = 0
    for _ in range(max_iter):
        pc = pb - fb * (pb - pa) / (fb - fa)
        if min(abs(fa), abs(fb)) < 1e-5 * scale or abs(pb - pa) < 1e-10 * (1 + abs(pc)):
            return pc, (sa if abs(fa) < abs(fb) else sb), True
        guess = sa if abs(pc - pa) < abs(pc - pb) else sb
        try:
            sol = solve(family(pc), guess, opts)
        except ConvergenceError:
            return pc, None, True
        fc = _stability(sol)["lowest_eigenvalue"]
        if fc * fb < 0:
            pa, fa, sa = pb, fb, sb
            side = 0
        else:
            if side == 1:
                fa *= 0.5
            side = 1
        pb, fb, sb = pc, fc, sol
    return pb, sb, True


def _rotate_on_orbit(disc: Discretisation, Y: np.ndarray, phi: float) -> np.ndarray:
    """Move a symmetric-ring state along its family: turn by ``phi`` about the clamp axis, sections back."""
    from dnarod.geometry import quat_from_axis_angle, quat_mul, quat_rotate, quat_to_matrix

    t0 = quat_rotate(disc.q0, [0, 0, 1.0])
    Q = quat_to_matrix(quat_from_axis_angle(t0, phi))
    Z = Y.copy()
    Z[0:3] = disc.r0[:, None] + Q @ (Y[0:3] - disc.r0[:, None])
    Z[7:10] = Q @ Y[7:10]
    Z[10:13] = Q @ Y[10:13]
    q = quat_mul(quat_from_axis_angle(t0, phi), Y[3:7].T)
    Z[3:7] = quat_mul(q, quat_from_axis_angle([0, 0, 1.0], -phi)).T
    return Z


def _break_symmetry(family: Family, p0: float, p1: float, sol0: RodSolution) -> list[RodSolution]:
    """Members of a symmetric start's family from which the symmetry-breaking branch p0 -> p1 emanates.

    At a symmetric start (closed isotropic ring, coaxial clamps) the equilibria form a circle of solutions;
    a perturbation of the boundary conditions selects the members where the solvability function
    ``g(phi) = <w(phi), dR/dp (Y(phi))>`` vanishes (w: left null vector). Returns candidate starts, best first.
    """
    from dnarod.bvp.collocation import left_null_vector

    s = sol0.scaled_mesh
    d0 = Discretisation(family(p0), s)
    if not d0.is_symmetric_ring():
        return [sol0]
    dp = 1e-6 * (p1 - p0) / abs(p1 - p0)
    d1 = Discretisation(family(p0 + dp), s)
    if d1.is_symmetric_ring():
        return [sol0]
    phis = np.linspace(0.0, 2 * np.pi, 25)[:-1]
    gs, ws = [], []

    def g_of(phi: float, w_ref: np.ndarray | None) -> tuple[float, np.ndarray]:
        Y = _rotate_on_orbit(d0, sol0.scaled_state, phi)
        w = left_null_vector(d0.jacobian(Y))
        if w_ref is not None and np.dot(w, w_ref) < 0:   # keep a continuous orientation of the null vector
            w = -w
        return float(np.dot(w, (d1.residual(Y) - d0.residual(Y)) / dp)), w

    for phi in phis:
        g, w = g_of(phi, ws[-1] if ws else None)
        gs.append(g)
        ws.append(w)
    gs = np.array(gs)
    cands = []
    step = 2 * np.pi / len(phis)
    for i in range(len(phis)):
        j = (i + 1) % len(phis)
        if gs[i] == 0 or gs[i] * gs[j] < 0:
            # secant (regula falsi) refinement of the zero of g between grid points i and i + 1
            a, ga, b, gb = phis[i], gs[i], phis[i] + step, gs[j]
            phi = a
            for _ in range(6):
                if ga == gb:
                    break
                phi = b - gb * (b - a) / (gb - ga)
                gp, _ = g_of(phi, ws[i])
                if abs(gp) < 1e-12 * (abs(gs).max() + 1e-300):
                    break
                if gp * ga < 0:
                    b, gb = phi, gp
                else:
                    a, ga = phi, gp
            cands.append((abs(gs[i]) + abs(gs[j]), phi))
    out = []
    for _, phi in sorted(cands):
        Y = _rotate_on_orbit(d0, sol0.scaled_state, phi)
        out.append(RodSolution.from_scaled(family(p0), d0, Y, dict(sol0.diagnostics, symmetry_phase=phi)))
    return out or [sol0]


def continuation(family: Family, start: float, stop: float, guess: Any = None, *, method: str = "arclength",
                 step: float | None = None, min_step: float | None = None, max_step: float | None = None,
                 max_steps: int = 400, stability: bool = True, locate: bool = True,
                 options: SolverOptions | None = None, parameter_name: str = "p",
                 callback: Callable[[BranchPoint], None] | None = None) -> Branch:
    """Follow the equilibria of ``family(p)`` from ``p = start`` to ``p = stop``.

    Parameters
    ----------
    family : callable
        ``p -> RodProblem``; see :func:`twist_end`, :func:`move_end`, :func:`model_parameter`,
        :func:`family_from_setter`.
    start, stop : float
        Parameter range; the branch starts at ``start`` and ends at the first point reaching ``stop``
        (pseudo-arclength may travel through folds on the way).
    guess : RodSolution, callable or None
        Initial guess for the problem at ``start`` (e.g. the exact ring).
    method : {"arclength", "natural"}
        Pseudo-arclength (secant predictor, arclength condition solved with the parameter as an unknown)
        or natural-parameter continuation (parameter stepped, secant predictor).
    step, min_step, max_step : float, optional
        Initial / smallest / largest step in the (weighted) arclength, or in p for natural continuation.
        Defaults: |stop - start| / 20, / 1e4 and / 4.
    stability : bool
        Compute the lowest eigenvalue of the second variation at every point (needed for bifurcations).
    locate : bool
        Refine the location of detected bifurcations and folds.
    options : SolverOptions, optional
        Solver settings for every corrector.
    callback : callable, optional
        Called with each new :class:`BranchPoint` (progress reporting; kernels never print).

    Returns
    -------
    Branch
        Points (parameter, solution, stability), events (folds, bifurcations), ``completed`` and ``message``.
    """
    with single_threaded_blas():
        branch = _continuation(family, start, stop, guess, method=method, step=step, min_step=min_step,
                               max_step=max_step, max_steps=max_steps, stability=stability, locate=locate,
                               options=options, parameter_name=parameter_name, callback=callback)
        if len(branch.points) >= 2:
            _detect(branch, family, options or SolverOptions(), locate, stability, final=True)
    branch.events.sort(key=lambda e: e.index)
    return branch


JUMP_RATIO = 2.0
"""Natural continuation refuses a step whose corrector moved the shape (RMS of positions / L and quaternions)
more than this times the predicted change plus ``JUMP_FLOOR``: the sign of a jump to another branch. Measured:
smooth steps of the Debye-length continuation correct the shape by <= 0.01 (predicted 1e-4 on the first,
convex step); the jump of tests/test_rod_electrostatics.py by 0.56 against a predicted 0.035."""
JUMP_FLOOR = 0.05


def _continuation(family: Family, start: float, stop: float, guess: Any, *, method: str, step: float | None,
                  min_step: float | None, max_step: float | None, max_steps: int, stability: bool, locate: bool,
                  options: SolverOptions | None, parameter_name: str,
                  callback: Callable[[BranchPoint], None] | None) -> Branch:
    V.choice("method", method, ["arclength", "natural"])
    start, stop = V.finite("start", start), V.finite("stop", stop)
    if start == stop:
        raise ValueError("start and stop must differ")
    span = abs(stop - start)
    step = V.positive("step", step) if step is not None else span / 20
    min_step = V.positive("min_step", min_step) if min_step is not None else span / 1e4
    max_step = V.positive("max_step", max_step) if max_step is not None else span / 4
    opts = options or SolverOptions()
    direction = 1.0 if stop > start else -1.0
    branch = Branch(parameter_name=parameter_name)

    sol0 = solve(family(start), guess, opts)
    branch.points.append(_point(start, sol0, stability))
    if callback:
        callback(branch.points[-1])

    def add(p: float, sol: RodSolution) -> None:
        branch.points.append(_point(p, sol, stability))
        if callback:
            callback(branch.points[-1])
        _detect(branch, family, opts, locate, stability)

    # first step: natural (from a symmetric start, along the branch the perturbation selects)
    h = min(step, max_step)
    starts = _break_symmetry(family, start, stop, sol0)
    sol1 = None
    while sol1 is None:
        p1 = start + direction * min(h, span)
        results, origins = [], []
        for cand in starts:
            try:
                results.append(solve(family(p1), cand, opts))
                origins.append(cand)
            except ConvergenceError as exc:
                last_exc = exc
        if results:
            # prefer a stable continuation of the symmetric start, then the lowest energy
            rank = [((not r.check_stability()["stable"]) if stability and len(results) > 1 else False,
                     r.energies_pN_nm["total"]) for r in results]
            k = min(range(len(results)), key=lambda j: rank[j])
            sol1 = results[k]
            if len(starts) > 1 or starts[0] is not sol0:
                sol0 = origins[k]   # the member the first step really started from (others may have failed)
                branch.points[0] = _point(start, sol0, stability)
            break
        h /= 2
        if h < min_step:
            branch.completed, branch.message = False, f"first step failed: {last_exc}"
            return branch
    p_prev, sol_prev = start, sol0
    add(p1, sol1)
    p_cur, sol_cur = p1, sol1
    weight = 1.0
    if method == "arclength":
        # steps are given in p; convert to the arclength of the first step (state changes dominate it)
        dZ1 = sol1.scaled_state - _on_mesh(sol0, sol1.scaled_mesh)
        rho = math.sqrt(weight * float(np.mean(dZ1 * dZ1)) + (p1 - start) ** 2) / abs(p1 - start)
        h, min_step, max_step = h * rho, min_step * rho, max_step * rho
    for _ in range(max_steps):
        if (p_cur - stop) * direction >= -1e-12 * (1 + abs(stop)):
            break
        s = sol_cur.scaled_mesh
        Z1 = sol_cur.scaled_state
        Z0 = _on_mesh(sol_prev, s)
        dZ, dp = Z1 - Z0, p_cur - p_prev
        norm = math.sqrt(weight * float(np.mean(dZ * dZ)) + dp * dp)
        tZ, tp = dZ / norm, dp / norm
        accepted = False
        jumps = 0
        while not accepted:
            if method == "natural":
                pn = p_cur + direction * h
                if (pn - stop) * direction > 0:
                    pn = stop
                frac = (pn - p_cur) / dp if dp != 0 else 0.0
                Zg = Z1 + frac * dZ
                Zg[3:7] /= np.linalg.norm(Zg[3:7], axis=0)
                g = RodSolution.from_scaled(family(pn), Discretisation(family(pn), s), Zg, {})
                try:
                    new = solve(family(pn), g, opts)
                    # a corrector that moves the *shape* (positions / L and quaternions) much further from the
                    # predictor than the predictor moved from the last point has jumped to another equilibrium
                    # (an overshooting secant): refuse it and halve the step, as for a failed solve. Forces and
                    # moments are left out: under a steeply growing load (the Debye length) they legitimately
                    # outrun the secant while the shape follows it.
                    Zn = _on_mesh(new, s)
                    pred = math.sqrt(float(np.mean((Zg[:7] - Z1[:7]) ** 2)))
                    corr = math.sqrt(float(np.mean((Zn[:7] - Zg[:7]) ** 2)))
                    accepted = corr <= JUMP_RATIO * pred + JUMP_FLOOR
                    if not accepted:
                        jumps += 1
                except ConvergenceError:
                    pass
            else:
                Zp = Z1 + h * tZ
                pp = p_cur + h * tp
                try:
                    disc = Discretisation(family(pp), s)
                    res = newton(disc, Zp, opts, family=family, p0=pp, arclength=(tZ, tp, Zp, pp, weight))
                    pn = float(res.stats["p"])
                    d_new = Discretisation(family(pn), s)
                    err = estimate_error(d_new, res.Y)
                    new = RodSolution.from_scaled(family(pn), d_new, res.Y,
                                                  {"newton_iterations": res.iterations, "mesh_nodes": d_new.M,
                                                   "residual_history": res.residual_history})
                    if err.max() > opts.tol or len(s) > 4 * opts.min_nodes and err.max() < 1e-3 * opts.tol:
                        new = solve(family(pn), new, opts)   # re-mesh at fixed p
                    accepted = True
                except ConvergenceError:
                    pass
            if not accepted:
                h /= 2
                if h < min_step:
                    branch.completed = False
                    branch.message = (f"step size fell below min_step at p = {p_cur:.6g}"
                                      + (f" ({jumps} corrector(s) jumped to another equilibrium)" if jumps else ""))
                    return branch
        iters = new.diagnostics.get("newton_iterations", 3)
        h = min(max_step, h * (1.4 if iters <= 3 else 1.0 if iters <= 6 else 0.6))
        # do not overshoot the end by much: land on stop with a natural corrector
        if method == "arclength" and (pn - stop) * direction > 0 and (p_cur - stop) * direction < 0:
            guess_stop = new if abs(pn - stop) < abs(p_cur - stop) else sol_cur
            try:
                new, pn = solve(family(stop), guess_stop, opts), stop
            except ConvergenceError:
                pass
        p_prev, sol_prev = p_cur, sol_cur
        p_cur, sol_cur = pn, new
        add(pn, new)
    else:
        branch.completed = False
        branch.message = f"max_steps = {max_steps} reached at p = {p_cur:.6g}"
    return branch


def _is_turn(pts: list[BranchPoint], j: int) -> bool:
    """True if the parameter turns back at point j (j-1, j, j+1 exist)."""
    if j < 1 or j + 1 >= len(pts):
        return False
    return (pts[j].parameter - pts[j - 1].parameter) * (pts[j + 1].parameter - pts[j].parameter) < 0


def _detect(branch: Branch, family: Family, opts: SolverOptions, locate: bool, stability: bool,
            final: bool = False) -> None:
    """Record folds at the newest triple; decide on a bifurcation one point later (when both triples that
    share the interval are known), or for the last interval when ``final``."""
    pts = branch.points
    if len(pts) >= 3 and not final and _is_turn(pts, len(pts) - 2):
        sig = [0.0]
        for a, b in ((pts[-3], pts[-2]), (pts[-2], pts[-1])):
            sig.append(sig[-1] + math.hypot(b.parameter - a.parameter, b.solution.energy_kT - a.solution.energy_kT))
        c = np.polyfit(sig, [pts[-3].parameter, pts[-2].parameter, pts[-1].parameter], 2)
        p_fold = float(c[2] - c[1] ** 2 / (4 * c[0])) if c[0] != 0 else pts[-2].parameter
        branch.events.append(BranchEvent("fold", p_fold if locate else pts[-2].parameter, len(pts) - 3,
                                         locate, pts[-2].solution, {"between": (len(pts) - 3, len(pts) - 1)}))
    if not stability:
        return
    i = len(pts) - 2 if final else len(pts) - 3   # the interval (i, i+1) to decide on
    if i < 0:
        return
    a, b = pts[i], pts[i + 1]
    if a.lowest_eigenvalue is None or b.lowest_eigenvalue is None:
        return
    if _is_turn(pts, i) or _is_turn(pts, i + 1):
        return  # a fold exchanges stability: not a bifurcation
    if abs(b.lowest_eigenvalue) < 1e-8:
        # landed on the critical point itself: report it there; the next sign change is skipped
        branch.events.append(BranchEvent("bifurcation", b.parameter, i + 1, True, b.solution,
                                         {"lowest_eigenvalue": (b.lowest_eigenvalue,), "stable_before": a.stable}))
        return
    if abs(a.lowest_eigenvalue) < 1e-8:
        return
    if a.lowest_eigenvalue * b.lowest_eigenvalue < 0:
        if locate:
            p_b, sol_b, ok = _locate_bifurcation(family, a, b, opts)
        else:
            p_b = a.parameter - a.lowest_eigenvalue * (b.parameter - a.parameter) / (b.lowest_eigenvalue - a.lowest_eigenvalue)
            sol_b, ok = None, False
        branch.events.append(BranchEvent("bifurcation", float(p_b), i, ok, sol_b,
                                         {"lowest_eigenvalue": (a.lowest_eigenvalue, b.lowest_eigenvalue),
                                          "stable_before": a.stable}))
