"""Brownian dynamics with RPY hydrodynamic interactions: dnarod's step time against a NumPy/SciPy dense
Ermak-McCammon baseline (Cholesky each step), in the same run, at N = 30, 100, 300, 1000 beads.

Times are CPU seconds of this process per step (time.process_time: on a shared machine the wall time also
counts the waits for the core). Both do the same work per step, one trajectory on one core (set OPENBLAS_NUM_THREADS=1 / OMP_NUM_THREADS=1 for
a one-core NumPy): the dense RPY matrix, the correlated noise (Cholesky factor; dnarod also the Lanczos square
root), the drift M F of the bending force and the projection on the bond constraints along M C^T (chord
iteration with the Cholesky factor of K = C M C^T). The metric drift of a configuration-dependent mobility
(O(N^3), needed for the exact Boltzmann equilibrium) is timed separately for dnarod; the baseline has none.
Memory: the dense mobility and its factor, 2 (3N)^2 doubles (Cholesky noise, and the NumPy baseline); with the
Lanczos noise dnarod keeps no dense M: RPY pair tables 2 N^2, C M and K^-1 C M 3 N^2 each and K N^2 doubles.

    python benchmarks/bench_bd_hi.py [--beads 30,100,300,1000] [--repeats 3] [--work 3]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import scipy.linalg as sla

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel, initial_configurations
from dnarod.wlc.hydro import rpy_matrix


def numpy_step(x: np.ndarray, m: BeadRodModel, rng: np.random.Generator) -> np.ndarray:
    """One dense Ermak-McCammon step (bending force, RPY, Cholesky noise, projection along M C^T)."""
    n = len(x)
    a, eta, kT, dt, b = m.bead_radius_nm, m.eta, m.kT, m.dt, m.chain.segment_nm
    M = rpy_matrix(x, a, eta)
    L = np.linalg.cholesky(M)
    u = np.diff(x, axis=0)
    e = u / b
    c = np.einsum("ia,ia->i", e[:-1], e[1:])
    th = np.arccos(np.clip(c, -1, 1))
    dudc = -m.chain.g * kT * np.where(th > 1e-6, th / np.sin(np.maximum(th, 1e-12)), 1.0)
    f = np.zeros((n, 3))
    d0 = (e[1:] - c[:, None] * e[:-1]) / b
    d1 = (e[:-1] - c[:, None] * e[1:]) / b
    f[:-2] += dudc[:, None] * d0
    f[1:-1] += -dudc[:, None] * d0 + dudc[:, None] * d1
    f[2:] += -dudc[:, None] * d1
    C = np.zeros((n - 1, 3 * n))
    idx = np.arange(n - 1)
    for al in range(3):
        C[idx, 3 * idx + al] = -u[:, al]
        C[idx, 3 * idx + 3 + al] = u[:, al]
    CM = C @ M
    K = sla.cho_factor(CM @ C.T, lower=True)
    y = x.ravel() + dt * (M @ f.ravel()) + math.sqrt(2 * kT * dt) * (L @ rng.standard_normal(3 * n))
    lam = np.zeros(n - 1)
    z = y.copy()
    for _ in range(60):
        dd = np.diff(z.reshape(n, 3), axis=0)
        g = np.einsum("ia,ia->i", dd, dd) - b * b
        if np.abs(g).max() < 1e-11 * b * b:
            break
        lam += sla.cho_solve(K, -0.5 * g)
        z = y + CM.T @ lam
    return z.reshape(n, 3)


def dnarod_rate(m: BeadRodModel, x0: np.ndarray, steps: int) -> tuple[float, float]:
    """CPU seconds per step and Lanczos iterations per step."""
    k = m.kernel
    t = time.process_time()
    out = m.integrate(k.equilibrium, steps, steps, 0, np.array([0], dtype=np.uint64), np.ascontiguousarray(x0[None]),
                      False, 1)
    return (time.process_time() - t) / steps, float(np.sum(out["lanczos_iterations"])) / steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--beads", default="30,100,300,1000")
    ap.add_argument("--repeats", type=int, default=3, help="alternating measurements per contender (best kept)")
    ap.add_argument("--work", type=float, default=10.0, help="steps per measurement = work x 1e7 / beads^3 (2 to 2000)")
    args = ap.parse_args()
    for nb in map(int, args.beads.split(",")):
        chain = DiscreteWLC(10.0 * (nb - 1))
        x0 = initial_configurations(chain, np.array([0]), seed=1)[0]
        steps = max(2, min(2000, int(args.work * 1e7 / nb**3)))
        # dense path: M and its Cholesky factor (3N)^2 each; Lanczos path: the RPY pair tables 2 N^2, C M and
        # K^-1 C M 3 N^2 each, K N^2 (doubles)
        row: dict = {"beads": nb, "steps": steps, "memory_dense_MB": 2 * (3 * nb) ** 2 * 8 / 1e6,
                     "memory_lanczos_MB": 9 * nb**2 * 8 / 1e6}
        base = BeadRodModel(chain, hydrodynamics="rpy", metric=False, noise_method="cholesky")
        variants = [(noise, metric) for noise in ("cholesky", "lanczos") for metric in (False, True)
                    if not (metric and nb > 300)]  # the O(N^3) metric drift at N = 1000 takes seconds per step
        times: dict[str, list[float]] = {}
        # alternate the contenders `repeats` times and keep each one's best: on a shared machine the load
        # changes between measurements, and the minimum is the least disturbed one
        for _ in range(args.repeats):
            rng = np.random.default_rng(0)
            x = x0.copy()
            t = time.process_time()
            for _ in range(steps):
                x = numpy_step(x, base, rng)
            times.setdefault("numpy_cholesky_s_per_step", []).append((time.process_time() - t) / steps)
            for noise, metric in variants:
                mm = BeadRodModel(chain, hydrodynamics="rpy", metric=metric, noise_method=noise)
                key = f"dnarod_{noise}{'_metric' if metric else ''}_s_per_step"
                dt, iters = dnarod_rate(mm, x0, steps)
                times.setdefault(key, []).append(dt)
                if noise == "lanczos" and not metric:
                    row["lanczos_iterations_per_step"] = iters
        row.update({k: min(v) for k, v in times.items()})
        row["speedup_cholesky"] = row["numpy_cholesky_s_per_step"] / row["dnarod_cholesky_s_per_step"]
        row["speedup_lanczos"] = row["numpy_cholesky_s_per_step"] / row["dnarod_lanczos_s_per_step"]
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
