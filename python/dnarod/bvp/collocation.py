"""Collocation solver for the 13-state rod boundary-value problem.

Scheme
------
Lobatto IIIA three-stage collocation (Hermite-Simpson, fourth order) in compressed form, the scheme of
``scipy.integrate.solve_bvp``: on each interval ``[s_i, s_i + h]``

    y_m = (y_i + y_{i+1}) / 2 + h / 8 (f_i - f_{i+1})
    0   = y_{i+1} - y_i - h / 6 (f_i + 4 f(y_m) + f_{i+1})

The unknowns are the nodal states; the Newton matrix is block bidiagonal (13 x 13 blocks from the
complex-step Jacobian of the right-hand side, exact to rounding) plus the boundary rows, factorised by
``scipy.sparse.linalg.splu``. An external load (possibly nonlocal) adds a dense block coupling the N rows
of every interval to the positions of all nodes; the load enters the midpoint stage as the mean of its
nodal values, so with a load the scheme is second order in the load term.

Damped Newton with the affine-invariant natural monotonicity test (Deuflhard): a step ``alpha dx`` is
accepted when the simplified Newton correction at the new point is smaller than ``(1 - alpha / 2) |dx|``.

Mesh adaptation refines *and* coarsens: the defect of the cubic collocation interpolant at two interior
points of each interval estimates the local error ``e_i ~ c_i h_i^4``; a new mesh equidistributes
``e_i^(1/4) / h_i`` with the number of intervals chosen so that every ``e_i`` is below ``tol``.
Everything is dimensionless (lengths / L, rigidities / A); see :class:`dnarod.rod.equations.Scales`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from dnarod import _validate as V
from dnarod._blas import single_threaded_blas
from dnarod.rod.equations import NSTATE, Scales, jacobian_local, rhs_local
from dnarod.rod.problem import RodProblem

__all__ = ["ConvergenceError", "SolverOptions", "Discretisation", "solve", "newton", "estimate_error", "remesh"]

Array = NDArray[np.float64]

try:
    from dnarod import _core as _rust
except ImportError:   # pragma: no cover - an extension built without it (source checkout)
    _rust = None
if _rust is not None and not hasattr(_rust, "rod_residual"):   # pragma: no cover - an older extension
    _rust = None

RUST_KERNELS = _rust is not None
"""Use the compiled kernels of ``src/rod.rs`` for the residual, the Newton matrix, its LU and the error
estimate. False runs the NumPy reference (``rhs_local``, ``jacobian_local``, LAPACK band LU), which the tests
compare against; both give the same numbers to rounding."""


def _use_rust() -> bool:
    return RUST_KERNELS and _rust is not None


class ConvergenceError(RuntimeError):
    """The solver did not converge. Attributes hold the diagnostics.

    Attributes
    ----------
    residual_history : list of float
        Max-norm of the collocation residual after each Newton iteration (dimensionless).
    mesh_nodes : int
        Nodes of the mesh on which it failed.
    last_step : float
        Max-norm of the last Newton correction.
    damping : list of float
        Damping factors used.
    """

    def __init__(self, message: str, *, residual_history: list[float] | None = None, mesh_nodes: int = 0,
                 last_step: float = float("nan"), damping: list[float] | None = None, **extra: Any) -> None:
        self.residual_history = list(residual_history or [])
        self.mesh_nodes = int(mesh_nodes)
        self.last_step = float(last_step)
        self.damping = list(damping or [])
        self.extra = extra
        hist = ", ".join(f"{r:.2e}" for r in self.residual_history[-8:])
        super().__init__(f"{message} [mesh nodes {self.mesh_nodes}; residual history (last 8): {hist}; "
                         f"last step {self.last_step:.2e}; damping {self.damping[-8:]}]")


@dataclass
class SolverOptions:
    """Options of :func:`solve` (all tolerances dimensionless: lengths / L, loads in units of A).

    Parameters
    ----------
    tol : float
        Target local error per interval for mesh adaptation.
    newton_tol : float
        Newton stops when the residual max-norm is below this.
    max_newton : int
        Newton iterations per mesh.
    nodes : int
        Nodes of the initial mesh when the guess has none.
    min_nodes, max_nodes : int
        Bounds of the adapted mesh.
    max_remesh : int
        Adaptation cycles.
    adapt : bool
        If False, solve on the initial mesh only (used for convergence-order studies).
    coarsen_factor : float
        Coarsen when the mesh needed is smaller than this fraction of the current one.
    """

    tol: float = 1e-6
    newton_tol: float = 1e-10
    max_newton: int = 40
    nodes: int = 65
    min_nodes: int = 17
    max_nodes: int = 4000
    max_remesh: int = 8
    adapt: bool = True
    coarsen_factor: float = 0.5

    def __post_init__(self) -> None:
        V.positive("tol", self.tol)
        V.positive("newton_tol", self.newton_tol)
        V.integer("max_newton", self.max_newton, 1)
        V.integer("nodes", self.nodes, 3)
        V.integer("min_nodes", self.min_nodes, 3)
        V.integer("max_nodes", self.max_nodes, self.min_nodes)
        V.integer("max_remesh", self.max_remesh, 0)
        V.in_range("coarsen_factor", self.coarsen_factor, 0.0, 1.0)


def _tangent(q: Array) -> tuple[float, float, float]:
    """d3 = R(q) e3 of one quaternion (divided by |q|^2, as everywhere in the solver)."""
    w, x, y, z = (float(v) for v in q)
    n2 = w * w + x * x + y * y + z * z
    return 2 * (x * z + w * y) / n2, 2 * (y * z - w * x) / n2, (w * w - x * x - y * y + z * z) / n2


def _left_mult(p: Array) -> Array:
    """Matrix of q -> p q (Hamilton product) acting on (w, x, y, z)."""
    w, x, y, z = p
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


class BandedLU:
    """LAPACK band LU (gbtrf) of the block-bidiagonal Newton matrix; ``solve(b, trans="N"|"T")``."""

    KL, KU = 19, 18   # bandwidths of the row ordering [bc(0) | intervals | bc(L)] with 13 states

    def __init__(self, n: int, rows: Array, cols: Array, data: Array) -> None:
        from scipy.linalg import lapack

        kl, ku = self.KL, self.KU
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
    """Newton matrix ``J = J_band + D E^T`` with a dense load block D (n, 3M) in the position columns only.

    Woodbury: ``J^-1 r = y - Z (I + E^T Z)^-1 y[cols]`` with ``y = J_band^-1 r`` and ``Z = J_band^-1 D``, so the
    nonlocal load costs 3M band solves and one dense (3M, 3M) LU instead of a sparse LU with dense fill-in.
    """

    def __init__(self, band: BandedLU, D: Array, cols: Array, R: Array | None = None) -> None:
        # with R (r, 3M): J = J_band + D R E^T, a load Jacobian of rank r = D.shape[1] (factored by the load)
        from scipy.linalg import lu_factor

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
        from scipy.linalg import lu_solve

        y = self.band.solve(b)
        yc = y[self.cols] if self.R is None else self.R @ y[self.cols]
        return y - self.Z @ lu_solve(self._C, yc)


_PATTERNS: dict[int, tuple[Array, Array, Array]] = {}
"""Sparsity patterns of the Newton matrix by node count (they depend on M only)."""
_COO: dict[int, tuple[Array, Array]] = {}


class Discretisation:
    """Residual and Newton matrix of one problem on one mesh (dimensionless).

    Parameters
    ----------
    problem : RodProblem
    s : ndarray (M,)
        Mesh in [0, 1] (s / L), strictly increasing, s[0] = 0, s[-1] = 1.
    """

    def __init__(self, problem: RodProblem, s: Array, template: "Discretisation | None" = None) -> None:
        self.problem = problem
        model = problem.model
        s = np.asarray(s, dtype=float)
        if template is not None and template.problem.model is model and template.s.shape == s.shape \
                and np.array_equal(template.s, s):
            # same model object on the same mesh (a boundary-condition homotopy): reuse the profiles
            self.scales, self.s, self.h, self.M = template.scales, template.s, template.h, template.M
            self.B_n, self.u0_n, self.B_m, self.u0_m = template.B_n, template.u0_n, template.B_m, template.u0_m
            self._tau_profiles = getattr(template, "_tau_profiles", None)
        else:
            self.scales = Scales(model.length_nm, model.bending_scale())
            if s.ndim != 1 or len(s) < 3 or np.any(np.diff(s) <= 0) or abs(s[0]) > 1e-14 or abs(s[-1] - 1) > 1e-12:
                raise ValueError("mesh must be strictly increasing from 0 to 1 with at least 3 nodes")
            self.s = s
            self.h = np.diff(s)
            self.M = len(s)
            L = model.length_nm
            A = self.scales.rigidity_pN_nm2
            sm = 0.5 * (s[:-1] + s[1:])
            self.B_n = model.rigidities(s * L) / A
            self.u0_n = model.intrinsic_strains(s * L) * L
            self.B_m = model.rigidities(sm * L) / A
            self.u0_m = model.intrinsic_strains(sm * L) * L
        L = model.length_nm
        bc = problem.bc
        self.r0 = bc.start.r_nm / L
        self.q0 = bc.start.q
        self.free_end = bc.end is None
        if not self.free_end:
            self.r1 = bc.end.r_nm / L
            self.q1 = bc.end.q
            self.Vq1 = _left_mult(self.q1 * np.array([1, -1, -1, -1]))[1:]
        self.load = model.external_force
        self.n = NSTATE * self.M
        self._pattern: tuple[Array, Array, Array] | None = None

    # --- load -------------------------------------------------------------------------------------
    def load_scaled(self, Y: Array) -> Array | None:
        if self.load is None:
            return None
        L = self.scales.length_nm
        f = np.asarray(self.load(self.s * L, (Y[0:3] * L).T), dtype=float)
        if f.shape != (self.M, 3):
            raise ValueError(f"external_force must return an (M, 3) array, got {f.shape}")
        return f.T / self.scales.load_pN_per_nm

    def load_jacobian_scaled(self, Y: Array) -> Array:
        """d g_i / d r_j (M, 3, M, 3) in scaled units; analytic if the load provides it, else differences."""
        L = self.scales.length_nm
        jac = getattr(self.load, "jacobian", None)
        if jac is not None:
            G = np.asarray(jac(self.s * L, (Y[0:3] * L).T), dtype=float).reshape(self.M, 3, self.M, 3)
            return G * (L / self.scales.load_pN_per_nm)
        g0 = self.load_scaled(Y)
        G = np.empty((self.M, 3, self.M, 3))
        eps = 1e-7
        for j in range(self.M):
            for k in range(3):
                Yp = Y.copy()
                Yp[k, j] += eps
                G[:, :, j, k] = ((self.load_scaled(Yp) - g0) / eps).T
        return G

    # --- residual ---------------------------------------------------------------------------------
    def stages(self, Y: Array) -> tuple[Array, Array, Array, Array | None]:
        """Nodal derivatives F (13, M), midpoint states Ym and derivatives Fm (13, M-1), load g.

        The last result is cached by array identity (callers never modify a state in place).
        """
        cached = getattr(self, "_stage_cache", None)
        if cached is not None and cached[0] is Y:
            return cached[1]
        out = self._stages(Y)
        self._stage_cache = (Y, out)
        return out

    def _stages(self, Y: Array) -> tuple[Array, Array, Array, Array | None]:
        g = self.load_scaled(Y)
        if _use_rust():
            F, Ym, Fm = _rust.rod_stages(Y, self.B_n, self.u0_n, self.B_m, self.u0_m, self.h, g)
            return F, Ym, Fm, g
        F = rhs_local(Y, self.B_n, self.u0_n)
        if g is not None:
            F[7:10] -= g
        Ym = 0.5 * (Y[:, :-1] + Y[:, 1:]) + (self.h / 8.0) * (F[:, :-1] - F[:, 1:])
        Fm = rhs_local(Ym, self.B_m, self.u0_m)
        if g is not None:
            Fm[7:10] -= 0.5 * (g[:, :-1] + g[:, 1:])
        return F, Ym, Fm, g

    def bc_residual(self, Y: Array) -> tuple[Array, Array]:
        y0, y1 = Y[:, 0], Y[:, -1]
        ra = np.concatenate([y0[0:3] - self.r0, y0[3:7] - self.q0])
        if self.free_end:
            rb = y1[7:13].copy()
        else:
            rb = np.concatenate([y1[0:3] - self.r1, self.Vq1 @ y1[3:7]])
        return ra, rb

    def residual(self, Y: Array) -> Array:
        if _use_rust():
            # one call for the residual and the stages, which the Jacobian and the error estimate reuse
            g = self.load_scaled(Y)
            end = (None, None) if self.free_end else (self.r1, self.Vq1)
            R, (F, Ym, Fm) = _rust.rod_residual(Y, self.B_n, self.u0_n, self.B_m, self.u0_m, self.h, self.r0,
                                                self.q0, *end, g)
            self._stage_cache = (Y, (F, Ym, Fm, g))
            return R
        F, Ym, Fm, _ = self.stages(Y)
        Rint = Y[:, 1:] - Y[:, :-1] - (self.h / 6.0) * (F[:, :-1] + 4.0 * Fm + F[:, 1:])
        ra, rb = self.bc_residual(Y)
        return np.concatenate([ra, Rint.T.ravel(), rb])

    def energy_densities(self, Y: Array) -> tuple[Array, Array, Array, Array]:
        """Bend and twist energy densities at the nodes and at the midpoint stages (units A / L^2)."""
        _, Ym, _, _ = self.stages(Y)
        if _use_rust():
            bn, tn = _rust.rod_energy_densities(Y, self.B_n, self.u0_n)
            bm, tm = _rust.rod_energy_densities(Ym, self.B_m, self.u0_m)
            return bn, tn, bm, tm
        from dnarod.rod.energy import energy_densities

        return (*energy_densities(Y, self.B_n, self.u0_n), *energy_densities(Ym, self.B_m, self.u0_m))

    # --- Jacobian ---------------------------------------------------------------------------------
    def _sparsity(self) -> tuple[Array, Array, Array]:
        """Row/column indices of the local part and the permutation into CSC storage order."""
        if self._pattern is None and self.M in _PATTERNS:
            self._pattern = _PATTERNS[self.M]
        if self._pattern is None:
            M, n = self.M, NSTATE
            rows, cols = [], []
            r7 = np.arange(7)
            rows.append(np.repeat(r7, n)); cols.append(np.tile(np.arange(n), 7))
            bi, bj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            for i in range(M - 1):
                base = 7 + n * i
                rows.append((base + bi).ravel()); cols.append((n * i + bj).ravel())
                rows.append((base + bi).ravel()); cols.append((n * (i + 1) + bj).ravel())
            rb = 7 + n * (M - 1) + np.arange(6)
            rows.append(np.repeat(rb, n)); cols.append(np.tile(n * (M - 1) + np.arange(n), 6))
            rows_a = np.concatenate(rows); cols_a = np.concatenate(cols)
            self._coo = (rows_a, cols_a)
            probe = sp.csc_matrix((np.arange(1, len(rows_a) + 1, dtype=float), (rows_a, cols_a)),
                                  shape=(self.n, self.n))
            perm = probe.data.astype(np.int64) - 1
            self._pattern = (probe.indices.copy(), probe.indptr.copy(), perm)
            if len(_PATTERNS) > 64:
                _PATTERNS.clear()
                _COO.clear()
            _PATTERNS[self.M] = self._pattern
        return self._pattern

    def _bc_blocks(self) -> tuple[Array, Array]:
        cached = getattr(self, "_bc_cache", None)
        if cached is None:
            cached = self._bc_cache = self._make_bc_blocks()
        return cached

    def _make_bc_blocks(self) -> tuple[Array, Array]:
        Ba = np.zeros((7, NSTATE))
        Ba[0:3, 0:3] = np.eye(3)
        Ba[3:7, 3:7] = np.eye(4)
        Bb = np.zeros((6, NSTATE))
        if self.free_end:
            Bb[:, 7:13] = np.eye(6)
        else:
            Bb[0:3, 0:3] = np.eye(3)
            Bb[3:6, 3:7] = self.Vq1
        return Ba, Bb

    def local_jacobians(self, Y: Array) -> tuple[Array, Array]:
        """Jacobians of the local right-hand side at the nodes (M, 13, 13) and midpoint stages (M-1, 13, 13)."""
        _, Ym, _, _ = self.stages(Y)
        if _use_rust():
            return (_rust.rod_jacobian(Y, self.B_n, self.u0_n), _rust.rod_jacobian(Ym, self.B_m, self.u0_m))
        return jacobian_local(Y, self.B_n, self.u0_n), jacobian_local(Ym, self.B_m, self.u0_m)

    def interval_blocks(self, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        """Blocks A_i = dR_i/dy_i, B_i = dR_i/dy_{i+1} (M-1, 13, 13) and the stage Jacobians J, Jm."""
        if _use_rust():
            return _rust.rod_blocks(Y, Ym, self.B_n, self.u0_n, self.B_m, self.u0_m, self.h)
        J = jacobian_local(Y, self.B_n, self.u0_n)
        Jm = jacobian_local(Ym, self.B_m, self.u0_m)
        h = self.h[:, None, None]
        I = np.eye(NSTATE)
        Ji, Jn = J[:-1], J[1:]
        A = -I - (h / 6) * Ji - (h / 3) * Jm - (h**2 / 12) * (Jm @ Ji)
        B = I - (h / 6) * Jn - (h / 3) * Jm + (h**2 / 12) * (Jm @ Jn)
        return A, B, J, Jm

    def _local_data(self, Y: Array, stages: tuple | None = None) -> tuple[Array, Array]:
        F, Ym, Fm, g = stages if stages is not None else self.stages(Y)
        A, B, J, Jm = self.interval_blocks(Y, Ym)
        Ba, Bb = self._bc_blocks()
        AB = np.stack([A.reshape(self.M - 1, -1), B.reshape(self.M - 1, -1)], axis=1).ravel()
        return np.concatenate([Ba.ravel(), AB, Bb.ravel()]), Jm

    def factorise(self, Y: Array):
        """LU of the Newton matrix: the LU of the local part (:meth:`local_factor`) without a load; with one,
        that LU and a Woodbury correction for the dense load block (:class:`LowRankLU`), or SuperLU of the
        whole matrix when the local part alone is singular."""
        if self.load is None:
            return self.local_factor(Y)[0]
        try:
            band, Jm = self.local_factor(Y)
            if getattr(self.load, "jacobian_factors", None) is not None:
                return LowRankLU(band, *self._load_factor_columns(Y, Jm))
            D, pos = self._load_columns(Y, Jm)
            return LowRankLU(band, D, pos)
        except (RuntimeError, np.linalg.LinAlgError, ValueError):
            return spla.splu(self.jacobian(Y))

    def local_factor(self, Y: Array) -> tuple[Any, Array | None]:
        """LU of the local part of the Newton matrix (no load block), with ``solve(b)`` for b (n,) or (n, k),
        and the midpoint Jacobians Jm (None from the compiled path without a load).

        Compiled: the blocks are built and eliminated in one call (``_core.RodLU``, the partial pivoting of
        gbtrf); NumPy: LAPACK band LU (:class:`BandedLU`). Raises RuntimeError for an exactly zero pivot.
        """
        if _use_rust():
            _, Ym, _, _ = self.stages(Y)
            Ba, Bb = self._bc_blocks()
            return _rust.rod_factor(Y, Ym, self.B_n, self.u0_n, self.B_m, self.u0_m, self.h, Ba, Bb,
                                    want_jm=self.load is not None)
        data, Jm = self._local_data(Y)
        if _COO.get(self.M) is None:
            self._pattern = None
            _PATTERNS.pop(self.M, None)
            self._sparsity()
            _COO[self.M] = self._coo
        rows, cols = _COO[self.M]
        return BandedLU(self.n, rows, cols, data), Jm

    def jacobian(self, Y: Array, stages: tuple | None = None) -> sp.csc_matrix:
        """Newton matrix dR/dY (n x n, CSC) of :meth:`residual`, with Y flattened node-major."""
        F, Ym, Fm, g = stages if stages is not None else self.stages(Y)
        A, B, J, Jm = self.interval_blocks(Y, Ym)
        Ba, Bb = self._bc_blocks()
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

    def _load_weights(self, Jm: Array) -> tuple[Array, Array]:
        """P, Q (M-1, 13, 3): interval i's rows depend on the load at nodes i and i+1 through P f_i + Q f_{i+1}
        (the load enters the N rows, and the midpoint stage as the mean of the nodal loads)."""
        h = self.h[:, None, None]
        E = np.zeros((NSTATE, 3))
        E[7:10] = -np.eye(3)
        JmE = Jm @ E                                           # (M-1, 13, 3)
        P = -(h / 6) * (3 * E + (h / 2) * JmE)
        Q = -(h / 6) * (3 * E - (h / 2) * JmE)
        return P, Q

    def _position_columns(self) -> Array:
        """Indices (3M,) of the position unknowns in the node-major state vector."""
        return (NSTATE * np.arange(self.M)[:, None] + np.arange(3)[None, :]).ravel()

    def _load_columns(self, Y: Array, Jm: Array) -> tuple[Array, Array]:
        """The load block as dense columns (n, 3M) and the position columns (3M,) they occupy."""
        M = self.M
        D = self._load_dense(Y, Jm)
        out = np.zeros((self.n, 3 * M))
        out[7:7 + NSTATE * (M - 1)] = D.reshape(NSTATE * (M - 1), 3 * M)
        return out, self._position_columns()

    def _load_factor_columns(self, Y: Array, Jm: Array) -> tuple[Array, Array, Array]:
        """A load Jacobian given as factors G = Lf Rf (rank r): columns D (n, r), positions, Rf (r, 3M)."""
        M, L = self.M, self.scales.length_nm
        Lf, Rf = self.load.jacobian_factors(self.s * L, (Y[0:3] * L).T)
        Lf = np.asarray(Lf, dtype=float).reshape(M, 3, -1) * (L / self.scales.load_pN_per_nm)
        P, Q = self._load_weights(Jm)                          # multiply Lf_i and Lf_{i+1}
        # inner dimension 3: three broadcast products beat a stacked matmul of tiny matrices
        D = sum(P[:, :, b, None] * Lf[:-1, None, b, :] + Q[:, :, b, None] * Lf[1:, None, b, :] for b in range(3))
        out = np.zeros((self.n, Lf.shape[2]))
        out[7:7 + NSTATE * (M - 1)] = D.reshape(NSTATE * (M - 1), -1)
        return out, self._position_columns(), np.asarray(Rf, dtype=float).reshape(-1, 3 * M)

    def _load_dense(self, Y: Array, Jm: Array) -> Array:
        G = self.load_jacobian_scaled(Y)                      # (M, 3, M, 3)
        P, Q = self._load_weights(Jm)                          # multiply G_i and G_{i+1}
        return np.einsum("iab,ibjc->iajc", P, G[:-1]) + np.einsum("iab,ibjc->iajc", Q, G[1:])

    def _load_block(self, Y: Array, Jm: Array) -> sp.csc_matrix:
        D = self._load_dense(Y, Jm)
        M = self.M
        dense = np.zeros((self.n, M, NSTATE))
        dense[7:7 + NSTATE * (M - 1), :, 0:3] = D.reshape(NSTATE * (M - 1), M, 3)
        return sp.csc_matrix(dense.reshape(self.n, self.n))

    # --- symmetry ------------------------------------------------------------------------------------
    def is_symmetric_ring(self) -> bool:
        """True if the problem has the axial symmetry described in :meth:`symmetry_generator`.

        That is the case for an isotropic rod without intrinsic curvature (and without load) whose clamped
        ends have the same tangent t0 and lie on one line along t0: a closed ring, or a straight or
        buckled strut between coaxial clamps.
        """
        cached = getattr(self, "_symmetric", None)
        if cached is not None:
            return cached
        self._symmetric = False
        if self.free_end or self.load is not None:
            return False
        # called once per Newton solve: scalar arithmetic, not array helpers
        t0, t1 = _tangent(self.q0), _tangent(self.q1)
        if max(abs(a - b) for a, b in zip(t0, t1)) > 1e-12:
            return False
        dr = [float(v) for v in self.r1 - self.r0]
        cross = (dr[1] * t0[2] - dr[2] * t0[1], dr[2] * t0[0] - dr[0] * t0[2], dr[0] * t0[1] - dr[1] * t0[0])
        if max(abs(c) for c in cross) > 1e-12:
            return False
        if np.max(np.abs(self.B_n[0] - self.B_n[1])) > 1e-12 * np.max(self.B_n[0]) or \
                np.max(np.abs(self.B_m[0] - self.B_m[1])) > 1e-12 * np.max(self.B_m[0]):
            return False
        if np.any(self.u0_n[:2] != 0) or np.any(self.u0_m[:2] != 0):
            return False
        self._symmetric = True
        return True

    def symmetry_generator(self, Y: Array) -> Array | None:
        """Generator (13, M) of the axial symmetry (turn about the clamp axis t0 and every section back).

        delta r = t0 x (r - r0), delta theta_lab = t0 - d3, delta N = t0 x N, delta M = t0 x M; None when
        the problem has no such symmetry.
        """
        if not self.is_symmetric_ring():
            return None
        from dnarod.geometry import quat_rotate
        from dnarod.rod.equations import directors

        t0 = quat_rotate(self.q0, [0, 0, 1.0])
        d3 = directors(Y[3:7])[2]
        v = np.zeros_like(Y)
        v[0:3] = np.cross(t0[:, None], Y[0:3] - self.r0[:, None], axis=0)
        dth = t0[:, None] - d3
        w, x, y, z = Y[3:7]
        # delta q = 1/2 (0, dth) q
        v[3] = 0.5 * (-dth[0] * x - dth[1] * y - dth[2] * z)
        v[4] = 0.5 * (dth[0] * w + dth[1] * z - dth[2] * y)
        v[5] = 0.5 * (-dth[0] * z + dth[1] * w + dth[2] * x)
        v[6] = 0.5 * (dth[0] * y - dth[1] * x + dth[2] * w)
        v[7:10] = np.cross(t0[:, None], Y[7:10], axis=0)
        v[10:13] = np.cross(t0[:, None], Y[10:13], axis=0)
        nv = np.linalg.norm(v)
        # a straight rod on the axis is mapped onto itself: no family, nothing to deflate
        return v / nv if nv > 1e-10 * np.sqrt(v.size) else None

    # --- interpolation ----------------------------------------------------------------------------
    def interpolant(self, Y: Array) -> CubicHermiteSpline:
        F, _, _, _ = self.stages(Y)
        return CubicHermiteSpline(self.s, Y, F, axis=1)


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


# --- Newton -------------------------------------------------------------------------------------------
@dataclass
class NewtonResult:
    Y: Array
    iterations: int
    residual_history: list[float]
    damping: list[float]
    lu: Any = None
    jacobian: Any = None
    stats: dict[str, Any] = field(default_factory=dict)


def newton(disc: Discretisation, Y0: Array, options: SolverOptions, *,
           family: Callable[[float], RodProblem] | None = None, p0: float | None = None,
           arclength: tuple[Array, float, Array, float, float] | None = None, lu0: Any = None) -> NewtonResult:
    """Damped Newton on one mesh; raises :class:`ConvergenceError` on failure.

    Parameters
    ----------
    disc : Discretisation
        The problem on its mesh (for ``family`` given: the discretisation at ``p0``).
    Y0 : ndarray (13, M)
        Dimensionless initial states.
    options : SolverOptions
    family, p0 : optional
        With ``arclength``, the continuation parameter p is an unknown: ``family(p)`` is the problem at p.
    arclength : (tY, tp, Ypred, ppred, weight), optional
        Pseudo-arclength condition ``weight <tY, Y - Ypred> + tp (p - ppred) = 0`` (mean over entries).
    lu0 : factorisation, optional
        A factorisation of a nearby Newton matrix (the previous continuation step) tried for the first step.

    Notes
    -----
    A closed, isotropic ring without intrinsic curvature has a one-parameter family of equilibria (turn the
    ring about the clamp tangent and every cross-section back about its own tangent). Newton then works on
    the bordered system ``R(Y) + mu c = 0``, ``<v, Y - Y0> = 0`` with the analytic generator ``v`` of that
    symmetry, ``c`` the near-null left vector of the Newton matrix, and the extra unknown ``mu`` (-> 0).
    """
    Y = np.array(Y0, dtype=float)
    M, n = disc.M, disc.n
    p = p0
    v_sym = disc.symmetry_generator(Y)
    Yref = Y.copy()
    c_sym: Array | None = None
    mu = 0.0
    n_extra = (1 if arclength is not None else 0) + (1 if v_sym is not None else 0)

    def discretisation(pp: float | None) -> Discretisation:
        if family is None or pp is None or pp == p0:
            return disc
        return Discretisation(family(pp), disc.s)

    def full_residual(Yc: Array, pc: float | None, muc: float) -> Array:
        d = discretisation(pc)
        R = d.residual(Yc)
        if n_extra == 0:
            return R
        parts = [R]
        if c_sym is not None:
            parts[0] = R + muc * c_sym
        if v_sym is not None:
            parts.append(np.array([np.sum(v_sym * (Yc - Yref))]))
        if arclength is not None:
            tY, tp, Yp, pp, wgt = arclength
            parts.append(np.array([wgt * np.mean(tY * (Yc - Yp)) + tp * (pc - pp)]))
        return np.concatenate(parts)

    def full_matrix(Yc: Array, pc: float | None) -> sp.csc_matrix:
        d = discretisation(pc)
        J = d.jacobian(Yc)
        if n_extra == 0:
            return J
        cols, rows = [], []
        if arclength is not None:
            dp = 1e-7 * max(1.0, abs(pc))
            Rp = (Discretisation(family(pc + dp), d.s).residual(Yc) - d.residual(Yc)) / dp
            cols.append(Rp)
        if v_sym is not None:
            cols.append(c_sym)
        if v_sym is not None:
            rows.append(v_sym.T.ravel())
        if arclength is not None:
            tY, tp, Yp, pp, wgt = arclength
            rows.append(wgt * tY.T.ravel() / tY.size)
        Cm = sp.csc_matrix(np.stack(cols, axis=1))
        Rm = np.stack(rows, axis=0)
        corner = np.zeros((n_extra, n_extra))
        if arclength is not None:
            corner[-1, 0] = arclength[1]
        return sp.bmat([[J, Cm], [sp.csr_matrix(Rm), sp.csr_matrix(corner)]], format="csc")

    def unpack(x: Array) -> tuple[Array, float | None, float]:
        dY = x[:n].reshape(M, NSTATE).T
        k = n
        dp = None
        if arclength is not None:
            dp = float(x[k]); k += 1
        dmu = float(x[k]) if v_sym is not None else 0.0
        return dY, dp, dmu

    if v_sym is not None:
        c_sym = left_null_vector(disc.jacobian(Y))

    R = full_residual(Y, p, mu)
    hist = [float(np.abs(R).max())]
    damping: list[float] = []
    last = float("nan")
    lu = Jmat = None
    chord: Array | None = None   # a simplified-Newton correction that may be used instead of a new LU
    factorisations = 0
    stale = lu0 is not None and n_extra == 0
    if stale:
        lu = lu0
        chord = -lu0.solve(R)
    for it in range(options.max_newton):
        if hist[-1] < options.newton_tol:
            return NewtonResult(Y, it, hist, damping, lu, Jmat, {"p": p, "mu": mu, "factorisations": factorisations})
        if chord is not None:
            # the last step contracted strongly: the correction with the old factorisation is good enough
            dx, chord = chord, None
        else:
            try:
                if n_extra == 0:
                    lu = disc.factorise(Y)
                else:
                    Jmat = full_matrix(Y, p)
                    lu = spla.splu(Jmat)
            except RuntimeError as exc:
                raise ConvergenceError(f"singular Newton matrix ({exc})", residual_history=hist, mesh_nodes=M,
                                       last_step=last, damping=damping) from None
            factorisations += 1
            dx = -lu.solve(R)
        ndx = float(np.abs(dx).max())
        if not np.isfinite(ndx):
            raise ConvergenceError("non-finite Newton step", residual_history=hist, mesh_nodes=M,
                                   last_step=last, damping=damping)
        dY, dp, dmu = unpack(dx)
        alpha = 1.0
        accepted = True
        while True:
            Yt = Y + alpha * dY
            pt = None if dp is None else p + alpha * dp
            mut = mu + alpha * dmu
            Rt = full_residual(Yt, pt, mut)
            nRt = float(np.abs(Rt).max())
            if np.isfinite(nRt):
                if nRt < options.newton_tol:
                    break   # converged: Newton returns before it would use the simplified correction
                corr = -lu.solve(Rt)
                simplified = float(np.abs(corr).max())
                if simplified <= (1.0 - alpha / 2.0) * ndx:
                    if alpha == 1.0 and simplified < 0.1 * ndx:
                        chord = corr
                    break
            if stale:
                accepted = False   # an old factorisation that does not contract: refactorise, do not damp
                break
            alpha *= 0.5
            if alpha < 1e-4:
                raise ConvergenceError("damped Newton stalled (no acceptable step)", residual_history=hist,
                                       mesh_nodes=M, last_step=ndx, damping=damping)
        stale = False
        if not accepted:
            chord = None
            continue
        Y, p, mu, R = Yt, pt, mut, Rt
        damping.append(alpha)
        last = alpha * ndx
        hist.append(nRt)
        if last < 1e-14 and hist[-1] < 100 * options.newton_tol:
            return NewtonResult(Y, it + 1, hist, damping, lu, Jmat, {"p": p, "mu": mu, "factorisations": factorisations})
    if hist[-1] < options.newton_tol:
        return NewtonResult(Y, options.max_newton, hist, damping, lu, Jmat, {"p": p, "mu": mu, "factorisations": factorisations})
    raise ConvergenceError(f"Newton did not converge in {options.max_newton} iterations", residual_history=hist,
                           mesh_nodes=M, last_step=last, damping=damping)



_REUSABLE_LU: tuple[type, ...] = (BandedLU, LowRankLU) + ((_rust.RodLU,) if _rust is not None else ())


# --- error estimate and re-meshing ------------------------------------------------------------------
_TAU = np.array([0.25, 0.75])


def estimate_error(disc: Discretisation, Y: Array) -> Array:
    """Local error estimate per interval (M-1,): h times the max defect of the cubic interpolant."""
    F, _, _, g = disc.stages(Y)
    h = disc.h
    m = disc.M - 1
    if getattr(disc, "_tau_profiles", None) is None:
        L = disc.scales.length_nm
        st = np.concatenate([disc.s[:-1] + tau * h for tau in _TAU])
        disc._tau_profiles = (disc.problem.model.rigidities(st * L) / disc.scales.rigidity_pN_nm2,
                              disc.problem.model.intrinsic_strains(st * L) * L)
    Bt, ut = disc._tau_profiles
    if _use_rust():
        return _rust.rod_defect(Y, F, h, Bt, ut, g)
    S, dS = [], []
    for tau in _TAU:
        h00, h10, h01, h11 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau, -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
        d00, d10, d01, d11 = 6 * tau**2 - 6 * tau, 3 * tau**2 - 4 * tau + 1, -6 * tau**2 + 6 * tau, 3 * tau**2 - 2 * tau
        S.append(h00 * Y[:, :-1] + h10 * h * F[:, :-1] + h01 * Y[:, 1:] + h11 * h * F[:, 1:])
        dS.append((d00 * Y[:, :-1] + d01 * Y[:, 1:]) / h + d10 * F[:, :-1] + d11 * F[:, 1:])
    fS = rhs_local(np.concatenate(S, axis=1), Bt, ut)
    if g is not None:
        fS[7:10] -= np.concatenate([(1 - tau) * g[:, :-1] + tau * g[:, 1:] for tau in _TAU], axis=1)
    D = np.abs(np.concatenate(dS, axis=1) - fS).max(axis=0)
    return h * np.maximum(D[:m], D[m:])


def remesh(s: Array, err: Array, tol: float, min_nodes: int, max_nodes: int) -> Array:
    """A new mesh that equidistributes the estimated error (refines and coarsens)."""
    cum, n_int = _remesh_plan(s, err, tol, min_nodes, max_nodes)
    targets = np.linspace(0.0, cum[-1], n_int + 1)
    new = np.interp(targets, cum, s)
    new[0], new[-1] = 0.0, 1.0
    return new


def _remesh_plan(s: Array, err: Array, tol: float, min_nodes: int, max_nodes: int) -> tuple[Array, int]:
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


def _normalise_q(Y: Array) -> Array:
    Y = Y.copy()
    Y[3:7] /= np.linalg.norm(Y[3:7], axis=0)
    return Y


# --- driver ---------------------------------------------------------------------------------------
def initial_state(problem: RodProblem, guess: Any, options: SolverOptions) -> tuple[Array, Array]:
    """Dimensionless mesh and states from a guess (RodSolution, callable s_nm -> (13, M) physical, None)."""
    from dnarod.rod.solution import RodSolution

    model = problem.model
    if isinstance(guess, RodSolution) and guess.problem is not None and guess.problem.model is model \
            and guess.scales is not None:
        scales = guess.scales   # a continuation step in the boundary conditions: no profile evaluations
    else:
        scales = Scales(model.length_nm, model.bending_scale())
    if isinstance(guess, RodSolution):
        if guess.scaled_mesh is not None and abs(guess.problem.model.length_nm - model.length_nm) < 1e-12 * model.length_nm \
                and abs(guess.scales.rigidity_pN_nm2 - scales.rigidity_pN_nm2) < 1e-12 * scales.rigidity_pN_nm2:
            return guess.scaled_mesh.copy(), guess.scaled_state.copy()
        # a solution of another model (or from a file): same physical state on the stretched mesh; the
        # positions stay in nm so that the clamped ends still match when only the length changed
        return guess.s_nm / guess.s_nm[-1], scales.to_scaled(guess.state)
    s = np.linspace(0.0, 1.0, options.nodes)
    if guess is None:
        from dnarod.rod.exact import straight_state

        return s, scales.to_scaled(straight_state(problem, s * model.length_nm))
    if callable(guess):
        Y = np.asarray(guess(s * model.length_nm), dtype=float)
        if Y.shape != (NSTATE, len(s)):
            raise ValueError(f"guess(s_nm) must return a (13, M) array, got {Y.shape}")
        return s, scales.to_scaled(Y)
    raise TypeError(f"guess must be a RodSolution, a callable s_nm -> (13, M) or None, got {type(guess).__name__}")


def solve(problem: RodProblem, guess: Any = None, options: SolverOptions | None = None, **kw: Any):
    """Solve the rod boundary-value problem by collocation with damped Newton and mesh adaptation.

    Parameters
    ----------
    problem : RodProblem
        Model and boundary conditions.
    guess : RodSolution, callable or None
        Initial guess: a previous solution (its mesh is reused), a function ``s_nm -> (13, M)`` physical
        state (r nm, q, N pN, M pN nm), or None for a straight rod along the start tangent.
    options : SolverOptions, optional
        Tolerances and mesh bounds; keyword arguments override its fields.

    Returns
    -------
    RodSolution
        With ``diagnostics`` holding Newton iterations, residual history, mesh sizes and error estimate.

    Raises
    ------
    ConvergenceError
        If Newton fails on the finest admissible mesh; carries the residual history, mesh size and last step.
    """
    with single_threaded_blas():
        return _solve(problem, guess, options, **kw)


def _solve(problem: RodProblem, guess: Any = None, options: SolverOptions | None = None, **kw: Any):
    from dnarod.rod.solution import RodSolution

    opts = options or SolverOptions()
    if kw:
        opts = SolverOptions(**{**opts.__dict__, **kw})
    t0 = time.perf_counter()
    s, Y = initial_state(problem, guess, opts)
    Y = _normalise_q(Y)
    total_it = 0
    meshes: list[int] = []
    hist_all: list[float] = []
    failures = 0
    err = None
    for cycle in range(opts.max_remesh + 1):
        disc = Discretisation(problem, s, template=getattr(guess, "_disc", None) if cycle == 0 else None)
        meshes.append(disc.M)
        try:
            reuse = getattr(guess, "_factor", None) if cycle == 0 else None
            if reuse is not None and reuse[0] != disc.M:
                reuse = None
            res = newton(disc, Y, opts, lu0=None if reuse is None else reuse[1])
        except ConvergenceError as exc:
            hist_all += exc.residual_history
            failures += 1
            if not opts.adapt or failures > 2 or 2 * disc.M - 1 > opts.max_nodes:
                raise ConvergenceError("rod BVP did not converge", residual_history=hist_all, mesh_nodes=disc.M,
                                       last_step=exc.last_step, damping=exc.damping) from exc
            # a finer mesh often rescues a rough guess
            s_new = np.linspace(0.0, 1.0, 2 * disc.M - 1) if failures == 1 else np.unique(
                np.concatenate([s, 0.5 * (s[:-1] + s[1:])]))
            Y = _normalise_q(disc.interpolant(Y)(s_new))
            s = s_new
            err = None
            continue
        total_it += res.iterations
        hist_all += res.residual_history
        Y = res.Y
        if not opts.adapt:
            break
        err = estimate_error(disc, Y)
        _, n_int = _remesh_plan(s, err, opts.tol, opts.min_nodes, opts.max_nodes)
        fine_enough = err.max() <= opts.tol
        too_fine = n_int + 1 < opts.coarsen_factor * disc.M
        if fine_enough and not too_fine:
            break
        if not fine_enough and disc.M >= opts.max_nodes:
            break
        if cycle == opts.max_remesh:
            break
        s_new = remesh(s, err, opts.tol, opts.min_nodes, opts.max_nodes)
        Y = _normalise_q(disc.interpolant(Y)(s_new))
        s = s_new
        err = None
    if disc.M != Y.shape[1]:
        raise ConvergenceError("rod BVP did not converge within max_remesh cycles", residual_history=hist_all,
                               mesh_nodes=disc.M)
    if err is None:
        err = estimate_error(disc, Y)
    diag = {
        "newton_iterations": total_it,
        "residual_history": hist_all,
        "mesh_history": meshes,
        "mesh_nodes": disc.M,
        "max_error_estimate": float(err.max()),
        "elapsed_s": time.perf_counter() - t0,
    }
    sol = RodSolution.from_scaled(problem, disc, Y, diag)
    sol._disc = disc
    if isinstance(res.lu, _REUSABLE_LU):
        # a factorisation for the next continuation step's first Newton step
        sol._factor = (disc.M, res.lu)
    return sol
