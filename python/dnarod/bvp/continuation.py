"""Continuation of equilibria in a scalar parameter: natural and pseudo-arclength, folds, bifurcations.

The driver :func:`continuation` follows a branch of solutions of a parametrised problem from ``start`` to
``stop`` with an adaptive step, re-meshes between steps, reports the stability of every point, and marks

* ``fold``: the parameter turns back along the branch (pseudo-arclength only), located by a parabola through
  the three points around the turn (in the arclength of parameter and energy);
* ``bifurcation``: the lowest eigenvalue of the constrained second variation changes sign where the branch
  does not fold, located by secant iteration on that eigenvalue.

It sees the problem only through :class:`ContinuationProblem`: solve at a parameter from a guess, the
discretisation at a parameter on a mesh, a solution object from a state, the state and energy of a solution,
its stability. The solution objects are the problem's own (they carry a ``diagnostics`` dict).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod._blas import single_threaded_blas
from dnarod.bvp.discretisation import Discretisation
from dnarod.bvp.newton import newton
from dnarod.bvp.options import ConvergenceError, SolverOptions

__all__ = ["ContinuationProblem", "Branch", "BranchPoint", "BranchEvent", "continuation", "JUMP_RATIO",
           "JUMP_FLOOR"]

Array = NDArray[np.float64]


class ContinuationProblem(ABC):
    """A one-parameter family of boundary-value problems as the continuation driver sees it.

    Solutions are opaque objects of the problem's own type with a ``diagnostics`` dict (the driver records
    ``parameter`` there and reads ``newton_iterations``).
    """

    shape: slice = slice(None)
    """Components of the state that describe the shape, compared by the jump test of natural continuation
    (components that may legitimately outrun the secant, e.g. forces under a steeply growing load, left out)."""

    @abstractmethod
    def solve(self, p: float, guess: Any, options: SolverOptions) -> Any:
        """The solution at ``p`` from ``guess`` (with mesh adaptation); raises ConvergenceError."""

    @abstractmethod
    def discretise(self, p: float, s: Array) -> Discretisation:
        """The problem at ``p`` on the mesh ``s``."""

    @abstractmethod
    def from_state(self, p: float, disc: Discretisation, Y: Array, diagnostics: dict[str, Any]) -> Any:
        """A solution object of the dimensionless state Y on ``disc`` (no solve)."""

    @abstractmethod
    def state(self, solution: Any) -> tuple[Array, Array]:
        """Mesh (M,) and dimensionless state (n, M) of a solution."""

    @abstractmethod
    def on_mesh(self, solution: Any, s: Array) -> Array:
        """The solution's state interpolated onto the mesh ``s`` (normalised)."""

    @abstractmethod
    def stability(self, solution: Any) -> dict[str, Any]:
        """Stability (``stable``, ``lowest_eigenvalue``) computed now and stored with the solution."""

    @abstractmethod
    def check_stability(self, solution: Any) -> dict[str, Any]:
        """Stability of a solution, computed once."""

    @abstractmethod
    def energy(self, solution: Any) -> float:
        """Energy in the units of the fold location (the arclength in parameter and energy)."""

    @abstractmethod
    def ranking_energy(self, solution: Any) -> float:
        """Energy by which candidate first steps are ranked (lowest first)."""

    def symmetric_starts(self, p0: float, p1: float, solution: Any) -> list[Any]:
        """Candidate starts of the first step p0 -> p1 (members of a symmetric family), best first."""
        return [solution]

    def new_branch(self, parameter_name: str) -> "Branch":
        """An empty branch (a problem may return a subclass with its own reports)."""
        return Branch(parameter_name=parameter_name)


# --- branch -----------------------------------------------------------------------------------------
@dataclass
class BranchPoint:
    """A point of a branch: parameter, solution and (when computed) its stability."""

    parameter: float
    solution: Any
    stable: bool | None = None
    lowest_eigenvalue: float | None = None


@dataclass
class BranchEvent:
    """A fold or bifurcation between points ``index`` and ``index + 1`` at ``parameter`` (located value)."""

    kind: str
    parameter: float
    index: int
    located: bool
    solution: Any = None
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
    def solutions(self) -> list[Any]:
        return [pt.solution for pt in self.points]

    @property
    def last(self) -> Any:
        return self.points[-1].solution

    def events_of(self, kind: str) -> list[BranchEvent]:
        return [e for e in self.events if e.kind == kind]


