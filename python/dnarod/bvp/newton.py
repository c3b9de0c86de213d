"""Damped Newton on one mesh, with optional bordering (pseudo-arclength, continuous symmetries).

A step ``alpha dx`` is accepted by the affine-invariant natural monotonicity test (Deuflhard): the
simplified Newton correction at the new point must be smaller than ``(1 - alpha / 2) |dx|``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from dnarod.bvp.discretisation import Discretisation
from dnarod.bvp.linalg import left_null_vector
from dnarod.bvp.options import ConvergenceError, SolverOptions

__all__ = ["NewtonResult", "newton", "Arclength"]

Array = NDArray[np.float64]
Arclength = tuple[Array, float, Array, float, float]
"""(tY, tp, Ypred, ppred, weight): the condition ``weight <tY, Y - Ypred> + tp (p - ppred) = 0``."""


@dataclass
class NewtonResult:
    """Converged state ``Y`` with its iteration count, residual history, damping factors, the last
    factorisation ``lu`` (``solve(b)``), the bordered matrix when one was used, and ``stats``
    (``p``: the parameter, ``mu``: the symmetry multiplier, ``factorisations``)."""

    Y: Array
    iterations: int
    residual_history: list[float]
    damping: list[float]
    lu: Any = None
    jacobian: Any = None
    stats: dict[str, Any] = field(default_factory=dict)


def newton(disc: Discretisation, Y0: Array, options: SolverOptions, *,
           discretise_at: Callable[[float], Discretisation] | None = None, p0: float | None = None,
           arclength: Arclength | None = None, lu0: Any = None) -> NewtonResult:
    """Damped Newton on one mesh; raises :class:`ConvergenceError` on failure.

    Parameters
    ----------
    disc : Discretisation
        The problem on its mesh (with ``discretise_at`` given: the discretisation at ``p0``).
    Y0 : ndarray (n, M)
        Dimensionless initial states.
    options : SolverOptions
    discretise_at, p0 : optional
        With ``arclength``, the continuation parameter p is an unknown: ``discretise_at(p)`` is the problem at
        p on the mesh of ``disc``.
    arclength : (tY, tp, Ypred, ppred, weight), optional
        Pseudo-arclength condition ``weight <tY, Y - Ypred> + tp (p - ppred) = 0`` (mean over entries).
    lu0 : factorisation, optional
        A factorisation of a nearby Newton matrix (the previous continuation step) tried for the first step.

    Notes
    -----
    A problem with a continuous symmetry (:meth:`Discretisation.symmetry_generator`, e.g. a closed isotropic
    ring) has a one-parameter family of equilibria. Newton then works on the bordered system
    ``R(Y) + mu c = 0``, ``<v, Y - Y0> = 0`` with the generator ``v`` of that symmetry, ``c`` the near-null
    left vector of the Newton matrix, and the extra unknown ``mu`` (-> 0).
    """
    Y = np.array(Y0, dtype=float)
    M, n, nstate = disc.M, disc.n, disc.nstate
    p = p0
    v_sym = disc.symmetry_generator(Y)
    Yref = Y.copy()
    c_sym: Array | None = None
    mu = 0.0
    n_extra = (1 if arclength is not None else 0) + (1 if v_sym is not None else 0)

    def discretisation(pp: float | None) -> Discretisation:
        if discretise_at is None or pp is None or pp == p0:
            return disc
        return discretise_at(pp)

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
            Rp = (discretise_at(pc + dp).residual(Yc) - d.residual(Yc)) / dp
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
        dY = x[:n].reshape(M, nstate).T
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
