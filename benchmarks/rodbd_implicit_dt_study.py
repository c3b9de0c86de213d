"""Time-step study of the implicit rod integrator (docs/rod_bd.md, "Implicit integrator"): bias of the
per-joint equipartition (free rod, 1-bp segments, B-DNA twist, anisotropic drag, mu = 1 and 4) and of the
clamped lac loop's mean elastic energy above its minimum against the harmonic (3 N - 3)/2 kT, as functions of
dt / (explicit stability limit). Not part of the suite (minutes); prints one line per case.

    PYTHONPATH=python python benchmarks/rodbd_implicit_dt_study.py free|lac|lac1|lacspeed|cost [fractions...]

``lac`` is the loop at 2 bp per segment (4 x 100 ns), ``lac1`` at 1 bp (N = 76, 4 x 50 ns after 10 ns; the
issue's speed case), each with the wall time and the simulated time per wall second of the thermal part.
``spin MODES [factor]``: the suite's mu = 4 rod at 300 x with the spin friction x factor (default 30).
``lacmid MODE [fractions] [--mu A1/A2] [--traj M]``: ``lac1`` with the ``_mid_rows`` variant MODE (default 300 and 1000 x);
``lacspeedmid MODES [fractions]``: ``lacspeed`` of those variants (300 steps, min of 2). ``lacspeed``: pure stepping of the 1-bp loop from its BVP state (one trajectory, one thread; CPU time, min of
3 repeats), the explicit step at 0.5 x its limit beside the implicit one. ``cost [N...]``: implicit us per
step of free 1-bp rods from exact equilibrium at 30 and 300 x (the docs' cost-vs-N table). ``rows``
(``rows0`` .. ``rows6``: one variant; ``rows|suite MODES [fractions] [--seed S]``, e.g. ``suite 6,7,8 30 300``: the
variants MODES on the diagnosis rod, seed 11, or in the suite's configuration, seed 7): the constraint-row variants of the implicit step on the session-6
diagnosis rod (N = 15, 1 bp, isotropic, kappa0 = 0, 32 x 1500 steps; docs/design/rod_bd_midpoint_rows.md).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from dnarod.rodbd import RodModel, strain_mean_square
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.theory import equilibrium_states

A = 205.8


def free(fracs: list[float], n: int = 40, m: int = 8, duration_ns: float = 3.0) -> None:
    for mu in (1.0, 4.0):
        model = RodModel(n_segments=n, ds_nm=0.34, A1_pN_nm2=2 * A / (1 + mu), A2_pN_nm2=2 * A * mu / (1 + mu))
        lim, exact = model.stability_limit_ns(), strain_mean_square(model)[0]
        x0, q0 = equilibrium_states(model, m, seed=7)
        for f in fracs:
            dt = f * lim
            t = time.perf_counter()
            try:
                r = simulate(model, duration_ns, dt_ns=dt, record_every=max(1, round(0.01 / dt)), trajectories=m,
                             seed=7, start=(x0, q0), integrator="implicit", threads=1)
            except RuntimeError as exc:
                print(f"free mu={mu} dt/limit={f:g}: stopped: {exc}", flush=True)
                continue
            d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)
            ratio, se = d2.mean(0) / exact, d2.std(0, ddof=1) / math.sqrt(m) / exact
            print(f"free mu={mu} N={n} dt/limit={f:g} dt={dt:.2e} ns: bend1 bend2 twist / exact = "
                  + " ".join(f"{a:.4f}({1e4 * b:.0f})" for a, b in zip(ratio, se))
                  + f"  fallbacks {int(r.fallbacks.sum())}  wall {time.perf_counter() - t:.0f} s", flush=True)


def lac(fracs: list[float], segment_bp: int = 2, m: int = 4, duration_ns: float = 100.0, burn_in_ns: float = 20.0,
        relax_ns: float = 300.0, mid_rows: int = 0, anisotropy: float = 1.0) -> None:
    """``mid_rows``: the implicit step's private ``_mid_rows`` variant (``ROWS``; the relaxation included);
    ``anisotropy``: A1/A2 of the loop (``lac_solution``; 1 in sections 8-9 except where stated)."""
    import functools

    from dnarod.rodbd import dynamics

    base = dynamics.kernel
    dynamics.kernel = functools.partial(base, _mid_rows=mid_rows)
    try:
        _lac(fracs, segment_bp, m, duration_ns, burn_in_ns, relax_ns, mid_rows, anisotropy)
    finally:
        dynamics.kernel = base


def _lac(fracs: list[float], segment_bp: int, m: int, duration_ns: float, burn_in_ns: float, relax_ns: float,
         mid_rows: int, anisotropy: float = 1.0) -> None:
    from dnarod.rodbd.lacloop import thermal_loop
    from dnarod.rodbd.loops import lac_solution

    sol = lac_solution("U", anisotropy)
    for f in fracs:
        t = time.perf_counter()
        integ = "explicit" if f < 1 else "implicit"
        from dnarod.rodbd.loops import model_of_solution

        lim = model_of_solution(sol, segment_bp).stability_limit_ns()
        s, _ = thermal_loop("U", solution=sol, anisotropy=anisotropy, segment_bp=segment_bp, duration_ns=duration_ns,
                            burn_in_ns=burn_in_ns, relax_ns=relax_ns, trajectories=m, seed=3, threads=1,
                            integrator=integ, dt_ns=f * lim)
        wall = time.perf_counter() - t
        fm, fs = np.array(s["hand_force_mean_pN"][0]), np.array(s["hand_force_stderr_pN"][0])
        f0 = ", ".join(f"{a:.3f}" for a in s["hand_force_zero_temperature_pN"][0])
        print(f"lac U {segment_bp} bp mu={anisotropy:g} {integ} rows={mid_rows} dt/limit={f:g}: <E> - E_min = {s['energy_above_minimum_kT']:.2f}"
              f"({100 * s['energy_above_minimum_stderr_kT']:.0f}) kT vs {s['energy_above_minimum_harmonic_kT']:.1f};"
              f" E_min {s['energy_zero_temperature_kT']:.4f} kT; start hand force "
              + ", ".join(f"{a:.2f}({100 * b:.0f})" for a, b in zip(fm, fs))
              + f" pN (0 K: {f0}); fallbacks {s['fallback_steps']}; wall {wall:.0f} s"
              f" ({m * (duration_ns + burn_in_ns) / wall:.2f} ns/s incl. relaxation)", flush=True)


def _cpu_per_step(model, f: float, steps: int, start, integrator: str = "implicit", repeats: int = 3) -> tuple[float, int]:
    """Best CPU time per step (us) of ``steps`` steps at ``f`` x the explicit limit, and the split steps."""
    dt = f * model.stability_limit_ns()
    best, split = math.inf, 0
    for _ in range(repeats):
        t = time.process_time()
        r = simulate(model, steps * dt * (1 + 1e-9), dt_ns=dt, record_every=steps, trajectories=1, seed=3, start=start,
                     integrator=integrator, threads=1)
        best, split = min(best, time.process_time() - t), int(r.fallbacks.sum())
    return 1e6 * best / steps, split


def lacspeed(fracs: list[float], steps: int = 2000) -> None:
    from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution

    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 1)
    start = state_of_solution(model, sol)
    for f in [0.5] + fracs:
        integ = "explicit" if f < 1 else "implicit"
        us, split = _cpu_per_step(model, f, steps, start, integ)
        ns_s = f * model.stability_limit_ns() / (1e-6 * us)
        print(f"lac U 1 bp {integ} dt/limit={f:g}: {us:.0f} us/step, {ns_s:.2f} ns/s, split {split}/{steps}", flush=True)


def lacspeedmid(modes: tuple[int, ...], fracs: list[float], steps: int = 300) -> None:
    """``lacspeed`` for the implicit step's ``_mid_rows`` variants ``modes`` (the default 0 beside them)."""
    import functools

    from dnarod.rodbd import dynamics
    from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution

    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 1)
    start = state_of_solution(model, sol)
    base = dynamics.kernel
    try:
        for code in modes:
            dynamics.kernel = functools.partial(base, _mid_rows=code)
            for f in fracs:
                us, split = _cpu_per_step(model, f, steps, start, repeats=2)
                ns_s = f * model.stability_limit_ns() / (1e-6 * us)
                print(f"lac U 1 bp implicit rows={code} dt/limit={f:g}: {us:.0f} us/step, {ns_s:.2f} ns/s, split {split}/{steps}",
                      flush=True)
    finally:
        dynamics.kernel = base


