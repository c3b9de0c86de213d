"""MD hand-off (issue 17): restrained minimisation of the lac U loop joined to both operators and the repressor
(LacA model, ../shared; GPL, not shipped) on OpenMM's CPU platform with 2 threads.

The goal (< 2 min on 2 cores) is the baseline (ratio = goal / measured; >= 1 meets it). The note gives the atom
count, the L-BFGS iterations, the CPU time of the process (all threads, which the load of a shared machine does
not inflate), the load average at the start and the quality after (O3'-P range, clashes). Nothing is measured
(an empty list) without OpenMM or without the LacA model.
"""

from __future__ import annotations

import os
from pathlib import Path


def run(quick: bool) -> list[dict]:
    pdb = Path(__file__).resolve().parents[2] / "shared" / "reference" / "structures" / "lacR_tetramer_model_LacA.pdb"
    try:
        import openmm  # noqa: F401
    except ImportError:
        return []
    if not pdb.is_file():
        return []
    from dnarod.lac import solve_loop
    from dnarod.md.join import join_loop
    from dnarod.md.system import build_system, relax

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    sol, _ = solve_loop("U")
    cx = join_loop(pdb, sol)
    built = build_system(cx, solvent="vacuum", cutoff_nm=1.0)
    res = relax(cx, built=built, threads=2)
    a = res["after"]
    t = res["minimise_s"]
    return [{"name": "md: restrained minimisation of the lac complex (U loop, LacA, vacuum, 1-nm cutoff)",
             "unit": "s", "baseline": 120.0, "value": t, "ratio": 120.0 / t, "goal": "< 120 s on 2 cores",
             "note": (f"goal used as baseline; {res['atoms']} atoms, {res['iterations']} iterations, "
                      f"{res['threads']} threads, CPU {res['minimise_cpu_s']:.1f} s; after: O3'-P "
                      f"{a['o3p']['all']['min']:.3f}-{a['o3p']['all']['max']:.3f} A, {a['clashes']} clashes; "
                      f"{os.cpu_count()} cores here, load average {load:.1f} at the start")}]
