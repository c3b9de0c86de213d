"""Ring J factors (issue 13): harmonic time per length, MC time to 5 % at 300 bp, split vs plain sampler.

* harmonic frame J of a 300-bp ring (1-bp resolution, Lk classes summed): seconds per length (goal < 0.5 s);
* MC frame J at 300 bp: the time to 5 % relative error extrapolated from a short run (error ~ t^-1/2),
  split-chain joining against the plain tolerance-window sampler in the same run (the speed-up).

Run: .venv/bin/python benchmarks/run.py bench_jfactor [--quick]
"""

from __future__ import annotations

import time

import numpy as np

from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.harmonic import harmonic_j
from dnarod.jfactor.mc import mc_j


def _time_to(res, seconds: float, rel: float = 0.05) -> float:
    """Seconds to reach ``rel`` relative error at the measured rate (inf without a usable error)."""
    if res.j_per_nm3 <= 0 or res.stderr_per_nm3 <= 0:
        return float("inf")
    return seconds * (res.stderr_per_nm3 / (rel * res.j_per_nm3)) ** 2


def run(quick: bool) -> list[dict]:
    rows = []
    ch = dna_chain(300)
    harmonic_j(ch, "frame")  # warm-up
    t = time.perf_counter()
    harmonic_j(ch, "frame")
    th = time.perf_counter() - t
    rows.append({"name": "harmonic frame J, 300 bp", "unit": "s/length", "baseline": 0.5, "value": th,
                 "ratio": 0.5 / th, "goal": "< 0.5 s per length", "note": f"{th:.3g} s (baseline: the goal)"})
    n = 10_000 if quick else 50_000
    er, et = np.linspace(3, 9, 4), np.linspace(0.2, 0.6, 4)
    t = time.perf_counter()
    split = mc_j(ch, "frame", samples=n, batches=4, eps_r_nm=er, eps_t_rad=et, seed=1)
    ts = _time_to(split, time.perf_counter() - t)
    t = time.perf_counter()
    plain = mc_j(ch, "frame", method="plain", samples=4 * n, batches=4, eps_r_nm=er, eps_t_rad=et, seed=1)
    tp = _time_to(plain, time.perf_counter() - t)
    rows.append({"name": "MC frame J to 5 %, 300 bp (split vs plain window)", "unit": "s", "baseline": tp,
                 "value": ts, "ratio": tp / ts if np.isfinite(tp) else float("inf"), "goal": "< 120 s",
                 "note": f"split {ts:.3g} s, plain {tp:.3g} s (extrapolated from {n} half chains x 4 batches)"})
    return rows


if __name__ == "__main__":
    for r in run(True):
        print(r)
