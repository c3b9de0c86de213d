"""Time-step study of the Ermak-McCammon scheme with RPY hydrodynamic interactions (l = 2 l_p, N = 10).

Bias of <cos theta> against exp(-b/l_p) and of <R^2> against the exact discrete-chain value, freely
draining (same scheme, mobility I/xi) and with RPY at the default bead radius; and the loop-closure time at
a = 15 nm (bridge test) at two steps. Prints one JSON line per case.

    python benchmarks/bd_hi_timestep_study.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time

from dnarod.wlc import DiscreteWLC, r2_exact
from dnarod.wlc.bd import BeadRodModel, simulate
from dnarod.wlc.looping import first_passage

ap = argparse.ArgumentParser()
ap.add_argument("--quick", action="store_true")
ap.add_argument("--closure", action="store_true", help="also the closure times (slow)")
args = ap.parse_args()
chain = DiscreteWLC(100.0)
dur, ntr = (20.0, 16) if args.quick else (60.0, 16)
r2x = r2_exact(10, 10.0, chain.mean_cos_bend)
for hyd in ("rpy", "none"):
    for dt in (0.25, 0.5, 1.0, 2.0):
        m = BeadRodModel(chain, hydrodynamics=hyd, scheme="ermak-mccammon", dt_ns=dt)
        t0 = time.perf_counter()
        r = simulate(m, dur, n_trajectories=ntr, seed=11)
        print(json.dumps({"hydrodynamics": hyd, "dt_ns": dt, "bead_radius_nm": m.bead_radius_nm,
                          "cos_bias": r.mean_cos_bend.value - math.exp(-0.2), "cos_stderr": r.mean_cos_bend.stderr,
                          "r2_rel_bias": r.r2_nm2.value / r2x - 1, "r2_rel_stderr": r.r2_nm2.stderr / r2x,
                          "wall_s": time.perf_counter() - t0}), flush=True)
if args.closure:
    for dt in (0.5, 1.0):
        m = BeadRodModel(chain, hydrodynamics="rpy", dt_ns=dt)
        f = first_passage(m, 15.0, 100, seed=3)
        tau, se = f.tau_mean_ms()
        print(json.dumps({"hydrodynamics": "rpy", "dt_ns": dt, "tau_15nm_ms": tau, "stderr_ms": se,
                          "elapsed_s": f.elapsed_s}), flush=True)
