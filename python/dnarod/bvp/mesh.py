"""Mesh adaptation: the defect of the cubic collocation interpolant and an equidistributing re-mesh.

The defect of the cubic Hermite interpolant at two interior points of each interval estimates the local
error ``e_i ~ c_i h_i^4``; a new mesh equidistributes ``e_i^(1/4) / h_i`` with the number of intervals chosen
so that every ``e_i`` is below ``tol``. The mesh refines *and* coarsens.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["ERROR_POINTS", "hermite_points", "defect_estimate", "remesh", "remesh_plan"]

Array = NDArray[np.float64]

ERROR_POINTS = np.array([0.25, 0.75])
"""Fractions of each interval at which the interpolant's defect is evaluated."""


def hermite_points(Y: Array, F: Array, h: Array) -> tuple[list[Array], list[Array]]:
    """The cubic Hermite interpolant S and its derivative dS (each (n, M-1)) at :data:`ERROR_POINTS`."""
    S, dS = [], []
    for tau in ERROR_POINTS:
        h00, h10, h01, h11 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau, -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
        d00, d10, d01, d11 = 6 * tau**2 - 6 * tau, 3 * tau**2 - 4 * tau + 1, -6 * tau**2 + 6 * tau, 3 * tau**2 - 2 * tau
        S.append(h00 * Y[:, :-1] + h10 * h * F[:, :-1] + h01 * Y[:, 1:] + h11 * h * F[:, 1:])
        dS.append((d00 * Y[:, :-1] + d01 * Y[:, 1:]) / h + d10 * F[:, :-1] + d11 * F[:, 1:])
    return S, dS


def defect_estimate(dS: list[Array], fS: Array, h: Array) -> Array:
    """h times the max over components and points of |S' - f(S)| per interval (M-1,).

    ``fS`` (n, 2 (M-1)) is the right-hand side at the concatenated points of :func:`hermite_points`.
    """
    m = len(h)
    D = np.abs(np.concatenate(dS, axis=1) - fS).max(axis=0)
    return h * np.maximum(D[:m], D[m:])


def remesh(s: Array, err: Array, tol: float, min_nodes: int, max_nodes: int) -> Array:
    """A new mesh that equidistributes the estimated error (refines and coarsens)."""
    cum, n_int = remesh_plan(s, err, tol, min_nodes, max_nodes)
    targets = np.linspace(0.0, cum[-1], n_int + 1)
    new = np.interp(targets, cum, s)
    new[0], new[-1] = 0.0, 1.0
    return new


def remesh_plan(s: Array, err: Array, tol: float, min_nodes: int, max_nodes: int) -> tuple[Array, int]:
    """Cumulative equidistribution density of :func:`remesh` and the number of intervals it will use."""
    h = np.diff(s)
    # e ~ c h^4: the interval length that would just meet tol, with a safety factor
    ratio = np.maximum(err / (0.3 * tol), 1e-12) ** 0.25
    dens = ratio / h
    # keep the density smooth so that neighbouring intervals differ by at most a factor ~2
    dens = np.maximum(dens, 0.05 * dens.max())
    for _ in range(2):
        dens[1:] = np.maximum(dens[1:], 0.5 * dens[:-1])
        dens[:-1] = np.maximum(dens[:-1], 0.5 * dens[1:])
    cum = np.concatenate([[0.0], np.cumsum(dens * h)])
    return cum, int(np.clip(np.ceil(cum[-1]), min_nodes - 1, max_nodes - 1))
