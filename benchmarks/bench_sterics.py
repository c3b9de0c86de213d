"""Steric exclusion (issue 15): the cost of a lac loop solved with sterics against the same loop without.

The goal (issue 15 s. 6): a solve with sterics costs at most 3x the same solve without, measured in the same
run. The loop is the one whose contact matters, U + CAP at 76 bp (the Figure 3 pipeline, the CAP
continuation, then the stiffness continuation of the contact to 1e6 pN/nm^4); O + CAP (no contact: the
stiffness shortcut) is reported beside it. ratio = 3 / (t_sterics / t_plain): >= 1 meets the goal. Each pair
is timed twice, interleaved, and the faster of each kept (the machine is shared).

With 1CGP and the LacA model in ../shared/reference/structures, also the solve with CAP's volume as a load
(docs/sterics.md s. 4b: sterics + the repressor's volume + CAP carried by the loop, ``with_cap_load``) against the
same CAP loop without sterics: ``dnarod.lac.capscan.solve_loop_cap_load``, the one-pass form of ``solve_loop(...,
sterics=True, protein_pdb, cap_pdb)`` then ``with_cap_load`` (the same solution, without the sterics-only loop's
report that ``with_cap_load`` replaces).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from dnarod.lac import solve_loop

REF = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "structures"
LACA, CGP = REF / "lacR_tetramer_model_LacA.pdb", REF / "1cgp.pdb"


def _pair(loop: str) -> tuple[float, float, dict]:
    best = [float("inf"), float("inf")]
    rep = {}
    for _ in range(2):
        for i, st in enumerate((False, True)):
            t = time.perf_counter()
            _, r = solve_loop(loop, cap=True, sterics=st)
            best[i] = min(best[i], time.perf_counter() - t)
            if st:
                rep = r
    return best[0], best[1], rep


def _cap_load_pair(loop: str) -> tuple[float, float, dict]:
    from dnarod.lac.capscan import solve_loop_cap_load

    best = [float("inf"), float("inf")]
    rep = {}
    for _ in range(2):
        t = time.perf_counter()
        solve_loop(loop, cap=True)
        best[0] = min(best[0], time.perf_counter() - t)
        t = time.perf_counter()
        _, rep = solve_loop_cap_load(loop, CGP, LACA)
        best[1] = min(best[1], time.perf_counter() - t)
    return best[0], best[1], rep


def run(quick: bool) -> list[dict]:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows = []
    for loop in ("U", "O") if not quick else ("U",):
        t0, t1, rep = _pair(loop)
        f = sum(c["force_pN"] for c in rep["contacts"])
        rows.append({"name": f"lac {loop} + CAP 76 bp with sterics vs without (cost ratio)", "unit": "x",
                     "baseline": 3.0, "value": t1 / t0, "ratio": 3.0 / (t1 / t0), "goal": "<= 3x the solve without",
                     "note": f"without {t0:.1f} s, with {t1:.1f} s; contact force {f:.1f} pN, d_min "
                             f"{rep['d_min_nm']:.3f} nm; {os.cpu_count()} cores, load average {load:.1f} at the start"})
    if CGP.is_file() and LACA.is_file():
        for loop in ("U", "O") if not quick else ("O",):
            t0, t1, rep = _cap_load_pair(loop)
            f = sum(c["force_pN"] for c in rep["contacts"])
            rows.append({"name": f"lac {loop} + CAP 76 bp with CAP's volume as a load vs without sterics (cost ratio)",
                         "unit": "x", "baseline": 3.0, "value": t1 / t0, "ratio": 3.0 / (t1 / t0),
                         "goal": "<= 3x the solve without", "note": f"without {t0:.1f} s, with the CAP load {t1:.1f} s; "
                         f"contact force {f:.1f} pN, CAP gap {rep['cap_clearance_nm']:.3f} nm; load average {load:.1f}"})
    return rows
