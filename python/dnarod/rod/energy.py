"""Elastic energy of the rod (eq. 2.6): densities, quadrature, and an independent recomputation from frames."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dnarod.geometry import quat_from_matrix, quat_log
from dnarod.rod.equations import body_strains
from dnarod.rod.model import RodModel

__all__ = ["energy_densities", "energy_from_frames"]


def energy_densities(Y: NDArray, B: NDArray, u0: NDArray) -> tuple[NDArray, NDArray]:
    """Bend and twist energy per length of states Y (13, ...) with rigidities B and intrinsic strains u0.

    Units follow the inputs (physical: pN nm / nm; dimensionless: A / L^2).
    """
    u = body_strains(Y, B, u0)
    du = u - u0
    bend = 0.5 * (B[0] * du[0] ** 2 + B[1] * du[1] ** 2)
    twist = 0.5 * B[2] * du[2] ** 2
    return bend, twist


def energy_from_frames(model: RodModel, s_nm: NDArray, d1: NDArray, d2: NDArray, d3: NDArray) -> dict[str, float]:
    """Energy (pN nm) recomputed from exported frames by finite differences (second order).

    The strain on each interval is the rotation vector of ``R_i^T R_{i+1}`` divided by the interval length
    (the exact mean body strain of a constant-strain segment), evaluated at the interval midpoint; the
    energy is summed with the midpoint rule. This uses neither the moments nor the solver's quadrature.
    """
    s = np.asarray(s_nm, dtype=float)
    R = np.stack([d1, d2, d3], axis=-1)                  # (M, 3, 3), columns d_i
    rel = np.einsum("mji,mjk->mik", R[:-1], R[1:])        # R_i^T R_{i+1}
    h = np.diff(s)
    u = quat_log(quat_from_matrix(rel)) / h[:, None]      # (M-1, 3) body strains at midpoints
    sm = 0.5 * (s[:-1] + s[1:])
    B = model.rigidities(sm)
    u0 = model.intrinsic_strains(sm)
    du = u.T - u0
    bend = float(np.sum(h * 0.5 * (B[0] * du[0] ** 2 + B[1] * du[1] ** 2)))
    twist = float(np.sum(h * 0.5 * B[2] * du[2] ** 2))
    return {"bend": bend, "twist": twist, "total": bend + twist}
