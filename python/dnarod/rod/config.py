"""Rod problems from a configuration table (the TOML of ``dnarod rod solve``): model, start, schedule.

:func:`build_model` turns the [model] table into a :class:`~dnarod.rod.model.RodModel`; :func:`run_config`
solves the exact ring, then runs the [[continuation]] schedule (move the end to the [bc] clamps, twist it,
change model parameters) and returns the last solution with its report. A distributed load that needs
more than this room (the electrostatics) is passed in as a :class:`LoadStage` by the caller. The
``[sterics]`` table is read by the caller too (:func:`dnarod.sterics.config.sterics_from_table`), as a last
stage after the schedule.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dnarod.bvp.options import SolverOptions
from dnarod.geometry import quat_from_matrix
from dnarod.rod.config_schema import validate_config
from dnarod.rod.continuation import Family, continuation, model_parameter, move_end, twist_end
from dnarod.rod.exact import ring_state
from dnarod.rod.model import RodModel, bending_mean, split_bending_rigidity
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem, ring_problem
from dnarod.rod.solution import RodSolution
from dnarod.rod.solver import solve
from dnarod.rod.stability import stability
from dnarod.units import DEFAULT_TEMPERATURE_K, DNA_PERSISTENCE_LENGTH_NM, DNA_TWIST_PERSISTENCE_LENGTH_NM, kT_pN_nm

__all__ = ["LoadStage", "LOAD_STAGE", "build_model", "frame_from_table", "run_config"]

LOAD_STAGE = "electrostatics"
"""The schedule's name of the stage that switches a :class:`LoadStage` on."""


@dataclass(frozen=True)
class LoadStage:
    """A distributed load switched on by continuation in a parameter from 0 (off) to 1 (the target).

    Attributes
    ----------
    family : callable
        ``problem -> (p -> RodProblem)``: the family that switches the load on from the current problem.
    method : str
        Continuation method of the stage unless the stage says otherwise ("natural": the Debye fraction of
        the electrostatic load is a monotonic, fold-free parameter).
    steps : int
        Steps of the stage unless the stage says otherwise.
    """

    family: Callable[[RodProblem], Family]
    method: str = "natural"
    steps: int = 4


def frame_from_table(tab: dict[str, Any], prefix: str) -> np.ndarray:
    """A frame quaternion (w, x, y, z) from ``<prefix>_q = [w, x, y, z]`` or ``<prefix>_d1`` and ``<prefix>_d3``
    (lab vectors; d1 is made orthogonal to d3)."""
    if f"{prefix}_q" in tab:
        return np.asarray(tab[f"{prefix}_q"], dtype=float)
    if f"{prefix}_d1" in tab and f"{prefix}_d3" in tab:
        d1 = np.asarray(tab[f"{prefix}_d1"], dtype=float)
        d3 = np.asarray(tab[f"{prefix}_d3"], dtype=float)
        d3 = d3 / np.linalg.norm(d3)
        d1 = d1 - np.dot(d1, d3) * d3
        if np.linalg.norm(d1) < 1e-12:
            raise ValueError(f"{prefix}_d1 must not be parallel to {prefix}_d3")
        d1 /= np.linalg.norm(d1)
        return quat_from_matrix(np.stack([d1, np.cross(d3, d1), d3], axis=1))
    raise ValueError(f"[bc] needs {prefix}_q = [w, x, y, z] or {prefix}_d1 and {prefix}_d3")


