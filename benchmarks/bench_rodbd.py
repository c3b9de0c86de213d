"""Brownian Kirchhoff rod (issue 12): cost per step vs N, the 76-bp lac loop at 1 bp against the issue's
goal, and (if PyElastica is installed: ``pip install pyelastica``, a benchmark-only peer) the step rate and
simulated time per wall second against PyElastica's damped Cosserat rod of 30 elements.

Every number is measured on one thread in this run. PyElastica integrates a different model (inertial,
extensible and shearable Cosserat rod with a linear damper); each program runs at the largest time step it
is stable at for the same rod (DNA stiffness, 30 elements of 3.4 nm): dnarod at its explicit Brownian limit
x 0.5 (noise off, the relaxation that is comparable), PyElastica at the step found by halving from 0.1 ns
until a damped run of 200 steps from a small random velocity stays finite and bounded; dnarod's implicit step
(unconditionally stable; with the Newton rescue it also runs at 10 bp) at 30 x the explicit limit is a further
row. The implicit rows: the lac loop at 1 bp beside the explicit one of the same run, and its cost per step vs N
at 1 bp.
"""

from __future__ import annotations

import math
import time

import numpy as np

from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.theory import equilibrium_states

A = 205.8


def _steps_per_s(model: RodModel, steps: int, dt_fraction: float = 0.1, noise: bool = True,
                 integrator: str = "explicit") -> float:
    x0, q0 = equilibrium_states(model, 1, seed=1)
    dt = dt_fraction * model.stability_limit_ns()
    t = time.perf_counter()
    simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x0, q0), threads=1, noise=noise,
             integrator=integrator)
    return steps / (time.perf_counter() - t)


def _cost_rows(quick: bool) -> list[dict]:
    rows = []
    per = {}
    for n in (30, 300) if quick else (30, 100, 300, 1000, 3000):
        model = RodModel(n_segments=n, ds_nm=3.4, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
        steps = max(200, int(2e6 / n)) if not quick else max(100, int(3e5 / n))
        rate = _steps_per_s(model, steps)
        per[n] = 1e6 / rate
        rows.append({"name": f"rod BD cost per step, N = {n}", "unit": "us/step", "baseline": per[min(per)] * n / min(per),
                     "value": per[n], "ratio": per[min(per)] * n / min(per) / per[n],
                     "note": "baseline: linear extrapolation from the smallest N (ratio 1 = O(N))"})
    return rows


def _elec_rows(quick: bool) -> list[dict]:
    """Cost per step with the Debye-Hueckel self-interaction (10 mM, Manning charge, 3.4-nm segments): the
    point-charge kernel of ``src/elec.rs`` (all pairs below 64 points, a cell list of the cutoff, 6 Debye
    lengths, above), so O(N) once the rod is longer than the cutoff; the ratio is to the linear
    extrapolation from the smallest N (1 = O(N))."""
    from dnarod.electrostatics import DebyeHuckel

    rows, per = [], {}
    for n in (30, 100) if quick else (30, 100, 300, 1000):
        model = RodModel(n_segments=n, ds_nm=3.4, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0),
                         electrostatics=DebyeHuckel(10.0))
        steps = max(50, int(1e5 / n)) if quick else max(100, int(1e6 / n))
        per[n] = 1e6 / _steps_per_s(model, steps)
        n0 = min(per)
        rows.append({"name": f"rod BD + DH (10 mM) cost per step, N = {n}", "unit": "us/step",
                     "baseline": per[n0] * n / n0, "value": per[n], "ratio": per[n0] * n / n0 / per[n],
                     "note": "baseline: linear extrapolation from the smallest N (ratio 1 = O(N))"})
    return rows


def _lac_row(quick: bool) -> dict:
    from dnarod.rodbd.lacloop import DEFAULT_LOOP_DT_FRACTION
    from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution

    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 1)
    x, q = state_of_solution(model, sol)
    dt = DEFAULT_LOOP_DT_FRACTION * model.stability_limit_ns()
    steps = 20_000 if quick else 200_000
    t = time.perf_counter()
    simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x, q), threads=1)
    w = time.perf_counter() - t
    ns_per_s = steps * dt / w
    goal = 1e4 / 60.0  # 10 us in one minute
    return {"name": "76-bp lac loop at 1 bp, 298 K", "unit": "simulated ns per wall s", "baseline": goal,
            "value": ns_per_s, "ratio": ns_per_s / goal, "goal": ">= 1 (10 us in < 1 min)",
            "note": f"explicit step dt = {dt:.2e} ns ({DEFAULT_LOOP_DT_FRACTION} x limit), {1e6 * w / steps:.1f} us/step"}


def _lac_implicit_rows(quick: bool, explicit: dict) -> list[dict]:
    """The lac loop at 1 bp with the implicit integrator (thermal, 298 K, from the BVP state) at its default step
    and at 300 x the explicit limit (the largest step with bending within ~5 %: docs/rod_bd.md), beside the
    explicit row of the same run."""
    from dnarod.rodbd.dynamics import DEFAULT_IMPLICIT_DT_FRACTION
    from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution

    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 1)
    x, q = state_of_solution(model, sol)
    goal = 1e4 / 60.0
    rows = []
    for frac in (DEFAULT_IMPLICIT_DT_FRACTION, 300.0):
        dt = frac * model.stability_limit_ns()
        steps = 300 if quick else 3000
        t = time.perf_counter()
        r = simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x, q), threads=1,
                     integrator="implicit")
        w = time.perf_counter() - t
        ns_per_s = steps * dt / w
        rows += [{"name": f"76-bp lac loop at 1 bp, 298 K, implicit {frac:g} x limit", "unit": "simulated ns per wall s",
                  "baseline": goal, "value": ns_per_s, "ratio": ns_per_s / goal, "goal": ">= 1 (10 us in < 1 min)",
                  "note": f"implicit dt = {dt:.2e} ns, {1e6 * w / steps:.0f} us/step, "
                          f"{int(r.fallbacks.sum())} of {steps} steps split"},
                 {"name": f"lac loop at 1 bp: implicit ({frac:g} x) / explicit simulated time per wall s", "unit": "ratio",
                  "baseline": explicit["value"], "value": ns_per_s, "ratio": ns_per_s / explicit["value"],
                  "note": "same run, explicit at its default step"}]
    return rows


