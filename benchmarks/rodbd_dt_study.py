"""Time-step study of the clamped lac loop (U, 4 bp/segment, isotropic): <E> - E_min vs dt (docs/rod_bd.md).
Writes rodbd_dt_study.json in the working directory; ~20 min on one loaded core."""
import json, time
from dnarod.rodbd.lacloop import thermal_loop
from dnarod.rodbd.loops import lac_solution, model_of_solution
sol = lac_solution("U", 1.0)
lim = model_of_solution(sol, 4).stability_limit_ns()
rows = []
for frac in (0.05, 0.1, 0.2, 0.4, 0.7):
    t = time.time()
    s, res = thermal_loop("U", solution=sol, anisotropy=1.0, segment_bp=4, duration_ns=300.0, burn_in_ns=40.0,
                          relax_ns=300.0, trajectories=4, seed=5, threads=1, dt_ns=frac * lim)
    w = time.time() - t
    rows.append({"dt_fraction": frac, "dt_ns": frac * lim, "E_above_min_kT": s["energy_above_minimum_kT"],
                 "stderr_kT": s["energy_above_minimum_stderr_kT"], "harmonic_kT": s["energy_above_minimum_harmonic_kT"],
                 "hand_force_mean_pN": s["hand_force_mean_pN"], "hand_force_stderr_pN": s["hand_force_stderr_pN"],
                 "fallbacks": s["fallback_steps"], "wall_s": w, "steps": int(round(300.0 / (frac * lim))) * 4})
    print(rows[-1], flush=True)
    json.dump(rows, open("rodbd_dt_study.json", "w"))
