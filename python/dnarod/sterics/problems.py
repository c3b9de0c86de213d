"""Rod problems with steric contact: the load on a problem (beside another load), the stiffness continuation
towards the hard limit, and the contact report of a solution."""

from __future__ import annotations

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
                       options: SolverOptions | None = None, *, max_substeps: int = 24, **kw: Any) -> list[RodSolution]:
    """Solve with the steric load continued in its stiffness towards the hard limit.

    ``problem`` carries a steric load (:func:`with_sterics`) or gets one from ``kw``. Each stiffness (pN/nm^4,
    increasing) starts from the previous solution; where Newton fails, the step in log k is halved (the
    geometric mean of the last converged stiffness and the target is solved first), at most ``max_substeps``
    times in all. The first stiffness is reached the same way from k_1 / 100 when it fails from ``guess``.
    Returns the solutions at the requested stiffnesses (the last is the reported one; the sequence shows the
    convergence); each solution's ``diagnostics['stiffness_substeps']`` lists the intermediate stiffnesses.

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
    for k in ks:
        target, steps = k, []
        while True:
            try:
                guess = solve(with_sterics(problem, st.with_stiffness(target)), guess, options)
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


def contact_report(solution: RodSolution) -> dict[str, Any]:
    """``d_min_nm``, ``contacts`` (``s1_nm``, ``s2_nm``, ``force_pN``...), ``protein_clearance_nm`` (obstacles;
    None without), ``contact_energy_kT``, ``penetration_nm`` (largest overlap with the rod itself or an
    obstacle), ``within_tolerance`` (penetration <= :data:`CONTACT_TOLERANCE_NM`; at k = 1e6 pN/nm^4 it holds
    for contact forces up to ~40 pN) and the ``sterics`` record; None/empty without sterics."""
    st = sterics_of(solution.problem) if solution.problem is not None else None
    if st is None:
        return {"d_min_nm": None, "contacts": [], "protein_clearance_nm": None, "contact_energy_kT": 0.0,
                "penetration_nm": None, "within_tolerance": None, "sterics": None}
    s, r = solution.s_nm, solution.r_nm
    d, cl = st.min_distance_nm(s, r), st.obstacle_clearance_nm(s, r)
    pen = max(0.0, st.diameter_nm - d if np.isfinite(d) else 0.0, -cl if cl is not None else 0.0)
    return {"d_min_nm": d, "contacts": st.contacts(s, r), "protein_clearance_nm": cl,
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
