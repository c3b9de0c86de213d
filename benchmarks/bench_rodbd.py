"""Brownian Kirchhoff rod (issue 12): cost per step vs N, the 76-bp lac loop at 1 bp against the issue's
goal, and (if PyElastica is installed: ``pip install pyelastica``, a benchmark-only peer) the step rate and
simulated time per wall second against PyElastica's damped Cosserat rod of 30 elements.

Every number is measured on one thread in this run. PyElastica integrates a different model (inertial,
extensible and shearable Cosserat rod with a linear damper); each program runs at the largest time step it
is stable at for the same rod (DNA stiffness, 30 elements of 3.4 nm), both found by the same search
(``_largest_stable``; dnarod's is capped by its analytic explicit limit, which it refuses to exceed), and
both are timed in CPU seconds of this process (`_elastica_rows`; the least of five runs, and the range of the
ratio over the five run pairs). dnarod's implicit step (unconditionally stable) has no largest stable step: its
rows take the largest multiple of the explicit limit whose noise-off relaxation path agrees with the explicit
one (`implicit_path`, `PATH_TOLERANCE`: 1 % of the energy drop and 0.05 nm at every node), over the whole path
and after its first `PATH_LATE_NS` (the fast modes' transient), and 30 x (the former row) with its path errors; the
error-controlled noise-off relaxation (``adaptive=True``, `adaptive_path`) over the whole path with its path errors. The implicit rows: the lac loop at 1 bp beside
the explicit one of the same run, and its cost per step vs N at 1 bp.
"""

from __future__ import annotations

import importlib.util
import math
import time

import numpy as np

from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import DEFAULT_DT_FRACTION, simulate
from dnarod.rodbd.model import energy
from dnarod.rodbd.theory import equilibrium_states

A = 205.8


def _steps_per_s(model: RodModel, steps: int, dt_fraction: float = 0.1, noise: bool = True,
                 integrator: str = "explicit") -> float:
    """Steps per CPU second of this process (one thread; CPU time, so that a loaded machine's waits do not count)."""
    x0, q0 = equilibrium_states(model, 1, seed=1)
    dt = dt_fraction * model.stability_limit_ns()
    t = time.process_time()
    simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x0, q0), threads=1, noise=noise,
             integrator=integrator)
    return steps / (time.process_time() - t)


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


def _lac_accuracy(frac: float, quick: bool, limit_ns: float, integrator: str = "implicit") -> str:
    """<E> - E_min of the thermal 1-bp lac U loop (isotropic bending, as the speed rows) at ``frac`` x the
    explicit limit against the harmonic (degrees of freedom)/2, as a note: the speed rows are worth only as much
    as the step's accuracy (docs/rod_bd.md: the default step is exact to 4 sigma at 30 x only)."""
    from dnarod.rodbd.lacloop import thermal_loop

    if quick:
        # the loop's slowest modes relax in ~2-17 ns: a quick run's burn-in and windows are too short for an
        # energy with a trustworthy error bar
        return "accuracy: full mode only"
    dur, burn = 60.0, 20.0
    s, _ = thermal_loop("U", anisotropy=1.0, segment_bp=1, duration_ns=dur, burn_in_ns=burn, trajectories=2,
                        threads=1, seed=1, integrator=integrator, dt_ns=frac * limit_ns)
    e, se, h = s["energy_above_minimum_kT"], s["energy_above_minimum_stderr_kT"], s["energy_above_minimum_harmonic_kT"]
    return (f"<E> - E_min = {e:.1f} +- {se:.1f} kT against the harmonic {h:g} ({(e - h) / se:+.1f} sigma; 2 x "
            f"{dur - burn:g} ns after {burn:g} ns burn-in)")