# --- driver -----------------------------------------------------------------------------------------
def _point(prob: ContinuationProblem, p: float, sol: Any, with_stability: bool) -> BranchPoint:
    sol.diagnostics["parameter"] = p
    if with_stability:
        st = prob.stability(sol)
        return BranchPoint(p, sol, st["stable"], st["lowest_eigenvalue"])
    return BranchPoint(p, sol)


def _locate_bifurcation(prob: ContinuationProblem, a: BranchPoint, b: BranchPoint, opts: SolverOptions,
                        max_iter: int = 14) -> tuple[float, Any, bool]:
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
            sol = prob.solve(pc, guess, opts)
        except ConvergenceError:
            return pc, None, True
        fc = prob.stability(sol)["lowest_eigenvalue"]
        if fc * fb < 0:
            pa, fa, sa = pb, fb, sb
            side = 0
        else:
            if side == 1:
                fa *= 0.5
            side = 1
        pb, fb, sb = pc, fc, sol
    return pb, sb, True


def continuation(prob: ContinuationProblem, start: float, stop: float, guess: Any = None, *,
                 method: str = "arclength", step: float | None = None, min_step: float | None = None,
                 max_step: float | None = None, max_steps: int = 400, stability: bool = True,
                 locate: bool = True, options: SolverOptions | None = None, parameter_name: str = "p",
                 callback: Callable[[BranchPoint], None] | None = None) -> Branch:
    """Follow the solutions of ``prob`` from ``p = start`` to ``p = stop``.

    Parameters
    ----------
    prob : ContinuationProblem
        The parametrised problem.
    start, stop : float
        Parameter range; the branch starts at ``start`` and ends at the first point reaching ``stop``
        (pseudo-arclength may travel through folds on the way).
    guess : optional
        Initial guess for the problem at ``start`` (whatever ``prob.solve`` accepts).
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
        branch = _continuation(prob, start, stop, guess, method=method, step=step, min_step=min_step,
                               max_step=max_step, max_steps=max_steps, stability=stability, locate=locate,
                               options=options, parameter_name=parameter_name, callback=callback)
        if len(branch.points) >= 2:
            _detect(branch, prob, options or SolverOptions(), locate, stability, final=True)
    branch.events.sort(key=lambda e: e.index)
    return branch


JUMP_RATIO = 2.0
"""Natural continuation refuses a step whose corrector moved the shape (RMS of the components
:attr:`ContinuationProblem.shape`: for the rod, positions / L and quaternions) more than this times the predicted change plus ``JUMP_FLOOR``:
the sign of a jump to another branch. Measured: smooth steps of the Debye-length continuation correct the
shape by <= 0.01 (predicted 1e-4 on the first, convex step); the jump of tests/test_rod_electrostatics.py
by 0.56 against a predicted 0.035."""
JUMP_FLOOR = 0.05


def _continuation(prob: ContinuationProblem, start: float, stop: float, guess: Any, *, method: str,
                  step: float | None, min_step: float | None, max_step: float | None, max_steps: int,
                  stability: bool, locate: bool, options: SolverOptions | None, parameter_name: str,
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
    branch = prob.new_branch(parameter_name)
    nshape = prob.shape

    sol0 = prob.solve(start, guess, opts)
    branch.points.append(_point(prob, start, sol0, stability))
    if callback:
        callback(branch.points[-1])

    def add(p: float, sol: Any) -> None:
        branch.points.append(_point(prob, p, sol, stability))
        if callback:
            callback(branch.points[-1])
        _detect(branch, prob, opts, locate, stability)

    # first step: natural (from a symmetric start, along the branch the perturbation selects)
    h = min(step, max_step)
    starts = prob.symmetric_starts(start, stop, sol0)
    sol1 = None
    while sol1 is None:
        p1 = start + direction * min(h, span)
        results, origins = [], []
        for cand in starts:
            try:
                results.append(prob.solve(p1, cand, opts))
                origins.append(cand)
            except ConvergenceError as exc:
                last_exc = exc
        if results:
            # prefer a stable continuation of the symmetric start, then the lowest energy
            rank = [((not prob.check_stability(r)["stable"]) if stability and len(results) > 1 else False,
                     prob.ranking_energy(r)) for r in results]
            k = min(range(len(results)), key=lambda j: rank[j])
            sol1 = results[k]
            if len(starts) > 1 or starts[0] is not sol0:
                sol0 = origins[k]   # the member the first step really started from (others may have failed)
                branch.points[0] = _point(prob, start, sol0, stability)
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
        s1, Z1 = prob.state(sol1)
        dZ1 = Z1 - prob.on_mesh(sol0, s1)
        rho = math.sqrt(weight * float(np.mean(dZ1 * dZ1)) + (p1 - start) ** 2) / abs(p1 - start)
        h, min_step, max_step = h * rho, min_step * rho, max_step * rho
    for _ in range(max_steps):
        if (p_cur - stop) * direction >= -1e-12 * (1 + abs(stop)):
            break
        s, Z1 = prob.state(sol_cur)
        Z0 = prob.on_mesh(sol_prev, s)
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
                dg = prob.discretise(pn, s)
                Zg = dg.normalise(Z1 + frac * dZ)
                g = prob.from_state(pn, dg, Zg, {})
                try:
                    new = prob.solve(pn, g, opts)
                    # a corrector that moves the *shape* much further from the predictor than the predictor
                    # moved from the last point has jumped to another equilibrium (an overshooting secant):
                    # refuse it and halve the step, as for a failed solve
                    Zn = prob.on_mesh(new, s)
                    pred = math.sqrt(float(np.mean((Zg[nshape] - Z1[nshape]) ** 2)))
                    corr = math.sqrt(float(np.mean((Zn[nshape] - Zg[nshape]) ** 2)))
                    accepted = corr <= JUMP_RATIO * pred + JUMP_FLOOR
                    if not accepted:
                        jumps += 1
                except ConvergenceError:
                    pass
            else:
                Zp = Z1 + h * tZ
                pp = p_cur + h * tp
                try:
                    disc = prob.discretise(pp, s)
                    res = newton(disc, Zp, opts, discretise_at=lambda q: prob.discretise(q, s), p0=pp,
                                 arclength=(tZ, tp, Zp, pp, weight))
                    pn = float(res.stats["p"])
                    d_new = prob.discretise(pn, s)
                    err = d_new.estimate_error(res.Y)
                    new = prob.from_state(pn, d_new, res.Y, {"newton_iterations": res.iterations,
                                                             "mesh_nodes": d_new.M,
                                                             "residual_history": res.residual_history})
                    if err.max() > opts.tol or len(s) > 4 * opts.min_nodes and err.max() < 1e-3 * opts.tol:
                        new = prob.solve(pn, new, opts)   # re-mesh at fixed p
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
                new, pn = prob.solve(stop, guess_stop, opts), stop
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


def _detect(branch: Branch, prob: ContinuationProblem, opts: SolverOptions, locate: bool, stability: bool,
            final: bool = False) -> None:
    """Record folds at the newest triple; decide on a bifurcation one point later (when both triples that
    share the interval are known), or for the last interval when ``final``."""
    pts = branch.points
    if len(pts) >= 3 and not final and _is_turn(pts, len(pts) - 2):
        sig = [0.0]
        for a, b in ((pts[-3], pts[-2]), (pts[-2], pts[-1])):
            sig.append(sig[-1] + math.hypot(b.parameter - a.parameter, prob.energy(b.solution) - prob.energy(a.solution)))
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
            p_b, sol_b, ok = _locate_bifurcation(prob, a, b, opts)
        else:
            p_b = a.parameter - a.lowest_eigenvalue * (b.parameter - a.parameter) / (b.lowest_eigenvalue - a.lowest_eigenvalue)
            sol_b, ok = None, False
        branch.events.append(BranchEvent("bifurcation", float(p_b), i, ok, sol_b,
                                         {"lowest_eigenvalue": (a.lowest_eigenvalue, b.lowest_eigenvalue),
                                          "stable_before": a.stable}))
