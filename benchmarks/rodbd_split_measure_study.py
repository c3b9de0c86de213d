"""The split integrator's measure on the clamped lac U loop against the exact sampler (docs/rod_bd.md, "Split
integrator"): ``thermal_loop(integrator="split")`` at several multiples of the explicit stability limit, with the
loop's exact Boltzmann averages drawn by ``dnarod.rodbd.loopmc`` (no time step) in the first case's call. Not part
of the suite (minutes); prints one JSON-ish line per case: <E> - E_min with its batch-means stderr, the z-score
against the exact sampler, the start hand force (the dynamics' own and the configurational one) and the steps
that took the halves fallback.

    PYTHONPATH=python python benchmarks/rodbd_split_measure_study.py MU SEGMENT_BP FRACS TRAJ DURATION_NS [SEED] [MC_MOVES]

e.g. ``1 1 3000,1000 8 400 11``: the isotropic 1-bp loop at 3000 and 1000 x, 8 trajectories of 400 ns (after
20 ns burn-in and 100 ns noise-off relaxation), seed 11, the exact sampler with 4000 moves of 32 chains.
"""

from __future__ import annotations

import sys
import time

from dnarod.rodbd.lacloop import thermal_loop
from dnarod.rodbd.loops import lac_solution, model_of_solution


def study(mu: float, segment_bp: int, fracs: list[float], trajectories: int, duration_ns: float, seed: int = 5,
          mc_moves: int = 4000) -> None:
    limit = model_of_solution(lac_solution("U", mu), segment_bp).stability_limit_ns()
    exact = None
    for i, f in enumerate(fracs):
        t = time.time()
        s, r = thermal_loop("U", anisotropy=mu, segment_bp=segment_bp, duration_ns=duration_ns, burn_in_ns=20.0,
                            relax_ns=100.0, dt_ns=f * limit, trajectories=trajectories, seed=seed, threads=1,
                            integrator="split", mc_iterations=mc_moves if i == 0 else None,
                            configurational_loads=True)
        if i == 0:
            exact = (s["energy_above_minimum_mc_kT"], s["energy_above_minimum_mc_stderr_kT"], s["hand_force_mc_pN"][0])
            exact_se = [round(v, 2) for v in s["hand_force_mc_stderr_pN"][0]]
            print(f"mu = {mu:g}, {segment_bp} bp: exact sampler <E> - E_min = {exact[0]:.2f}({exact[1]:.2f}) kT, "
                  f"start hand force {[round(v, 2) for v in exact[2]]} +- {exact_se} pN; explicit limit {limit * 1e6:.1f} fs",
                  flush=True)
        e, se = s["energy_above_minimum_kT"], s["energy_above_minimum_stderr_kT"]
        z = (e - exact[0]) / (se ** 2 + exact[1] ** 2) ** 0.5
        own = [round(v, 2) for v in s["hand_force_mean_pN"][0]]
        conf = [round(v, 2) for v in s["hand_force_configurational_pN"][0]]
        conf_se = [round(v, 2) for v in s["hand_force_configurational_stderr_pN"][0]]
        print(f"  {f:g} x (dt = {f * limit * 1e3:.1f} ps): <E> - E_min = {e:.2f}({se:.2f}) kT, z = {z:+.1f}; "
              f"start hand force own {own}, configurational {conf} +- {conf_se} pN; "
              f"halves {int(r.fallbacks.sum())}; {time.time() - t:.0f} s", flush=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    study(float(a[0]), int(a[1]), [float(v) for v in a[2].split(",")], int(a[3]), float(a[4]),
          *(int(v) for v in a[5:7]))
