"""One iteration of the seed paper's outlook: the rod's loads on the protein, a short MD, re-fit, re-solve.

Steps (docs/md.md)
------------------
1. The clamped complex (protein + bound DNA, no loop; :func:`dnarod.md.join.clamped_complex`) carries the rod's
   end loads as constant forces on the terminal pairs (:mod:`dnarod.md.loads`); no base-pair restraints (the
   operators must be free to move). It is minimised and then run for ``ps`` of Langevin dynamics.
2. Rigid-body motion is removed: the final structure is superposed on the initial one by the protein's CA atoms
   (all heavy atoms when there is no protein). The rod's loads sum to zero force and zero moment (the rod is in
   equilibrium), so the drift is thermal only.
3. The pairs' frames are re-fitted (Olson 2001, :func:`dnarod.md.join.pair_frames`); each rod end moves with
   the rigid motion of its bound segment (least squares over its pairs; or of its terminal pair alone):
   ``r -> dR (r - o) + o'``, frame ``-> dR frame``, so the ideal B-DNA extension between a terminal pair and
   the clamp point (the lac ``extend`` convention) moves with it.
4. The rod is re-solved (:func:`dnarod.rod.solver.solve`, the old solution as the guess) and the report says how
   far the end frames (A, deg), the loop energy (kT) and the end loads (pN, pN nm) moved.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np

from dnarod.geometry import quat_from_matrix, quat_to_matrix, superpose
from dnarod.md.join import clamped_complex, pair_frames
from dnarod.md.system import build_system, relax, require_openmm, short_md
from dnarod.rod.problem import BoundaryConditions, ClampedEnd
from dnarod.rod.solver import solve
from dnarod.units import ANGSTROM_NM

__all__ = ["moved_ends", "outlook_iteration"]


def _records_at(topology: Any, pos_A: np.ndarray) -> list[tuple]:
    return [(a.residue.chain.id, a.residue.name, int(a.residue.id), a.name, pos_A[a.index],
             a.element.symbol if a.element is not None else a.name[0]) for a in topology.atoms()]


def moved_ends(bc: BoundaryConditions, R_before: np.ndarray, o_before_A: np.ndarray, R_after: np.ndarray,
               o_after_A: np.ndarray) -> tuple[BoundaryConditions, list[dict[str, Any]]]:
    """Clamped ends moved with the rigid motions of their terminal base pairs.

    Parameters
    ----------
    bc : BoundaryConditions
        The rod's ends (nm), start then end.
    R_before, R_after : (2, 3, 3) arrays
        Frames of the start's and the end's terminal pairs before and after.
    o_before_A, o_after_A : (2, 3) arrays
        Their origins, Angstrom.

    Returns
    -------
    (BoundaryConditions, list of dict)
        The moved ends (``r -> dR (r - o) + o'``, frame ``-> dR frame``, ``dR = R' R^T``) and per end
        ``shift_A`` (pair origin), ``rotation_deg`` (angle of dR), ``clamp_shift_A``.
    """
    out, rep = [], []
    for k, end in enumerate((bc.start, bc.end)):
        dR = R_after[k] @ R_before[k].T
        r_new = (dR @ (end.r_nm / ANGSTROM_NM - o_before_A[k]) + o_after_A[k]) * ANGSTROM_NM
        out.append(ClampedEnd(r_new, quat_from_matrix(dR @ quat_to_matrix(end.q))))
        ang = math.degrees(math.acos(float(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
        rep.append({"shift_A": float(np.linalg.norm(o_after_A[k] - o_before_A[k])), "rotation_deg": ang,
                    "clamp_shift_A": float(np.linalg.norm(r_new - end.r_nm) / ANGSTROM_NM)})
    return BoundaryConditions(out[0], out[1]), rep


def outlook_iteration(solution: Any, protein: str | os.PathLike[str], *, ps: float = 1.0, seed: int = 1,
                      threads: int | None = None, solvent: str = "vacuum", cutoff_nm: float | None = 1.0,
                      temperature_K: float = 298.15, max_iterations: int = 0, frames: str = "segment",
                      loads: Any = None) -> dict[str, Any]:
    """Loads on the protein -> short MD -> re-fitted end frames -> re-solved rod; how far everything moved.

    Parameters
    ----------
    solution : RodSolution
        The loop (nm, in the structure's frame), with its problem (re-solved with moved ends).
    protein : path
        Structure with the two bound duplexes the rod ends extend (as for :func:`dnarod.md.join.join_loop`).
    ps : float
        Length of the loaded Langevin run, ps.
    seed, threads, solvent, cutoff_nm, temperature_K, max_iterations :
        As :func:`dnarod.md.system.short_md` / :func:`dnarod.md.system.relax`.
    frames : {"segment", "terminal"}
        How an end's motion is measured: the rigid motion of its whole bound segment (least squares on every
        pair's origin and the points 5 A along d1 and d2; default, robust to the wobble of one pair) or of
        the terminal pair alone.
    loads : dnarod.md.thermal.EndLoads, optional
        The loads of the loaded run (default the solution's zero-temperature ones); thermal means sum to zero
        force and moment only within their errors. The re-solved rod is the BVP's either way.

    Returns
    -------
    dict
        ``ends``: per rod end the move of its terminal pair after the rigid-body fit (``shift_A``,
        ``rotation_deg``) and of the clamp (``clamp_shift_A``); ``energy_kT`` (``before``, ``after``,
        ``change``); ``end_forces_pN`` / ``end_torques_pN_nm`` (``before``, ``after``, and the norms of the
        changes ``force_change_pN``, ``torque_change_pN_nm``); ``md`` (steps, time, temperature);
        ``fit_rmsd_A`` (rigid-body fit); ``atoms``; ``solution`` (the re-solved RodSolution, not JSON).
    """
    require_openmm()
    from dnarod import _validate as V

    V.choice("frames", frames, ["segment", "terminal"])
    t0 = time.perf_counter()
    cl = clamped_complex(protein, solution)
    if loads is not None:
        from dnarod.md.thermal import with_loads

        cl = with_loads(cl, loads)
    built = build_system(cl, solvent=solvent, restraint_k=0.0, loads=True, cutoff_nm=cutoff_nm)
    relaxed = relax(cl, built=built, threads=threads, max_iterations=max_iterations)
    md = short_md(cl, relaxed, ps, temperature_K=temperature_K, seed=seed, threads=threads)
    top = built["topology"]
    pos0 = relaxed["positions_nm"] / ANGSTROM_NM  # the minimised start, Angstrom
    pos1 = md["positions_nm"] / ANGSTROM_NM
    ca = [a.index for a in top.atoms() if a.name == "CA" and not a.residue.name.startswith("D")]
    if len(ca) < 3:
        ca = [a.index for a in top.atoms() if a.element is not None and a.element.symbol != "H"]
    Rf, tf = superpose(pos1[ca], pos0[ca])
    pos1 = pos1 @ Rf.T + tf
    fit_rmsd = float(np.sqrt(np.mean(np.sum((pos1[ca] - pos0[ca]) ** 2, axis=1))))
    pairs = [cl.pairs[c["pair"]] for c in cl.clamps]
    rec0, rec1 = _records_at(top, pos0), _records_at(top, pos1)
    Ra, oa = pair_frames(rec0, pairs)
    Rb, ob = pair_frames(rec1, pairs)
    _, term = moved_ends(solution.problem.bc, Ra, oa, Rb, ob)
    if frames == "segment":  # the rigid motion of each whole bound segment, applied to its terminal pair
        for k, c in enumerate(cl.clamps):
            seg = [p for p in cl.pairs if p["part"] == cl.pairs[c["pair"]]["part"]]
            Sa, sa = pair_frames(rec0, seg)
            Sb, sb = pair_frames(rec1, seg)
            G, t = superpose(np.concatenate([sa, sa + 5.0 * Sa[:, :, 0], sa + 5.0 * Sa[:, :, 1]]),
                           np.concatenate([sb, sb + 5.0 * Sb[:, :, 0], sb + 5.0 * Sb[:, :, 1]]))
            Rb[k], ob[k] = G @ Ra[k], G @ oa[k] + t
    new_bc, ends = moved_ends(solution.problem.bc, Ra, oa, Rb, ob)
    for e, p, tm in zip(ends, pairs, term):
        e["pair"] = p["label"]
        e["terminal_pair"] = tm  # the terminal pair's own move (includes its thermal wobble)
    problem = solution.problem.replace(bc=new_bc)
    new = solve(problem, solution)
    F0, F1 = solution.end_forces_pN(), new.end_forces_pN()
    T0, T1 = solution.end_torques_pN_nm(), new.end_torques_pN_nm()
    return {"ends": ends, "frames": frames, "loads_source": "bvp" if loads is None else loads.source, "fit_rmsd_A": fit_rmsd, "atoms": int(built["system"].getNumParticles()),
            "energy_kT": {"before": float(solution.energy_kT), "after": float(new.energy_kT),
                          "change": float(new.energy_kT - solution.energy_kT)},
            "end_forces_pN": {"before": F0.tolist(), "after": F1.tolist(),
                              "force_change_pN": np.linalg.norm(F1 - F0, axis=1).tolist()},
            "end_torques_pN_nm": {"before": T0.tolist(), "after": T1.tolist(),
                                  "torque_change_pN_nm": np.linalg.norm(T1 - T0, axis=1).tolist()},
            "md": {k: v for k, v in md.items() if k not in ("after", "positions_nm")},
            "minimise": {"iterations": relaxed["iterations"], "minimise_s": relaxed["minimise_s"]},
            "elapsed_s": time.perf_counter() - t0, "solution": new}