def _lac_implicit_rows(quick: bool, explicit: dict) -> list[dict]:
    """The lac loop at 1 bp with the implicit integrator (thermal, 298 K, from the BVP state) at its default step
    and at 300 / 1000 / 3000 x the explicit limit, and with the split one at 1000 / 3000 x, beside the explicit row
    of the same run, each with its accuracy (`_lac_accuracy`: of the implicit rows only the default step is
    accurate; the split rows are; docs/rod_bd.md)."""
    from dnarod.rodbd.dynamics import DEFAULT_IMPLICIT_DT_FRACTION
    from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution

    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 1)
    x, q = state_of_solution(model, sol)
    goal = 1e4 / 60.0
    rows = []
    # the split step (integrator="split") is the one whose measure stays right at 1000-3000 x (docs/rod_bd.md)
    cases = [("implicit", f) for f in (DEFAULT_IMPLICIT_DT_FRACTION, 300.0, 1000.0, 3000.0)] + [
        ("split", f) for f in (1000.0, 3000.0)]
    for integ, frac in cases:
        dt = frac * model.stability_limit_ns()
        steps = 300 if quick else 3000
        t = time.perf_counter()
        r = simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x, q), threads=1,
                     integrator=integ)
        w = time.perf_counter() - t
        ns_per_s = steps * dt / w
        acc = _lac_accuracy(frac, quick, model.stability_limit_ns(), integ)
        rows += [{"name": f"76-bp lac loop at 1 bp, 298 K, {integ} {frac:g} x limit", "unit": "simulated ns per wall s",
                  "baseline": goal, "value": ns_per_s, "ratio": ns_per_s / goal, "goal": ">= 1 (10 us in < 1 min)",
                  "note": f"{integ} dt = {dt:.2e} ns, {1e6 * w / steps:.0f} us/step, "
                          f"{int(r.fallbacks.sum())} of {steps} steps split; {acc}"},
                 {"name": f"lac loop at 1 bp: {integ} ({frac:g} x) / explicit simulated time per wall s", "unit": "ratio",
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


def _largest_stable(ok, dt_max: float, rel: float = 0.02) -> float:
    """The largest step dt <= dt_max with ok(dt), found the same way for both programs: dt_max if it passes,
    else halving until a step passes, then bisection (geometric) between it and its double to ``rel``."""
    if ok(dt_max):
        return dt_max
    hi = dt_max
    lo = dt_max / 2
    while not ok(lo):
        hi, lo = lo, lo / 2
        if lo < 1e-12 * dt_max:
            raise RuntimeError("no stable step found")
    while hi / lo > 1 + rel:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


PATH_TOLERANCE = (0.01, 0.05)
"""Agreement of the implicit noise-off relaxation with the explicit one (`implicit_path`): the largest energy
difference along the path as a fraction of the energy drop, and the largest node distance (nm)."""

PATH_LATE_NS = 50.0
"""The late part of the relaxation path (t >= this, after the fast modes have relaxed), judged apart."""


def implicit_path(model: RodModel, start: tuple[np.ndarray, np.ndarray], horizon_ns: float,
                  fractions: tuple[float, ...]) -> list[dict]:
    """The implicit step's noise-off relaxation path against the explicit one, for each integer multiple f of the
    explicit limit in ``fractions``: energy, end-to-end distance and every node at each implicit step t = j f lim up
    to ``horizon_ns``, against the explicit path at 0.05 x the limit (records every 20 steps, i.e. every lim). The
    reference's own error is bounded by the explicit path at 0.1 x (`ref_*`: first order, so about its error).
    Returns per f the largest |dE| / (E(0) - E(end)), node distance (nm) and |dR| (nm), over the whole path and
    for t >= PATH_LATE_NS."""
    lim = model.stability_limit_ns()
    kT = model.kT

    def path(dt: float, every: int, steps: int, integrator: str) -> tuple[np.ndarray, np.ndarray]:
        r = simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=every, start=start, threads=1, noise=False,
                     integrator=integrator)
        return r.energy_pN_nm[0] / kT, r.positions[0]

    nrec = int(horizon_ns / lim)
    e_ref, x_ref = path(0.05 * lim, 20, 20 * nrec, "explicit")
    e_chk, x_chk = path(0.1 * lim, 10, 10 * nrec, "explicit")
    e0 = float(np.ravel(energy(model, start[1]))[0]) / kT
    drop = e0 - float(e_ref[-1])
    rows = []
    for f in fractions:
        k = int(round(f))
        steps = nrec // k
        e_i, x_i = path(k * lim, 1, steps, "implicit")
        idx = np.arange(1, steps + 1) * k - 1  # the reference's records at t = j k lim
        t = (idx + 1) * lim
        late = t >= PATH_LATE_NS
        out = {"f": k, "steps": steps}
        for name, (e, x) in (("", (e_i, x_i)), ("ref_", (e_chk[idx], x_chk[idx]))):
            de = np.abs(e - e_ref[idx]) / drop
            dx = np.linalg.norm(x - x_ref[idx], axis=-1).max(axis=1)
            dr = np.abs(np.linalg.norm(x[:, -1] - x[:, 0], axis=-1) - np.linalg.norm(x_ref[idx, -1] - x_ref[idx, 0], axis=-1))
            out.update({f"{name}energy": float(de.max()), f"{name}node_nm": float(dx.max()), f"{name}end_to_end_nm": float(dr.max()),
                        f"{name}energy_late": float(de[late].max()), f"{name}node_late_nm": float(dx[late].max())})
        out["t_worst_ns"] = float(t[int(np.abs(e_i - e_ref[idx]).argmax())])
        out["energy_at"] = {round(float(t[j]), 2): (round(float(e_ref[idx][j]), 3), round(float(e_i[j]), 3))
                            for j in (0, 1, 4, 19, 99) if j < steps}
        rows.append(out)
    return rows


ADAPTIVE_RECORDS = 40
"""Records of the adaptive path check (`adaptive_path`): log-spaced over the reference's records."""


def adaptive_path(model: RodModel, start: tuple[np.ndarray, np.ndarray], horizon_ns: float,
                  atol_nm: float) -> dict:
    """The error-controlled noise-off relaxation (``simulate(..., adaptive=True)``, first step 0.1 x the limit)
    against the explicit path at 0.05 x the limit as in `implicit_path`, at ``ADAPTIVE_RECORDS`` record times
    log-spaced over the reference's records (t = lim .. horizon_ns; the steps land on them, which they barely
    constrain: the accepted steps grow ~1.2-1.5 x each). The same measures as `implicit_path` (keys without
    ``f``), plus the controller's counts."""
    lim = model.stability_limit_ns()
    kT = model.kT
    nrec = int(horizon_ns / lim)
    ref = simulate(model, (20 * nrec + 0.5) * 0.05 * lim, dt_ns=0.05 * lim, record_every=20, start=start, threads=1,
                   noise=False)
    idx = np.unique(np.geomspace(1, nrec, ADAPTIVE_RECORDS).astype(int)) - 1
    t = ref.times_ns[idx]
    r = simulate(model, float(t[-1]), dt_ns=0.1 * lim, start=start, threads=1, noise=False, integrator="implicit",
                 adaptive=True, atol_nm=atol_nm, record_times_ns=t)
    e_ref, x_ref = ref.energy_pN_nm[0, idx] / kT, ref.positions[0, idx]
    e, x = r.energy_pN_nm[0] / kT, r.positions[0]
    drop = float(np.ravel(energy(model, start[1]))[0]) / kT - float(ref.energy_pN_nm[0, -1]) / kT
    de = np.abs(e - e_ref) / drop
    dx = np.linalg.norm(x - x_ref, axis=-1).max(axis=1)
    dr = np.abs(np.linalg.norm(x[:, -1] - x[:, 0], axis=-1) - np.linalg.norm(x_ref[:, -1] - x_ref[:, 0], axis=-1))
    late = t >= PATH_LATE_NS
    return {"energy": float(de.max()), "node_nm": float(dx.max()), "end_to_end_nm": float(dr.max()),
            "energy_late": float(de[late].max()), "node_late_nm": float(dx[late].max()),
            "t_worst_ns": float(t[int(de.argmax())]), "records": int(t.size),
            **{k: int(r.adaptive[k][0]) for k in ("accepted", "rejected", "failed")},
            "h_max_x_limit": float(r.adaptive["h_max_ns"][0] / lim), "times_ns": t}


def _agrees(row: dict, late: bool = False) -> bool:
    sfx = "_late" if late else ""
    return row["energy" + sfx] <= PATH_TOLERANCE[0] and row["node" + sfx + "_nm"] <= PATH_TOLERANCE[1]


ELASTICA_ROD = (30, 3.4, 1.0)  # elements, length of one (nm), radius (nm)


def run_elastica(dt: float, steps: int) -> tuple[bool, float]:
    """PyElastica's rod of `_elastica_rows` (30 elements of 3.4 nm, DNA stiffness, its AnalyticalLinearDamper and
    PositionVerlet): `steps` steps of `dt` ns; (stable, CPU seconds). Needs ``elastica``."""
    import elastica as ea

    n, ds, radius = ELASTICA_ROD
    L = n * ds
    E = A / (math.pi * radius**4 / 4)  # A = E I (pN nm^2 / nm^4 = pN/nm^2)
    density = 1.7e-3  # 1.7 g/cm^3 in pN ns^2 nm^-4 (1 kg = 1e21 pN ns^2 / nm)

    class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Damping):
        pass

    sim = Sim()
    rod = ea.CosseratRod.straight_rod(n, np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), L,
                                      radius, density, youngs_modulus=E, shear_modulus=E / 1.5)
    sim.append(rod)
    # a small random initial velocity: an unstable step blows it up, a stable one damps it
    rod.velocity_collection[:] += 0.01 * np.random.default_rng(1).normal(size=rod.velocity_collection.shape)
    x0, v0 = rod.position_collection.copy(), float(np.abs(rod.velocity_collection).max())
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, damping_constant=1.0, time_step=dt)
    sim.finalize()
    c = time.process_time()
    ea.integrate(ea.PositionVerlet(), sim, steps * dt, steps, progress_bar=False)
    cpu = time.process_time() - c
    xs, vs = rod.position_collection, rod.velocity_collection
    ok = (bool(np.all(np.isfinite(xs)) and np.all(np.isfinite(vs))) and float(np.abs(xs - x0).max()) < 0.1 * L
          and float(np.abs(vs).max()) <= 10 * v0)
    return ok, cpu


