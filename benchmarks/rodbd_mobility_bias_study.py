"""Per-joint bending of a free rod against the exact (N- and end-independent) expectation, with the node
friction anisotropy xi_perp / xi_par set by hand (session 6, docs/rod_bd.md "Drag and noise"): the
local-mobility path of the explicit step had the Ito drift kT div M and the Fixman force of C M C^T but not the
projection drift of a configuration-dependent M (P sum_j (d_j M)(C^T K^-1 C M)_{., j}, `src/bd/hi.rs`), and
paired its noise with M^(1/2) of the wrong step; this study showed the dt-independent bias at an exaggerated
anisotropy, and that the fix removes it.

    python benchmarks/rodbd_mobility_bias_study.py RATIO N TRAJECTORIES STEPS DT_FRACTION

Session 6 (10-bp segments, A = 205.8 pN nm^2, exact starts, record every 20 steps, stderr from the scatter
of the trajectory means): N = 4, 64 x 100 000 steps, bend / exact = 0.9995(20) isotropic (ratio 1),
0.9990(22) at ratio 1.5 (the physical Tirado ratio is 1.3-1.5), 1.0043(30) at 5, 1.0246(23) at 0.2 and
1.0241(31) at 0.2 with dt = 0.03 x the limit (so not an O(dt) error); twist exact in all. After the fix
(`constraints::add_metric_local` and the noise pairing of `integrator::step`): 0.9994(21) at 0.2, 1.0001(30)
at 5.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.theory import equilibrium_states, strain_mean_square

A = 205.8


def run(ratio: float, n: int, m: int, steps: int, frac: float) -> dict:
    class Aniso(RodModel):
        """The rod with node frictions (xi, ratio xi) along and across the tangent, xi = zeta_iso ds."""

        @property
        def bead_friction_par_perp(self) -> tuple[float, float]:
            return self.bead_friction, self.bead_friction * ratio

    model = Aniso(n_segments=n, ds_nm=3.4, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
    x0, q0 = equilibrium_states(model, m, seed=21)
    dt = frac * model.stability_limit_ns()
    r = simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=20, trajectories=m, seed=22, start=(x0, q0))
    ex = strain_mean_square(model)[0]
    per = (r.strains() ** 2).mean(axis=1)  # (m, N - 1, 3)
    pooled = per.mean(axis=1) / ex
    bend = pooled[:, :2].mean(axis=1)
    return {"ratio": ratio, "N": n, "dt_fraction": frac, "bend": float(bend.mean()),
            "bend_stderr": float(bend.std(ddof=1) / np.sqrt(m)), "twist": float(pooled[:, 2].mean()),
            "twist_stderr": float(pooled[:, 2].std(ddof=1) / np.sqrt(m)),
            "per_joint_bend": (per.mean(0)[:, :2].mean(1) / ex[:2].mean()).round(4).tolist()}


if __name__ == "__main__":
    a = sys.argv[1:]
    print(json.dumps(run(float(a[0]), int(a[1]), int(a[2]), int(a[3]), float(a[4]))))