def build_model(tab: dict[str, Any]) -> RodModel:
    """RodModel from the [model] table of a config (see docs/rod_cli.md).

    ``anisotropy`` (A1/A2) is split by :func:`dnarod.rod.model.split_bending_rigidity` at the fixed ``mean``
    (default "harmonic") equal to A = kT ``persistence_length_nm``.
    """
    known = {"length_nm", "temperature_K", "persistence_length_nm", "twist_persistence_length_nm", "A_over_C",
             "anisotropy", "A1_pN_nm2", "A2_pN_nm2", "C_pN_nm2", "kappa1_0_per_nm", "kappa2_0_per_nm",
             "omega_0_per_nm", "mean"}
    bad = set(tab) - known
    if bad:
        raise ValueError(f"unknown [model] keys {sorted(bad)}; valid: {sorted(known)}")
    if "length_nm" not in tab:
        raise ValueError("[model] needs length_nm")
    T = float(tab.get("temperature_K", DEFAULT_TEMPERATURE_K))
    kT = kT_pN_nm(T)
    A = kT * float(tab.get("persistence_length_nm", DNA_PERSISTENCE_LENGTH_NM))
    C = kT * float(tab.get("twist_persistence_length_nm", DNA_TWIST_PERSISTENCE_LENGTH_NM))
    if "A_over_C" in tab:
        C = A / float(tab["A_over_C"])
    A1, A2 = split_bending_rigidity(A, float(tab.get("anisotropy", 1.0)), tab.get("mean", "harmonic"))

    def prof(key: str, default: float) -> Any:
        v = tab.get(key, default)
        if isinstance(v, dict):
            return (np.asarray(v["s_nm"], dtype=float), np.asarray(v["values"], dtype=float))
        return float(v)

    return RodModel(length_nm=float(tab["length_nm"]), A1=prof("A1_pN_nm2", A1), A2=prof("A2_pN_nm2", A2),
                    C=prof("C_pN_nm2", C), kappa1_0=prof("kappa1_0_per_nm", 0.0),
                    kappa2_0=prof("kappa2_0_per_nm", 0.0), omega_0=prof("omega_0_per_nm", 0.0), temperature_K=T)


