"""Brownian dynamics of the discrete Kirchhoff rod (seed paper eqs. 2.7-2.12; kernel ``src/rodbd``).

Integrator (explicit; docs/rod_bd.md): nodes move by the constrained bead-rod step (Leimkuhler-Matthews
noise averaging, projection onto the bond lengths, Fixman metric force) under the rod's node forces; frames
follow their bonds by horizontal transport and spin about d3 under the spin torque with the rotational
noise of eq. 2.10. The time step must stay below :meth:`RodModel.stability_limit_ns`. ``integrator="implicit"``
(open rods; ``src/rodbd/implicit.rs``): the constrained implicit midpoint in the elastic and Fixman forces,
equipartition within ~1 % up to ~50 x that limit at 1-2 bp (docs/rod_bd.md, "Implicit integrator"); noise off,
``adaptive=True`` gives it an error-controlled step size (``dnarod.rodbd.adaptive``).

Drag (per node and per segment): node friction ``ds (zeta_par t t + zeta_perp (1 - t t))`` about the node
tangent t (eq. 2.7; ``RodModel.drag``), spin friction ``lambda_3 ds``. Noise: ``<R R> = 2 kT xi / dt`` per
node (xi the friction tensor), ``<T T> = 2 kT lambda_3 ds / dt`` per segment (eqs. 2.9-2.10 discretised).
Clamped ends (``RodModel.clamp_start`` / ``clamp_end``) hold their node and frame; the loads on them are
recorded (``BdResult.hand_force_pN``, ``hand_torque_pN_nm``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dnarod import _core
from dnarod import _validate as v
from dnarod.geometry import quat_conj, quat_log, quat_mul, quat_to_matrix
from dnarod.rodbd import adaptive as _adaptive
from dnarod.rodbd import hydro
from dnarod.rodbd.model import RodModel, energy_parts, intrinsic_configuration, strains
from dnarod.rodbd.theory import (leading_mean_square, strain_mean_square, tangent_correlation_exact,
                                 twist_variance_turns2)
from dnarod.stats import Estimate, mean_with_tau
from dnarod.units import DNA_RISE_NM

__all__ = ["INTEGRATORS", "DEFAULT_SPLIT_DT_FRACTION", "kernel", "electrostatic", "simulate", "simulate_ensemble", "simulate_chunks", "stack", "concatenate", "summary", "BdResult", "DEFAULT_DT_FRACTION", "DEFAULT_IMPLICIT_DT_FRACTION",
           "com_diffusion_straight"]

DEFAULT_DT_FRACTION = 0.05
"""Default time step as a fraction of the explicit stability limit (the time-step study in docs/rod_bd.md)."""


DEFAULT_IMPLICIT_DT_FRACTION = 30.0
"""Default time step of the implicit integrator as a multiple of the explicit stability limit (the implicit
time-step study in docs/rod_bd.md: equipartition within 1 % at 1 bp up to ~50 x)."""

DEFAULT_SPLIT_DT_FRACTION = 300.0
"""Default time step of the split integrator as a multiple of the explicit stability limit (docs/rod_bd.md,
"Split integrator": equipartition of every strain within 4 sigma at 300 and 1000 x on the suite's rods, the
1-bp lac loop's energy right at 300-3000 x)."""

INTEGRATORS = ("explicit", "implicit", "split")
"""``explicit``: the step below the explicit stability limit; ``implicit``: the large-step scheme
(``src/rodbd/implicit.rs``; open rods), accurate to ~30-100 x the limit; ``split``: the split large step (nodes by
the midpoint constraint rows with the step-metric Fixman force and the spins frozen, then the spins;
``src/rodbd/implicit_split*.rs``; open rods), accurate to ~1000 x, ~3 implicit steps' cost."""

_SPLIT_ROWS = 12
"""The kernel's variant code of the split step (``_mid_rows``; docs/design/rod_bd_midpoint_rows.md section 10)."""


def kernel(model: RodModel, dt_ns: float, metric: bool = True, noise: bool = True,
           integrator: str = "explicit", _mid_rows: int = 0) -> "_core.RodBdModel":
    """The compiled parameter object of ``model`` at time step dt_ns (noise off: kT = 0, relaxation) for the
    ``integrator`` (one of ``INTEGRATORS``). ``_mid_rows`` (private, an experiment of issue 12: 0 the default;
    1-10 the implicit step's midpoint constraint rows: 2 with the scaled joint energies, 3-7 with the step-metric
    Fixman force and its diagnostics, 8-9 with only the bending part scaled (9: the best, exact on the 1-bp lac
    loop at 300 and 1000 x, not on the mu = 4 rod at 300 x), 10 the forces averaged along the chord, 11 the
    split step: the nodes by 9 with the spins frozen, then the spins by midpoint substeps (src/rodbd/implicit_split.rs),
    12 the split step with its node equations solved cheaply (src/rodbd/implicit_split_nodes.rs), 13 12 in the Strang order;
    src/rodbd/implicit_mid.rs, docs/design/rod_bd_midpoint_rows.md sections 7-10)."""
    dt = v.positive("dt_ns", dt_ns, "ns")
    implicit = _integrator(integrator, model)
    if integrator == "split":
        if _mid_rows not in (0, _SPLIT_ROWS):
            raise ValueError(f"_mid_rows = {_mid_rows} is a variant of integrator='implicit', not of 'split'")
        _mid_rows = _SPLIT_ROWS
    lim = model.stability_limit_ns()
    if dt > lim and not implicit:
        raise ValueError(f"dt_ns = {dt:g} exceeds the explicit stability limit {lim:.4g} ns of this rod "
                         f"(ds_nm = {model.ds_nm:g}; bending xi ds^3/(8 A), twist lambda3 ds^2/(2 C))")
    if noise and not implicit:
        # the implicit step reports its own non-convergence there (src/rodbd/implicit.rs)
        _check_slack(model, dt)
    xi_par, xi_perp = model.bead_friction_par_perp
    cs, ce = (None if c is None else list(c.q) for c in (model.clamp_start, model.clamp_end))
    return _core.RodBdModel(model.n_segments, model.ds_nm, list(map(float, model.stiffness)),
                            np.ascontiguousarray(model.kappa0), model.kT if noise else 0.0, xi_par, xi_perp,
                            model.spin_friction, dt, bool(metric), cs, ce, bool(model.ring),
                            list(model.end_force_pN), list(model.end_torque_pN_nm), hydro=hydro.kernel_args(model),
                            implicit=implicit, _mid_rows=int(_mid_rows),
                            **_elec_kwargs(model))


TAUT_SLACK = 1e-12
"""Relative slack ``1 - |r_end - r_start| / (N ds)`` of a rod clamped at both ends below which it counts as taut
(the kernel's ``TAUT_TOL``: every node frozen, src/rodbd/integrator.rs)."""


def slack_bounds(model: RodModel, dt_ns: float) -> tuple[float, float] | None:
    """(slack, smallest slack a thermal step dt_ns can take) of a rod clamped at both ends, None otherwise.

    Between taut and ``2 kT dt / (xi ds^2)`` (xi the smaller node friction; RPY: the bead's 6 pi eta a) the
    nodes have less transverse room, ~ds sqrt(slack), than one step's Brownian displacement
    ``sqrt(2 kT dt / xi)``, and the bond projection has no solution: measured (zigzag starts, 2 x 1000 steps,
    N = 6 / 10 / 19 at 10 / 2 / 4 bp, dt = 0.05 / 0.2 / 0.5 x the limit) every slack from 0.13-0.33 x that
    bound on ran and every smaller one stopped within the first steps, so the bound has a factor ~3 of margin."""
    if model.clamp_start is None or model.clamp_end is None:
        return None
    n, ds = model.n_segments, model.ds_nm
    gap = np.asarray(model.clamp_end.r_nm, dtype=float) - np.asarray(model.clamp_start.r_nm, dtype=float)
    slack = 1.0 - float(np.linalg.norm(gap)) / (n * ds)
    if model.hydrodynamics == "rpy":
        xi = 6 * np.pi * model.eta * model.bead_radius_nm
    else:
        xi = min(model.bead_friction_par_perp)
    return slack, 2 * model.kT * dt_ns / (xi * ds**2)


def _check_slack(model: RodModel, dt_ns: float) -> None:
    """ValueError for a thermal run of a nearly taut rod (see `slack_bounds`), naming the slack and the range."""
    b = slack_bounds(model, dt_ns)
    if b is None:
        return
    slack, least = b
    if TAUT_SLACK < slack < least:
        raise ValueError(
            f"the clamps are {slack:.3g} (relative slack 1 - |r_end - r_start| / (N ds)) short of the taut rod: a "
            f"thermal step of dt_ns = {dt_ns:.4g} has no solution of the bond constraints there (the nodes' room "
            f"~ds sqrt(slack) is below one step's Brownian displacement); valid: slack <= {TAUT_SLACK:g} (taut, "
            f"nodes frozen) or slack >= {least:.3g} = 2 kT dt / (xi ds^2) (proportional to dt_ns: a smaller dt_ns "
            "lowers it), or noise off")


def _integrator(integrator: str, model: RodModel) -> bool:
    """Whether ``integrator`` is the implicit one (ValueError naming the choices or the ring)."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    large = integrator in ("implicit", "split")
    if large and model.ring:
        raise ValueError(f"integrator = {integrator!r} handles open rods (free or clamped ends); use 'explicit' for a ring")
    if large and model.hydrodynamics != "none":
        raise ValueError(f"integrator = {integrator!r} has the local drag only; hydrodynamics = {model.hydrodynamics!r} "
                         "needs integrator = 'explicit'")
    return large


def _elec_kwargs(model: RodModel) -> dict:
    args = model.elec_kernel_args()
    if args is None:
        return {}
    kw = {"elec": args, "elec_scale": model.kT, "self_interaction": bool(model.self_interaction),
          "elec_exclude_nm": float(model.electrostatics.exclude_nm)}
    if model.external_charges is not None:
        y, qy = model.external_charges
        kw.update(ext_y=np.ascontiguousarray(y), ext_q=np.ascontiguousarray(qy))
    return kw


def electrostatic(model: RodModel, positions: np.ndarray) -> tuple[float, np.ndarray]:
    """Debye-Hueckel energy (pN nm) of the rod's nodes ``positions`` (N + 1, 3; nm) and the node forces
    (N + 1, 3; pN), minus its gradient; (0, zeros) without electrostatics."""
    x = np.ascontiguousarray(positions, dtype=float)
    k = kernel(model, model.stability_limit_ns())
    e, f = k.electrostatic(x)
    return float(e), f


@dataclass(frozen=True)
class BdResult:
    """Time series of a free-rod run.

    Attributes
    ----------
    model : RodModel
    dt_ns : float
        Time step.
    times_ns : ndarray (nrec,)
        Record times from the start.
    positions : ndarray (m, nrec, N + 1, 3)
        Nodes in nm.
    frames : ndarray (m, nrec, N, 4)
        Segment quaternions.
    energy_pN_nm : ndarray (m, nrec)
        Elastic energy.
    last_positions, last_frames : ndarray
        The final state of each trajectory (a start for a continuation).
    fallbacks : ndarray (m,)
        Steps redone as substeps because the bond projection had no nearby solution (rare large kicks).
    noise_fallbacks : ndarray (m,) or None
        With RPY hydrodynamics: applications of the mobility's square root (one per (sub)step draw, the first
        draw, retried steps and the substeps of a fallback each counted) whose Lanczos iteration missed its
        tolerance and used the Cholesky factor (always 0 with ``noise_method="cholesky"`` and without
        hydrodynamics).
    hand_force_pN, hand_torque_pN_nm : ndarray (m, nrec, 2, 3)
        Force and torque the rod exerts on the clamps [start, end] (lab), each the mean over the steps of
        one record interval (zero at a free end): the force is the elastic force on the clamped node plus
        the tension of its bond, the torque that of the half joint on the clamp frame.
    electrostatic_energy_pN_nm : ndarray (m, nrec) or None
        Debye-Hueckel energy at the records (None without electrostatics); the Boltzmann weight is
        exp(-(energy_pN_nm + electrostatic_energy_pN_nm) / kT).
    adaptive : dict or None
        With ``simulate(..., adaptive=True)``: arrays (m,) ``accepted``, ``rejected`` (trial steps; ``failed``:
        the rejections by a failed solve), ``h_min_ns``, ``h_max_ns`` (accepted steps); ``dt_ns`` is then the
        first trial step.
    """

    model: RodModel
    dt_ns: float
    times_ns: np.ndarray
    positions: np.ndarray
    frames: np.ndarray
    energy_pN_nm: np.ndarray
    last_positions: np.ndarray
    last_frames: np.ndarray
    fallbacks: np.ndarray
    hand_force_pN: np.ndarray | None = None
    hand_torque_pN_nm: np.ndarray | None = None
    electrostatic_energy_pN_nm: np.ndarray | None = None
    noise_fallbacks: np.ndarray | None = None
    adaptive: dict | None = None

    def strains(self) -> np.ndarray:
        """Strain deviations kappa - kappa0 (m, nrec, N - 1, 3) in nm^-1."""
        return strains(self.model, self.frames) - self.model.kappa0

    def energy_parts_kT(self) -> tuple[np.ndarray, np.ndarray]:
        """(bending, twist) energies (m, nrec) in kT."""
        b, t = energy_parts(self.model, self.frames)
        return b / self.model.kT, t / self.model.kT

    def equipartition(self) -> dict[str, Estimate]:
        """Mean square strain deviation per joint, nm^-2, for bend1, bend2 and twist, with the
        autocorrelation-corrected standard error of the joint-averaged series (``stats.mean_with_tau``)."""
        d2 = (self.strains() ** 2).mean(axis=2)  # (m, nrec, 3)
        return {name: mean_with_tau(d2[..., a])[0] for a, name in enumerate(("bend1", "bend2", "twist"))}

    def total_twist_turns(self) -> np.ndarray:
        """Tw - Tw0 = sum_j (kappa3 - kappa3_0) ds / (2 pi) (m, nrec), turns."""
        return self.strains()[..., 2].sum(-1) * self.model.ds_nm / (2 * np.pi)

    def com_nm(self) -> np.ndarray:
        """Centre of the nodes (m, nrec, 3), nm."""
        return self.positions.mean(axis=2)

    def spin_angle(self) -> np.ndarray:
        """Collective spin angle (m, nrec) in rad, relative to the first record: the cumulative sum over
        records of the mean over segments of the d3 component of the body rotation vector of
        ``q_j(t)^* q_j(t + delta)`` (unwrapped; records must be close enough for these increments to be small).
        For a straight rod it performs free rotational diffusion with D = kT / (lambda_3 L)."""
        rel = quat_mul(quat_conj(self.frames[:, :-1]), self.frames[:, 1:])
        inc = quat_log(rel)[..., 2].mean(axis=-1)
        out = np.zeros(self.frames.shape[:2])
        out[:, 1:] = np.cumsum(inc, axis=1)
        return out

    def tangent_correlation(self) -> np.ndarray:
        """<d3(j) . d3(j + k)> for k = 0 .. N - 1, averaged over j, records and trajectories."""
        d3 = quat_to_matrix(self.frames)[..., :, 2]
        n = self.model.n_segments
        return np.array([np.mean(np.sum(d3[..., : n - k, :] * d3[..., k:, :], -1)) for k in range(n)])


def simulate(model: RodModel, duration_ns: float, *, dt_ns: float | None = None, record_every: int = 10,
             trajectories: int = 1, seed: int = 0, threads: int = 0, start: tuple[np.ndarray, np.ndarray] | None = None,
             metric: bool = True, noise: bool = True, first_index: int = 0, chunk: int = 0,
             integrator: str = "explicit", adaptive: bool = False, atol_nm: float | None = None,
             rtol: float | None = None, record_times_ns: Any = None, max_step_ns: float | None = None) -> BdResult:
    """Brownian dynamics of the rod (free, clamped or ring), run here on ``threads`` threads.

    Parameters
    ----------
    model : RodModel
        The rod, solvent and temperature.
    duration_ns : float
        Simulated time per trajectory (ns); rounded down to whole steps.
    dt_ns : float, optional
        Time step (ns); default ``DEFAULT_DT_FRACTION`` (explicit) or ``DEFAULT_IMPLICIT_DT_FRACTION``
        (implicit) x the explicit stability limit. Explicit above the limit: ValueError.
    record_every : int
        Steps between records.
    trajectories : int
        Independent trajectories (streams ``first_index .. first_index + trajectories - 1`` of ``seed``).
    seed, threads : int
        Random seed; threads (0: all cores). The result does not depend on ``threads``.
    start : (positions (N + 1, 3) or (m, N + 1, 3), frames (N, 4) or (m, N, 4)), optional
        Start state with d3 along the bonds and |bond| = ds; default the intrinsic configuration.
    metric : bool
        Fixman pseudo-force (needed for the Boltzmann distribution; off only for tests).
    noise : bool
        False: kT = 0 in the dynamics (relaxation to the nearest minimum).
    chunk : int
        Number of a continuation piece (its own random streams).
    integrator : str
        ``"explicit"`` (dt below the stability limit), ``"implicit"`` (the large-step scheme of
        ``src/rodbd/implicit.rs``, open rods; dt may exceed the explicit limit, docs/rod_bd.md time-step study) or
        ``"split"`` (the split large step, accurate to ~1000 x the limit; ``INTEGRATORS``).
    adaptive : bool
        Noise-off implicit runs only (``noise=False, integrator="implicit"``): the error-controlled step size
        (``dnarod.rodbd.adaptive``, step doubling); ``dt_ns`` is the first trial step, the records land on
        ``record_times_ns`` (default: one record at ``duration_ns``; every record time ends a step, so close
        records cap the step; ``record_every`` is not used).
    atol_nm, rtol : float, optional
        Adaptive only: local error per step, absolute (nm; frames as rotation angle x ds) and relative to the
        step's change (defaults ``adaptive.DEFAULT_ATOL_NM`` = 0.01 nm and 0).
    record_times_ns : array, optional
        Adaptive only: the record times (ns from the start, increasing, <= duration_ns; 1-D); the run ends at
        the last one.
    max_step_ns : float, optional
        Adaptive only: the largest step (ns; default none). A step far above the slowest mode's decay time
        reflects that mode (midpoint factor -> -1) instead of damping it: cap it at ~2 x that time to relax
        to the minimum rather than to the control's tolerance.

    Returns
    -------
    BdResult
    """
    dur = v.positive("duration_ns", duration_ns, "ns")
    frac = {"implicit": DEFAULT_IMPLICIT_DT_FRACTION, "split": DEFAULT_SPLIT_DT_FRACTION}.get(integrator, DEFAULT_DT_FRACTION)
    dt = model.stability_limit_ns() * frac if dt_ns is None else v.positive("dt_ns", dt_ns, "ns")
    k = kernel(model, dt, metric=metric, noise=noise, integrator=integrator)
    rec = v.integer("record_every", record_every, minimum=1)
    m = v.integer("trajectories", trajectories, minimum=1)
    steps = int(dur / dt)
    if adaptive and (noise or integrator != "implicit"):
        raise ValueError(f"adaptive=True is the noise-off implicit relaxation: it needs noise=False and "
                         f"integrator='implicit' (got noise={noise!r}, integrator={integrator!r})")
    if not adaptive and (atol_nm is not None or rtol is not None or record_times_ns is not None
                         or max_step_ns is not None):
        raise ValueError("atol_nm, rtol, record_times_ns and max_step_ns apply to adaptive=True only")
    if adaptive:
        steps, rec = 1, 1  # the records are the given times (default: the end)
    if steps < rec:
        raise ValueError(f"duration_ns = {dur:g} is shorter than one record ({rec} steps of {dt:g} ns)")
    n = model.n_segments
    if start is None:
        x0, q0 = intrinsic_configuration(model)
    else:
        x0, q0 = (np.asarray(a, dtype=float) for a in start)
    x0 = np.ascontiguousarray(np.broadcast_to(x0, (m, n + 1, 3)))
    q0 = np.ascontiguousarray(np.broadcast_to(q0, (m, n, 4)))
    d3 = quat_to_matrix(q0)[..., :, 2]
    b = np.diff(x0, axis=1)
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(q0))):
        raise ValueError("start: positions and frames must be finite (a NaN or inf was given)")
    err = np.abs(b - model.ds_nm * d3).max()
    if not err <= 1e-8 * model.ds_nm:
        raise ValueError(f"start: bonds must equal ds_nm * d3 of their frames (largest deviation {err:.3g} nm)")
    if model.ring:
        gap = np.abs(x0[:, n] - x0[:, 0]).max()
        if gap > 1e-8 * model.ds_nm:
            raise ValueError(f"start: a ring's node N must equal node 0 (gap {gap:.3g} nm)")
    for name, c, node in (("clamp_start", model.clamp_start, 0), ("clamp_end", model.clamp_end, n)):
        if c is not None:
            off = np.abs(x0[:, node] - np.asarray(c.r_nm)).max()
            if off > 1e-8 * model.ds_nm:
                raise ValueError(f"start: node {node} must sit at {name}.r_nm (off by {off:.3g} nm)")
    idx = np.arange(first_index, first_index + m, dtype=np.uint64)
    if adaptive:
        times = _adaptive.record_times([dur] if record_times_ns is None else record_times_ns, dur)
        hmax = np.inf if max_step_ns is None else v.positive("max_step_ns", max_step_ns, "ns")
        out = _adaptive.run(k, times, x0, q0, dt, *_adaptive.tolerances(atol_nm, rtol), v.threads("threads", threads),
                            max_step_ns=hmax)
        out["fallbacks"] = np.zeros(m, dtype=np.uint64)
        stats = {key: out[key] for key in ("accepted", "rejected", "failed")}
        stats.update(h_min_ns=out["h_min"], h_max_ns=out["h_max"])
    else:
        times, stats = None, None
        out = k.run(steps, rec, v.seed("seed", seed), idx, x0, q0, v.threads("threads", threads), chunk)
    nrec = steps // rec
    return BdResult(model=model, dt_ns=dt, times_ns=dt * rec * np.arange(1, nrec + 1) if times is None else times,
                    adaptive=stats, positions=out["positions"],
                    frames=out["frames"], energy_pN_nm=out["energy"], last_positions=out["last_positions"],
                    last_frames=out["last_frames"], fallbacks=out["fallbacks"], hand_force_pN=out["hand_force"],
                    hand_torque_pN_nm=out["hand_torque"], electrostatic_energy_pN_nm=out.get("elec_energy"),
                    noise_fallbacks=out.get("noise_fallbacks"))


def concatenate(pieces: list[BdResult]) -> BdResult:
    """Consecutive pieces of the same trajectories (each started from the previous one's last state) as one
    result: records joined, times continued, fallbacks (and adaptive step counts) summed."""
    if not pieces:
        raise ValueError("concatenate needs at least one piece")
    t, off = [], 0.0
    for p in pieces:
        t.append(p.times_ns + off)
        off += float(p.times_ns[-1])
    cat = lambda name: np.concatenate([getattr(p, name) for p in pieces], axis=1)  # noqa: E731
    last = pieces[-1]
    ad = None
    if all(p.adaptive is not None for p in pieces):
        # the pieces are consecutive: step counts add up, the step range spans all of them
        ad = {k: sum(p.adaptive[k] for p in pieces) for k in ("accepted", "rejected", "failed")}
        ad["h_min_ns"] = np.min([p.adaptive["h_min_ns"] for p in pieces], axis=0)
        ad["h_max_ns"] = np.max([p.adaptive["h_max_ns"] for p in pieces], axis=0)
    return BdResult(model=last.model, dt_ns=last.dt_ns, times_ns=np.concatenate(t), positions=cat("positions"),
                    frames=cat("frames"), energy_pN_nm=cat("energy_pN_nm"), last_positions=last.last_positions,
                    last_frames=last.last_frames, fallbacks=sum(p.fallbacks for p in pieces),
                    hand_force_pN=cat("hand_force_pN"), hand_torque_pN_nm=cat("hand_torque_pN_nm"),
                    electrostatic_energy_pN_nm=None if last.electrostatic_energy_pN_nm is None
                    else cat("electrostatic_energy_pN_nm"),
                    noise_fallbacks=None if any(p.noise_fallbacks is None for p in pieces)
                    else sum(p.noise_fallbacks for p in pieces), adaptive=ad)


def stack(groups: list[BdResult]) -> BdResult:
    """Results of disjoint groups of trajectories (same model, step and records) as one, trajectories in the
    order given."""
    if not groups:
        raise ValueError("stack needs at least one group")
    cat = lambda name: None if getattr(groups[0], name) is None else np.concatenate(  # noqa: E731
        [getattr(g, name) for g in groups], axis=0)
    g0 = groups[0]
    return BdResult(model=g0.model, dt_ns=g0.dt_ns, times_ns=g0.times_ns, positions=cat("positions"),
                    frames=cat("frames"), energy_pN_nm=cat("energy_pN_nm"), last_positions=cat("last_positions"),
                    last_frames=cat("last_frames"), fallbacks=cat("fallbacks"), hand_force_pN=cat("hand_force_pN"),
                    hand_torque_pN_nm=cat("hand_torque_pN_nm"),
                    electrostatic_energy_pN_nm=cat("electrostatic_energy_pN_nm"), noise_fallbacks=cat("noise_fallbacks"),
                    adaptive=None if any(g.adaptive is None for g in groups)
                    else {k: np.concatenate([g.adaptive[k] for g in groups]) for k in g0.adaptive})


def _run_group(args: tuple) -> BdResult:
    """One group of an ensemble (module level, so that Dask can ship it): trajectories first .. first + m - 1."""
    model, duration_ns, x, q, first, kw = args
    return simulate(model, duration_ns, start=(x, q), trajectories=len(x), first_index=first, **kw)


def simulate_ensemble(model: RodModel, duration_ns: float, *, trajectories: int = 1, client: Any = None,
                      batch: int = 1, start: tuple[np.ndarray, np.ndarray] | None = None, first_index: int = 0,
                      **kw: Any) -> BdResult:
    """:func:`simulate` of ``trajectories`` trajectories spread over a Dask cluster in groups of ``batch``.

    Each trajectory keeps its own random stream (its index from ``first_index``), so the result is the same
    as ``simulate(model, duration_ns, trajectories=..., ...)`` run here, whatever ``batch`` and the cluster.

    Parameters
    ----------
    client : dask.distributed.Client, optional
        The cluster; None runs here (one call of :func:`simulate`).
    batch : int
        Trajectories per Dask task.
    start : (positions, frames), optional
        Per trajectory ((m, N + 1, 3), (m, N, 4)) or one state for all; default the intrinsic configuration.
    kw :
        Passed to :func:`simulate` (``dt_ns``, ``record_every``, ``seed``, ``threads``, ``noise``, ``chunk``, ...).
    """
    m = v.integer("trajectories", trajectories, minimum=1)
    if client is None:
        return simulate(model, duration_ns, trajectories=m, start=start, first_index=first_index, **kw)
    b = v.integer("batch", batch, minimum=1)
    n = model.n_segments
    x0, q0 = intrinsic_configuration(model) if start is None else (np.asarray(a, dtype=float) for a in start)
    x0 = np.broadcast_to(x0, (m, n + 1, 3))
    q0 = np.broadcast_to(q0, (m, n, 4))
    kw.setdefault("threads", 1)
    tasks = [(model, duration_ns, np.array(x0[i:i + b]), np.array(q0[i:i + b]), first_index + i, kw)
             for i in range(0, m, b)]
    futures = [client.submit(_run_group, t, pure=False) for t in tasks]
    return stack(client.gather(futures))


def simulate_chunks(model: RodModel, duration_ns: float, chunk_ns: float, *, start: tuple[np.ndarray, np.ndarray],
                    done: tuple[BdResult, int] | None = None, on_chunk=None, client: Any = None, batch: int = 1,
                    **kw) -> BdResult:
    """``simulate`` in pieces of ``chunk_ns`` (piece c uses the random streams of chunk c), for progress,
    checkpoints and resumption: ``on_chunk(chunks_done, total, result_so_far)`` after each piece; ``done`` =
    (result so far, chunks done) continues an interrupted run, giving the same numbers as an uninterrupted
    one. ``kw`` go to :func:`simulate` (dt_ns, record_every, trajectories, seed, threads, ...); with a Dask
    ``client`` each piece is spread over it (:func:`simulate_ensemble`, same numbers)."""
    dur = v.positive("duration_ns", duration_ns, "ns")
    ch = v.positive("chunk_ns", chunk_ns, "ns")
    total = max(1, int(np.ceil(dur / ch - 1e-9)))
    res, k = done if done is not None else (None, 0)
    if res is not None and res.model is None:  # a result read back from a checkpoint
        res = replace(res, model=model)
    for c in range(k, total):
        state = start if res is None else (res.last_positions, res.last_frames)
        piece = simulate_ensemble(model, min(ch, dur - c * ch), start=state, chunk=c, client=client, batch=batch, **kw)
        res = piece if res is None else concatenate([res, piece])
        if on_chunk is not None:
            on_chunk(c + 1, total, res)
    return res


def com_diffusion_straight(model: RodModel) -> float:
    """Per-component centre-of-node diffusion of a straight rod, orientation averaged (nm^2/ns):
    kT / (N + 1) (1/xi_par + 2/xi_perp) / 3 (exact for a straight rod: equal node mobilities, internal forces
    summing to zero; for isotropic drag exact for any shape)."""
    xp, xn = model.bead_friction_par_perp
    return model.kT / (model.n_segments + 1) * (1.0 / xp + 2.0 / xn) / 3.0


def _persistence_fit(corr: np.ndarray, ds: float) -> np.ndarray:
    """Persistence length (nm) per row of correlations corr (m, K + 1) at separations k ds: minus ds over
    the least-squares slope (through the origin) of ln corr over k = 1 .. K with corr above 1/e."""
    out = np.empty(len(corr))
    for i, c in enumerate(corr):
        k = np.arange(1, len(c))
        ok = c[1:] > np.exp(-1.0)
        if not ok.any():
            ok[0] = True
        kk, lc = k[ok], np.log(np.clip(c[1:][ok], 1e-300, None))
        out[i] = -ds * float(kk @ kk) / float(kk @ lc)
    return out


def _estimate(per_traj: np.ndarray, series: np.ndarray) -> Estimate:
    """Batch means over trajectories (>= 4 of them), else the autocorrelation-corrected error of the series."""
    if len(per_traj) >= 4:
        return Estimate(float(per_traj.mean()), float(per_traj.std(ddof=1) / np.sqrt(len(per_traj))))
    return mean_with_tau(series)[0]


def summary(result: BdResult, lag_records: int = 10) -> dict:
    """The JSON summary of a free-rod run (keys of issue 12's ``dnarod rod bd``).

    Equipartition: mean square strain deviation per joint (nm^-2) with ``expected`` = kT/(K ds) and
    ``expected_exact`` (Haar-weighted, :func:`dnarod.rodbd.theory.strain_mean_square`); twist variance of
    the free ends (turns^2) against L/(4 pi^2 l_tw) over the N - 1 joints; centre-of-node diffusion per
    component (nm^2/ns, expected kT/((N + 1) xi); with RPY the Kirkwood value, ``hydro.summary_keys``) and collective spin diffusion (rad^2/ns, expected
    kT/(lambda_3 L)) from mean square displacements over ``lag_records`` records. Errors: batch means over
    trajectories when there are at least 4, else autocorrelation-corrected.
    """
    m = result.model
    d2 = (result.strains() ** 2).mean(axis=2)
    lead = leading_mean_square(m)
    exact = strain_mean_square(m).mean(axis=0)
    eq = {}
    for a, name in enumerate(("bend1", "bend2", "twist")):
        e = _estimate(d2[..., a].mean(axis=1), d2[..., a])
        eq[name] = {"measured": e.value, "stderr": e.stderr, "expected": float(lead[a]), "expected_exact": float(exact[a])}
    tw2 = result.total_twist_turns() ** 2
    tw = _estimate(tw2.mean(axis=1), tw2)
    tw_exact, tw_lead = twist_variance_turns2(m)
    t_rec = float(result.times_ns[0])
    lag = min(lag_records, max(1, len(result.times_ns) // 4))
    com = result.com_nm()
    dcom = ((com[:, lag::lag] - com[:, :-lag:lag]) ** 2).sum(-1) / (6 * lag * t_rec)
    spin = result.spin_angle()
    dspin = (spin[:, lag::lag] - spin[:, :-lag:lag]) ** 2 / (2 * lag * t_rec)
    dc = _estimate(dcom.mean(axis=1), dcom)
    dsp = _estimate(dspin.mean(axis=1), dspin)
    steps = int(round(result.times_ns[-1] / result.dt_ns))
    free = m.clamp_start is None and m.clamp_end is None and not m.ring
    # tangent persistence: least-squares slope of ln <d3_j . d3_{j+k}> over k = 1 .. K (K: the correlation
    # stays above 1/e, at most N - 1), per trajectory (batches); reference: the same fit of the exact discrete
    # correlation (free ends with uniform intrinsic strains) and the continuum 2 A1 A2 / ((A1 + A2) kT)
    d3 = quat_to_matrix(result.frames)[..., :, 2]
    n = m.n_segments
    corr = np.stack([np.sum(d3[..., : n - k, :] * d3[..., k:, :], -1).mean(axis=(1, 2)) for k in range(n)], 1)
    lp_traj, lp_exact = _persistence_fit(corr, m.ds_nm), None
    if free and np.allclose(m.kappa0, m.kappa0[0]):
        lp_exact = float(_persistence_fit(tangent_correlation_exact(m, n - 1)[None, :], m.ds_nm)[0])
    lp = _estimate(lp_traj, lp_traj[:, None])
    loads = {}
    if m.clamp_start is not None and result.hand_force_pN is not None:
        # the mean load on the clamp of a rod with a free other end is zero (nothing else acts on the rod)
        for key, arr in (("hand_force_start_pN", result.hand_force_pN[:, :, 0]),
                         ("hand_torque_start_pN_nm", result.hand_torque_pN_nm[:, :, 0])):
            est = [_estimate(arr[:, :, c].mean(axis=1), arr[:, :, c]) for c in range(3)]
            loads[key] = [e.value for e in est]
            loads[key.replace("_start", "_start_stderr")] = [e.stderr for e in est]
    out = {
        "length_bp": m.length_nm / DNA_RISE_NM, "segment_nm": m.ds_nm, "bc": "free" if free else "clamped", "n_segments": m.n_segments, "dt_ns": result.dt_ns,
        "stability_limit_ns": m.stability_limit_ns(), "duration_us": steps * result.dt_ns / 1e3,
        "trajectories": int(result.frames.shape[0]), "A1_pN_nm2": m.A1_pN_nm2, "A2_pN_nm2": m.A2_pN_nm2,
        "C_pN_nm2": m.C_pN_nm2, "temperature_K": m.temperature_K, "equipartition": eq,
        "twist_variance_turns2": tw.value, "twist_variance_stderr_turns2": tw.stderr,
        "twist_variance_expected_turns2": tw_lead, "twist_variance_exact_turns2": tw_exact,
        "com_diffusion_nm2_per_ns": dc.value, "com_diffusion_stderr_nm2_per_ns": dc.stderr,
        "com_diffusion_expected_nm2_per_ns": com_diffusion_straight(m),
        "spin_diffusion_per_ns": dsp.value, "spin_diffusion_stderr_per_ns": dsp.stderr,
        "spin_diffusion_expected_per_ns": m.kT / (m.lambda3 * m.length_nm),
        "fallback_steps": int(result.fallbacks.sum()), **loads,
        "tangent_persistence_nm": lp.value, "tangent_persistence_stderr_nm": lp.stderr,
        "tangent_persistence_exact_nm": lp_exact,
        "tangent_persistence_expected_nm": 2 * m.A1_pN_nm2 * m.A2_pN_nm2 / ((m.A1_pN_nm2 + m.A2_pN_nm2) * m.kT),
    }
    if m.electrostatics is not None:
        # the expected values above are those of the elastic rod; the DH energy is reported beside them
        edh = result.electrostatic_energy_pN_nm / m.kT
        ee = _estimate(edh.mean(axis=1), edh)
        out.update({"ionic_strength_mM": m.electrostatics.ionic_strength_mM,
                    "debye_length_nm": m.electrostatics.debye_length_nm, "exclude_nm": m.electrostatics.exclude_nm,
                    "electrostatic_energy_mean_kT": ee.value, "electrostatic_energy_stderr_kT": ee.stderr,
                    "expected_values_exclude_electrostatics": True})
    out.update(hydro.summary_keys(result, free))
    if not free:
        # diffusion of a clamped rod is not that of a free one: no expected values
        for k in ("com_diffusion_expected_nm2_per_ns", "spin_diffusion_expected_per_ns"):
            out[k] = None
    return out