def _implicit_cost_rows(quick: bool) -> list[dict]:
    """Cost per implicit step vs N (1-bp segments, thermal, default step): O(N) expected (banded solve)."""
    from dnarod.rodbd.dynamics import DEFAULT_IMPLICIT_DT_FRACTION

    rows, per = [], {}
    for n in (30, 300) if quick else (30, 100, 300, 1000, 3000):
        model = RodModel(n_segments=n, ds_nm=0.34)
        x0, q0 = equilibrium_states(model, 1, seed=1)
        dt = DEFAULT_IMPLICIT_DT_FRACTION * model.stability_limit_ns()
        steps = max(20, int((2e4 if quick else 1e5) / n))
        t = time.perf_counter()
        simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x0, q0), threads=1,
                 integrator="implicit")
        per[n] = 1e6 * (time.perf_counter() - t) / steps
        n0 = min(per)
        rows.append({"name": f"rod BD implicit cost per step, 1 bp, N = {n}", "unit": "us/step",
                     "baseline": per[n0] * n / n0, "value": per[n], "ratio": per[n0] * n / n0 / per[n],
                     "note": "baseline: linear extrapolation from the smallest N (ratio 1 = O(N))"})
    return rows


def _elastica_rows(quick: bool) -> list[dict]:
    try:
        import elastica as ea
    except ImportError:
        return []
    n, ds, radius = 30, 3.4, 1.0
    L = n * ds
    E = A / (math.pi * radius**4 / 4)  # A = E I (pN nm^2 / nm^4 = pN/nm^2)
    density = 1.7e-3  # 1.7 g/cm^3 in pN ns^2 nm^-4 (1 kg = 1e21 pN ns^2 / nm)

    def run_elastica(dt: float, final: float) -> tuple[bool, float, int]:
        class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Damping):
            pass

        sim = Sim()
        rod = ea.CosseratRod.straight_rod(n, np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), L,
                                          radius, density, youngs_modulus=E, shear_modulus=E / 1.5)
        sim.append(rod)
        # a small random initial velocity: an unstable step blows it up, a stable one damps it
        rod.velocity_collection[:] += 0.01 * np.random.default_rng(1).normal(size=rod.velocity_collection.shape)
        x0 = rod.position_collection.copy()
        sim.dampen(rod).using(ea.AnalyticalLinearDamper, damping_constant=1.0, time_step=dt)
        sim.finalize()
        steps = int(final / dt)
        t = time.perf_counter()
        ea.integrate(ea.PositionVerlet(), sim, final, steps, progress_bar=False)
        w = time.perf_counter() - t
        ok = bool(np.all(np.isfinite(rod.position_collection))) and float(np.abs(rod.position_collection - x0).max()) < 0.1 * L
        return ok, w, steps

    dt = 0.1
    while dt > 1e-12:
        ok, _, _ = run_elastica(dt, 200 * dt)
        if ok:
            break
        dt /= 2
    ok, w, steps = run_elastica(dt, (200 if quick else 2000) * dt)
    el_rate, el_sim = steps / w, steps * dt / w
    model = RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
    rate = _steps_per_s(model, 20_000 if quick else 200_000, dt_fraction=0.5, noise=False)
    sim_rate = rate * 0.5 * model.stability_limit_ns()
    # the implicit step at 30 x the explicit limit (noise off, the relaxation): unconditionally stable, so this
    # is a chosen accurate step, not the largest stable one
    irate = _steps_per_s(model, 500 if quick else 5000, dt_fraction=30.0, noise=False, integrator="implicit")
    isim = irate * 30.0 * model.stability_limit_ns()
    return [{"name": "steps/s vs PyElastica (30 elements)", "unit": "steps/s", "baseline": el_rate, "value": rate,
             "ratio": rate / el_rate, "goal": ">= 10x", "note": f"PyElastica dt = {dt:.3g} ns"},
            {"name": "simulated time per wall s vs PyElastica", "unit": "ns/s", "baseline": el_sim, "value": sim_rate,
             "ratio": sim_rate / el_sim, "goal": ">= 1000x", "note": "each at its largest stable step"},
            {"name": "simulated time per wall s vs PyElastica, dnarod implicit 30 x limit", "unit": "ns/s",
             "baseline": el_sim, "value": isim, "ratio": isim / el_sim, "goal": ">= 1000x",
             "note": f"dnarod implicit dt = {30.0 * model.stability_limit_ns():.3g} ns (noise off)"}]


def run(quick: bool) -> list[dict]:
    lac = _lac_row(quick)
    return [*_cost_rows(quick), *_elec_rows(quick), lac, *_lac_implicit_rows(quick, lac), *_implicit_cost_rows(quick),
            *_elastica_rows(quick)]