def run_config(cfg: dict[str, Any], progress: Callable[[int, str], None] | None = None,
               load: LoadStage | None = None) -> tuple[RodSolution, dict[str, Any]]:
    """Run a rod config: initial state, then the continuation schedule. Returns (solution, report).

    Parameters
    ----------
    cfg : dict
        The parsed TOML (tables [model], [initial], [bc], [[continuation]], [solver]; see docs/rod_cli.md).
    progress : callable, optional
        Called with (stage index, parameter name) after each stage.
    load : LoadStage, optional
        A distributed load (the electrostatics of ``dnarod rod solve``, built above this room) switched on by
        continuation from 0 to 1: at the stage ``parameter = "electrostatics"`` of the schedule, or after the
        last stage when the schedule has none (on a closed ring too).

    Returns
    -------
    (RodSolution, dict)
        The last solution (its stability computed) and the report: ``stages`` (parameter, range, points,
        folds, Newton iterations), ``newton_iterations`` (total) and ``bending_split`` (the [model] mean).
    """
    validate_config(cfg)
    model = build_model(cfg.get("model", {}))
    mean = cfg.get("model", {}).get("mean", "harmonic")
    opts = SolverOptions(**cfg.get("solver", {}))
    init = cfg.get("initial", {"type": "ring"})
    kind = init.get("type", "ring")
    if kind == "ring":
        tw = float(init.get("twist_turns", 0.0))
        # the exact ring needs a uniform isotropic rod without intrinsic curvature: start there and let the
        # schedule bring in the anisotropy ("anisotropy") and the curvature ("intrinsic_curvature_scale", 0 -> 1);
        # the ring's rigidity is the [model] mean of A1 and A2, which an anisotropy stage then keeps
        s_tab = np.linspace(0.0, model.length_nm, 65)
        Bt = model.rigidities(s_tab)
        Abar = float(np.mean(bending_mean(Bt[0], Bt[1], mean)))
        iso = model.replace(A1=Abar, A2=Abar, C=float(np.mean(Bt[2])), kappa1_0=0.0, kappa2_0=0.0,
                            omega_0=float(np.mean(model.intrinsic_strains(s_tab)[2])))
        problem = ring_problem(iso, tw)
        sol = solve(problem, lambda s: ring_state(iso, tw, s), opts)
    else:
        # a straight rod between clamps at distance L is singular (its tension is undetermined and any
        # approach of the ends buckles it): the exact ring is the only start offered
        raise ValueError(f"[initial] type must be 'ring', got {kind!r}")
    report: dict[str, Any] = {"stages": [], "newton_iterations": sol.diagnostics.get("newton_iterations", 0),
                              "bending_split": mean}
    schedule = list(cfg.get("continuation", []))
    if load is not None and not any(st.get("parameter") == LOAD_STAGE for st in schedule):
        schedule.append({"parameter": LOAD_STAGE})
    for k, stage in enumerate(schedule):
        par = stage.get("parameter")
        method = stage.get("method", "arclength")
        steps = int(stage.get("steps", 10))
        prob = sol.problem
        if par == LOAD_STAGE:
            if load is None:
                raise ValueError("an electrostatics stage needs [electrostatics] ionic_strength_mM "
                                 "(or --ionic-strength-mM)")
            method = stage.get("method", load.method)
            steps = int(stage.get("steps", load.steps))
            fam, a, b = load.family(prob), 0.0, 1.0
        elif par == "move_end":
            bc = cfg.get("bc")
            if bc is None:
                raise ValueError("a move_end stage needs a [bc] table with the target boundary conditions")
            start = ClampedEnd(bc.get("start_r_nm", prob.bc.start.r_nm.tolist()),
                               frame_from_table(bc, "start") if ("start_q" in bc or "start_d1" in bc) else prob.bc.start.q)
            target = BoundaryConditions(start, ClampedEnd(bc["end_r_nm"], frame_from_table(bc, "end")))
            fam, a, b = move_end(prob, target), 0.0, 1.0
        elif par == "twist_end":
            fam, a, b = twist_end(prob), 0.0, float(stage.get("turns", 1.0))
        else:
            fam = model_parameter(prob, par, mean=mean)
            cur = {"A_over_C": lambda: 0.5 * (float(prob.model.A1) + float(prob.model.A2)) / float(prob.model.C),
                   "anisotropy": lambda: float(prob.model.A1) / float(prob.model.A2),
                   "intrinsic_curvature_scale": lambda: 0.0}.get(par, lambda: float(getattr(prob.model, par)))
            a, b = float(stage.get("from", cur())), float(stage["to"])
            if par == "intrinsic_curvature_scale":
                # scale the configured model's intrinsic curvature by p (0: the ring's straight reference)
                fam = model_parameter(prob.with_model(kappa1_0=model.kappa1_0, kappa2_0=model.kappa2_0), par)
        if a == b:
            continue
        try:
            br = continuation(fam, a, b, sol, method=method, step=abs(b - a) / steps, stability=False, options=opts)
        except ValueError as exc:
            # the family refused a parameter value the continuation stepped to (e.g. a pseudo-arclength
            # predictor past a fold into anisotropy < 0): say which stage and what it was asked to do
            raise ValueError(f"continuation stage {k} ({par} from {a:g} to {b:g}, {method}, {steps} steps) left the "
                             f"valid range of {par}: {exc}; the branch turns back before {b:g} (a fold): try "
                             "method = \"natural\", more steps or a nearer target") from None
        if not br.completed:
            raise RuntimeError(f"continuation stage {k} ({par} from {a:g} to {b:g}) stopped: {br.message}")
        sol = br.last
        its = sum(int(pt.solution.diagnostics.get("newton_iterations") or 0) for pt in br.points[1:])
        report["newton_iterations"] += its
        report["stages"].append({"parameter": par, "from": a, "to": b, "points": len(br.points),
                                 "folds": [e.parameter for e in br.events_of("fold")],
                                 "newton_iterations": its})
        if progress:
            progress(k, par)
    stability(sol)
    return sol, report
