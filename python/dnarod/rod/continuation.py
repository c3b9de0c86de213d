"""Continuation of rod equilibria: the families of the paper's pipeline and the rod side of the driver.

A *family* is a function ``p -> RodProblem``; helpers build the usual ones (twist or move an end, change a
model parameter, anything through a setter). :func:`continuation` follows the branch with the generic
driver of :mod:`dnarod.bvp.continuation` (natural or pseudo-arclength, folds, bifurcations), seeing the
family through :class:`RodFamily`: rod solves, rod solutions, their energies and stability, and the
symmetry breaking at a symmetric start (a closed isotropic ring, coaxial clamps).

The paper's pipeline (section 3) is: the exact ring (:func:`dnarod.rod.ring_problem`), :func:`move_end` to
the target positions and frames, :func:`twist_end` by whole turns to select the linking number, then
:func:`model_parameter` (A/C, anisotropy) and a custom family for the Debye length.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dnarod import _validate as V
from dnarod.bvp.continuation import Branch, BranchEvent, BranchPoint, ContinuationProblem
from dnarod.bvp.continuation import continuation as follow
from dnarod.bvp.linalg import left_null_vector
from dnarod.bvp.options import SolverOptions
from dnarod.geometry import quat_from_axis_angle, quat_mul, quat_rotate, quat_to_matrix
from dnarod.io import write_hdf5
from dnarod.rod.discretisation import RodDiscretisation
from dnarod.rod.model import bending_mean, split_bending_rigidity
from dnarod.rod.problem import BoundaryConditions, RodProblem, ring_problem
from dnarod.rod.solution import RodSolution
from dnarod.rod.solver import solve
from dnarod.rod.stability import stability as rod_stability

__all__ = ["switch_branch", "RodBranch", "RodFamily", "Branch", "BranchPoint", "BranchEvent", "continuation",
           "twist_end", "rotate_end", "move_end", "model_parameter", "family_from_setter", "ring_twist",
           "ring_twist_scan", "MAX_RING_TWIST_STEP_TURNS"]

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


def model_parameter(problem: RodProblem, name: str, mean: str = "harmonic") -> Family:
    """Change one model parameter: a RodModel field (``C``, ``A1``, ``length_nm``...) or a derived one.

    Derived names: ``"A_over_C"`` (C = (A1 + A2) / 2 / p), ``"anisotropy"`` (A1/A2 = p at the fixed current
    ``mean`` of A1 and A2, split by :func:`dnarod.rod.model.split_bending_rigidity` with the package's one
    default, "harmonic"; pass ``mean="arithmetic"`` to hold (A1 + A2)/2 instead), ``"intrinsic_curvature_scale"``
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
        Akeep = bending_mean(float(m.A1), float(m.A2), mean)   # the mean the anisotropy family holds fixed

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
    disc = RodDiscretisation(solution.problem, solution.scaled_mesh)
    guess = RodSolution.from_scaled(solution.problem, disc, Z, {})
    return solve(problem, guess, options)



# --- branch -----------------------------------------------------------------------------------------
class RodBranch(Branch):
    """A branch of rod equilibria: energies in kT, a JSON summary and the HDF5 file of all points."""

    @property
    def energies_kT(self) -> np.ndarray:
        return np.array([pt.solution.energy_kT for pt in self.points])

    def save_hdf5(self, path: Any, command: str = "") -> Any:
        """All points in one file: group ``branch`` (attributes ``parameter_name``, ``events_json``) and
        datasets ``parameters``, ``energies_kT``; ``branch/point_NNN`` with the datasets of docs/rod_solution_format.md plus ``parameter``."""
        groups: dict[str, dict[str, Any]] = {"branch": {
            "parameter_name": self.parameter_name, "completed": bool(self.completed), "message": self.message,
            "parameters": self.parameters, "energies_kT": self.energies_kT,
            "events_json": json.dumps([{"kind": e.kind, "parameter": e.parameter, "index": e.index,
                                        "located": e.located} for e in self.events])}}
        for k, pt in enumerate(self.points):
            g = dict(pt.solution.datasets())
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



# --- the family as the driver sees it ----------------------------------------------------------------
@dataclass
class RodFamily(ContinuationProblem):
    """A family ``p -> RodProblem`` as a :class:`dnarod.bvp.continuation.ContinuationProblem`."""

    family: Family
    shape = slice(0, 7)   # positions / L and quaternions: forces and moments may outrun the secant

    def solve(self, p: float, guess: Any, options: SolverOptions) -> RodSolution:
        return solve(self.family(p), guess, options)

    def discretise(self, p: float, s: np.ndarray) -> RodDiscretisation:
        return RodDiscretisation(self.family(p), s)

    def from_state(self, p: float, disc: RodDiscretisation, Y: np.ndarray, diagnostics: dict[str, Any]) -> RodSolution:
        return RodSolution.from_scaled(self.family(p), disc, Y, diagnostics)

    def state(self, solution: RodSolution) -> tuple[np.ndarray, np.ndarray]:
        return solution.scaled_mesh, solution.scaled_state

    def on_mesh(self, solution: RodSolution, s: np.ndarray) -> np.ndarray:
        disc = solution.discretisation()
        return disc.normalise(disc.interpolant(solution.scaled_state)(s))

    def stability(self, solution: RodSolution) -> dict[str, Any]:
        return rod_stability(solution)

    def check_stability(self, solution: RodSolution) -> dict[str, Any]:
        return solution.check_stability()

    def energy(self, solution: RodSolution) -> float:
        return solution.energy_kT

    def ranking_energy(self, solution: RodSolution) -> float:
        return solution.energies_pN_nm["total"]

    def symmetric_starts(self, p0: float, p1: float, solution: RodSolution) -> list[RodSolution]:
        return _break_symmetry(self.family, p0, p1, solution)

    def new_branch(self, parameter_name: str) -> RodBranch:
        return RodBranch(parameter_name=parameter_name)


