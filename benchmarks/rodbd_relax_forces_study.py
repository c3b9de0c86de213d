"""Zero-temperature hand forces of the relaxed lac loops at 4, 2 and 1 bp vs the BVP (the study of docs/rod_bd.md;
~35 min on one loaded core). Writes rodbd_relax_forces.json in the working directory."""
import json
import time
from dnarod.rodbd.loops import model_of_solution, state_of_solution, zero_temperature_reference
from dnarod.rodbd.dynamics import simulate
from dnarod.lac.stages import elastic_loops
loops = elastic_loops(anisotropy=1.0)
out = {}
for loop in ("U", "O"):
    sol = loops[loop][-1].solution
    ref = zero_temperature_reference(sol)
    out[loop] = {"bvp": ref}
    for sb in (4, 2, 1):
        if sb == 1 and loop == "O":
            continue
        m = model_of_solution(sol, sb)
        x, q = state_of_solution(m, sol)
        lim = m.stability_limit_ns()
        t = time.time()
        r = simulate(m, 250.0, dt_ns=0.5 * lim, record_every=int(25.0 / (0.5 * lim)), start=(x, q), noise=False, threads=1)
        out[loop][sb] = {"energy_kT": (r.energy_pN_nm[0] / m.kT).tolist(), "times_ns": r.times_ns.tolist(),
                         "hand_force_pN": r.hand_force_pN[0].tolist(), "hand_torque_pN_nm": r.hand_torque_pN_nm[0].tolist(),
                         "wall_s": time.time() - t}
        print(loop, sb, out[loop][sb]["energy_kT"][-1] - ref["energy_kT"], r.hand_force_pN[0, -1].tolist(), time.time() - t, flush=True)
        json.dump(out, open("rodbd_relax_forces.json", "w"))
