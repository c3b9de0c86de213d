"""The thermal lac loop: Brownian dynamics of the 76-bp loop clamped at the LacA ends (issue 12's
``dnarod lac bd``), with the time-averaged loads on the two repressor hands beside the zero-temperature ones.

Procedure (:func:`thermal_loop`): the BVP solution of the loop (``dnarod.lac``, no electrostatics) mapped onto
the discrete rod (:mod:`dnarod.rodbd.loops`); a noise-off relaxation from the sampled BVP solution gives the
discrete zero-temperature state (its energy, the reference of the thermal energy, and its hand loads); the
thermal trajectories start there, drop a burn-in, and report means with standard errors from the scatter
of the per-trajectory means (independent batches) or, for fewer than 4 trajectories, the
autocorrelation-corrected error of the series (``dnarod.stats.mean_with_tau``).

Harmonic reference: the clamped discrete rod has 3 (N - 1) free node coordinates, N bond constraints and N
spins, so 3 N - 3 degrees of freedom and a mean elastic energy above the minimum of (3 N - 3) kT / 2 in
the harmonic regime (corrections of relative order kT ds / A from the Haar measure and anharmonicity).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from dnarod import _validate as v
from dnarod.rodbd.dynamics import (DEFAULT_IMPLICIT_DT_FRACTION, BdResult, simulate, simulate_chunks,
                                   simulate_ensemble)
from dnarod.rodbd.hydro import noise_fallback_count
from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution, zero_temperature_reference
from dnarod.rodbd.relax import MAX_STEP_TIMES, relaxation_time_ns
from dnarod.stats import Estimate, batch_mean, mean_with_tau

__all__ = ["thermal_loop", "harmonic_dof", "DEFAULT_LOOP_DT_FRACTION", "DEFAULT_LOOP_SPLIT_DT_FRACTION",
           "RELAX_ADAPTIVE_FIRST_DT_FRACTION"]

DEFAULT_LOOP_DT_FRACTION = 0.2
"""Default thermal step of the clamped loop as a fraction of the explicit stability limit (time-step study)."""

DEFAULT_LOOP_SPLIT_DT_FRACTION = 1000.0
"""Default thermal step of the loop with ``integrator="split"`` (multiple of the explicit limit): the 1-bp U loop at
mu = 4 samples its energy there to ~0.6 % (docs/rod_bd.md, "Split integrator": 112.45(24) kT against the exact
sampler's 111.83(35); 300 x within 1 sigma); 3000 x is within its errors (111.71(65)), 10 000 x is not (103.6(9))."""

CONFIGURATIONAL_RECORDS = 2000
"""Most records per trajectory (evenly spaced after the burn-in) at which ``thermal_loop(configurational_loads=True)``
evaluates the loads (each ~0.1-1 ms; the loads' error is that of the slow modes, which this many records resolve)."""

RELAX_ADAPTIVE_FIRST_DT_FRACTION = 0.1
"""First trial step of the implicit integrator's error-controlled noise-off relaxation (multiple of the explicit
limit; the controller grows it once the stiff modes have relaxed)."""


def harmonic_dof(n_segments: int) -> int:
    """Degrees of freedom of the rod clamped at both ends: 3 (N - 1) node coordinates - N bonds + N spins."""
    return 3 * n_segments - 3


def _est(per_traj: np.ndarray, series: np.ndarray) -> Estimate:
    if len(per_traj) >= 4:
        return batch_mean(per_traj)
    return mean_with_tau(series)[0]


def _vec_est(x: np.ndarray) -> tuple[list, list]:
    """Mean and stderr of x (m, nrec, ...) per trailing component."""
    flat = x.reshape(x.shape[0], x.shape[1], -1)
    est = [_est(flat[:, :, c].mean(axis=1), flat[:, :, c]) for c in range(flat.shape[2])]
    shape = x.shape[2:]
    return (np.array([e.value for e in est]).reshape(shape).tolist(),
            np.array([e.stderr for e in est]).reshape(shape).tolist())


def thermal_loop(loop: str = "U", *, anisotropy: float = 4.0, segment_bp: int = 2, duration_ns: float = 100.0,
                 burn_in_ns: float = 20.0, relax_ns: float = 100.0, dt_ns: float | None = None, trajectories: int = 4,
                 temperature_K: float | None = None, seed: int = 0, threads: int = 0, record_every: int | None = None,
                 progress: Callable[[str], None] | None = None, solution: Any = None, chunk_ns: float | None = None,
                 on_chunk: Callable[[int, int, BdResult], None] | None = None,
                 resume: tuple[BdResult, int] | None = None, ionic_strength_mM: float | None = None,
                 client: Any = None, batch: int = 1, hydrodynamics: str = "none",
                 bead_radius_nm: float | None = None, integrator: str = "explicit", mc_iterations: int | None = None,
                 mc_chains: int = 32, configurational_loads: bool = False,
                 configurational_records: int | None = None) -> tuple[dict[str, Any], BdResult]:
    """Brownian dynamics of the clamped lac loop.

    Parameters
    ----------
    loop : {"U", "O"}
    anisotropy : float
        A1 / A2 (harmonic split at kT 50 nm, as ``dnarod lac solve``).
    segment_bp : int
        Base pairs per segment (76 must be a multiple). 1 and 2 keep the B-DNA twist per joint well inside the
        strain measure's range; the discretisation error of the energy is 0.69 / 2.8 kT at 1 / 2 bp (U loop).
    duration_ns, burn_in_ns : float
        Thermal time per trajectory and the part of it dropped at the start (ns).
    relax_ns : float
        Noise-off relaxation from the sampled BVP solution (ns); the state reached is the thermal start.
    dt_ns : float, optional
        Thermal time step; default DEFAULT_LOOP_DT_FRACTION = 0.2 x the explicit stability limit (docs/rod_bd.md:
        time-step study: <E> - E_min unchanged within 0.1 kT from 0.05 to 0.4 x the limit).
    temperature_K : float, optional
        Temperature of the noise (default the model's, 298.15 K); 0: no thermal run, the relaxation only.
    trajectories, seed, threads : int
        Independent trajectories (streams of ``seed``), threads (0: all cores).
    record_every : int, optional
        Steps between records; default 200 explicit steps, and for the implicit step the same interval in time
        (at most 20 000 records per trajectory).
    solution : RodSolution, optional
        The BVP solution to use (default :func:`dnarod.rodbd.loops.lac_solution` of ``loop``, ``anisotropy``).
    chunk_ns, on_chunk, resume :
        Thermal run in pieces (:func:`dnarod.rodbd.dynamics.simulate_chunks`): ``on_chunk(done, total, result)``
        after each (progress, checkpoints), ``resume = (result so far, chunks done)`` continues one (the
        deterministic relaxation is redone). Same numbers with or without interruption.
    ionic_strength_mM : float, optional
        Debye-Hueckel self-interaction of the loop at this ionic strength (Manning charge, ``RodModel``'s
        ``electrostatics``): part of the relaxation and of the thermal dynamics. The BVP reference keys
        (``*_bvp_*``) stay those of the elastic loop; ``energy_*`` keys are elastic, with the DH energy beside
        them (``energy_electrostatic_*``) and the total above its minimum against the harmonic count.
    integrator : {"explicit", "implicit", "split"}
        The time step (``dnarod.rodbd.dynamics.INTEGRATORS``): implicit and split run the relaxation with the
        implicit step's error-controlled steps (``dnarod.rodbd.adaptive``, first trial
        ``RELAX_ADAPTIVE_FIRST_DT_FRACTION`` x the limit; JSON ``relax_steps_accepted`` / ``relax_steps_rejected``)
        and the thermal part at ``DEFAULT_IMPLICIT_DT_FRACTION`` / ``DEFAULT_LOOP_SPLIT_DT_FRACTION`` x the limit.
    client, batch :
        A Dask client to spread the thermal trajectories over, ``batch`` per task (the relaxation runs here);
        the same numbers as without (per-trajectory streams).
    hydrodynamics, bead_radius_nm :
        "rpy": RPY interactions between the nodes in the thermal run (``RodModel``; ``dnarod.rodbd.hydro``). The
        noise-off relaxation is freely draining: the minimum it finds does not depend on the mobility.

    mc_iterations, mc_chains : int, optional
        Also draw the loop's exact Boltzmann distribution by Monte Carlo (:func:`dnarod.rodbd.loopmc.sample_clamped_loop`,
        ``mc_iterations`` moves of ``mc_chains`` chains about the relaxed state; elastic loops only): keys
        ``energy_above_minimum_mc_kT``, ``hand_force_mc_pN``, ``hand_torque_mc_pN_nm`` with ``*_stderr*``, an
        independent reference for the dynamics' averages (the same measure, no time step).

    configurational_loads, configurational_records :
        Also the hand loads as functions of the recorded states (:func:`dnarod.rodbd.loopmc.configurational_loads`,
        at most ``configurational_records`` (default ``CONFIGURATIONAL_RECORDS``) records per trajectory after the
        burn-in; elastic loops only): keys
        ``hand_force_configurational_pN``, ``hand_torque_configurational_pN_nm`` with ``*_stderr*``. Their mean
        does not carry the step's error of the dynamics' own loads (tension and midpoint forces), and their
        variance is ~4 x smaller (docs/rod_bd.md).

    Returns
    -------
    (dict, BdResult or None)
        The summary (keys of issue 12's ``dnarod lac bd``) and the thermal result (None at 0 K).
    """
    say = progress or (lambda _m: None)
    if temperature_K != 0 and not 0 <= burn_in_ns < v.positive("duration_ns", duration_ns, "ns"):
        raise ValueError(f"burn_in_ns = {burn_in_ns:g} must lie in [0, duration_ns = {duration_ns:g})")
    if configurational_loads and (temperature_K == 0 or ionic_strength_mM is not None):
        raise ValueError("configurational_loads: the thermal elastic loop only (temperature_K > 0, no ionic_strength_mM)")
    if mc_iterations is not None and (temperature_K == 0 or ionic_strength_mM is not None):
        raise ValueError(f"mc_iterations = {mc_iterations}: the exact sampler draws the thermal elastic loop "
                         "(temperature_K > 0, no ionic_strength_mM)")
    # checked before the runs, not after them
    if mc_iterations is not None:
        v.integer("mc_iterations", mc_iterations, minimum=20)
    most = CONFIGURATIONAL_RECORDS if configurational_records is None else v.integer(
        "configurational_records", configurational_records, minimum=4)
    sol = lac_solution(loop, anisotropy) if solution is None else solution
    ref = zero_temperature_reference(sol)
    kw = {} if temperature_K in (None, 0) else {"temperature_K": v.positive("temperature_K", temperature_K, "K")}
    if ionic_strength_mM is not None:
        from dnarod.electrostatics import DebyeHuckel

        t_dh = kw.get("temperature_K", sol.problem.model.temperature_K)
        kw["electrostatics"] = DebyeHuckel(v.nonnegative("ionic_strength_mM", ionic_strength_mM, "mM"), temperature_K=t_dh)
    model = model_of_solution(sol, segment_bp, hydrodynamics=hydrodynamics, bead_radius_nm=bead_radius_nm, **kw)
    x, q = state_of_solution(model, sol)
    lim = model.stability_limit_ns()
    say(f"BVP {loop}: {ref['energy_kT']:.3f} kT; discrete rod N = {model.n_segments}, stability limit {lim:.3g} ns")
    # the relaxation runs free draining: the minimum does not depend on the mobility
    fd = replace(model, hydrodynamics="none")
    v.choice("integrator", integrator, ["explicit", "implicit", "split"])
    implicit = integrator in ("implicit", "split")  # the large steps; the noise-off relaxation is the implicit one's
    relax_ns = v.positive("relax_ns", relax_ns, "ns")
    if implicit:
        # error-controlled steps (dnarod.rodbd.adaptive): small while the stiff modes relax, then growing; the
        # loads are averaged over a record's interval, so the last record covers only the last 1 % of the run
        relax = simulate(fd, relax_ns, dt_ns=RELAX_ADAPTIVE_FIRST_DT_FRACTION * fd.stability_limit_ns(),
                         start=(x, q), noise=False, integrator="implicit", adaptive=True,
                         record_times_ns=[0.99 * relax_ns, relax_ns],
                         max_step_ns=MAX_STEP_TIMES * relaxation_time_ns(fd))
    else:
        relax = simulate(fd, relax_ns, dt_ns=0.5 * fd.stability_limit_ns(), record_every=1000, start=(x, q),
                         noise=False, integrator=integrator)
    e_min = float(relax.energy_pN_nm[0, -1] / model.kT)
    dh = relax.electrostatic_energy_pN_nm
    e_dh_min = None if dh is None else float(dh[0, -1] / model.kT)
    out: dict[str, Any] = {
        "loop": loop, "length_bp": 76, "segment_bp": int(segment_bp), "n_segments": model.n_segments,
        "anisotropy": float(anisotropy), "A1_pN_nm2": model.A1_pN_nm2, "A2_pN_nm2": model.A2_pN_nm2,
        "C_pN_nm2": model.C_pN_nm2, "temperature_K": 0.0 if temperature_K == 0 else model.temperature_K,
        "energy_zero_temperature_kT": e_min, "energy_bvp_kT": ref["energy_kT"], "relax_ns": float(relax.times_ns[-1]),
        "hand_force_zero_temperature_pN": relax.hand_force_pN[0, -1].tolist(),
        "hand_torque_zero_temperature_pN_nm": relax.hand_torque_pN_nm[0, -1].tolist(),
        "hand_force_bvp_pN": ref["hand_force_pN"], "hand_torque_bvp_pN_nm": ref["hand_torque_pN_nm"],
        "ionic_strength_mM": ionic_strength_mM, "energy_electrostatic_zero_temperature_kT": e_dh_min,
        "hydrodynamics": model.hydrodynamics, "bead_radius_nm": model.bead_radius_nm if hydrodynamics != "none" else None,
        "viscosity_mPa_s": model.viscosity_mPa_s,
    }
    if relax.adaptive is not None:
        out["relax_steps_accepted"] = int(relax.adaptive["accepted"][0])
        out["relax_steps_rejected"] = int(relax.adaptive["rejected"][0])
    say(f"relaxed ({relax.times_ns[-1]:.1f} ns, noise off): {e_min:.3f} kT")
    if mc_iterations is not None:
        from dnarod.rodbd.loopmc import sample_clamped_loop

        mc = sample_clamped_loop(model, (relax.last_positions[0], relax.last_frames[0]),
                                 iterations=mc_iterations,
                                 burn_in=max(10, mc_iterations // 10), chains=mc_chains, seed=seed)
        out.update({"energy_above_minimum_mc_kT": mc["energy_above_minimum_kT"],
                    "energy_above_minimum_mc_stderr_kT": mc["energy_above_minimum_stderr_kT"],
                    "hand_force_mc_pN": mc["hand_force_mean_pN"], "hand_force_mc_stderr_pN": mc["hand_force_stderr_pN"],
                    "hand_torque_mc_pN_nm": mc["hand_torque_mean_pN_nm"],
                    "hand_torque_mc_stderr_pN_nm": mc["hand_torque_stderr_pN_nm"], "mc_acceptance": mc["acceptance"],
                    "mc_samples": mc["samples"], "mc_chains": mc["chains"]})
        say(f"exact sampler: <E> - E_min = {mc['energy_above_minimum_kT']:.3f} ± "
            f"{mc['energy_above_minimum_stderr_kT']:.3f} kT (acceptance {mc['acceptance']:.2f})")
    if temperature_K == 0:
        out["energy_final_kT"] = e_min
        return out, None
    frac = {"implicit": DEFAULT_IMPLICIT_DT_FRACTION, "split": DEFAULT_LOOP_SPLIT_DT_FRACTION}.get(integrator,
                                                                                            DEFAULT_LOOP_DT_FRACTION)
    dt = frac * lim if dt_ns is None else v.positive("dt_ns", dt_ns, "ns")
    m = v.integer("trajectories", trajectories, minimum=1)
    if record_every is None:
        # 200 explicit steps; the implicit step records at the same interval in time (its steps are ~150 x
        # longer), at most 20 000 records per trajectory
        rec = 200 if not implicit else max(1, round(200 * DEFAULT_LOOP_DT_FRACTION * lim / dt),
                                           int(duration_ns / dt) // 20_000)
    else:
        rec = v.integer("record_every", record_every, minimum=1)
    kw = dict(dt_ns=dt, record_every=rec, trajectories=m, seed=seed, threads=threads, integrator=integrator)
    start = (relax.last_positions[0], relax.last_frames[0])
    if chunk_ns is None and resume is None:
        res = simulate_ensemble(model, v.positive("duration_ns", duration_ns, "ns"), start=start, client=client,
                                batch=batch, **kw)
    else:
        res = simulate_chunks(model, duration_ns, chunk_ns or duration_ns, start=start, done=resume, on_chunk=on_chunk,
                              client=client, batch=batch, **kw)
    keep = res.times_ns > burn_in_ns
    if keep.sum() < 4:
        raise ValueError(f"burn_in_ns = {burn_in_ns:g} leaves fewer than 4 records of duration_ns = {duration_ns:g}")
    e = res.energy_pN_nm[:, keep] / model.kT - e_min
    ee = _est(e.mean(axis=1), e)
    dof = harmonic_dof(model.n_segments)
    fmean, fse = _vec_est(res.hand_force_pN[:, keep])
    tmean, tse = _vec_est(res.hand_torque_pN_nm[:, keep])
    if e_dh_min is not None:
        edh = res.electrostatic_energy_pN_nm[:, keep] / model.kT
        edh_e = _est(edh.mean(axis=1), edh)
        tot = e + edh - e_dh_min
        tot_e = _est(tot.mean(axis=1), tot)
        out.update({"energy_electrostatic_mean_kT": edh_e.value, "energy_electrostatic_stderr_kT": edh_e.stderr,
                    "energy_total_above_minimum_kT": tot_e.value, "energy_total_above_minimum_stderr_kT": tot_e.stderr})
    out.update({
        "dt_ns": dt, "stability_limit_ns": lim, "integrator": integrator, "duration_us": float(res.times_ns[-1]) / 1e3, "burn_in_ns": burn_in_ns,
        "trajectories": m, "energy_elastic_mean_kT": e_min + ee.value, "energy_elastic_stderr_kT": ee.stderr,
        "energy_above_minimum_kT": ee.value, "energy_above_minimum_stderr_kT": ee.stderr,
        "degrees_of_freedom": dof, "energy_above_minimum_harmonic_kT": dof / 2.0,
        "hand_force_mean_pN": fmean, "hand_force_stderr_pN": fse,
        "hand_torque_mean_pN_nm": tmean, "hand_torque_stderr_pN_nm": tse,
        "fallback_steps": int(res.fallbacks.sum()), "noise_fallbacks": noise_fallback_count(res),
    })
    if configurational_loads:
        from dnarod.rodbd.loopmc import configurational_loads as conf

        idx = np.nonzero(keep)[0]
        idx = idx[np.unique(np.linspace(0, len(idx) - 1, min(len(idx), most)).round().astype(int))]
        cf, ct = conf(model, (relax.last_positions[0], relax.last_frames[0]), res.frames[:, idx])
        (cfm, cfs), (ctm, cts) = _vec_est(cf), _vec_est(ct)
        out.update({"hand_force_configurational_pN": cfm, "hand_force_configurational_stderr_pN": cfs,
                    "hand_torque_configurational_pN_nm": ctm, "hand_torque_configurational_stderr_pN_nm": cts,
                    "configurational_records": int(len(idx))})
    say(f"thermal: <E> - E_min = {ee.value:.2f} ± {ee.stderr:.2f} kT (harmonic {dof / 2:.1f} kT)")
    return out, res
