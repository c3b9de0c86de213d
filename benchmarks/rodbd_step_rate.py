"""The explicit rod step's rate, two builds alternating, against PyElastica in the same run (docs/rod_bd.md
"Performance", session 8): each round times dnarod (30 x 3.4 nm, noise off at its explicit limit, and thermal at
the default dt; one thread; after a warm-up, the lesser of two runs) in a subprocess per build, then PyElastica (`bench_rodbd.run_elastica` at its largest
stable step) in this process; CPU seconds, least over the rounds.

    python benchmarks/rodbd_step_rate.py OLD_PYTHONPATH NEW_PYTHONPATH [rounds]

Each PYTHONPATH is a ``python/`` directory holding the ``dnarod`` package with the build to time.
"""

from __future__ import annotations

import os
import subprocess
import sys

CHILD = """
import sys, time
from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import DEFAULT_DT_FRACTION, simulate
from dnarod.rodbd.theory import equilibrium_states
m = RodModel(n_segments=30, ds_nm=3.4, A1_pN_nm2=205.8, A2_pN_nm2=205.8, kappa0_per_nm=(0.0, 0.0, 0.0))
lim = m.stability_limit_ns()
x0, q0 = equilibrium_states(m, 1, seed=1)
steps = int(sys.argv[1])
simulate(m, 1000.5 * lim, dt_ns=lim, record_every=1000, start=(x0, q0), threads=1, noise=False)  # warm-up
for noise, dt in ((False, lim), (True, DEFAULT_DT_FRACTION * lim)):
    best = float("inf")
    for _ in range(2):
        c = time.process_time()
        simulate(m, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x0, q0), threads=1, noise=noise)
        best = min(best, time.process_time() - c)
    print(1e6 * best / steps)
"""

EL_DT_NS = 2.87e-3  # PyElastica's largest stable step for this rod (bench_rodbd._elastica_rows)


def main(old: str, new: str, rounds: int = 9, steps: int = 100_000, el_steps: int = 20_000) -> None:
    sys.path.insert(0, os.path.dirname(__file__))
    from bench_rodbd import run_elastica

    times: dict[str, list[list[float]]] = {"old": [], "new": [], "elastica": []}
    for _ in range(rounds):
        for name, path in (("old", old), ("new", new)):
            out = subprocess.run([sys.executable, "-c", CHILD, str(steps)], env={**os.environ, "PYTHONPATH": path},
                                 capture_output=True, text=True, check=True).stdout.split()
            times[name].append([float(v) for v in out])
        ok, cpu = run_elastica(EL_DT_NS, el_steps)
        assert ok
        times["elastica"].append([1e6 * cpu / el_steps])
    el = [t[0] for t in times["elastica"]]
    print(f"PyElastica: least {min(el):.2f} us/step (all {' '.join(f'{v:.1f}' for v in el)})")
    for name in ("old", "new"):
        off = [t[0] for t in times[name]]
        th = [t[1] for t in times[name]]
        pairs = [e / o for e, o in zip(el, off)]
        print(f"{name}: noise off least {min(off):.3f} us (all {' '.join(f'{v:.2f}' for v in off)}), "
              f"thermal least {min(th):.2f} us; step rate vs PyElastica {min(el) / min(off):.2f} x "
              f"(per round {min(pairs):.2f}-{max(pairs):.2f})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
