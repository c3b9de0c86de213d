"""Closed-form rod states used as initial guesses and as references: straight rod, twisted ring, helix.

Each returns the physical 13-state array (13, M): r (nm), q, N (pN), M (pN nm), lab components.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dnarod.geometry import quat_from_axis_angle, quat_mul, quat_rotate
from dnarod.rod.model import RodModel
from dnarod.rod.problem import RING_FRAME, RodProblem

__all__ = ["straight_state", "ring_state", "ring_energy_pN_nm", "helix_state"]


def straight_state(problem: RodProblem, s_nm: NDArray[np.float64]) -> NDArray[np.float64]:
    """Straight, unloaded rod along the start tangent, frame of the start (a crude guess)."""
    st = problem.bc.start
    d3 = quat_rotate(st.q, [0.0, 0.0, 1.0])
    Y = np.zeros((13, len(s_nm)))
    Y[0:3] = st.r_nm[:, None] + d3[:, None] * s_nm[None, :]
    Y[3:7] = st.q[:, None]
    return Y


def ring_state(model: RodModel, twist_turns: float, s_nm: NDArray[np.float64],
               origin_nm=(0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """The exact twisted circle (isotropic, uniform rod; see :func:`dnarod.rod.problem.ring_problem`).

    Frame ``q(s) = q0 e1(kappa s) e3(Omega s)`` with kappa = 2 pi / L and Omega = omega_0 + 2 pi Tw / L;
    moment ``M = A kappa e_z + C omega d3`` and constant force ``N = C omega kappa e_z`` (omega = 2 pi Tw / L).
    """
    if not model.is_uniform_isotropic():
        raise ValueError("the exact ring needs a uniform isotropic rod without intrinsic curvature")
    L = model.length_nm
    s = np.asarray(s_nm, dtype=float)
    kap = 2 * np.pi / L
    om = 2 * np.pi * float(twist_turns) / L
    Om = om + float(model.omega_0)
    R = 1.0 / kap
    o = np.asarray(origin_nm, dtype=float)
    Y = np.zeros((13, len(s)))
    Y[0] = o[0] + R * np.sin(kap * s)
    Y[1] = o[1] + R * (1 - np.cos(kap * s))
    Y[2] = o[2]
    q = quat_mul(quat_mul(RING_FRAME, quat_from_axis_angle([1, 0, 0], kap * s)), quat_from_axis_angle([0, 0, 1], Om * s))
    Y[3:7] = q.T
    A, C = float(model.A1), float(model.C)
    Y[9] = C * om * kap
    t = np.stack([np.cos(kap * s), np.sin(kap * s), np.zeros_like(s)])
    Y[10:13] = C * om * t
    Y[12] += A * kap
    return Y


def ring_energy_pN_nm(model: RodModel, twist_turns: float) -> float:
    """Exact energy of the twisted circle, ``2 pi^2 A / L + C (2 pi Tw)^2 / (2 L)`` (pN nm)."""
    L = model.length_nm
    return 2 * np.pi**2 * float(model.A1) / L + float(model.C) * (2 * np.pi * twist_turns) ** 2 / (2 * L)


def helix_state(q0: NDArray[np.float64], r0: NDArray[np.float64], u0: NDArray[np.float64],
                s_nm: NDArray[np.float64]) -> NDArray[np.float64]:
    """Stress-free rod with constant body strains ``u0`` (rad/nm): the exact helix ``q = q0 exp(s u0 / 2)``.

    The centreline is integrated in closed form: with the rotation ``exp(s [u0]x)`` (Rodrigues),
    ``r(s) = r0 + R0 int_0^s exp(t [u0]x) e3 dt``.
    """
    s = np.asarray(s_nm, dtype=float)
    u = np.asarray(u0, dtype=float)
    k = np.linalg.norm(u)
    a = u / k
    e3 = np.array([0.0, 0.0, 1.0])
    par = np.dot(a, e3) * a
    perp = e3 - par
    cr = np.cross(a, e3)
    # int_0^s [par + cos(k t) perp + sin(k t) a x e3] dt
    body = (s[:, None] * par[None] + (np.sin(k * s) / k)[:, None] * perp[None]
            + ((1 - np.cos(k * s)) / k)[:, None] * cr[None])
    Y = np.zeros((13, len(s)))
    Y[0:3] = (np.asarray(r0, float)[:, None] + quat_rotate(q0, body).T)
    Y[3:7] = quat_mul(np.asarray(q0, float), quat_from_axis_angle(a, k * s)).T
    return Y
