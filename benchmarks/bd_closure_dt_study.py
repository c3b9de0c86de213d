"""Time-step study of the loop-closure time at a small reaction radius (documented in docs/wlc_bd.md).

l = 2 l_p (N = 10, b = 10 nm), a = 5 nm, Leimkuhler-Matthews scheme: tau_D at dt = 0.5 and 2 ns (and 1 ns
with ``--with-1ns``) with the Brownian-bridge crossing test (``bridge=True``, the default) and at 2 ns without
it (R tested only at the steps). Shows that the bridge removes the sqrt(dt) detection bias, which justifies the 2 ns step of the
full Figure 5b run. Trajectories are appended to CSV files under OUT/closure_dt and a rerun resumes them.

Run: .venv/bin/python benchmarks/bd_closure_dt_study.py [--events N] [--out DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dnarod.io import write_json
from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel
from dnarod.wlc.looping import first_passage


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=200)
    ap.add_argument("--out", default="bench-results")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--with-1ns", action="store_true", help="also dt = 1 ns with and without the bridge")
    args = ap.parse_args()
    chain = DiscreteWLC(100.0)
    out = Path(args.out) / "closure_dt"
    rows = []
    configs = [(2.0, True), (2.0, False), (0.5, True)] + ([(1.0, True), (1.0, False)] if args.with_1ns else [])
    for dt, bridge in configs:
        m = BeadRodModel(chain, dt_ns=dt)
        t0 = time.process_time()
        w0 = time.perf_counter()
        r = first_passage(m, 5.0, args.events, seed=11, threads=args.threads, max_time_ms=2000.0, bridge=bridge,
                          output=out / f"dt{dt:g}_bridge{int(bridge)}.csv", resume=True)
        tau, se = r.tau_mean_ms()
        row = {"dt_ns": dt, "bridge": bridge, "events": args.events, "tau_ms": tau, "tau_stderr_ms": se,
               "wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - t0}
        rows.append(row)
        print(f"dt={dt:4.2f} ns bridge={bridge!s:5s} tau(5 nm) = {tau:.4f} ± {se:.4f} ms ({row['wall_s']:.0f} s)",
              flush=True)
    write_json(Path(args.out) / "bd_closure_dt_study.json", rows)


if __name__ == "__main__":
    main()
