"""The hand-off in one call: joined complex, optional restrained minimisation, the clamped system with the rod's
loads, files and the JSON summary (``dnarod lac build``; keys in docs/md.md)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from dnarod.io import write_json
from dnarod.md.cap import place_cap
from dnarod.md.export import write_openmm_files, write_positions_pdb
from dnarod.md.join import clamped_complex, join_loop
from dnarod.md.loads import PN_TO_KJ_MOL_NM
from dnarod.md.system import DEFAULT_RESTRAINT_K, build_system, relax, require_openmm, short_md
from dnarod.md.thermal import EndLoads, bvp_loads, with_loads

__all__ = ["applied_loads", "build_complex"]


def applied_loads(system: Any, positions_nm: Any, clamps: list[dict[str, Any]], loads: list[Any]
                  ) -> list[dict[str, Any]]:
    """Resultants read back from the System's ``CustomExternalForce`` (pN, pN nm about each clamp point)."""
    openmm = require_openmm()
    ext = next(f for f in system.getForces() if isinstance(f, openmm.CustomExternalForce))
    f = {}
    for k in range(ext.getNumParticles()):
        i, p = ext.getParticleParameters(k)
        f[i] = np.array(p) / PN_TO_KJ_MOL_NM
    x = np.asarray(positions_nm, float)
    out = []
    for c, load in zip(clamps, loads):
        ids = [int(i) for i in load.atoms]
        F = sum(f[i] for i in ids)
        T = sum(np.cross(x[i] - c["point_nm"], f[i]) for i in ids)
        out.append({"force_pN": F.tolist(), "torque_pN_nm": T.tolist(), "n_atoms": len(ids),
                    "rod_force_pN": np.asarray(c["force_pN"]).tolist(),
                    "rod_torque_pN_nm": np.asarray(c["torque_pN_nm"]).tolist(),
                    "force_rel_error": _rel(F, c["force_pN"]), "torque_rel_error": _rel(T, c["torque_pN_nm"])})
    return out


def _rel(a: Any, b: Any) -> float:
    """|a - b| / |b|; the absolute error when b = 0 (a rod end without force or torque)."""
    b = np.asarray(b, float)
    d = float(np.linalg.norm(np.asarray(a, float) - b))
    n = float(np.linalg.norm(b))
    return d / n if n > 0 else d


def _summary(state: dict[str, Any]) -> dict[str, Any]:
    o = state["o3p"]["all"]
    return {"o3p_bond_mean_A": o["mean"], "o3p_bond_min_A": o["min"], "o3p_bond_max_A": o["max"],
            "o3p_junction_A": state["o3p"]["junction_distances"], "o3p_loop": state["o3p"]["loop"],
            "clashes": state["clashes"], "backbone_torsion_outliers": state["torsion_outliers"],
            "rmsd_to_rod_A": state["rmsd_to_rod_A"],
            "energy_kJ_mol": state["energy_kJ_mol"]}


