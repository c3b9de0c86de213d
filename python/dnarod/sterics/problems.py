"""Rod problems with steric contact: the load on a problem (beside another load), the stiffness continuation
towards the hard limit, and the contact report of a solution."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod.bvp.options import ConvergenceError, SolverOptions
from dnarod.rod.problem import RodProblem
from dnarod.rod.solution import RodSolution
from dnarod.rod.solver import solve
from dnarod.sterics.contact import StericForce, steric_force

__all__ = ["CONTACT_TOLERANCE_NM", "CombinedLoad", "load_energies_kT", "with_sterics", "sterics_of", "solve_with_sterics", "contact_report",
           "DEFAULT_STIFFNESS_SEQUENCE"]

Array = NDArray[np.float64]

DEFAULT_STIFFNESS_SEQUENCE = tuple(float(10 ** (x / 2)) for x in range(2, 13))
"""Penalty stiffnesses (pN/nm^4) of the continuation towards the hard limit: 1e1 to 1e6 in half decades (no
step of the U + CAP loop fails at this ratio; penetration 0.011 nm at the end, docs/sterics.md)."""

CONTACT_TOLERANCE_NM = 0.02
"""Penetration (nm) allowed to a solution at the last stiffness of :data:`DEFAULT_STIFFNESS_SEQUENCE`: every reported
solution with sterics on has d_min >= D - this (measured 0.011 nm for the U + CAP loop's 7-pN contact)."""


@dataclass(eq=False)
class CombinedLoad:
    """The sum of external loads (e.g. electrostatics + sterics): force, Jacobian, low-rank factors, energy."""

    parts: tuple[Any, ...]
    name: str = "combined"
    electrostatic: bool = False

    def __call__(self, s_nm: Array, r_nm: Array) -> Array:
        return sum(np.asarray(p(s_nm, r_nm), dtype=float) for p in self.parts)

    def energy(self, s_nm: Array, r_nm: Array) -> float:
        return float(sum(p.energy(s_nm, r_nm) for p in self.parts if getattr(p, "energy", None) is not None))

    @property
    def jacobian(self):
        if any(getattr(p, "jacobian", None) is None for p in self.parts):
            return None   # the solver differences the whole load
        return lambda s, r: sum(np.asarray(p.jacobian(s, r), dtype=float) for p in self.parts)

    @property
    def rotation_invariant(self) -> bool:
        """True when every part is (the ring's axial gauge is kept, :mod:`dnarod.rod.discretisation`)."""
        return all(getattr(p, "rotation_invariant", False) for p in self.parts)

    @property
    def jacobian_factors(self):
        fs = [getattr(p, "jacobian_factors", None) for p in self.parts]
        if any(f is None for f in fs):
            return None

        def factors(s: Array, r: Array) -> tuple[Array, Array]:
            M = len(s)
            LR = [f(s, r) for f in fs]
            Lf = np.concatenate([np.asarray(a, dtype=float).reshape(M, 3, -1) for a, _ in LR], axis=2)
            Rf = np.concatenate([np.asarray(b, dtype=float).reshape(-1, M, 3) for _, b in LR], axis=0)
            return Lf, Rf

        return factors


def sterics_of(problem: RodProblem) -> StericForce | None:
    """The steric load of a problem's model (alone or inside a :class:`CombinedLoad`), or None."""
    ef = problem.model.external_force
    for p in (ef.parts if isinstance(ef, CombinedLoad) else (ef,)):
        if isinstance(p, StericForce):
            return p
    return None


def with_sterics(problem: RodProblem, load: StericForce | None = None, **kw: Any) -> RodProblem:
    """A copy of ``problem`` with a steric load (``load``, or :func:`steric_force` of ``kw``).

    A previous steric load is replaced; another load (electrostatics) is kept beside it in a
    :class:`CombinedLoad`. A closed ring gets the periodic contact grid and exclusion.
    """
    if load is None:
        if problem.closed:
            kw = {**kw, "period_nm": problem.model.length_nm}
        load = steric_force(**kw)
    elif problem.closed and load.period_nm is None:
        raise ValueError("a closed ring needs the periodic steric load: period_nm = model.length_nm")
    ef = problem.model.external_force
    others = [p for p in (ef.parts if isinstance(ef, CombinedLoad) else (ef,))
              if p is not None and not isinstance(p, StericForce)]
    new = load if not others else CombinedLoad(tuple(others) + (load,))
    if others and any(getattr(p, "electrostatic", False) for p in others):
        new.name = "+".join(getattr(p, "name", type(p).__name__) for p in new.parts)
    out = problem.with_model(external_force=new)
    out.meta = {**problem.meta, "sterics": load.record()}
    return out


def solve_with_sterics(problem: RodProblem, guess: Any = None, stiffnesses: Sequence[float] = DEFAULT_STIFFNESS_SEQUENCE,
                       options: SolverOptions | None = None, *, max_substeps: int = 24,
                       intermediate_newton_tol: float | None = None, **kw: Any) -> list[RodSolution]:
    """Solve with the steric load continued in its stiffness towards the hard limit.

    ``problem`` carries a steric load (:func:`with_sterics`) or gets one from ``kw``. Each stiffness (pN/nm^4,
    increasing) starts from the previous solution; where Newton fails, the step in log k is halved (the
    geometric mean of the last converged stiffness and the target is solved first), at most ``max_substeps``
    times in all. The first stiffness is reached the same way from k_1 / 100 when it fails from ``guess``.
    Returns the solutions at the requested stiffnesses (the last is the reported one; the sequence shows the
    convergence); each solution's ``diagnostics['stiffness_substeps']`` lists the intermediate stiffnesses.

    Cost: a guess that touches nothing is first solved at the last stiffness alone; if that solution touches
    nothing either, it is the solution at every stiffness (the penalty is exactly zero) and is returned for
    each (``diagnostics['stiffness_shortcut']``). With contact, each step starts from the last solution
    extrapolated along the stiffness path (:data:`CONTACT_EXPONENT`), and the steps before the last are solved
    to ``intermediate_newton_tol`` (default :data:`INTERMEDIATE_NEWTON_TOL`; 0: the caller's options for every
    step) on a fixed mesh: they only carry the path, and the returned sequence's intermediate members are
    accurate to that tolerance.

    Raises
    ------
    ConvergenceError
        When the halving runs out of ``max_substeps``.
    """
    st = sterics_of(problem)
    if st is None:
        problem = with_sterics(problem, **kw)
        st = sterics_of(problem)
    elif kw:
        raise ValueError(f"problem already carries a steric load; unexpected keywords {sorted(kw)}")
    ks = [float(k) for k in stiffnesses]
    if not ks or any(not k > 0 for k in ks) or any(b <= a for a, b in zip(ks, ks[1:])):
        raise ValueError(f"stiffnesses must be positive and increasing (pN/nm^4), got {list(stiffnesses)!r}")
    out: list[RodSolution] = []
    k_done, budget = ks[0] / 100.0, int(max_substeps)
    if isinstance(guess, RodSolution) and len(ks) > 1 and not st.touching(guess.s_nm, guess.r_nm):
        # no contact at the guess: try the last stiffness directly; where the rod stays apart the penalty is
        # exactly zero, so every stiffness of the sequence has this same solution
        try:
            sol = solve(with_sterics(problem, st.with_stiffness(ks[-1])), guess, options)
        except ConvergenceError:
            sol = None
        if sol is not None and not sterics_of(sol.problem).touching(sol.s_nm, sol.r_nm):
            sol.diagnostics["stiffness_substeps"] = []
            sol.diagnostics["stiffness_shortcut"] = True
            return [sol] * len(ks)
    hist: list[tuple[float, RodSolution]] = []      # converged (stiffness, solution) pairs: the predictor's data
    base = options or SolverOptions()
    # the steps on the way only carry the path: Newton to INTERMEDIATE_NEWTON_TOL on the mesh they start from
    # (the last stiffness is solved with the caller's tolerances and mesh adaptation)
    tol_i = INTERMEDIATE_NEWTON_TOL if intermediate_newton_tol is None else float(intermediate_newton_tol)
    inter = base.updated(newton_tol=max(base.newton_tol, tol_i), adapt=False) if tol_i > 0 else base
    for k in ks:
        target, steps = k, []
        while True:
            try:
                start = _predicted(hist[-2], hist[-1], target) if len(hist) >= 2 else guess
                last = target == ks[-1] or not isinstance(start, RodSolution)
                guess = solve(with_sterics(problem, st.with_stiffness(target)), start, base if last else inter)
                hist.append((target, guess))
            except ConvergenceError:
                if budget <= 0:
                    raise
                budget -= 1
                target = float(np.sqrt(k_done * target))
                continue
            k_done = target
            if target == k:
                break
            steps.append(target)
            target = k
        guess.diagnostics["stiffness_substeps"] = steps
        out.append(guess)
    return out


INTERMEDIATE_NEWTON_TOL = 1e-7
"""Newton tolerance (scaled residual) of the stiffness steps before the last (:func:`solve_with_sterics`)."""

CONTACT_EXPONENT = 0.4
"""Penetration ~ k^(-p) of a contact (measured 0.40 +- 0.1, docs/sterics.md): the predictor's exponent."""


def _predicted(prev: tuple[float, RodSolution], cur: tuple[float, RodSolution], k: float) -> RodSolution:
    """The guess at stiffness k: the last solution, extrapolated along the stiffness path when the last two
    share a mesh. The contact's shape changes like its penetration, ~ k^(-p), so the step from k_1 to k is the
    last step scaled by (k^-p - k_1^-p) / (k_1^-p - k_0^-p); Newton then needs fewer iterations."""
    k1, s1 = cur
    if s1.scaled_mesh is None or prev[1].scaled_mesh is None or \
            prev[1].scaled_mesh.shape != s1.scaled_mesh.shape or not np.array_equal(prev[1].scaled_mesh, s1.scaled_mesh) \
            or prev[1].problem.model.length_nm != s1.problem.model.length_nm:
        return s1
    k0, s0 = prev
    p = CONTACT_EXPONENT
    a = (k ** -p - k1 ** -p) / (k1 ** -p - k0 ** -p)
    if not np.isfinite(a) or not 0 < a < 2:
        return s1
    out = copy.copy(s1)
    out.scaled_state = s1.scaled_state + a * (s1.scaled_state - s0.scaled_state)
    return out


def contact_report(solution: RodSolution) -> dict[str, Any]:
    """``d_min_nm``, ``contacts`` (``s1_nm``, ``s2_nm``, ``force_pN``...), ``protein_clearance_nm`` (obstacles;
    None without), ``contact_energy_kT``, ``penetration_nm`` (largest overlap with the rod itself or an
    obstacle), ``attached_clearance_nm`` (gaps of bodies carried by the rod, by label: ``rod`` and one per
    partner cloud; None without), ``cap_clearance_nm`` (the smallest of the body labelled CAP), ``within_tolerance`` (penetration <= :data:`CONTACT_TOLERANCE_NM`; at k = 1e6 pN/nm^4 it holds
    for contact forces up to ~40 pN) and the ``sterics`` record; None/empty without sterics."""
    st = sterics_of(solution.problem) if solution.problem is not None else None
    if st is None:
        return {"d_min_nm": None, "contacts": [], "protein_clearance_nm": None, "attached_clearance_nm": None,
                "cap_clearance_nm": None, "contact_energy_kT": 0.0,
                "penetration_nm": None, "within_tolerance": None, "sterics": None}
    s, r = solution.s_nm, solution.r_nm
    d, cl = st.min_distance_nm(s, r), st.obstacle_clearance_nm(s, r)
    pen = max(0.0, st.diameter_nm - d if np.isfinite(d) else 0.0, -cl if cl is not None else 0.0)
    att = st.attached_clearances_nm(s, r)
    return {"d_min_nm": d, "contacts": st.contacts(s, r), "protein_clearance_nm": cl,
            "attached_clearance_nm": att or None,
            "cap_clearance_nm": min(att["CAP"].values()) if "CAP" in att else None,
            "contact_energy_kT": st.energy(s, r) / solution.kT, "penetration_nm": pen,
            "within_tolerance": bool(pen <= CONTACT_TOLERANCE_NM), "sterics": st.record()}


def load_energies_kT(solution: RodSolution) -> dict[str, float]:
    """The external load's energy split (kT): ``electrostatic`` (parts flagged ``electrostatic``), ``contact``
    (the steric penalty) and ``other``, for a load alone or combined."""
    ef = solution.problem.model.external_force if solution.problem is not None else None
    out = {"electrostatic": 0.0, "contact": 0.0, "other": 0.0}
    for p in (ef.parts if isinstance(ef, CombinedLoad) else (ef,)):
        if p is None or getattr(p, "energy", None) is None:
            continue
        key = "contact" if isinstance(p, StericForce) else "electrostatic" if getattr(p, "electrostatic", False) else "other"
        out[key] += float(p.energy(solution.s_nm, solution.r_nm)) / solution.kT
    return out
