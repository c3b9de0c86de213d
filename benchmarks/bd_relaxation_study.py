"""End-to-end relaxation time with and without RPY hydrodynamic interactions against chain length.

tau_R: the integrated autocorrelation time of R^2 (records every 10 ns), from `simulate` (16 trajectories).
Rouse (freely draining) expects tau ~ N^2 for flexible chains, Zimm (HI) ~ N^{3/2}; for these semiflexible
chains (l <= 6 l_p) the bending modes dominate and both laws are only guides. Prints JSON lines.

    python benchmarks/bd_relaxation_study.py [--lengths 1,2,4] [--duration-us 40]
"""

from __future__ import annotations

import argparse
import json
import time

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel, simulate

ap = argparse.ArgumentParser()
ap.add_argument("--lengths", default="1,2,4")
ap.add_argument("--duration-us", type=float, default=40.0)
args = ap.parse_args()
for L in map(float, args.lengths.split(",")):
    for hyd in ("none", "rpy"):
        m = BeadRodModel(DiscreteWLC(L * 50.0), hydrodynamics=hyd, scheme="ermak-mccammon", dt_ns=0.5)
        t0 = time.perf_counter()
        r = simulate(m, args.duration_us, n_trajectories=16, seed=5)
        print(json.dumps({"length_lp": L, "n_segments": m.chain.n_segments, "hydrodynamics": hyd,
                          "bead_radius_nm": m.bead_radius_nm, "tau_R2_ns": r.tau_int_records * r.record_ns,
                          "d_com_nm2_per_ns": r.com_diffusion_nm2_per_ns.value, "wall_s": time.perf_counter() - t0}),
              flush=True)