def build_complex(solution: Any, protein: str | os.PathLike[str], out_dir: str | os.PathLike[str], *,
                  sequence: str | None = None, do_relax: bool = False, solvent: str = "vacuum",
                  restraint_k: float = DEFAULT_RESTRAINT_K, cutoff_nm: float | None = 1.0,
                  max_iterations: int = 0, tolerance_kJ_mol_nm: float = 10.0, threads: int | None = None,
                  md_ps: float = 0.0, md_seed: int = 1, temperature_K: float = 298.15,
                  cap_pdb: str | os.PathLike[str] | None = None, cap_side: str | None = None,
                  outlook_ps: float = 0.0, loads: EndLoads | None = None,
                  json_path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Join, (relax), export, report.

    Writes into ``out_dir``: ``complex/`` (the joined model with hydrogens as PDB and mmCIF, its System
    with the base-pair restraints, ``run_md.py``) and ``clamped/`` (protein and bound DNA without the loop,
    whose System carries the rod's end loads as constant forces on the clamped pairs). Returns the JSON
    summary (also written to ``json_path``): ``atoms``, ``o3p_bond_{mean,min,max}_A``, ``clashes``,
    ``rmsd_to_rod_A``, ``energy_kJ_mol`` (each a ``{"before", "after"}`` pair when relaxed, else the built
    model's value), ``applied_force_pN`` / ``applied_torque_pN_nm`` (resultants per clamp, read back from the
    exported System), and the details. ``md_ps > 0`` adds a short restrained Langevin run of the complex after
    the minimisation (which it implies): ``md`` in the JSON (its end state, time, temperature) and
    ``complex/complex_md.pdb``. ``cap_pdb`` (1CGP) places CAP on the loop's CAP site
    (:func:`dnarod.md.cap.place_cap`; ``cap_side`` default: the solution's ``problem.meta["cap_side"]``);
    the JSON gains ``cap`` (fit and clashes as placed). The clamped system has no CAP (it has no loop).
    ``outlook_ps > 0`` adds one outlook iteration (:func:`dnarod.md.iterate.outlook_iteration`, a loaded run of
    that length): ``outlook`` in the JSON.

    ``loads`` (:mod:`dnarod.md.thermal`): the end loads the clamped system carries, default the solution's
    zero-temperature ones (:func:`~dnarod.md.thermal.bvp_loads`); :func:`~dnarod.md.thermal.thermal_loads`
    or :func:`~dnarod.md.thermal.thermal_loads_from_json` give the Brownian rod's thermal means. Same atoms,
    points and distribution either way; the JSON gains ``loads_source``, ``applied_force_stderr_pN``,
    ``applied_torque_stderr_pN_nm`` (None for the BVP's), ``zero_temperature_force_pN`` /
    ``zero_temperature_torque_pN_nm`` (the BVP's, beside) and, for thermal loads, ``thermal`` (the run, the
    discrete zero-temperature loads and the thermal shift, the net force of the two means).
    """
    from dnarod import _validate as V

    V.nonnegative("md_ps", md_ps, "ps")
    V.nonnegative("outlook_ps", outlook_ps, "ps")
    do_relax = do_relax or md_ps > 0
    ld = bvp_loads(solution) if loads is None else loads
    if loads is not None and not (np.allclose(loads.bvp_force_pN, solution.end_forces_pN(), rtol=1e-9, atol=1e-12)
                                  and np.allclose(loads.bvp_torque_pN_nm, solution.end_torques_pN_nm(), rtol=1e-9,
                                                  atol=1e-12)):
        raise ValueError("loads were made for another rod solution (their zero-temperature loads differ from its)")
    t0 = time.perf_counter()
    out = Path(out_dir)
    cx = join_loop(protein, solution, sequence)
    cap_rep = None
    if cap_pdb is not None:
        problem = getattr(solution, "problem", None)
        side = cap_side or (problem.meta.get("cap_side") if problem is not None else None) or "start"
        cx, cap_rep = place_cap(cx, cap_pdb, side=side)
    built = build_system(cx, solvent=solvent, restraint_k=restraint_k, cutoff_nm=cutoff_nm)
    res = relax(cx, built=built, max_iterations=max_iterations, tolerance_kJ_mol_nm=tolerance_kJ_mol_nm,
                threads=threads, minimise=do_relax)
    files = {"complex": write_openmm_files(out / "complex", res["topology"], res["positions_nm"], res["system"],
                                           loads_note="none (the loop's own atoms exert them)")}
    md = None
    if md_ps > 0:
        md = short_md(cx, res, md_ps, temperature_K=temperature_K, seed=md_seed, threads=threads)
        files["complex"]["md_pdb"] = write_positions_pdb(out / "complex" / "complex_md.pdb", res["topology"],
                                                         md["positions_nm"])
    cl = with_loads(clamped_complex(protein, solution), ld)
    cb = build_system(cl, solvent=solvent, restraint_k=restraint_k, cutoff_nm=cutoff_nm, loads=True)
    pos = np.array(cb["positions"].value_in_unit(_nm()))
    files["clamped"] = write_openmm_files(out / "clamped", cb["topology"], pos, cb["system"], stem="clamped",
                                          loads_note=ld.summary_line())
    applied = applied_loads(cb["system"], pos, cl.clamps, cb["loads"])
    b, a = _summary(res["before"]), _summary(res["after"])
    keys = ("o3p_bond_mean_A", "o3p_bond_min_A", "o3p_bond_max_A", "clashes", "rmsd_to_rod_A", "energy_kJ_mol",
            "backbone_torsion_outliers")
    rep: dict[str, Any] = {"atoms": res["atoms"]}
    for k in keys:
        rep[k] = {"before": b[k], "after": a[k]} if do_relax else b[k]
    rep.update({"applied_force_pN": [x["force_pN"] for x in applied],
                "applied_torque_pN_nm": [x["torque_pN_nm"] for x in applied], **ld.describe(),
                "relaxed": do_relax, "iterations": res["iterations"] if do_relax else 0,
                "minimise_s": res["minimise_s"] if do_relax else 0.0,
                "minimise_cpu_s": res["minimise_cpu_s"] if do_relax else 0.0, "threads": res["threads"],
                "solvent": solvent,
                "restraint_k_kJ_mol_nm2": restraint_k, "cutoff_nm": cutoff_nm,
                "o3p_junction_A": {"before": b["o3p_junction_A"], "after": a["o3p_junction_A"]} if do_relax
                else b["o3p_junction_A"],
                "loads": applied, "clamped_atoms": cb["system"].getNumParticles(),
                "join": {k: v for k, v in cx.report.items() if k not in ("residue_map", "o3p")},
                "files": files, "elapsed_s": time.perf_counter() - t0})
    if cap_rep is not None:
        rep["cap"] = cap_rep
    if outlook_ps > 0:
        from dnarod.md.iterate import outlook_iteration

        it = outlook_iteration(solution, protein, ps=outlook_ps, seed=md_seed, threads=threads, solvent=solvent,
                               cutoff_nm=cutoff_nm, temperature_K=temperature_K, loads=ld)
        it.pop("solution")
        rep["outlook"] = it
    if md is not None:
        rep["md"] = {**{k: v for k, v in md.items() if k not in ("after", "positions_nm")},
                     "after": _summary(md["after"])}
    if json_path is not None:
        write_json(json_path, rep)
    return rep


def _nm() -> Any:
    from openmm import unit

    return unit.nanometer
