"""Time-step convergence study of the bead-rod Brownian dynamics (documented in docs/wlc_bd.md).

For l = 2 l_p (N = 10, b = 10 nm) and both schemes, measures against exact references:
* the bias of <cos theta> (exact: exp(-b/l_p)) with its standard error;
* the bias of <R^2> (exact discrete-chain formula);
* the loop-closure time tau_D(a = 15 nm) relative to the smallest step.

Run: .venv/bin/python benchmarks/bd_timestep_study.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
import time

from dnarod.io import write_json
from dnarod.wlc import DiscreteWLC, r2_exact
from dnarod.wlc.bd import BeadRodModel, simulate
from dnarod.wlc.looping import first_passage


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="bench-results")
    args = ap.parse_args()
    chain = DiscreteWLC(100.0)
    exact_cos = chain.mean_cos_bend
    exact_r2 = r2_exact(chain.n_segments, chain.segment_nm, exact_cos)
    dur = 100.0 if args.quick else 400.0
    events = 100 if args.quick else 400
    rows = []
    for scheme, dts in (("leimkuhler-matthews", (0.5, 1.0, 2.0)), ("midpoint", (0.25, 0.5, 1.0, 2.0))):
        for dt in dts:
            m = BeadRodModel(chain, dt_ns=dt, scheme=scheme)
            t0 = time.perf_counter()
            eq = simulate(m, dur, n_trajectories=16, seed=1)
            lp = first_passage(m, 15.0, events, seed=2)
            tau, se = lp.tau_mean_ms()
            row = {"scheme": scheme, "dt_ns": dt,
                   "cos_bias": eq.mean_cos_bend.value - exact_cos, "cos_stderr": eq.mean_cos_bend.stderr,
                   "r2_rel_bias": eq.r2_nm2.value / exact_r2 - 1, "r2_rel_stderr": eq.r2_nm2.stderr / exact_r2,
                   "tau_ms": tau, "tau_stderr_ms": se, "elapsed_s": time.perf_counter() - t0}
            rows.append(row)
            print(f"{scheme:20s} dt={dt:5.2f} ns  <cos>-exact = {row['cos_bias']:+.5f} ± {row['cos_stderr']:.5f}  "
                  f"<R2>/exact-1 = {row['r2_rel_bias']:+.4f} ± {row['r2_rel_stderr']:.4f}  "
                  f"tau(15 nm) = {tau:.4f} ± {se:.4f} ms  ({row['elapsed_s']:.0f} s)", flush=True)
    write_json(f"{args.out}/bd_timestep_study.json", rows)


if __name__ == "__main__":
    main()
