"""Lobatto IIIA collocation of a first-order boundary-value problem on one mesh: the kernel interface.

Scheme
------
Three-stage Lobatto IIIA (Hermite-Simpson, fourth order) in compressed form, the scheme of
``scipy.integrate.solve_bvp``: on each interval ``[s_i, s_i + h]``

    y_m = (y_i + y_{i+1}) / 2 + h / 8 (f_i - f_{i+1})
    0   = y_{i+1} - y_i - h / 6 (f_i + 4 f(y_m) + f_{i+1})

The unknowns are the nodal states, flattened node-major; the residual is ordered
``[bc(0) (n_left rows) | intervals (nstate rows each) | bc(1) (nstate - n_left rows)]``, so the Newton matrix
is block bidiagonal plus the boundary rows. An optional nonlocal source ``g`` (for the rod: an external
load depending on the positions of all nodes) enters the rows ``load_rows`` of the right-hand side with a
minus sign, and the midpoint stage as the mean of its nodal values; it depends on the components
``load_cols`` of every node, which adds a dense block to the Newton matrix.

:class:`Discretisation` is the interface between the generic solver (Newton, mesh adaptation,
continuation, stability) and a problem: a problem subclasses it and supplies the abstract methods (the
right-hand side and its Jacobians through the collocation stages, the boundary conditions, the error
defect, the metric of the second variation, and, with a source, its Jacobian). Where a problem has compiled
and NumPy versions of these kernels the choice is made once, when the subclass is built, not here.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from dnarod.bvp.linalg import BandedLU, LowRankLU, band_widths

__all__ = ["Discretisation", "Stages"]

Array = NDArray[np.float64]
Stages = tuple[Array, Array, Array, "Array | None"]
"""Nodal derivatives F (n, M), midpoint states Ym and derivatives Fm (n, M-1), source g (k, M) or None."""

_PATTERNS: dict[tuple[int, int, int], tuple[Array, Array, Array]] = {}
"""Sparsity patterns of the Newton matrix by (nodes, states, start conditions)."""
_COO: dict[tuple[int, int, int], tuple[Array, Array]] = {}


class Discretisation(ABC):
    """A boundary-value problem collocated on one mesh (dimensionless).

    Subclasses set ``s`` (mesh in [0, 1]), ``h``, ``M``, ``nstate``, ``n_left`` (conditions at s = 0),
    ``load_rows`` and ``load_cols`` (slices of the state: where a source enters, what it depends on) and
    ``has_load``, then call :meth:`init_collocation`.

    Attributes
    ----------
    s : ndarray (M,)
        Mesh, strictly increasing from 0 to 1.
    h : ndarray (M-1,)
        Interval lengths.
    M, n : int
        Nodes and unknowns (``nstate * M``).
    """

    s: Array
    h: Array
    M: int
    nstate: int
    n_left: int
    load_rows: slice
    load_cols: slice
    has_load: bool

    def init_collocation(self) -> None:
        """Set ``n`` and the caches; subclasses call it at the end of their constructor."""
        self.n = self.nstate * self.M
        self._pattern: tuple[Array, Array, Array] | None = None
        self._stage_cache: tuple[Array, Stages] | None = None
        self._coo: tuple[Array, Array] | None = None

    # --- the kernel interface (supplied by the problem) --------------------------------------------
    @abstractmethod
    def compute_stages(self, Y: Array) -> Stages:
        """Nodal derivatives, midpoint stages and source of the state Y (n, M) (see :data:`Stages`)."""

    @abstractmethod
    def residual(self, Y: Array) -> Array:
        """Collocation residual (n,): boundary rows, interval rows, end rows (see the module docstring).

        An implementation that computes the stages on the way stores them with :meth:`remember_stages`.
        """

    @abstractmethod
    def bc_residual(self, Y: Array) -> tuple[Array, Array]:
        """Residuals of the conditions at s = 0 (n_left,) and s = 1 (nstate - n_left,)."""

    @abstractmethod
    def bc_blocks(self) -> tuple[Array, Array]:
        """Jacobians of :meth:`bc_residual` with respect to y(0) and y(1) (the conditions are affine)."""

    @abstractmethod
    def local_jacobians(self, Y: Array) -> tuple[Array, Array]:
        """Jacobians of the local right-hand side at the nodes (M, n, n) and midpoint stages (M-1, n, n)."""

    @abstractmethod
    def interval_blocks(self, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        """Blocks A_i = dR_i/dy_i, B_i = dR_i/dy_{i+1} (M-1, n, n) and the stage Jacobians J, Jm."""

    @abstractmethod
    def local_factor(self, Y: Array) -> tuple[Any, Array | None]:
        """LU of the local part of the Newton matrix (``solve(b)``) and the midpoint Jacobians (or None).

        :meth:`banded_factor` is the NumPy implementation.
        """

    @abstractmethod
    def defect(self, Y: Array, F: Array, g: Array | None) -> Array:
        """Local error estimate per interval (M-1,), see :func:`dnarod.bvp.mesh.hermite_defect`."""

    @abstractmethod
    def metric_blocks(self, Y: Array, Ym: Array) -> tuple[Array, Array]:
        """Blocks G (M, n, n), Gm (M-1, n, n): d(rhs)/d(lambda) per unit eigenvalue of the second variation
        (the metric in which the eigenvalues are measured), at the nodes and midpoint stages."""

    def load_jacobian_scaled(self, Y: Array) -> Array:
        """d g_i / d y_j[load_cols] (M, k, M, k) of the source (only called when ``has_load``)."""
        raise NotImplementedError(f"{type(self).__name__} has a nonlocal load (has_load) but does not provide "
                                  "load_jacobian_scaled: a problem with a load must implement it")

    def load_jacobian_factors(self, Y: Array) -> tuple[Array, Array] | None:
        """The source Jacobian as factors ``Lf (M, k, r)``, ``Rf (r, k M)`` when it has low rank, else None."""
        return None

    def symmetry_generator(self, Y: Array) -> Array | None:
        """Generator (n, M) of a continuous symmetry of the problem at Y (a family of solutions), or None."""
        return None

    def normalise(self, Y: Array) -> Array:
        """Project an interpolated state back onto its invariant manifold (default: unchanged copy)."""
        return Y.copy()

    # --- stages -------------------------------------------------------------------------------------
    def stages(self, Y: Array) -> Stages:
        """:meth:`compute_stages`, the last result cached by array identity (states are never modified in place)."""
        cached = self._stage_cache
        if cached is not None and cached[0] is Y:
            return cached[1]
        out = self.compute_stages(Y)
        self._stage_cache = (Y, out)
        return out

    def remember_stages(self, Y: Array, stages: Stages) -> None:
        """Store stages computed together with something else (a fused residual kernel)."""
        self._stage_cache = (Y, stages)

    def collocation_residual(self, Y: Array) -> Array:
        """The residual from the cached stages and :meth:`bc_residual` (the NumPy implementation)."""
        F, Ym, Fm, _ = self.stages(Y)
        Rint = Y[:, 1:] - Y[:, :-1] - (self.h / 6.0) * (F[:, :-1] + 4.0 * Fm + F[:, 1:])
        ra, rb = self.bc_residual(Y)
        return np.concatenate([ra, Rint.T.ravel(), rb])

    # --- Jacobian -----------------------------------------------------------------------------------
    def _key(self) -> tuple[int, int, int]:
        return (self.M, self.nstate, self.n_left)

    def _sparsity(self) -> tuple[Array, Array, Array]:
        """Row/column indices of the local part and the permutation into CSC storage order."""
        if self._pattern is None and self._key() in _PATTERNS:
            self._pattern = _PATTERNS[self._key()]
        if self._pattern is None:
            M, n, nl = self.M, self.nstate, self.n_left
            rows, cols = [], []
            rows.append(np.repeat(np.arange(nl), n)); cols.append(np.tile(np.arange(n), nl))
            bi, bj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            for i in range(M - 1):
                base = nl + n * i
                rows.append((base + bi).ravel()); cols.append((n * i + bj).ravel())
                rows.append((base + bi).ravel()); cols.append((n * (i + 1) + bj).ravel())
            rb = nl + n * (M - 1) + np.arange(n - nl)
            rows.append(np.repeat(rb, n)); cols.append(np.tile(n * (M - 1) + np.arange(n), n - nl))
            rows_a = np.concatenate(rows); cols_a = np.concatenate(cols)
            self._coo = (rows_a, cols_a)
            probe = sp.csc_matrix((np.arange(1, len(rows_a) + 1, dtype=float), (rows_a, cols_a)),
                                  shape=(self.n, self.n))
            perm = probe.data.astype(np.int64) - 1
            self._pattern = (probe.indices.copy(), probe.indptr.copy(), perm)
            if len(_PATTERNS) > 64:
                _PATTERNS.clear()
                _COO.clear()
            _PATTERNS[self._key()] = self._pattern
        return self._pattern

    def _local_data(self, Y: Array) -> tuple[Array, Array]:
        F, Ym, Fm, g = self.stages(Y)
        A, B, J, Jm = self.interval_blocks(Y, Ym)
        Ba, Bb = self.bc_blocks()
        AB = np.stack([A.reshape(self.M - 1, -1), B.reshape(self.M - 1, -1)], axis=1).ravel()
        return np.concatenate([Ba.ravel(), AB, Bb.ravel()]), Jm

    def banded_factor(self, Y: Array) -> tuple[BandedLU, Array]:
        """LAPACK band LU of the local part (NumPy implementation of :meth:`local_factor`)."""
        data, Jm = self._local_data(Y)
        if _COO.get(self._key()) is None:
            self._pattern = None
            _PATTERNS.pop(self._key(), None)
            self._sparsity()
            _COO[self._key()] = self._coo
        rows, cols = _COO[self._key()]
        return BandedLU(self.n, rows, cols, data, *band_widths(self.nstate, self.n_left)), Jm

    def factorise(self, Y: Array) -> Any:
        """LU of the Newton matrix: the LU of the local part (:meth:`local_factor`) without a source; with one,
        that LU and a Woodbury correction for the dense source block (:class:`LowRankLU`), or SuperLU of the
        whole matrix when the local part alone is singular."""
        if not self.has_load:
            return self.local_factor(Y)[0]
        try:
            band, Jm = self.local_factor(Y)
            factors = self.load_jacobian_factors(Y)
            if factors is not None:
                return LowRankLU(band, *self._load_factor_columns(factors, Jm))
            D, pos = self._load_columns(Y, Jm)
            return LowRankLU(band, D, pos)
        except (RuntimeError, np.linalg.LinAlgError, ValueError):
            return spla.splu(self.jacobian(Y))

    def jacobian(self, Y: Array, stages: Stages | None = None) -> sp.csc_matrix:
        """Newton matrix dR/dY (n x n, CSC) of :meth:`residual`, with Y flattened node-major."""
        F, Ym, Fm, g = stages if stages is not None else self.stages(Y)
        A, B, J, Jm = self.interval_blocks(Y, Ym)
        Ba, Bb = self.bc_blocks()
        vals = [Ba.ravel()]
        AB = np.stack([A.reshape(self.M - 1, -1), B.reshape(self.M - 1, -1)], axis=1).ravel()
        vals.append(AB)
        vals.append(Bb.ravel())
        data = np.concatenate(vals)
        indices, indptr, perm = self._sparsity()
        Jmat = sp.csc_matrix((data[perm], indices, indptr), shape=(self.n, self.n))
        if g is not None:
            Jmat = Jmat + self._load_block(Y, Jm)
        return Jmat

    # --- the dense source block ------------------------------------------------------------------------
    def source_matrix(self) -> Array:
        """E (nstate, k): the source enters the right-hand side as ``-E g`` (rows ``load_rows``)."""
        k = self.load_cols.stop - self.load_cols.start
        E = np.zeros((self.nstate, k))
        E[self.load_rows] = -np.eye(k)
        return E

    def _load_weights(self, Jm: Array) -> tuple[Array, Array]:
        """P, Q (M-1, n, k): interval i's rows depend on the source at nodes i and i+1 through P g_i + Q g_{i+1}
        (the source enters the load rows, and the midpoint stage as the mean of the nodal values)."""
        h = self.h[:, None, None]
        E = self.source_matrix()
        JmE = Jm @ E                                           # (M-1, n, k)
        P = -(h / 6) * (3 * E + (h / 2) * JmE)
        Q = -(h / 6) * (3 * E - (h / 2) * JmE)
        return P, Q

    def load_columns(self) -> Array:
        """Indices (k M,) of the components the source depends on, in the node-major state vector."""
        c = self.load_cols
        return (self.nstate * np.arange(self.M)[:, None] + np.arange(c.start, c.stop)[None, :]).ravel()

    def _load_columns(self, Y: Array, Jm: Array) -> tuple[Array, Array]:
        """The source block as dense columns (n, k M) and the columns (k M,) they occupy."""
        M, n, nl = self.M, self.nstate, self.n_left
        D = self._load_dense(Y, Jm)                           # (M-1, n, M, k)
        k = D.shape[3]
        out = np.zeros((self.n, k * M))
        out[nl:nl + n * (M - 1)] = D.reshape(n * (M - 1), k * M)
        return out, self.load_columns()

    def _load_factor_columns(self, factors: tuple[Array, Array], Jm: Array) -> tuple[Array, Array, Array]:
        """A source Jacobian given as factors G = Lf Rf (rank r): columns D (n, r), positions, Rf (r, k M)."""
        M, n, nl = self.M, self.nstate, self.n_left
        Lf, Rf = factors
        P, Q = self._load_weights(Jm)                          # multiply Lf_i and Lf_{i+1}
        # inner dimension k = 3 for the rod: broadcast products beat a stacked matmul of tiny matrices
        D = sum(P[:, :, b, None] * Lf[:-1, None, b, :] + Q[:, :, b, None] * Lf[1:, None, b, :]
                for b in range(Lf.shape[1]))
        out = np.zeros((self.n, Lf.shape[2]))
        out[nl:nl + n * (M - 1)] = D.reshape(n * (M - 1), -1)
        return out, self.load_columns(), np.asarray(Rf, dtype=float).reshape(-1, Lf.shape[1] * M)

    def _load_dense(self, Y: Array, Jm: Array) -> Array:
        G = self.load_jacobian_scaled(Y)                      # (M, k, M, k)
        P, Q = self._load_weights(Jm)                          # multiply G_i and G_{i+1}
        return np.einsum("iab,ibjc->iajc", P, G[:-1]) + np.einsum("iab,ibjc->iajc", Q, G[1:])

    def _load_block(self, Y: Array, Jm: Array) -> sp.csc_matrix:
        D = self._load_dense(Y, Jm)
        M, n, nl = self.M, self.nstate, self.n_left
        dense = np.zeros((self.n, M, n))
        dense[nl:nl + n * (M - 1), :, self.load_cols] = D.reshape(n * (M - 1), M, D.shape[3])
        return sp.csc_matrix(dense.reshape(self.n, self.n))

    # --- error and interpolation ----------------------------------------------------------------------
    def estimate_error(self, Y: Array) -> Array:
        """Local error estimate per interval (M-1,): h times the max defect of the cubic interpolant."""
        F, _, _, g = self.stages(Y)
        return self.defect(Y, F, g)

    def interpolant(self, Y: Array) -> CubicHermiteSpline:
        """The cubic Hermite interpolant of the nodal states and derivatives (fourth order), in s in [0, 1]."""
        F, _, _, _ = self.stages(Y)
        return CubicHermiteSpline(self.s, Y, F, axis=1)
