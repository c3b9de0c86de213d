"""Linear algebra of the collocation Newton matrix: band LU, Woodbury correction for a dense load block,
left null vectors of nearly singular matrices."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.linalg import lapack, lu_factor, lu_solve

__all__ = ["BandedLU", "LowRankLU", "left_null_vector", "band_widths", "is_reusable_factor"]

Array = NDArray[np.float64]


def band_widths(nstate: int, n_left: int) -> tuple[int, int]:
    """Lower and upper bandwidths of the row ordering [bc(0) (n_left rows) | intervals | bc(1)].

    Interval i's rows ``n_left + nstate i ...`` couple the states of nodes i and i+1 (columns
    ``nstate i ... nstate (i + 2) - 1``): 19 and 18 for the rod's 13 states and 7 start conditions.
    """
    return n_left + nstate - 1, 2 * nstate - 1 - n_left


class BandedLU:
    """LAPACK band LU (gbtrf) of the block-bidiagonal Newton matrix; ``solve(b, trans="N"|"T")``.

    Parameters
    ----------
    n : int
        Order of the matrix.
    rows, cols, data : ndarray
        Its entries in coordinate form.
    kl, ku : int
        Bandwidths, see :func:`band_widths`.
    """

    def __init__(self, n: int, rows: Array, cols: Array, data: Array, kl: int, ku: int) -> None:
        self.KL, self.KU = kl, ku
        ab = np.zeros((2 * kl + ku + 1, n))
        ab[kl + ku + rows - cols, cols] = data
        self._lub, self._piv, info = lapack.dgbtrf(ab, kl, ku)
        if info > 0:
            raise RuntimeError("Factor is exactly singular")
        self._trs = lapack.dgbtrs

    def solve(self, b: Array, trans: str = "N") -> Array:
        x, info = self._trs(self._lub, self.KL, self.KU, b, self._piv, trans=0 if trans == "N" else 1)
        return x


class LowRankLU:
    """Newton matrix ``J = J_band + D E^T`` with a dense load block D (n, 3M) in the load columns only.

    Woodbury: ``J^-1 r = y - Z (I + E^T Z)^-1 y[cols]`` with ``y = J_band^-1 r`` and ``Z = J_band^-1 D``, so the
    nonlocal load costs 3M band solves and one dense (3M, 3M) LU instead of a sparse LU with dense fill-in.
    With ``R`` (r, 3M): ``J = J_band + D R E^T``, a load Jacobian of rank r = D.shape[1] (factored by the load).
    """

    def __init__(self, band: object, D: Array, cols: Array, R: Array | None = None) -> None:
        Z = band.solve(D)
        if not np.all(np.isfinite(Z)):
            raise RuntimeError("band factor of the local part is singular")
        C = np.eye(D.shape[1]) + (Z[cols] if R is None else R @ Z[cols])
        self._C = lu_factor(C, check_finite=True)
        u = np.abs(np.diag(self._C[0]))
        if u.min() <= 1e-13 * u.max():
            raise RuntimeError("capacitance matrix of the load block is singular")
        self.band, self.Z, self.cols, self.R = band, Z, cols, R

    def solve(self, b: Array) -> Array:
        y = self.band.solve(b)
        yc = y[self.cols] if self.R is None else self.R @ y[self.cols]
        return y - self.Z @ lu_solve(self._C, yc)


def is_reusable_factor(lu: object) -> bool:
    """True for a factorisation of the plain Newton matrix that the next solve may try for its first step.

    SuperLU objects are left out: they are the fallback for a singular local part or the LU of a bordered
    (continuation, symmetry) matrix, neither of which is the Newton matrix of a nearby problem.
    """
    return lu is not None and not isinstance(lu, spla.SuperLU)


def left_null_vector(J: sp.spmatrix) -> Array:
    """Unit vector w with J^T w ~ 0 for a (nearly) singular J: inverse iteration on a slightly shifted J."""
    n = J.shape[0]
    eps = 1e-11 * float(abs(J).max())
    lu = spla.splu((J + eps * sp.eye(n, format="csc")).tocsc())
    w = np.cos(np.arange(n) * 0.7)
    for _ in range(2):
        w = lu.solve(w, trans="T")
        w /= np.linalg.norm(w)
    return w
