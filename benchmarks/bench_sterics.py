"""Steric exclusion (issue 15): the cost of a lac loop solved with sterics against the same loop without.

The goal (issue 15 s. 6): a solve with sterics costs at most 3x the same solve without, measured in the same
run. The loop is the one whose contact matters, U + CAP at 76 bp (the Figure 3 pipeline, the CAP
continuation, then the stiffness continuation of the contact to 1e6 pN/nm^4); O + CAP (no contact: the
stiffness shortcut) is reported beside it. ratio = 3 / (t_sterics / t_plain): >= 1 meets the goal. Each pair
is timed twice, interleaved, and the faster of each kept (the machine is shared).
"""

from __future__ import annotations

import os
import time

from dnarod.lac import solve_loop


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
    return rows
