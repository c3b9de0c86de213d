"""Clamped loops for the Brownian rod: the discrete model of a BVP solution (the lac U and O loops of
``dnarod.lac``), exact constrained start states from the continuum solution, perturbations, and the
zero-temperature references (energy and end loads of the BVP solution of the same model).

Mapping of the continuum rod onto the discrete one (docs/rod_bd.md, "Clamped ends"): N = L / ds segments,
the same stiffnesses and intrinsic strains, the BVP's end positions and frames as :class:`Clamp` s. Start
state: the BVP centreline at the nodes s_k = k ds, moved by the least-squares projection onto the bond
lengths (ends fixed), and the BVP frames at the segment midpoints carried onto the bonds by the minimal
rotation. Every step of that is second order in ds, as is the discrete energy (midpoint rules for the
joints and the half joints), so the discrete minimum converges to the BVP energy as O(ds^2) (tested).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dnarod import _validate as v
from dnarod.geometry import quat_exp, quat_mul, quat_normalize, quat_to_matrix
from dnarod.rodbd.model import Clamp, RodModel
from dnarod.units import DNA_RISE_NM

__all__ = ["ring_state", "lac_solution", "model_of_solution", "state_of_solution", "project_nodes", "transport_frames",
           "perturbed_state", "zero_temperature_reference"]


def lac_solution(loop: str = "U", anisotropy: float = 1.0, mean: str = "harmonic") -> Any:
    """The elastic lac loop (``"U"`` or ``"O"``, 76 bp, A/C = 3/2, B-DNA twist, ``anisotropy`` = A1/A2, no
    electrostatics) as a :class:`dnarod.rod.solution.RodSolution`, from :func:`dnarod.lac.stages.elastic_loops`."""
    from dnarod.lac.stages import elastic_loops

    v.choice("loop", loop, ["U", "O"])
    return elastic_loops(anisotropy=v.positive("anisotropy", anisotropy), mean=mean)[loop][-1].solution


def _const(profile: Any, what: str) -> float:
    if callable(profile) or isinstance(profile, tuple):
        raise ValueError(f"{what}: only uniform (constant) profiles map onto the Brownian rod so far")
    return float(profile)


def model_of_solution(solution: Any, segment_bp: int = 1, **kw: Any) -> RodModel:
    """The discrete rod of a clamped BVP solution: ``L / (segment_bp * 0.34 nm)`` segments, its constant
    stiffnesses and intrinsic strains, temperature, and its ends as clamps. ``kw`` go to :class:`RodModel`
    (e.g. ``drag``, ``viscosity_mPa_s``)."""
    m = solution.problem.model
    bc = solution.problem.bc
    if bc.end is None or solution.closed:
        raise ValueError("model_of_solution needs a solution clamped at both ends")
    ds = v.integer("segment_bp", segment_bp, minimum=1) * DNA_RISE_NM
    n = int(round(m.length_nm / ds))
    if abs(n * ds - m.length_nm) > 1e-9 * m.length_nm:
        raise ValueError(f"rod length {m.length_nm:g} nm is not a whole number of {segment_bp}-bp segments")
    k0 = (_const(m.kappa1_0, "kappa1_0"), _const(m.kappa2_0, "kappa2_0"), _const(m.omega_0, "omega_0"))
    kw.setdefault("temperature_K", m.temperature_K)
    return RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=_const(m.A1, "A1"), A2_pN_nm2=_const(m.A2, "A2"),
                    C_pN_nm2=_const(m.C, "C"), kappa0_per_nm=k0,
                    clamp_start=Clamp(tuple(bc.start.r_nm), tuple(bc.start.q)),
                    clamp_end=Clamp(tuple(bc.end.r_nm), tuple(bc.end.q)), **kw)


def project_nodes(model: RodModel, p: np.ndarray, iterations: int = 50) -> np.ndarray:
    """Nodes x near p (N + 1, 3) with every |x_{k+1} - x_k| = ds, x = p + C(p)^T lambda (the ends held when
    clamped, else moved like the others), by Newton on lambda. Raises if it does not converge."""
    n = model.n_segments
    p = np.asarray(p, dtype=float)
    if model.ring:
        return _project_ring(model, p, iterations)
    free = np.ones(n + 1)
    free[0] = model.clamp_start is None
    free[n] = model.clamp_end is None
    u = np.diff(p, axis=0)
    lam = np.zeros(n)
    for _ in range(iterations):
        disp = np.zeros_like(p)
        disp[:-1] -= lam[:, None] * u
        disp[1:] += lam[:, None] * u
        x = p + free[:, None] * disp
        d = np.diff(x, axis=0)
        g = np.sum(d * d, 1) - model.ds_nm**2
        if np.abs(g).max() < 1e-13 * model.ds_nm**2:
            return x
        J = np.zeros((n, n))
        for j in range(n):
            J[j, j] = 2 * d[j] @ u[j] * (free[j] + free[j + 1])
            if j + 1 < n:
                J[j, j + 1] = -2 * d[j] @ u[j + 1] * free[j + 1]
            if j > 0:
                J[j, j - 1] = -2 * d[j] @ u[j - 1] * free[j]
        lam -= np.linalg.solve(J, g)
    raise RuntimeError(f"project_nodes: bond lengths not reached in {iterations} Newton steps (|g| = {np.abs(g).max():.3g})")


def _project_ring(model: RodModel, p: np.ndarray, iterations: int) -> np.ndarray:
    n = model.n_segments
    u = np.roll(p[:n], -1, axis=0) - p[:n]
    lam = np.zeros(n)
    for _ in range(iterations):
        disp = lam[:, None] * u - np.roll(lam[:, None] * u, 1, axis=0)  # node k: lam_k u_k - lam_{k-1} u_{k-1}
        xs = p[:n] + disp
        d = np.roll(xs, -1, axis=0) - xs
        g = np.sum(d * d, 1) - model.ds_nm**2
        if np.abs(g).max() < 1e-13 * model.ds_nm**2:
            return np.concatenate([xs, xs[:1]])
        J = np.zeros((n, n))
        for j in range(n):
            J[j, j] -= 4 * d[j] @ u[j]
            J[j, (j + 1) % n] += 2 * d[j] @ u[(j + 1) % n]
            J[j, (j - 1) % n] += 2 * d[j] @ u[(j - 1) % n]
        lam -= np.linalg.solve(J, g)
    raise RuntimeError(f"project_nodes (ring): bond lengths not reached in {iterations} Newton steps")


def ring_state(model: RodModel, link_turns: int, out_of_plane_nm: float = 0.0, seed: int = 0
               ) -> tuple[np.ndarray, np.ndarray]:
    """A closed ring state (nodes (N + 1, 3) with node N = node 0, frames (N, 4)): the regular N-gon in the
    xy plane with d1 normal to the plane, the frames spun by 2 pi link_turns (j + 1/2) / N about d3 (so
    Lk = link_turns, Wr = 0), then the nodes displaced out of the plane by random modes 2..4 of rms
    ``out_of_plane_nm``, re-projected onto the bond lengths and the frames transported onto the bonds."""
    if not model.ring:
        raise ValueError("ring_state needs a RodModel with ring=True")
    lk = v.integer("link_turns", link_turns)
    n = model.n_segments
    rad = model.ds_nm / (2 * math.sin(math.pi / n))
    a = 2 * math.pi * np.arange(n + 1) / n
    x = np.stack([rad * np.cos(a), rad * np.sin(a), np.zeros(n + 1)], 1)
    t = np.diff(x, axis=0) / model.ds_nm
    d1 = np.tile([0.0, 0.0, 1.0], (n, 1))
    R = np.stack([d1, np.cross(t, d1), t], axis=2)
    from dnarod.geometry import quat_from_matrix

    q = quat_normalize(np.array([quat_from_matrix(r) for r in R]))
    phi = 2 * math.pi * lk * (np.arange(n) + 0.5) / n
    q = quat_mul(q, quat_exp(np.stack([np.zeros(n), np.zeros(n), phi], 1)))
    if out_of_plane_nm > 0:
        rng = np.random.default_rng(seed)
        z = sum(rng.normal() * np.cos(k * a + rng.uniform(0, 2 * math.pi)) for k in (2, 3, 4))
        z *= out_of_plane_nm / math.sqrt(np.mean(z**2))
        x2 = project_nodes(model, x + np.stack([np.zeros(n + 1), np.zeros(n + 1), z], 1))
        q = transport_frames(x2, q)
        x = x2
    return x, q


def transport_frames(x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Frames q (N, 4) carried by the minimal rotation of their d3 onto the bond directions of x (N + 1, 3)."""
    t = np.diff(x, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    a = quat_to_matrix(q)[:, :, 2]
    r = np.concatenate([1.0 + np.sum(a * t, 1)[:, None], np.cross(a, t)], axis=1)
    return quat_normalize(quat_mul(quat_normalize(r), q))


def state_of_solution(model: RodModel, solution: Any) -> tuple[np.ndarray, np.ndarray]:
    """Exact constrained start state (nodes (N + 1, 3), frames (N, 4)) of ``model`` from a BVP solution."""
    n, ds = model.n_segments, model.ds_nm
    r, _ = solution.at(np.arange(n + 1) * ds)
    _, q = solution.at((np.arange(n) + 0.5) * ds)
    x = project_nodes(model, r)
    return x, transport_frames(x, q)


def perturbed_state(model: RodModel, x: np.ndarray, q: np.ndarray, amplitude_nm: float, spin_rad: float,
                    wavelength_nm: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A perturbed constrained state: interior nodes displaced by random modes of wavelengths down to
    ``wavelength_nm`` (rms ``amplitude_nm``), re-projected, frames transported and spun by random smooth
    angles (rms ``spin_rad``). Clamped ends stay."""
    rng = np.random.default_rng(seed)
    n = model.n_segments
    s = np.arange(n + 1) / n
    top = max(1, int(2 * model.length_nm / wavelength_nm))
    modes = np.arange(top // 2, top + 1)
    disp = np.zeros((n + 1, 3))
    for k in modes:
        disp += np.sin(math.pi * k * s)[:, None] * rng.normal(size=3)
    disp *= amplitude_nm / math.sqrt(np.mean(np.sum(disp**2, 1)))
    x2 = project_nodes(model, x + disp)
    sm = (np.arange(n) + 0.5) / n
    ang = sum(rng.normal() * np.sin(math.pi * k * sm) for k in modes)
    ang = spin_rad * ang / math.sqrt(np.mean(ang**2))
    spins = quat_exp(np.stack([np.zeros(n), np.zeros(n), ang], 1))
    return x2, quat_mul(transport_frames(x2, q), spins)


def zero_temperature_reference(solution: Any) -> dict[str, Any]:
    """The BVP's energy (kT) and end loads: ``hand_force_pN`` [start, end] (the force each end exerts on its
    support) and ``hand_torque_pN_nm`` (the moment about the end point), lists of 3-vectors."""
    return {"energy_kT": float(solution.energy_kT), "hand_force_pN": solution.end_forces_pN().tolist(),
            "hand_torque_pN_nm": solution.end_torques_pN_nm().tolist()}
