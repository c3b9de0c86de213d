"""Quadrature of the rod's line charge: node weights, the charge grid, hat overlaps, exclusion corrections.

The rod's line charge is carried by point charges, at the collocation nodes s_i with the trapezoidal weights
w_i (:func:`node_weights`) or, by default, on a uniform charge grid sigma_k of the arclength
(:func:`charge_grid`, spacing :data:`DEFAULT_CHARGE_SPACING_NM`) whose hat functions phi_k are averaged
against the centreline's piecewise-linear interpolant (:func:`hat_overlaps`), with the curvature correction
of those averages (:func:`unsmoothing_matrix`). The excluded self-interaction |s - s'| < b is integrated to
second order by :func:`exclusion_corrections`. The load that uses them is :mod:`dnarod.electrostatics.load`;
the reasoning is in docs/electrostatics.md.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.electrostatics.debye_huckel import line_charges
from dnarod.units import DNA_RISE_NM

__all__ = ["DEFAULT_CHARGE_SPACING_NM", "node_weights", "exclusion_corrections", "charge_grid", "hat_overlaps",
           "unsmoothing_matrix", "grid_weights"]

Array = NDArray[np.float64]

DEFAULT_CHARGE_SPACING_NM = DNA_RISE_NM
"""Default spacing of the rod's charge grid (nm): one point charge per base pair (0.34 nm); measured error of U
below 1e-3 (docs/electrostatics.md)."""



def node_weights(s_nm: Array) -> Array:
    """Trapezoidal quadrature weights (nm) of the nodes ``s_nm`` (the weights the collocation balance uses)."""
    return line_charges(s_nm, 1.0)


def exclusion_corrections(s_nm: Array, exclude_nm: float, period_nm: float | None = None
                          ) -> tuple[Array, Array, Array]:
    """Pair-weight corrections (i, j, dw in nm) that make the excluded self-interaction second order in h.

    The kernel sums node pairs with |s_i - s_j| >= b with the full trapezoidal weight w_j: the exclusion
    boundary s_i +- b then falls anywhere inside an interval, an O(h) quadrature error that jumps whenever
    the mesh changes (and defeats the mesh adaptation). On each side of every node i the interval
    [s_{j0-1}, s_j0] holding s_i + b is integrated instead by the trapezoid rule from s_i + b on, with the
    integrand linearly interpolated at s_i + b: with theta = (s_j0 - (s_i + b)) / h', the weight of j0
    changes by -h' (1 - theta)^2 / 2 and the (excluded) node j0-1 gets theta^2 h' / 2 (mirror image on
    the left). The row weights of i and j are averaged by the load (:class:`~dnarod.electrostatics.load.ElectrostaticForce`:
    a symmetric pair weight, so the discrete functional stays an energy).

    With ``period_nm`` (a closed ring: points on [0, period), none repeated) the distance is the periodic
    one, as in the kernel, and the neighbours of i are taken cyclically.
    """
    s = np.asarray(s_nm, dtype=float)
    M = len(s)
    I, J, D = [], [], []
    if exclude_nm <= 0 or M < 3:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    if period_nm is not None:
        P = float(period_nm)
        for i in range(M):
            # the kernel's comparison, bit for bit: d = |s_i - s_j| mod P, excluded if min(d, P - d) < b
            d = np.abs(s[i] - s) % P
            arc = np.minimum(d, P - d)
            for sgn in (1, -1):
                order = (i + sgn * np.arange(M)) % M               # i, then its neighbours on one side
                inc = np.nonzero(arc[order[1:]] >= exclude_nm)[0]
                if not len(inc):
                    continue
                m = inc[0] + 1
                dist = (sgn * (s[order[: m + 1]] - s[i])) % P      # cyclic distance along that side
                hp = dist[m] - dist[m - 1]
                th = min(max((dist[m] - exclude_nm) / hp, 0.0), 1.0)
                I.append(i); J.append(order[m]); D.append(-hp * (1 - th) ** 2 / 2)
                if m - 1 != 0:
                    I.append(i); J.append(order[m - 1]); D.append(th**2 * hp / 2)
                if m + 1 < M:
                    _end_slope(I, D, J, i, order[m - 1] if m - 1 != 0 else order[m], order[m + 1],
                               (sgn * (s[order[m + 1]] - s[i])) % P - (dist[m - 1] if m - 1 != 0 else dist[m]),
                               (sgn * (s[order[m + 1]] - s[i])) % P - dist[m])
        return np.asarray(I, int), np.asarray(J, int), np.asarray(D, float)
    for i in range(M):
        # the same comparison as the kernel, so included/excluded agree bit for bit
        right = np.nonzero(np.abs(s[i] - s[i + 1:]) >= exclude_nm)[0]
        if len(right):
            j0 = i + 1 + right[0]
            hp = s[j0] - s[j0 - 1]
            th = min(max((s[j0] - (s[i] + exclude_nm)) / hp, 0.0), 1.0)
            I.append(i); J.append(j0); D.append(-hp * (1 - th) ** 2 / 2)
            if j0 - 1 != i:
                I.append(i); J.append(j0 - 1); D.append(th**2 * hp / 2)
            if j0 + 1 < M:
                jl = j0 - 1 if j0 - 1 != i else j0
                _end_slope(I, D, J, i, jl, j0 + 1, s[j0 + 1] - s[jl], s[j0 + 1] - s[j0])
        left = np.nonzero(np.abs(s[i] - s[:i]) >= exclude_nm)[0]
        if len(left):
            j0 = left[-1]
            hp = s[j0 + 1] - s[j0]
            th = min(max(((s[i] - exclude_nm) - s[j0]) / hp, 0.0), 1.0)
            I.append(i); J.append(j0); D.append(-hp * (1 - th) ** 2 / 2)
            if j0 + 1 != i:
                I.append(i); J.append(j0 + 1); D.append(th**2 * hp / 2)
            if j0 - 1 >= 0:
                jr = j0 + 1 if j0 + 1 != i else j0
                _end_slope(I, D, J, i, jr, j0 - 1, s[jr] - s[j0 - 1], s[j0] - s[j0 - 1])
    return np.asarray(I, int), np.asarray(J, int), np.asarray(D, float)


def _end_slope(I: list, D: list, J: list, i: int, near: int, far: int, span: float, h: float) -> None:
    """Euler-Maclaurin end correction h^2/12 f'(a) of the trapezoid rule that starts at the first included node a.

    The trapezoid sum over the included side overestimates the integral of the convex, decreasing kernel by
    -(h^2/12) f'(a) (the far end is screened away): f'(a) is taken as the difference of the kernel values at
    ``far`` (one step beyond a) and ``near`` (a's other neighbour), a distance ``span`` apart.
    """
    c = h * h / (12.0 * span)
    I.append(i); J.append(far); D.append(c)
    I.append(i); J.append(near); D.append(-c)


def charge_grid(length_nm: float, spacing_nm: float, period_nm: float | None = None) -> Array:
    """The uniform arclength grid (nm) of the rod's point charges: spacing <= ``spacing_nm``.

    Open rod: K = ceil(L / spacing) + 1 points from 0 to L. Closed ring: K = ceil(L / spacing) points on
    [0, L) (s = L is s = 0).
    """
    L = V.positive("length_nm", length_nm, "nm")
    h = V.positive("charge_spacing_nm", spacing_nm, "nm")
    if period_nm is not None:
        K = max(3, math.ceil(L / h - 1e-9))
        return np.arange(K) * (L / K)
    K = max(2, math.ceil(L / h - 1e-9)) + 1
    return np.linspace(0.0, L, K)


def hat_overlaps(s_nm: Array, sigma_nm: Array, period_nm: float | None = None) -> sp.csr_matrix:
    """Sparse (K, M) matrix S_kj = int phi_k(s) psi_j(s) ds (nm) of the hat functions of two grids.

    psi_j: hats of the mesh s (M nodes, s_0 = 0, s_{M-1} = L); phi_k: hats of the charge grid sigma (with
    ``period_nm`` periodic: the hat of sigma_0 = 0 wraps across s = L). Both are linear on every interval of
    the merged breakpoints, so Simpson's rule there is exact. Row sums are int phi_k, column sums the
    trapezoidal node weights int psi_j.
    """
    s = np.asarray(s_nm, dtype=float)
    sig = np.asarray(sigma_nm, dtype=float)
    M, K = len(s), len(sig)
    L = s[-1]
    ext = np.append(sig, L) if period_nm is not None else sig
    u = np.unique(np.concatenate([s, ext]))
    a, b = u[:-1], u[1:]
    keep = b - a > 1e-12 * L
    a, b = a[keep], b[keep]
    m = 0.5 * (a + b)
    j = np.clip(np.searchsorted(s, m) - 1, 0, M - 2)
    k = np.clip(np.searchsorted(ext, m) - 1, 0, len(ext) - 2)
    hs, hg = s[j + 1] - s[j], ext[k + 1] - ext[k]
    wts = (b - a)[:, None] * np.array([1.0, 4.0, 1.0]) / 6.0         # Simpson on each merged interval
    pts = np.stack([a, m, b], axis=1)
    psi = [(s[j + 1][:, None] - pts) / hs[:, None], (pts - s[j][:, None]) / hs[:, None]]
    phi = [(ext[k + 1][:, None] - pts) / hg[:, None], (pts - ext[k][:, None]) / hg[:, None]]
    rows, cols, vals = [], [], []
    for dk in (0, 1):
        for dj in (0, 1):
            rows.append((k + dk) % K if period_nm is not None else k + dk)
            cols.append(j + dj)
            vals.append(np.sum(wts * phi[dk] * psi[dj], axis=1))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(K, M))


def unsmoothing_matrix(K: int, periodic: bool) -> sp.csr_matrix:
    """Sparse (K, K) map from hat averages A_k of the centreline to r(sigma_k) + O(h^4).

    A hat average is r(sigma_k) + (h^2 / 12) r''(sigma_k) + O(h^4): on a curved rod it lies inside the curve
    (0.004 nm at h = 0.34 nm, R = 2.5 nm, which raised U of a lac-like loop by 1.4e-3). Interior points get
    A_k - (A_{k+1} - 2 A_k + A_{k-1}) / 12. The end half-hats are kept: a charge c_0 = h/2 at the centroid of
    its half-hat (h/3 from the end) integrates a linear integrand exactly, and measured on straight rods it
    is more accurate than the trapezoid's charge at the end itself. The map is linear and fixed, so the node
    forces remain its transpose applied to the point forces (virtual work unchanged).
    """
    k = np.arange(K)
    rows = np.concatenate([k, k, k])
    cols = np.concatenate([k, (k - 1) % K, (k + 1) % K])
    vals = np.concatenate([np.full(K, 7.0 / 6.0), np.full(K, -1.0 / 12.0), np.full(K, -1.0 / 12.0)])
    B = sp.lil_matrix(sp.csr_matrix((vals, (rows, cols)), shape=(K, K)))
    if not periodic:
        B[0, :] = 0.0
        B[K - 1, :] = 0.0
        B[0, 0] = B[K - 1, K - 1] = 1.0
    return B.tocsr()


def grid_weights(sigma: Array, period_nm: float | None) -> Array:
    """int phi_k of the charge grid's hats (trapezoidal weights; all equal on a periodic grid)."""
    if period_nm is None:
        return node_weights(sigma)
    return np.full(len(sigma), period_nm / len(sigma))
