"""Study of the Brownian rod with RPY hydrodynamics (issue 14; numbers in docs/rod_bd.md, "The rod with HI").

equipartition: free rod of 10-bp segments (kappa0 = 0), exact equilibrium starts, RPY with and without the
metric drift, two time steps: ratio of the measured mean-square strains to the exact Haar-weighted values.
cost: microseconds per step against N with and without RPY (one thread).
metric: the metric drift resolved (128 trajectories, with/without it, Lanczos noise).
lac_speed: the 76-bp lac loop at 1 bp, simulated time per wall second with and without RPY.
relaxation: the end-to-end relaxation time of a free rod with and without RPY.
Run: PYTHONPATH=python python benchmarks/rodbd_hydro_study.py [equipartition|cost|metric|lac_speed|relaxation] (nice it).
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



def metric(n: int = 6, traj: int = 128, steps: int = 40000) -> None:
    """The metric drift resolved: RPY at 0.2 x the limit with and without it, and with the Lanczos noise."""
    for metric_on, noise in ((True, "cholesky"), (False, "cholesky"), (True, "lanczos")):
        m = RodModel(n, ds_nm=3.4, hydrodynamics="rpy", noise_method=noise, kappa0_per_nm=(0, 0, 0))
        dt = 0.2 * m.stability_limit_ns()
        t = time.time()
        r = dynamics.simulate(m, steps * dt, dt_ns=dt, record_every=20, trajectories=traj, seed=21,
                              start=theory.equilibrium_states(m, traj, 22), metric=metric_on)
        s = dynamics.summary(r)
        row = "  ".join(f"{k} {e['measured'] / e['expected_exact']:.4f}({1e4 * e['stderr'] / e['expected_exact']:.0f})"
                        for k, e in s["equipartition"].items())
        print(f"N={n} rpy/{noise} metric={metric_on} dt/limit=0.2 {traj}x{steps}: {row}  wall {time.time() - t:.0f} s", flush=True)


def lac_speed(steps: int = 200) -> None:
    """Simulated ns per wall second of the 76-bp lac loop at 1 bp, free draining and RPY (0.2 x their limits)."""
    from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution

    sol = lac_solution("U", 1.0)
    for hyd in ("none", "rpy"):
        m = model_of_solution(sol, 1, hydrodynamics=hyd)
        x, q = state_of_solution(m, sol)
        dt = 0.2 * m.stability_limit_ns()
        n = steps * (1 if hyd == "rpy" else 20)
        t = time.time()
        dynamics.simulate(m, n * dt * (1 + 1e-9), dt_ns=dt, record_every=n, start=(x, q), threads=1, seed=1)
        w = time.time() - t
        print(f"lac U 1 bp {hyd}: limit {m.stability_limit_ns():.3g} ns, {1e6 * w / n:.0f} us/step, "
              f"{n * dt / w:.3g} ns per wall second", flush=True)


def relaxation(n: int = 10, traj: int = 16, duration_ns: float = 2000.0) -> None:
    """Relaxation with and without HI: the autocorrelation of the squared end-to-end distance of a free rod of
    10-bp segments (integrated over lags while the correlation is above 0.05), against the slowest bending mode
    of the continuum free-free beam, tau_1 = zeta_perp L^4 / (A beta_1^4) (beta_1 = 4.730, Tirado zeta_perp;
    |R|^2 relaxes at about tau_1 / 2, the square of the mode amplitude)."""
    for hyd in ("none", "rpy"):
        m = RodModel(n, ds_nm=3.4, hydrodynamics=hyd, kappa0_per_nm=(0, 0, 0))
        dt = 0.2 * m.stability_limit_ns()
        rec = max(1, int(0.5 / dt))
        t = time.time()
        r = dynamics.simulate(m, duration_ns, dt_ns=dt, record_every=rec, trajectories=traj, seed=31,
                              start=theory.equilibrium_states(m, traj, 32))
        r2 = ((r.positions[:, :, -1] - r.positions[:, :, 0]) ** 2).sum(-1)
        d = r2 - r2.mean()
        nlag = d.shape[1] // 10
        acf = np.array([(d[:, : d.shape[1] - k] * d[:, k:]).mean() for k in range(nlag)]) / (d * d).mean()
        cut = int(np.argmax(acf < 0.05)) or nlag
        tau = float(acf[:cut].sum() * rec * dt)
        tau1 = m.zeta_perp * m.length_nm**4 / (m.A1_pN_nm2 * 4.730**4)
        print(f"N={n} {hyd}: integrated tau(|R|^2) {tau:.1f} ns, continuum free-draining tau_1/2 {tau1 / 2:.1f} ns, "
              f"wall {time.time() - t:.0f} s", flush=True)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "equipartition"
    {"equipartition": equipartition, "cost": cost, "metric": metric, "lac_speed": lac_speed, "relaxation": relaxation}[what]()
