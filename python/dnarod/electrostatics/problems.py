"""The electrostatic load on rod problems: attaching it, salt continuation families, saved records, reading.

:func:`with_electrostatics` puts the load of :mod:`dnarod.electrostatics.load` on a
:class:`~dnarod.rod.problem.RodProblem` (periodic on a closed ring) and stores its JSON record in the problem's
``meta``, which :meth:`RodSolution.save_hdf5` writes; :func:`load_from_parameters` rebuilds the load from that
record and :func:`read_solution` reads a saved solution with its load. :func:`ionic_strength_family` is the
continuation family in the salt (from lambda_D = 0, or in the ionic strength itself).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.electrostatics.debye_huckel import DebyeHuckel
from dnarod.electrostatics.load import rod_electrostatic_force
from dnarod.rod.problem import RodProblem
from dnarod.rod.solution import RodSolution

__all__ = ["IONIC_STRENGTH_PARAMETERS", "with_electrostatics", "load_from_parameters", "read_solution",
           "electrostatic_energy_kT", "ionic_strength_family"]

Array = NDArray[np.float64]

IONIC_STRENGTH_PARAMETERS = ("ionic_strength_mM", "debye_fraction")
"""Continuation parameters of :func:`ionic_strength_family`."""


def _check_ends(problem: RodProblem) -> None:
    if not problem.closed and problem.bc.end is not None and \
            np.linalg.norm(problem.bc.end.r_nm - problem.bc.start.r_nm) < 1e-9:
        raise ValueError("electrostatics needs the ends apart or a closed ring (closed=True): both ends are at "
                         f"{problem.bc.start.r_nm.tolist()} nm but the problem is open")


def _ring_period(problem: RodProblem, kw: dict) -> dict:
    """``kw`` with the period of a closed ring (the exclusion and the charge grid wrap across s = 0 = L)."""
    if problem.closed:
        return {**kw, "period_nm": problem.model.length_nm}
    return kw


def with_electrostatics(problem: RodProblem, dh: DebyeHuckel | None, **kw: Any) -> RodProblem:
    """A copy of ``problem`` whose model carries the electrostatic load (``kw``: :func:`rod_electrostatic_force`).

    ``dh=None`` gives the lambda_D = 0 limit (an electrostatic load that vanishes identically). Any previous
    external force is replaced. A closed ring (``problem.closed``) gets the periodic exclusion and charge grid.
    """
    _check_ends(problem)
    if dh is not None and abs(dh.temperature_K - problem.model.temperature_K) > 1e-9:
        raise ValueError(f"dh.temperature_K = {dh.temperature_K:g} K differs from the rod model's "
                         f"temperature_K = {problem.model.temperature_K:g} K")
    ef = rod_electrostatic_force(dh, **_ring_period(problem, kw))
    ef.temperature_K = problem.model.temperature_K
    out = problem.with_model(external_force=ef)
    # JSON-ready record (saved in the HDF5 parameters_json, from which read_solution rebuilds the load)
    out.meta = {**problem.meta, "electrostatics": ef.record()}
    return out


def load_from_parameters(problem: RodProblem, rec: dict | None, s_nm: Array | None = None) -> RodProblem:
    """``problem`` with the electrostatic load described by a saved record (``parameters()['electrostatics']``).

    The inverse of the record :func:`with_electrostatics` stores: the screening, charge model, cutoff, exclusion,
    charge grid, fixed charges and (as the table of its sampled values, interpolated linearly) the charge
    profile. ``rec=None`` returns ``problem`` unchanged.
    """
    if not rec:
        return problem
    keys = ("ionic_strength_mM", "temperature_K", "charge_model", "cutoff_debye", "exclude_nm")
    missing = [k for k in keys if k not in rec]
    if missing:
        raise ValueError(f"electrostatics record lacks {missing}")
    dh = DebyeHuckel(float(rec["ionic_strength_mM"]), float(rec["temperature_K"]), rec["charge_model"],
                     rec.get("charge_e_per_nm"), float(rec["cutoff_debye"]), float(rec["exclude_nm"]))
    # records written before the charge grid existed had the charges at the nodes
    kw: dict[str, Any] = {"charge_spacing_nm": rec.get("charge_spacing_nm")}
    if rec.get("sources_nm") is not None:
        kw["sources_nm"] = np.asarray(rec["sources_nm"], dtype=float).reshape(-1, 3)
        kw["source_charges_e"] = np.asarray(rec["source_charges_e"], dtype=float)
    elif rec.get("fixed_charges"):
        raise ValueError(f"the record counts {rec['fixed_charges']} fixed charges but does not store them")
    tab = rec.get("charge_profile_table")
    if tab is not None:
        ts, tv = np.asarray(tab["s_nm"], dtype=float), np.asarray(tab["values"], dtype=float)
        kw["charge_profile"] = lambda s: np.interp(s, ts, tv)
    elif rec.get("charge_profile") is not None:
        raise ValueError(f"charge profile {rec['charge_profile']} was not stored as a table")
    return with_electrostatics(problem, dh, **kw)


def electrostatic_energy_kT(solution: Any, dh: DebyeHuckel, **kw: Any) -> float:
    """Electrostatic energy (kT) of a solved rod's centreline under ``dh`` (same discretised functional).

    Works for any solution (with or without electrostatics in its model): it evaluates U on the solution's
    nodes (periodically for a closed ring). ``kw``: as :func:`rod_electrostatic_force`.
    """
    prob = getattr(solution, "problem", None)
    if prob is not None:
        kw = _ring_period(prob, kw)
    ef = rod_electrostatic_force(dh, **kw)
    return ef.energy_forces_kT(np.asarray(solution.s_nm, dtype=float), np.asarray(solution.r_nm, dtype=float))[0]


def _dh_with_debye_length(dh: DebyeHuckel, lam_nm: float) -> DebyeHuckel:
    """``dh`` with the ionic strength that gives Debye length ``lam_nm`` (I proportional to 1/lambda^2)."""
    lam_t = dh.debye_length_nm
    if math.isinf(lam_t):
        raise ValueError("debye_fraction continuation needs a finite target Debye length (ionic_strength_mM > 0)")
    return dataclasses.replace(dh, ionic_strength_mM=dh.ionic_strength_mM * (lam_t / lam_nm) ** 2)


def ionic_strength_family(problem: RodProblem, dh_template: DebyeHuckel, parameter: str = "debye_fraction",
                          **kw: Any) -> Callable[[float], RodProblem]:
    """A continuation family (``p -> RodProblem``) in the salt, for :func:`dnarod.rod.continuation.continuation`.

    Parameters
    ----------
    problem : RodProblem
        A rod problem, open or a closed ring (its external force is replaced).
    dh_template : DebyeHuckel
        Charge model, temperature, cutoff and exclusion; for ``"debye_fraction"`` also the target ionic strength.
    parameter : {"debye_fraction", "ionic_strength_mM"}
        ``"debye_fraction"``: p = lambda_D / lambda_D(target) in [0, 1] (p = 0: infinite ionic strength, no
        interaction, the plain elastic problem; p = 1: the target). The Debye length grows linearly with p
        and the ionic strength is I_target / p^2; a salt-dependent charge (``"stigter"``) is held at its target
        value for p < 1. ``"ionic_strength_mM"``: p is the ionic strength (mM, > 0), the charge follows it.
    kw
        Passed to :func:`rod_electrostatic_force` (charge profile, fixed charges, threads).
    """
    V.choice("parameter", parameter, IONIC_STRENGTH_PARAMETERS)
    _check_ends(problem)
    frozen = dh_template
    if parameter == "debye_fraction" and dh_template.charge_model == "stigter":
        # Stigter's charge grows like exp(kappa a) at high salt, so that nu^2 exp(-b kappa) would not vanish as
        # lambda_D -> 0 (b = 2a): along this homotopy the charge is held at its target value, and the path
        # still starts from no interaction and ends at the physical point (p = 1 uses the template itself)
        frozen = dataclasses.replace(dh_template, charge_model="user", charge_e_per_nm=dh_template.line_charge)

    def fam(p: float) -> RodProblem:
        p = float(p)
        if parameter == "ionic_strength_mM":
            dh = dataclasses.replace(dh_template, ionic_strength_mM=V.positive("ionic_strength_mM", p, "mM"))
        else:
            V.nonnegative("debye_fraction", p)
            dh = None if p == 0.0 else (dh_template if p == 1.0 else
                                        _dh_with_debye_length(frozen, p * dh_template.debye_length_nm))
        return with_electrostatics(problem, dh, **kw)

    return fam


def read_solution(path: str | Path) -> RodSolution:
    """Read a rod solution saved by :meth:`RodSolution.save_hdf5`, with its electrostatic load rebuilt.

    The file's ``parameters_json['electrostatics']`` record (written by :func:`with_electrostatics`) gives the
    screening, charge model, charge grid, fixed charges and the sampled charge profile
    (:func:`load_from_parameters`), so the solution can be re-solved or continued under the same load.
    A solution saved without electrostatics is returned as read.
    """
    # the rod room sits below electrostatics: its reader keeps the load's record, the load is rebuilt here
    sol = RodSolution.load_hdf5(path)
    rec = sol.load_parameters
    if rec and sol.problem is not None and sol.problem.model.external_force is None:
        sol.problem = load_from_parameters(sol.problem, rec)
    return sol
