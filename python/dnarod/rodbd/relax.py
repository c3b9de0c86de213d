"""Noise-off relaxation of a free or start-clamped rod to its nearest equilibrium (``dnarod rod bd --temperature-K
0``; issue 12, section 2: "noise off relaxes to the nearest equilibrium"), with the exact zero-temperature values
it should reach beside the ones it reaches.

The start is perturbed: by default an exact equilibrium state of ``model`` at its own temperature (the reference
298.15 K unless set; :func:`dnarod.rodbd.theory.equilibrium_states`, ``clamped_equilibrium_states``), seeded. The
relaxation runs with kT = 0 in the dynamics (``simulate(..., noise=False)``): by default the implicit step with
error-controlled step size (``dnarod.rodbd.adaptive``, first trial ``FIRST_DT_FRACTION`` x the explicit limit),
or the explicit step at a fixed dt below the explicit limit. Energies are in kT at the model's temperature (the
unit only: no noise acts).

Exact references (:func:`exact_references`; discrete model, no electrostatics, intrinsic bending zero for the
clamped rod):

* free ends, no end loads: E = 0 and the intrinsic shape (``intrinsic_configuration``) up to a rigid motion;
* start clamped (frame d3_c), end load F d3_c and T d3_c along the clamp axis: the straight rod along d3_c, end
  node at r_c + N ds d3_c; every joint carries the moment T, so the excess twist of the last frame is
  T (N - 1/2) ds / C (the half joint at the clamp has length ds/2) and the elastic energy T^2 (N - 1/2) ds /
  (2 C); the clamp holds the rod with the force -F d3_c and the torque -T d3_c. Without torque a compressive
  F < 0 buckles the straight rod beyond Euler's clamped-free load pi^2 min(A1, A2) / (4 L^2) (continuum, L =
  N ds): there the straight rod is not the nearest stable equilibrium and the references are None. With a
  torque the straight rod is reported whatever its stability (Greenhill's threshold is not checked).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dnarod import _validate as v
from dnarod.geometry import quat_to_matrix, superpose
from dnarod.rodbd.dynamics import BdResult, simulate
from dnarod.rodbd.model import RodModel, clamp_strains, energy, intrinsic_configuration, strains
from dnarod.rodbd.theory import clamped_equilibrium_states, equilibrium_states
from dnarod.units import DNA_RISE_NM

__all__ = ["FIRST_DT_FRACTION", "EXPLICIT_DT_FRACTION", "MAX_STEP_TIMES", "MAX_EXPLICIT_SEGMENT_STEPS", "DEFAULT_DURATION_TIMES", "relax_rod", "exact_references",
           "relaxation_time_ns", "twist_angle_rad"]

FIRST_DT_FRACTION = 0.1
"""First trial step of the implicit error-controlled relaxation, a multiple of the explicit stability limit (as
``dnarod.rodbd.lacloop.RELAX_ADAPTIVE_FIRST_DT_FRACTION``: the controller grows it once the stiff modes relaxed)."""

EXPLICIT_DT_FRACTION = 0.5
"""Default fixed step of the explicit relaxation, a fraction of the explicit stability limit (as the ring's and
the lac loop's explicit 0-K relaxations)."""


MAX_STEP_TIMES = 2.0
"""Largest step of the implicit error-controlled relaxation as a multiple of :func:`relaxation_time_ns`: the
midpoint factor of the slowest mode per step, (1 - z/2)/(1 + z/2) with z = h / tau, stays >= 0, so that mode
decays monotonically instead of being reflected at a step far above its decay time (without the cap the end
state stays at the control's tolerance however long the run)."""

MAX_EXPLICIT_SEGMENT_STEPS = 2e9
"""Largest explicit relaxation accepted (steps x segments, ~10 min of CPU at ~0.25 us per segment and step):
above it `relax_rod` refuses with the estimate instead of starting an hours-long run."""

DEFAULT_DURATION_TIMES = 30.0
"""Default relaxation time as a multiple of :func:`relaxation_time_ns` (the slowest mode's amplitude then falls
by ~e^-20 or more: the estimate is 10-40 % below the measured decay time)."""


def relaxation_time_ns(model: RodModel) -> float:
    """Estimate (ns) of the decay time of the slowest bending mode's amplitude: the Euler-Bernoulli beam in a
    viscous medium, zeta_perp L^4 / (min(A1, A2) (beta L)^4) with beta L = 4.730 (free ends, or both clamped:
    a loop, whose own curvature is not counted) or 1.875 (clamped-free), for a clamped-free rod divided by
    1 + F / F_c (axial end force F, Euler's load F_c; at most 20 x longer near buckling). Measured (10 / 20 segments of 10 bp, noise-off energy decay): 2.26 / 27.5 us clamped against the
    estimate's 1.88 / 25.2, 65 / 742 ns free against 47 / 622. An end torque slows it (Greenhill), not counted."""
    L = model.n_segments * model.ds_nm
    cantilever = (model.clamp_start is None) != (model.clamp_end is None)
    bl = 1.875 if cantilever else 4.730
    tau = model.zeta_perp * L**4 / (min(model.A1_pN_nm2, model.A2_pN_nm2) * bl**4)
    if model.clamp_start is not None and model.clamp_end is None:
        d3 = quat_to_matrix(np.asarray(model.clamp_start.q))[:, 2]
        fc = math.pi**2 * min(model.A1_pN_nm2, model.A2_pN_nm2) / (4 * L**2)
        tau /= max(0.05, 1.0 + float(np.asarray(model.end_force_pN) @ d3) / fc)
    return float(tau)


def _check(model: RodModel) -> None:
    if model.ring or model.clamp_end is not None:
        raise ValueError("relax_rod takes free rods and rods clamped at the start only (no clamp_end, ring=False); "
                         "loops: dnarod.rodbd.lacloop, rings: dnarod.rodbd.loops")
    if model.clamp_start is None and (any(model.end_force_pN) or any(model.end_torque_pN_nm)):
        raise ValueError(f"a free rod with an end load (end_force_pN = {model.end_force_pN}, end_torque_pN_nm = "
                         f"{model.end_torque_pN_nm}) has no equilibrium: clamp its start (clamp_start)")


def twist_angle_rad(model: RodModel, q: np.ndarray) -> float:
    """Excess twist (rad) of the last frame of a start-clamped rod over the clamp: the sum of the twist strain
    deviations times the joint lengths (the half joint at the clamp ds/2, the others ds). For a straight rod
    along the clamp axis it is the last frame's rotation about that axis relative to the unloaded rod."""
    if model.clamp_start is None:
        raise ValueError("twist_angle_rad needs clamp_start")
    ds = model.ds_nm
    d = strains(model, q) - model.kappa0
    dc, _ = clamp_strains(model, q)
    return float(d[..., 2].sum(-1) * ds + dc[..., 2] * 0.5 * ds)


def exact_references(model: RodModel) -> dict[str, Any]:
    """The exact zero-temperature values of the discrete model (module docstring), None where there is none.

    Returns
    -------
    dict
        Free rod: ``energy_exact_kT`` (0). Clamped: ``energy_exact_kT`` (elastic), ``end_position_exact_nm``,
        ``twist_angle_exact_rad``, ``clamp_force_exact_pN``, ``clamp_torque_exact_pN_nm`` (the clamp's load on
        the rod, lab frame), ``euler_critical_force_pN`` and ``straight_rod_stable`` (True, False, or None with
        a torque: not checked).
    """
    _check(model)
    none = {"energy_exact_kT": None, "end_position_exact_nm": None, "twist_angle_exact_rad": None,
            "clamp_force_exact_pN": None, "clamp_torque_exact_pN_nm": None}
    if model.clamp_start is None:
        return {"energy_exact_kT": None if model.electrostatics is not None else 0.0}
    if model.electrostatics is not None:
        return {**none, "euler_critical_force_pN": None, "straight_rod_stable": None}
    c = model.clamp_start
    d3 = quat_to_matrix(np.asarray(c.q))[:, 2]
    F, T = np.asarray(model.end_force_pN), np.asarray(model.end_torque_pN_nm)
    f, t = float(F @ d3), float(T @ d3)
    L = model.n_segments * model.ds_nm
    fc = math.pi**2 * min(model.A1_pN_nm2, model.A2_pN_nm2) / (4 * L**2)
    stable = None if t != 0.0 else bool(f > -fc)
    out: dict[str, Any] = {"euler_critical_force_pN": fc, "straight_rod_stable": stable}
    axial = np.allclose(F, f * d3, atol=1e-12 * (1 + abs(f))) and np.allclose(T, t * d3, atol=1e-12 * (1 + abs(t)))
    if not axial or np.any(model.kappa0[:, :2] != 0) or stable is False:
        return {**out, **none}
    leff = (model.n_segments - 0.5) * model.ds_nm
    return {**out, "energy_exact_kT": t**2 * leff / (2 * model.C_pN_nm2) / model.kT,
            "end_position_exact_nm": (np.asarray(c.r_nm) + L * d3).tolist(),
            "twist_angle_exact_rad": t * leff / model.C_pN_nm2,
            "clamp_force_exact_pN": (-F).tolist(), "clamp_torque_exact_pN_nm": (-T).tolist()}


def relax_rod(model: RodModel, duration_ns: float | None = None, *, start: tuple[np.ndarray, np.ndarray] | None = None,
              seed: int = 0, integrator: str = "implicit", dt_ns: float | None = None, atol_nm: float | None = None,
              threads: int = 0) -> tuple[dict[str, Any], BdResult]:
    """Noise-off relaxation of a free or start-clamped rod from a perturbed start, with the exact 0-K values.

    Parameters
    ----------
    model : RodModel
        Free ends, or ``clamp_start`` with an optional end load (``end_force_pN``, ``end_torque_pN_nm``); its
        temperature sets the energy unit kT and the start's perturbation, not the dynamics (kT = 0 there);
        local drag (the minimum does not depend on the mobility; RPY: ValueError).
    duration_ns : float, optional
        Relaxation time (ns); default ``DEFAULT_DURATION_TIMES`` x :func:`relaxation_time_ns`.
    start : (positions (N + 1, 3), frames (N, 4)), optional
        Start state; default one exact equilibrium state of ``model`` at its temperature (stream ``seed``).
    seed : int
        Seed of the default start.
    integrator : {"implicit", "explicit"}
        Implicit: error-controlled steps (``atol_nm``, default ``dnarod.rodbd.adaptive.DEFAULT_ATOL_NM``), the
        first trial ``dt_ns`` (default ``FIRST_DT_FRACTION`` x the explicit limit), none longer than
        ``MAX_STEP_TIMES`` x :func:`relaxation_time_ns`. Explicit: fixed ``dt_ns``
        (default ``EXPLICIT_DT_FRACTION`` x the limit; above it: ValueError naming dt and the limit).
    threads : int
        Threads (0: all).

    Returns
    -------
    (dict, BdResult)
        Summary: ``energy_initial_kT``, ``energy_final_kT`` (elastic, kT), ``energy_change_last_percent_kT``
        (E at 99 % of the run minus E at its end: how far from stationary), ``steps_accepted``,
        ``steps_rejected``, ``dt_ns`` (the first trial step), ``duration_us`` and the :func:`exact_references`
        beside the measured ones: free rod ``shape_rmsd_nm`` (nodes against the intrinsic shape after the best
        rigid superposition) and ``strain_deviation_max_per_nm``; clamped ``end_position_nm`` (the free end's
        node), ``twist_angle_rad`` (:func:`twist_angle_rad`), ``clamp_force_pN``, ``clamp_torque_pN_nm`` (the
        load the clamp exerts on the rod: minus ``BdResult.hand_force_pN`` at the start, the last 1 % of the
        run's mean). The relaxation (two records: at 99 % and 100 % of ``duration_ns``).
    """
    _check(model)
    if model.hydrodynamics != "none":
        raise ValueError(f"relax_rod runs freely draining (hydrodynamics = {model.hydrodynamics!r}): the minimum "
                         "does not depend on the mobility; use hydrodynamics = 'none'")
    tau = relaxation_time_ns(model)
    dur = DEFAULT_DURATION_TIMES * tau if duration_ns is None else v.positive("duration_ns", duration_ns, "ns")
    v.choice("integrator", integrator, ["implicit", "explicit"])
    lim = model.stability_limit_ns()
    if start is None:
        x0, q0 = (clamped_equilibrium_states if model.clamp_start else equilibrium_states)(model, 1, seed=seed)
        x0, q0 = x0[0], q0[0]
    else:
        x0, q0 = (np.asarray(a, dtype=float) for a in start)
    if integrator == "implicit":
        dt = FIRST_DT_FRACTION * lim if dt_ns is None else v.positive("dt_ns", dt_ns, "ns")
        # the loads are a record interval's mean: the last record covers the last 1 %, so they are the end state's
        res = simulate(model, dur, dt_ns=dt, start=(x0, q0), noise=False, integrator="implicit", adaptive=True,
                       atol_nm=atol_nm, record_times_ns=[0.99 * dur, dur], threads=threads,
                       max_step_ns=max(dt, MAX_STEP_TIMES * tau))
        acc, rej = int(res.adaptive["accepted"][0]), int(res.adaptive["rejected"][0])
    else:
        if atol_nm is not None:
            raise ValueError("atol_nm applies to the implicit (error-controlled) relaxation only")
        dt = EXPLICIT_DT_FRACTION * lim if dt_ns is None else v.positive("dt_ns", dt_ns, "ns")
        work = dur / dt * model.n_segments
        if work > MAX_EXPLICIT_SEGMENT_STEPS:
            # the default duration grows as L^4 while the explicit limit is fixed by the segment length
            raise ValueError(f"the explicit relaxation would take {dur / dt:.3g} steps of {dt:.3g} ns for "
                             f"{dur:.4g} ns ({work:.2g} segment-steps, ~{work * 0.25e-6:.0f} s at ~0.25 us each; "
                             f"at most {MAX_EXPLICIT_SEGMENT_STEPS:.0e}): use integrator='implicit' (error-controlled "
                             "steps) or a shorter duration_ns")
        rec = max(1, int(dur / dt) // 100)  # 100 records: the last one's loads are the last 1 %'s mean
        res = simulate(model, dur, dt_ns=dt, record_every=rec, start=(x0, q0), noise=False, integrator="explicit",
                       threads=threads)
        acc, rej = rec * len(res.times_ns), 0
    kT = model.kT
    e = res.energy_pN_nm[0] / kT
    x, q = res.positions[0, -1], res.frames[0, -1]
    ref = exact_references(model)
    out: dict[str, Any] = {
        "bc": "free" if model.clamp_start is None else "clamped", "n_segments": model.n_segments,
        "length_bp": round(model.length_nm / DNA_RISE_NM, 9), "segment_nm": model.ds_nm, "A1_pN_nm2": model.A1_pN_nm2,
        "A2_pN_nm2": model.A2_pN_nm2, "C_pN_nm2": model.C_pN_nm2, "temperature_K": 0.0,
        "energy_unit_temperature_K": model.temperature_K, "integrator": integrator, "dt_ns": dt,
        "stability_limit_ns": lim, "duration_us": float(res.times_ns[-1]) / 1e3,
        "relaxation_time_estimate_ns": tau, "duration_default": duration_ns is None,
        "steps_accepted": acc, "steps_rejected": rej,
        "energy_initial_kT": float(energy(model, q0) / kT), "energy_final_kT": float(e[-1]),
        "energy_change_last_percent_kT": float(e[-2] - e[-1]) if len(e) > 1 else None,
        "end_force_pN": list(model.end_force_pN), "end_torque_pN_nm": list(model.end_torque_pN_nm), **ref,
    }
    if res.electrostatic_energy_pN_nm is not None:
        # the exact references above are those of the elastic rod (None); the DH energy is reported beside
        out["energy_electrostatic_final_kT"] = float(res.electrostatic_energy_pN_nm[0, -1] / kT)
    if model.clamp_start is None:
        xi, _ = intrinsic_configuration(model)
        R, t = superpose(x, xi)
        out["shape_rmsd_nm"] = float(np.sqrt(np.mean(np.sum((x @ R.T + t - xi) ** 2, axis=1))))
        out["shape_rmsd_exact_nm"] = 0.0 if model.electrostatics is None else None
        out["strain_deviation_max_per_nm"] = float(np.abs(strains(model, q) - model.kappa0).max())
    else:
        out.update({"end_position_nm": x[-1].tolist(), "twist_angle_rad": twist_angle_rad(model, q),
                    "clamp_force_pN": (-res.hand_force_pN[0, -1, 0]).tolist(),
                    "clamp_torque_pN_nm": (-res.hand_torque_pN_nm[0, -1, 0]).tolist()})
    return out, res