def _rotate_on_orbit(disc: RodDiscretisation, Y: np.ndarray, phi: float) -> np.ndarray:
    """Move a symmetric-ring state along its family: turn by ``phi`` about the clamp axis, sections back."""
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
    s = sol0.scaled_mesh
    d0 = RodDiscretisation(family(p0), s)
    if not d0.is_symmetric_ring():
        return [sol0]
    dp = 1e-6 * (p1 - p0) / abs(p1 - p0)
    d1 = RodDiscretisation(family(p0 + dp), s)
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
                 callback: Callable[[BranchPoint], None] | None = None) -> RodBranch:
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
    method, step, min_step, max_step, max_steps, stability, locate, options, parameter_name, callback
        As for the generic :func:`dnarod.bvp.continuation.continuation` (pseudo-arclength or natural steps,
        step bounds, stability and event location, solver options, progress callback).

    Returns
    -------
    RodBranch
        Points (parameter, solution, stability), events (folds, bifurcations), ``completed`` and ``message``.
    """
    br = follow(RodFamily(family), start, stop, guess, method=method, step=step, min_step=min_step,
                max_step=max_step, max_steps=max_steps, stability=stability, locate=locate, options=options,
                parameter_name=parameter_name, callback=callback)
    if not br.completed and br.points:
        p_last = float(br.points[-1].parameter)
        lo, hi = min(start, stop), max(start, stop)
        if not lo - 1e-12 * (1 + abs(lo)) <= p_last <= hi + 1e-12 * (1 + abs(hi)):
            # pseudo-arclength went round a fold and away: say that, not only where it stopped
            br.message = (f"the branch turned away from the target {stop:g}: it reached {parameter_name} = "
                          f"{p_last:.4g}, outside {start:g} .. {stop:g} (a fold: no equilibrium on this branch "
                          f"reaches {stop:g}); {br.message}")
    return br


MAX_RING_TWIST_STEP_TURNS = 0.25
"""Largest twist step (turns) of :func:`ring_twist_scan`. The closed ring's boundary conditions see the twist
only modulo whole turns, so a natural step of a turn lands back on the untwisted ring (another linking
number): steps of at most a quarter turn keep the corrector on the branch it starts from."""
RING_LINK_TOLERANCE_TURNS = 1e-3


def ring_twist_scan(model: Any, start: float, stop: float, solution: RodSolution, steps: int,
                    options: SolverOptions | None = None) -> tuple[RodBranch, int]:
    """The closed twisted ring continued in its excess twist from ``start`` to ``stop`` (turns).

    The step is |stop - start| / ``steps``, refined to at most :data:`MAX_RING_TWIST_STEP_TURNS` (an odd
    number of steps, which keeps the grid off sqrt(3) A/C for symmetric ranges); stability is computed at
    every point and the bifurcation where it changes is located by the driver. Every point is checked to lie
    on the branch of the start: its link Tw + Wr equals the imposed twist p (another linking number is
    another branch).

    Returns
    -------
    (RodBranch, int)
        The branch and the number of steps used.

    Raises
    ------
    RuntimeError
        When a point left the branch (its link differs from p) even at the refined step.
    """
    steps = V.integer("steps", steps, 1)
    width = abs(float(stop) - float(start))
    if width == 0:
        raise ValueError("the scan needs stop != start")
    used = max(steps, math.ceil(width / MAX_RING_TWIST_STEP_TURNS - 1e-9))
    if used != steps and used % 2 == 0:
        used += 1
    br = continuation(ring_twist(model), start, stop, solution, method="natural", step=width / used,
                      options=options)
    for pt in br.points:
        lk = pt.solution.excess_twist_turns() + pt.solution.writhe_turns()
        if abs(lk - pt.parameter) > RING_LINK_TOLERANCE_TURNS * max(1.0, abs(pt.parameter)):
            raise RuntimeError(f"the twist scan left its branch at Tw = {pt.parameter:g} turns: the solution there "
                               f"has link {lk:.4g} turns, another linking number; with {used} steps of "
                               f"{width / used:.3g} turns; use more steps")
    return br, used