def cost(sizes: list[int]) -> None:
    for n in sizes:
        model = RodModel(n_segments=n, ds_nm=0.34, A1_pN_nm2=A, A2_pN_nm2=A)
        x0, q0 = equilibrium_states(model, 1, seed=7)
        steps = max(20, 20000 // n)
        for f in (30.0, 300.0):
            us, split = _cpu_per_step(model, f, steps, (x0[0], q0[0]), repeats=2)
            print(f"free N={n} dt/limit={f:g}: {us:.0f} us/step ({us / n:.1f} per segment), split {split}/{steps}",
                  flush=True)


ROWS = {0: "start rows", 1: "midpoint rows", 2: "midpoint rows, scaled joint energies",
        3: "midpoint rows, scaled joint energies, step-metric Fixman force", 4: "3 with the radial gradient",
        5: "3 with B decoupled from the spins", 6: "3 with B renewed at every Newton iterate",
        7: "3 with B at the solution (fixed point)", 8: "7 with only the bending scaled",
        9: "6 with only the bending scaled", 10: "9 averaged along the chord (radial part kept)",
        11: "split: nodes by 9 with the spins frozen, then the spins by midpoint substeps",
        12: "11 with the node part's equations solved cheaply (implicit_split_nodes)",
        13: "12 in the Strang order spins (h/2), nodes (h), spins (h/2)"}


def rows(fracs: list[float], n: int = 15, m: int = 32, steps: int = 1500, which: tuple[int, ...] = (0, 1, 2, 3),
         drag: str = "isotropic", kappa0: bool = False, seed: int = 7, mu: float = 1.0, record_every: int = 5) -> None:
    """The session-6 diagnosis of the large-dt bias (docs/rod_bd.md "Implicit integrator", item 2): free rod,
    1 bp, isotropic drag, kappa0 = 0, 32 x 1500 steps from exact equilibrium, per-joint mean squares over exact
    (stderr from the trajectory scatter) for the implicit step's constraint rows (the kernel's private
    ``_mid_rows``: 0 start, 1 midpoint, 2 midpoint with the joint energies scaled by rho_j rho_{j+1}, 3 as 2
    with the step-metric Fixman force, 4-8 its variants (``ROWS``); docs/design/rod_bd_midpoint_rows.md, "Rod runs,
    sessions 7 and 8"). ``kappa0``/``drag``/``mu``: the suite's configuration instead (``suite``). The same seed
    gives the same starts and noise in every variant (paired differences)."""
    import functools

    from dnarod.rodbd import dynamics

    kw = {} if kappa0 else {"kappa0_per_nm": (0.0, 0.0, 0.0)}
    model = RodModel(n_segments=n, ds_nm=0.34, A1_pN_nm2=2 * A / (1 + mu), A2_pN_nm2=2 * A * mu / (1 + mu), drag=drag, **kw)
    lim, exact = model.stability_limit_ns(), strain_mean_square(model)[0]
    x0, q0 = equilibrium_states(model, m, seed=seed)
    base = dynamics.kernel
    try:
        for code in which:
            dynamics.kernel = functools.partial(base, _mid_rows=code)
            for f in fracs:
                dt = f * lim
                t = time.perf_counter()
                r = simulate(model, steps * dt * (1 + 1e-9), dt_ns=dt, record_every=record_every, trajectories=m, seed=seed,
                             start=(x0, q0), integrator="implicit", threads=1)
                d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)
                ratio, se = d2.mean(0) / exact, d2.std(0, ddof=1) / math.sqrt(m) / exact
                print(f"rows={code} ({ROWS[code]}) N={n} {drag} mu={mu:g} seed={seed} dt/limit={f:g}: bend1 bend2 twist / exact = "
                      + " ".join(f"{a:.4f}({1e4 * b:.0f})" for a, b in zip(ratio, se))
                      + " [" + ", ".join(f"{(a - 1) / b:+.1f}" for a, b in zip(ratio, se)) + "]"
                      + f"  split {int(r.fallbacks.sum())}  wall {time.perf_counter() - t:.0f} s", flush=True)
    finally:
        dynamics.kernel = base


