"""lac loop: wall and CPU time of the Figure 3 pipeline (U and O, stages a-f) and of the Figure 4c length scan.

There is no natural baseline implementation, so the issue's goals are the baselines (ratio = goal / measured,
bigger is better; >= 1 meets the goal). The goals are for 2 cores; the note gives this machine's core count,
its load average at the start (the timings of a shared machine are inflated by the other processes) and the
process CPU time (all threads), which the load does not inflate. Stage (e) includes the bound operators'
phosphates when the LacA model is found in ../shared (developer checkouts), else the rod's self-interaction
only; the note says which. The quick form runs a shorter scan (76..84 bp) and says so.
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

from dnarod.lac.figures import figure3_data, figure4_data


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run(quick: bool) -> list[dict]:
    cores = os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    pdb = Path(__file__).resolve().parents[2] / "shared" / "reference" / "structures" / "lacR_tetramer_model_LacA.pdb"
    pdb = pdb if pdb.is_file() else None
    t, c = time.perf_counter(), _cpu_s()
    figure3_data(quick=quick, phosphate_pdb=pdb)
    t3, c3 = time.perf_counter() - t, _cpu_s() - c
    rows = [{"name": "lac Figure 3 pipeline (U and O, a-f, 100/25/10 mM)", "unit": "s", "baseline": 60.0, "value": t3,
             "ratio": 60.0 / t3, "goal": "< 60 s on 2 cores",
             "note": (f"goal used as baseline; CPU {c3:.1f} s; operator phosphates "
                      f"{'included' if pdb else 'not found (self-interaction only)'}; {cores} cores here, "
                      f"load average {load:.1f} at the start")}]
    t, c = time.perf_counter(), _cpu_s()
    r4 = figure4_data(quick=quick)
    t4, c4 = r4["scan_elapsed_s"], _cpu_s() - c
    rows.append({"name": f"lac Figure 4c scan ({r4['scan_range']} bp, U/O, with/without CAP)", "unit": "s",
                 "baseline": 120.0, "value": t4, "ratio": 120.0 / t4, "goal": "< 120 s on 2 cores",
                 "note": f"goal used as baseline; CAP continuations took {time.perf_counter() - t - t4:.1f} s more; "
                         f"CPU (scan + CAP) {c4:.1f} s; {cores} cores here, load average {load:.1f} at the start"})
    return rows
