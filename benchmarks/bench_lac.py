"""lac loop: wall time of the Figure 3 pipeline (U and O, stages a-f) and of the Figure 4c length scan.

There is no natural baseline implementation, so the issue's goals are the baselines (ratio = goal / measured,
bigger is better; >= 1 meets the goal). The goals are for 2 cores; the note gives this machine's core count.
The quick form runs the elastic stages (a)-(d) only and a shorter scan (76..84 bp), and says so.
"""

from __future__ import annotations

import os
import time


def run(quick: bool) -> list[dict]:
    from dnarod.lac.figures import figure3_data, figure4_data

    cores = os.cpu_count()
    t = time.perf_counter()
    r3 = figure3_data(quick=quick, electrostatics=not quick)
    t3 = time.perf_counter() - t
    rows = [{"name": "lac Figure 3 pipeline (U and O)", "unit": "s", "baseline": 60.0, "value": t3,
             "ratio": 60.0 / t3, "goal": "< 60 s on 2 cores",
             "note": (f"goal used as baseline; stages a-d{'' if quick else ' + e at 100/25/10 mM (rod self-interaction only)'}"
                      f"{' (quick: no electrostatics)' if quick else ''}; {cores} cores here")}]
    t = time.perf_counter()
    r4 = figure4_data(quick=quick)
    t4 = r4["scan_elapsed_s"]
    rows.append({"name": f"lac Figure 4c scan ({r4['scan_range']} bp, U/O, with/without CAP)", "unit": "s",
                 "baseline": 120.0, "value": t4, "ratio": 120.0 / t4, "goal": "< 120 s on 2 cores",
                 "note": f"goal used as baseline; CAP continuations took {time.perf_counter() - t - t4:.1f} s more; "
                         f"{cores} cores here"})
    return rows