def _elastica_rows(quick: bool) -> list[dict]:
    """dnarod against PyElastica (30 elements of 3.4 nm, DNA bending stiffness, its damped Cosserat rod), in
    steps and simulated time per CPU second of this process (one core each: PyElastica's numba kernels and
    dnarod's threads=1; CPU time, not wall time, so that the load of a shared machine does not enter).

    The time step of each is its largest stable one, found by the same procedure (`_largest_stable`, 2 %):
    a run of 2000 steps from a perturbed rod must stay finite and must not gain energy (PyElastica: damped,
    from a small random velocity, positions within 0.1 L and the largest speed not above 10 x the start's;
    dnarod: noise off from a thermal state, the elastic energy at the end not above the start's). dnarod
    refuses steps above its analytic explicit limit (the zigzag bending mode; exact for the straight rod), so
    its search starts there. The timed runs are longer runs at the steps found (stepped down by 2 % if one
    fails; the least CPU time of three). Both are deterministic relaxations (PyElastica has no thermal
    noise); the thermal dnarod step (298 K, Fixman metric and noise, at the default dt) is reported beside."""
    if importlib.util.find_spec("elastica") is None:
        return []
    n, ds = ELASTICA_ROD[:2]
    model = RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
    lim = model.stability_limit_ns()
    x0, q0 = equilibrium_states(model, 1, seed=1)

    def run_dnarod(dt: float, steps: int, noise: bool = False) -> tuple[bool, float]:
        c = time.process_time()
        try:
            r = simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x0, q0), threads=1,
                         noise=noise)
        except (RuntimeError, ValueError):
            return False, time.process_time() - c
        cpu = time.process_time() - c
        e0 = float(np.ravel(energy(model, q0))[0])
        return noise or bool(np.isfinite(r.energy_pN_nm[0, -1]) and r.energy_pN_nm[0, -1] <= e0), cpu

    def timed(run, dt: float, steps: int, repeats: int = 5, **kw) -> tuple[float, list[float]]:
        """(dt, CPU times of `repeats` runs): the same for both programs; the least counts (load spikes), the
        spread over the repeats is reported."""
        for _ in range(5):
            ok, cpu = run(dt, steps, **kw)
            if ok:
                return dt, [cpu, *(run(dt, steps, **kw)[1] for _ in range(repeats - 1))]
            dt *= 0.98
        raise RuntimeError(f"no stable long run near dt = {dt:g} ns")

    def run_implicit(dt: float, steps: int) -> tuple[bool, float]:
        c = time.process_time()
        simulate(model, (steps + 0.5) * dt, dt_ns=dt, record_every=steps, start=(x0, q0), threads=1, noise=False,
                 integrator="implicit")
        return True, time.process_time() - c

    el_steps, our_steps, im_steps = (2000, 20_000, 500) if quick else (20_000, 200_000, 5000)
    el_dt = _largest_stable(lambda dt: run_elastica(dt, 2000)[0], 0.1)
    el_dt, el_cpus = timed(run_elastica, el_dt, el_steps)
    our_dt = _largest_stable(lambda dt: run_dnarod(dt, 2000)[0], lim)
    our_dt, our_cpus = timed(run_dnarod, our_dt, our_steps)
    th_dt = DEFAULT_DT_FRACTION * lim
    _, th_cpus = timed(run_dnarod, th_dt, our_steps, noise=True)
    el_cpu, our_cpu, th_cpu = min(el_cpus), min(our_cpus), min(th_cpus)
    el_rate, rate, th_rate = el_steps / el_cpu, our_steps / our_cpu, our_steps / th_cpu
    el_sim, sim_rate = el_rate * el_dt, rate * our_dt

    def spread(cpus: list[float], steps: int, dt: float) -> str:
        """Range of the ratio of simulated time per CPU s over the repeats (i-th run against PyElastica's i-th)."""
        r = [steps * dt / c / (el_steps * el_dt / e) for c, e in zip(cpus, el_cpus)]
        return f"{min(r):.0f}-{max(r):.0f} over {len(r)} repeat pairs"

    # the implicit step (unconditionally stable, noise off: the relaxation) at the largest multiple of the limit
    # whose relaxation path agrees with the explicit one (PATH_TOLERANCE), over the whole path and after
    # PATH_LATE_NS; and at 30 x (the former row)
    paths = implicit_path(model, (x0, q0), 300.0 if quick else 1000.0, (1, 2, 3, 5, 10, 20, 30, 50, 100))
    best = {late: max((r["f"] for r in paths if _agrees(r, late)), default=None) for late in (False, True)}
    rows = [{"name": "steps per CPU s vs PyElastica (30 elements, noise off)", "unit": "steps/s", "baseline": el_rate,
             "value": rate, "ratio": rate / el_rate, "goal": ">= 10x",
             "note": f"{1e6 / rate:.2f} us/step against {1e6 / el_rate:.1f} (least of {len(our_cpus)}; ratio "
                     f"{min(e / el_steps * our_steps / c for c, e in zip(our_cpus, el_cpus)):.2f}-"
                     f"{max(e / el_steps * our_steps / c for c, e in zip(our_cpus, el_cpus)):.2f} over the repeat pairs)"},
            {"name": "thermal steps per CPU s vs PyElastica (298 K, Fixman metric)", "unit": "steps/s",
             "baseline": el_rate, "value": th_rate, "ratio": th_rate / el_rate,
             "note": f"{1e6 / th_rate:.2f} us/step at the default dt {th_dt:.3g} ns"},
            {"name": "simulated time per CPU s vs PyElastica", "unit": "ns/s", "baseline": el_sim, "value": sim_rate,
             "ratio": sim_rate / el_sim, "goal": ">= 1000x",
             "note": f"largest stable steps: dnarod {our_dt:.3g} ns ({our_dt / lim:.2f} x its limit), "
                     f"PyElastica {el_dt:.3g} ns; ratio {spread(our_cpus, our_steps, our_dt)}"}]
    for label, f in (("whole path", best[False]), (f"path after {PATH_LATE_NS:g} ns", best[True]), ("chosen 30 x", 30)):
        if f is None:
            rows.append({"name": f"dnarod implicit, {label}: no multiple of the limit agrees", "unit": "ns/s",
                         "baseline": el_sim, "value": float("nan"), "ratio": float("nan"), "note": str(paths)})
            continue
        p = next(r for r in paths if r["f"] == f)
        _, cpus = timed(run_implicit, f * lim, im_steps)
        isim = im_steps * f * lim / min(cpus)
        rows.append({"name": f"simulated time per CPU s vs PyElastica, dnarod implicit {f} x limit ({label})",
                     "unit": "ns/s", "baseline": el_sim, "value": isim, "ratio": isim / el_sim, "goal": ">= 1000x",
                     "note": f"dt = {f * lim:.3g} ns, noise off, {1e6 * min(cpus) / im_steps:.0f} us/step; ratio "
                             f"{spread(cpus, im_steps, f * lim)}; path vs explicit: |dE| <= {p['energy']:.2g} of the "
                             f"drop (t >= {PATH_LATE_NS:g} ns: {p['energy_late']:.2g}), nodes <= {p['node_nm']:.3f} nm "
                             f"({p['node_late_nm']:.3f}); tolerance {PATH_TOLERANCE}"})
    # the error-controlled noise-off relaxation (dnarod.rodbd.adaptive, default atol_nm): its path against the same
    # explicit reference (`adaptive_path`), and its simulated time over the whole horizon (one record at the end)
    from dnarod.rodbd.adaptive import DEFAULT_ATOL_NM

    horizon = 300.0 if quick else 1000.0
    ap = adaptive_path(model, (x0, q0), horizon, DEFAULT_ATOL_NM)
    counts = {}

    def run_adaptive(t_ns: float, steps: int, records: np.ndarray | None = None) -> tuple[bool, float]:
        c = time.process_time()
        r = simulate(model, t_ns, dt_ns=0.1 * lim, start=(x0, q0), threads=1, noise=False, integrator="implicit",
                     adaptive=True, record_times_ns=[t_ns] if records is None else records)
        counts.update({k: int(r.adaptive[k][0]) for k in ("accepted", "rejected")})
        return True, time.process_time() - c

    # the run of the path check itself (its records shorten some steps), then the whole path with one record
    _, pcpus = timed(run_adaptive, float(ap["times_ns"][-1]), 1, records=ap["times_ns"])
    _, cpus = timed(run_adaptive, horizon, 1)
    asim = horizon / min(cpus)
    rows.append({"name": f"simulated time per CPU s vs PyElastica, dnarod implicit adaptive (whole {horizon:g}-ns path)",
                 "unit": "ns/s", "baseline": el_sim, "value": asim, "ratio": asim / el_sim, "goal": ">= 1000x",
                 "note": f"atol_nm = {DEFAULT_ATOL_NM:g}, noise off, {counts['accepted']} steps ({counts['rejected']} "
                         f"rejected, x 3 solves), {1e3 * min(cpus):.2f} ms per path; ratio {spread(cpus, 1, horizon)}; path "
                         f"at {ap['records']} log-spaced records ({ap['accepted']} steps, {ap['rejected']} rejected, up to "
                         f"{ap['h_max_x_limit']:.0f} x the limit; that run itself {ap['times_ns'][-1] / min(pcpus) / el_sim:.0f} x, "
                         f"{spread(pcpus, 1, float(ap['times_ns'][-1]))}) vs explicit: |dE| <= {ap['energy']:.2g} of the drop "
                         f"(t >= {PATH_LATE_NS:g} ns: {ap['energy_late']:.2g}), nodes <= {ap['node_nm']:.3f} nm "
                         f"({ap['node_late_nm']:.3f}); tolerance {PATH_TOLERANCE}: "
                         f"{'agrees' if _agrees(ap) else 'DISAGREES'}"})
    table = "; ".join(f"{r['f']} x: {100 * r['energy']:.2g} % {r['node_nm']:.3f} nm (late {100 * r['energy_late']:.2g} % "
                      f"{r['node_late_nm']:.3f} nm)" for r in paths)
    for label, late in (("whole path", False), (f"after {PATH_LATE_NS:g} ns", True)):
        rows.append({"name": f"implicit relaxation path: largest multiple of the limit agreeing with the explicit one, {label}",
                     "unit": "x explicit limit", "baseline": 30.0, "value": float(best[late] or "nan"),
                     "ratio": float(best[late] or "nan") / 30.0,
                     "note": f"baseline: the former chosen 30 x; max |dE| / drop and node distance per multiple: {table}"})
    return rows


def run(quick: bool) -> list[dict]:
    lac = _lac_row(quick)
    return [*_cost_rows(quick), *_elec_rows(quick), lac, *_lac_implicit_rows(quick, lac), *_implicit_cost_rows(quick),
            *_elastica_rows(quick)]