def suite(fracs: list[float], which: tuple[int, ...], seed: int = 7) -> None:
    """The suite's configuration (``test_implicit_equipartition_far_above_the_explicit_limit``: N = 16, 1 bp,
    B-DNA twist, anisotropic drag, 16 trajectories, the steps of 2 ns at 30 x, record every 10) at mu = 1 and 4
    for the ``_mid_rows`` variants ``which``; z-scores in brackets."""
    for mu in (1.0, 4.0):
        model = RodModel(n_segments=16, ds_nm=0.34, A1_pN_nm2=2 * A / (1 + mu), A2_pN_nm2=2 * A * mu / (1 + mu))
        steps = round(2.0 / (30 * model.stability_limit_ns()))
        rows(fracs, n=16, m=16, steps=steps, which=which, drag="anisotropic", kappa0=True, seed=seed, mu=mu,
             record_every=10)


def spin(modes: tuple[int, ...], factor: float = 30.0, f: float = 300.0) -> None:
    """The suite's mu = 4 rod at ``f`` x its explicit limit with the spin friction times ``factor`` (same dt; the
    stationary measure does not depend on the friction): isolates the spin chord's part of the large-dt bias."""

    class SlowSpin(RodModel):
        @property
        def spin_friction(self) -> float:
            return factor * self.lambda3 * self.ds_nm

    import functools

    from dnarod.rodbd import dynamics

    kw = dict(n_segments=16, ds_nm=0.34, A1_pN_nm2=2 * A / 5, A2_pN_nm2=8 * A / 5)
    lim = RodModel(**kw).stability_limit_ns()
    steps, model = round(2.0 / (30 * lim)), SlowSpin(**kw)
    exact = strain_mean_square(model)[0]
    x0, q0 = equilibrium_states(model, 16, seed=7)
    base = dynamics.kernel
    try:
        for code in modes:
            dynamics.kernel = functools.partial(base, _mid_rows=code)
            r = simulate(model, steps * f * lim * (1 + 1e-9), dt_ns=f * lim, record_every=10, trajectories=16, seed=7,
                         start=(x0, q0), integrator="implicit", threads=1)
            d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)
            ratio, se = d2.mean(0) / exact, d2.std(0, ddof=1) / 4.0 / exact
            print(f"spin friction x{factor:g} rows={code} mu=4 dt/limit={f:g}: bend1 bend2 twist / exact = "
                  + " ".join(f"{a:.4f}({1e4 * b:.0f})" for a, b in zip(ratio, se))
                  + f"  split {int(r.fallbacks.sum())}", flush=True)
    finally:
        dynamics.kernel = base


