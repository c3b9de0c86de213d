"""Forward flux sampling with error bars from independent replicas against the brute-force Figure 5b.

For each l/l_p and a, `replicas` independent FFS estimates (`ffs_closure_time(..., replicas=R)`), compared
with the brute-force tau_D of docs/figures/figure5b.json (200 first passages per point, dt = 2 ns, bridge):
z = (FFS - brute) / sqrt(se_FFS^2 + se_brute^2). Prints one JSON line per point.

    python benchmarks/bd_ffs_replica_study.py [--replicas 8] [--trials 1000]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel
from dnarod.wlc.ffs import ffs_closure_time

ap = argparse.ArgumentParser()
ap.add_argument("--replicas", type=int, default=8)
ap.add_argument("--trials", type=int, default=1000)
ap.add_argument("--lengths", default="1,2,3,4,5,6")
ap.add_argument("--radii", default="5,10")
args = ap.parse_args()
ref = json.loads((Path(__file__).parent.parent / "docs/figures/figure5b.json").read_text())["brute_force"]
for a in map(float, args.radii.split(",")):
    for L in map(float, args.lengths.split(",")):
        bf = next(r for r in ref if r["a_reac_nm"] == a and r["length_lp"] == L)
        m = BeadRodModel(DiscreteWLC(L * 50.0), dt_ns=2.0)
        f = ffs_closure_time(m, a, trials=args.trials, replicas=args.replicas, seed=0)
        z = (f.tau_ms - bf["tau_mean_ms"]) / math.hypot(f.tau_stderr_ms, bf["tau_stderr_ms"])
        print(json.dumps({"length_lp": L, "a_reac_nm": a, "ffs_ms": f.tau_ms, "ffs_stderr_ms": f.tau_stderr_ms,
                          "replica_tau_ms": f.extra["replica_tau_ms"],
                          "binomial_stderr_ms": f.extra["replica_binomial_stderr_ms"],
                          "brute_ms": bf["tau_mean_ms"], "brute_stderr_ms": bf["tau_stderr_ms"], "z": z,
                          "elapsed_s": f.elapsed_s}), flush=True)
