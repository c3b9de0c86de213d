"""CPU cost of the implicit rod step (issue 12, session 8 "implicit cost"): the 76-bp lac U loop at 1 bp,
thermal (298 K), from the BVP state, at multiples of the explicit stability limit, and the cost per step vs N
(free 1-bp rods at 300 x). Prints one JSON line per case: CPU us per step, simulated ns per CPU s, fallbacks.

    python benchmarks/rodbd_implicit_cost.py lac 30,300,1000,3000 STEPS
    python benchmarks/rodbd_implicit_cost.py n 76,300,1000,3000 STEPS_TIMES_N
    python benchmarks/rodbd_implicit_cost.py arrays save|compare PATH   # seeded implicit arrays, before/after

Old/new comparisons: run this file alternately with the two extensions (PYTHONPATH), min of >= 5 repeats.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution
from dnarod.rodbd.theory import equilibrium_states


def _lac():
    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 1)
    return model, state_of_solution(model, sol)


def _timed(model, start, frac: float, steps: int) -> dict:
    dt = frac * model.stability_limit_ns()
    t = time.process_time()
    r = simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=start, threads=1, seed=1,
                 integrator="implicit")
    cpu = time.process_time() - t
    return {"frac": frac, "steps": steps, "us_per_step": 1e6 * cpu / steps, "ns_per_s": steps * dt / cpu,
            "fallbacks": int(r.fallbacks.sum())}


def arrays() -> dict[str, np.ndarray]:
    """Seeded implicit runs (lac loop at 1 bp at 30 / 300 / 1000 / 3000 x, a free 1-bp rod at 300 x)."""
    model, start = _lac()
    out = {}
    cases = [(f"lac{f}", model, start, f, 200) for f in (30, 300, 1000, 3000)]
    free = RodModel(n_segments=76, ds_nm=0.34)
    cases.append(("free300", free, equilibrium_states(free, 1, seed=1), 300, 200))
    for name, m, st, f, steps in cases:
        dt = f * m.stability_limit_ns()
        r = simulate(m, (steps + 0.5) * dt, dt_ns=dt, record_every=steps // 4, start=st, threads=1, seed=5,
                     trajectories=2, integrator="implicit")
        out.update({f"{name}_x": r.positions, f"{name}_q": r.frames, f"{name}_e": r.energy_pN_nm,
                    f"{name}_hf": r.hand_force_pN, f"{name}_fb": r.fallbacks})
    return out


if __name__ == "__main__":
    if sys.argv[1] == "arrays":
        from rodbd_step_arrays import main

        main(arrays, sys.argv[1:])
    elif sys.argv[1] == "lac":
        model, start = _lac()
        for f in sys.argv[2].split(","):
            print(json.dumps({"case": "lac", **_timed(model, start, float(f), int(sys.argv[3]))}), flush=True)
    else:
        for n in sys.argv[2].split(","):
            m = RodModel(n_segments=int(n), ds_nm=0.34)
            res = _timed(m, equilibrium_states(m, 1, seed=1), 300.0, max(10, int(sys.argv[3]) // int(n)))
            print(json.dumps({"case": "n", "n": int(n), **res}), flush=True)
