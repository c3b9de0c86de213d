"""Study of the Brownian rod with RPY hydrodynamics (issue 14; numbers in docs/rod_bd.md, "The rod with HI").

equipartition: free rod of 10-bp segments (kappa0 = 0), exact equilibrium starts, RPY with and without the
metric drift, two time steps: ratio of the measured mean-square strains to the exact Haar-weighted values.
cost: microseconds per step against N with and without RPY (one thread).
Run: PYTHONPATH=python python benchmarks/rodbd_hydro_study.py [equipartition|cost] (nice it on a shared machine).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from dnarod.rodbd import dynamics, theory
from dnarod.rodbd.model import RodModel


def equipartition(n: int = 6, traj: int = 64, steps: int = 40000) -> None:
    for hyd, metric, frac in (("rpy", True, 0.05), ("rpy", False, 0.05), ("rpy", True, 0.2), ("none", True, 0.05)):
        m = RodModel(n, ds_nm=3.4, hydrodynamics=hyd, kappa0_per_nm=(0, 0, 0))
        dt = frac * m.stability_limit_ns()
        t = time.time()
        r = dynamics.simulate(m, steps * dt, dt_ns=dt, record_every=20, trajectories=traj, seed=11,
                              start=theory.equilibrium_states(m, traj, 4), metric=metric)
        s = dynamics.summary(r)
        row = "  ".join(f"{k} {e['measured'] / e['expected_exact']:.4f}({1e4 * e['stderr'] / e['expected_exact']:.0f})"
                        for k, e in s["equipartition"].items())
        print(f"N={n} {hyd} metric={metric} dt/limit={frac}: {row}  wall {time.time() - t:.0f} s", flush=True)


def cost(ns=(10, 30, 100, 300)) -> None:
    for n in ns:
        line = [f"N={n}"]
        for hyd, noise in (("none", "auto"), ("rpy", "cholesky"), ("rpy", "lanczos")):
            if hyd == "rpy" and n > 100 and noise == "cholesky":
                line.append("rpy/cholesky -")
                continue
            m = RodModel(n, ds_nm=3.4, hydrodynamics=hyd, noise_method=noise, kappa0_per_nm=(0, 0, 0))
            dt = 0.05 * m.stability_limit_ns()
            steps = max(20, int(2e5 / n ** (2 if hyd == "rpy" else 1)))
            t = time.time()
            dynamics.simulate(m, steps * dt, dt_ns=dt, record_every=steps, trajectories=1, seed=1, threads=1)
            line.append(f"{hyd}/{noise} {1e6 * (time.time() - t) / steps:.1f} us")
        print("  ".join(line), flush=True)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "equipartition"
    equipartition() if what == "equipartition" else cost()
