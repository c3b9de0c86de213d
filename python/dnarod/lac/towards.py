"""Targeted search for lac loops pointing towards the repressor (seed paper, section 3(iii)).

The paper finds such loops higher in energy and sterically excluded. With the LacA ends both clamp tangents
point away from the tetramer (the loop leaves the start and enters the end from the far side), so a loop
pointing towards it must fold back past the operators. :func:`push_towards_repressor` makes such shapes by a
temporary load: a constant force, distributed as a Gaussian (width L/8) about the loop midpoint and directed
from the operators' midpoint to the tetramer centroid, grown by natural continuation until the loop's
centroid lies ``target_offset_nm`` on the protein side. The load is then removed in one Newton solve from the
pushed shape: if it lands on the starting loop, no equilibrium pointing towards the repressor lies where the
push reached (the push branch has no fold, measured up to 200 pN), and the pushed loop's elastic energy and
its overlap with the protein atoms measure what pointing towards the repressor costs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dnarod import _validate as V
from dnarod.rod import ConvergenceError, solve
from dnarod.lac.frames import OPERATOR_CENTROIDS_A, TETRAMER_CENTROID_A
from dnarod.lac.report import loop_report
from dnarod.lac.sterics import contact_report, envelope_clearance_nm
from dnarod.rod.model import DistributedForce
from dnarod.units import ANGSTROM_NM

__all__ = ["repressor_direction", "centroid_offset_nm", "push_towards_repressor"]


def repressor_direction() -> tuple[np.ndarray, np.ndarray]:
    """(operators' midpoint (nm), unit vector from it to the tetramer centroid) in the model frame."""
    mid = 0.5 * (np.asarray(OPERATOR_CENTROIDS_A["EF"]) + np.asarray(OPERATOR_CENTROIDS_A["GH"])) * ANGSTROM_NM
    v = np.asarray(TETRAMER_CENTROID_A) * ANGSTROM_NM - mid
    return mid, v / np.linalg.norm(v)


def centroid_offset_nm(solution: Any) -> float:
    """Signed distance (nm) of the loop centroid from the operators' midpoint along the repressor direction:
    negative = pointing away (the sign :func:`dnarod.lac.report.points_away` tests), positive = towards."""
    mid, n = repressor_direction()
    return float(np.dot(np.asarray(solution.r_nm).mean(axis=0) - mid, n))


def _push_load(L: float, force_pN: float, n: np.ndarray) -> DistributedForce:
    sig = L / 8.0

    def f(s: np.ndarray, r: np.ndarray) -> np.ndarray:
        w = np.exp(-0.5 * ((s - 0.5 * L) / sig) ** 2) / (np.sqrt(2 * np.pi) * sig)
        return force_pN * w[:, None] * n[None, :]

    def jac(s: np.ndarray, r: np.ndarray) -> np.ndarray:
        # a constant-direction force does not depend on the positions
        m = len(s)
        return np.zeros((m, 3, m, 3))

    load = DistributedForce(f, jac, name="push_towards_repressor")
    # zero low-rank factors: beside the steric load the solver keeps the Woodbury form instead of dense blocks
    load.jacobian_factors = lambda s, r: (np.zeros((len(s), 3, 3)), np.zeros((3, len(s), 3)))
    return load


def _elastic_kT(sol: Any) -> float:
    e = sol.energies_kT()
    return float(e["energy_bend_kT"] + e["energy_twist_kT"])


def push_towards_repressor(solution: Any, *, target_offset_nm: float = 2.0, force_step_pN: float = 4.0,
                           max_force_pN: float = 200.0, structure_pdb: Any = None, volume_pdb: Any = None,
                           contact_stiffness: float = 1.0e4) -> dict[str, Any]:
    """Push a loop towards the repressor until its centroid passes to the protein side, then release it.

    Parameters
    ----------
    solution : RodSolution
        A lac loop without external load (e.g. from :func:`dnarod.lac.solve_loop`).
    target_offset_nm : float
        Centroid offset (nm, > 0, see :func:`centroid_offset_nm`) on the protein side at which the push stops.
    force_step_pN : float
        First natural-continuation step of the total force (pN, > 0; grown by 1.5 up to 25 pN on success,
        halved on failure).
    max_force_pN : float
        Give up above this total force (pN).
    structure_pdb : path, optional
        The LacA model file: with it the pushed loop's all-atom contacts with the protein are reported
        (:func:`dnarod.lac.sterics.contact_report`), else the envelope clearance only.
    volume_pdb : path, optional
        The LacA model as a steric obstacle (issue 15): the loop feels its own 2-nm duplex and the repressor's
        and operators' volumes (:func:`dnarod.lac.volume.repressor_volume`) at ``contact_stiffness``
        (pN/nm^4) while it is pushed and released, so the push meets the protein instead of passing through it;
        rows gain ``protein_clearance_nm`` and ``contact_force_pN`` (the obstacles' total force on the loop).

    Returns
    -------
    dict
        ``rows`` (force pN, elastic energy kT, centroid offset nm along the push; with ``structure_pdb`` also
        ``body_to_protein_A``, the loop body's closest heavy atom to the protein), ``first_protein_contact``
        (the first row whose body comes within 3 A of a protein atom, or None), ``start_offset_nm``,
        ``start_energy_kT``, ``reached`` (bool), ``pushed`` (force, energy, energy increase, offset, minimal
        self-distance, contacts) and ``released`` (energy, link, centroid offset, largest distance to the starting
        loop in nm, ``returns_to_start`` and ``newton_from_force_pN``: the pushed loop the load was removed from
        in one Newton solve, None if it was removed by continuation down the same forces), ``pushed_solution`` and ``released_solution`` (RodSolution).
    """
    tgt = V.positive("target_offset_nm", target_offset_nm, "nm")
    h = V.positive("force_step_pN", force_step_pN, "pN")
    fmax = V.positive("max_force_pN", max_force_pN, "pN")
    if solution.problem.model.external_force is not None:
        raise ValueError("solution must be a loop without external load (external_force is set)")
    pr = solution.problem
    L = pr.model.length_nm
    _, n = repressor_direction()
    steric = None
    if volume_pdb is not None:
        from dnarod.lac.volume import repressor_volume
        from dnarod.sterics import contact_report as steric_report, steric_force, with_sterics

        steric = steric_force(stiffness=V.positive("contact_stiffness", contact_stiffness, "pN/nm^4"),
                              obstacles=repressor_volume(volume_pdb))
        pr = with_sterics(pr, steric)

    def loaded(F: float) -> Any:
        """The loop's problem with the push F (pN) beside the steric load, if any."""
        if F <= 0:
            return pr
        push = _push_load(L, F, n)
        return pr.with_model(external_force=push) if steric is None else with_sterics(
            solution.problem.with_model(external_force=push), steric)

    if steric is not None:
        solution = solve(pr, solution)

    def row(F: float, s: Any) -> dict[str, Any]:
        r = {"force_pN": F, "energy_elastic_kT": _elastic_kT(s), "offset_nm": centroid_offset_nm(s)}
        if steric is not None:
            c = steric_report(s)
            r["protein_clearance_nm"] = c["protein_clearance_nm"]
            r["contact_force_pN"] = float(np.linalg.norm(np.sum([x["force_vector_pN"] for x in c["contacts"]
                                                                 if x.get("obstacle")] or [np.zeros(3)], axis=0)))
        if structure_pdb is not None:
            r["body_to_protein_A"] = contact_report(s, structure_pdb)["body_min_atom_distance_to_protein_A"]
        return r

    rows = [row(0.0, solution)]
    kept = [solution]
    F, sol = 0.0, solution
    while rows[-1]["offset_nm"] < tgt and F < fmax:
        try:
            nxt = solve(loaded(min(F + h, fmax)), sol)
        except ConvergenceError:
            h *= 0.5
            if h < 1e-3 * force_step_pN:
                break
            continue
        F, sol = min(F + h, fmax), nxt
        h = min(1.5 * h, 25.0)
        rows.append(row(F, sol))
        kept.append(sol)
    reached = rows[-1]["offset_nm"] >= tgt
    pushed = sol
    e0 = rows[0]["energy_elastic_kT"]
    p_info: dict[str, Any] = {"force_pN": F, "energy_elastic_kT": rows[-1]["energy_elastic_kT"],
                              "energy_increase_kT": rows[-1]["energy_elastic_kT"] - e0,
                              "offset_nm": rows[-1]["offset_nm"],
                              "envelope_clearance_nm": envelope_clearance_nm(pushed)}
    rep = loop_report(pushed, stability=False)
    p_info["min_self_distance_nm"] = rep["min_self_distance_nm"]
    p_info["link_turns"] = rep["link_turns"]
    if steric is not None:
        p_info.update({k: rows[-1][k] for k in ("protein_clearance_nm", "contact_force_pN")})
        p_info["steric_contacts"] = rep.get("contacts", [])
    if structure_pdb is not None:
        p_info["contacts"] = contact_report(pushed, structure_pdb)
    # release: the same problem without the load, by Newton from the first pushed loop whose centroid is on the
    # protein side (from the loops pushed further Newton does not converge: measured), else by continuation down
    cross = next((k for k, r in enumerate(rows) if r["offset_nm"] >= 0.0), None)
    try:
        if cross is None:
            raise ConvergenceError("the push did not reach the protein side")
        rel = solve(pr, kept[cross])
        released_from = rows[cross]["force_pN"]
    except ConvergenceError:
        rel = pushed
        for r in reversed(rows[:-1]):
            rel = solve(loaded(r["force_pN"]), rel)
        released_from = None
    s = np.linspace(0.0, L, 200)
    dr = float(np.max(np.linalg.norm(rel.at(s)[0] - solution.at(s)[0], axis=1)))
    r_rep = loop_report(rel)
    released = {"energy_elastic_kT": r_rep["energy_elastic_kT"], "link_turns": r_rep["link_turns"],
                "offset_nm": centroid_offset_nm(rel), "max_distance_to_start_nm": dr, "stable": r_rep["stable"],
                "returns_to_start": dr < 0.01, "newton_from_force_pN": released_from}
    contact = next((r for r in rows if r.get("body_to_protein_A", np.inf) < 3.0), None)
    return {"rows": rows, "first_protein_contact": contact, "start_offset_nm": rows[0]["offset_nm"], "start_energy_kT": e0, "reached": bool(reached),
            "target_offset_nm": tgt, "pushed": p_info, "released": released, "pushed_solution": pushed,
            "released_solution": rel}