if __name__ == "__main__":
    if sys.argv[1] == "spin":
        # spin MODES [factor]: e.g. ``spin 1,9 30``
        spin(tuple(int(c) for c in sys.argv[2].split(",")), *(float(a) for a in sys.argv[3:4]))
        sys.exit(0)
    if sys.argv[1] == "lacspeedmid":
        # lacspeedmid MODES [fractions...]: e.g. ``lacspeedmid 0,9,11 300 1000``
        lacspeedmid(tuple(int(c) for c in sys.argv[2].split(",")), [float(a) for a in sys.argv[3:]] or [300, 1000])
        sys.exit(0)
    if sys.argv[1] == "lacmid":
        # lacmid MODE [fractions...] [--mu A1/A2] [--traj M]: lac1 (1 bp, M x 50 ns, default 4) with the _mid_rows
        # variant MODE
        args, mu, traj = sys.argv[3:], 1.0, 4
        for flag in ("--mu", "--traj"):
            if flag in args:
                i = args.index(flag)
                if flag == "--mu":
                    mu = float(args[i + 1])
                else:
                    traj = int(args[i + 1])
                args = args[:i] + args[i + 2:]
        for f in [float(a) for a in args] or [300, 1000]:
            lac([f], segment_bp=1, m=traj, duration_ns=50.0, burn_in_ns=10.0, relax_ns=100.0, mid_rows=int(sys.argv[2]),
                anisotropy=mu)
        sys.exit(0)
    if sys.argv[1] in ("rows", "suite") and len(sys.argv) > 2 and "," in sys.argv[2] + ",":
        # rows|suite MODES [fractions...] [--seed S]: e.g. ``suite 6,7,8 30 100 300``
        args = sys.argv[3:]
        seed = 11 if sys.argv[1] == "rows" else 7
        if "--seed" in args:
            i = args.index("--seed")
            seed, args = int(args[i + 1]), args[:i] + args[i + 2:]
        fr = [float(a) for a in args] or [30, 100, 300]
        modes = tuple(int(c) for c in sys.argv[2].split(","))
        if sys.argv[1] == "rows":
            rows(fr, which=modes, seed=seed)
        else:
            suite(fr, modes, seed=seed)
        sys.exit(0)
    which, fr = sys.argv[1], [float(a) for a in sys.argv[2:]]
    if which == "free":
        free(fr or [10, 30, 100, 300, 1000])
    elif which == "lacspeed":
        lacspeed(fr or [30, 100, 300, 1000])
    elif which == "cost":
        cost([int(a) for a in sys.argv[2:]] or [30, 100, 300, 1000, 3000])
    elif which == "rows":
        rows(fr or [30, 100, 300])
    elif which == "rows0":
        rows(fr or [30, 100, 300], which=(0,))
    elif which in ("rows1", "rows2", "rows3", "rows4", "rows5", "rows6"):
        rows(fr or [30, 100, 300], which=(int(which[-1]),))
    elif which == "lac1":
        lac(fr or [30, 100, 300], segment_bp=1, duration_ns=50.0, burn_in_ns=10.0, relax_ns=100.0)
    else:
        lac(fr or [0.2, 10, 30, 100])
