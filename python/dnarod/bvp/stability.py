"""Stability of an equilibrium: the lowest eigenvalues of the constrained second variation.

The second variation of the energy, restricted to perturbations that keep the boundary conditions, is
probed through its Jacobi (linearised equilibrium) equations. The problem supplies the metric of the
eigenproblem (:meth:`~dnarod.bvp.discretisation.Discretisation.metric_blocks`, for the rod: a distributed
torque ``lambda delta theta`` in the linearised moment balance, so the eigenvalues are those of the second
variation in the L2 metric of rotations); the linear problem has a non-trivial solution exactly when
``lambda`` is an eigenvalue. An equilibrium is a strict local energy minimum when the lowest one is positive.

Discretisation: Hermite-Simpson in separated form (nodal and midpoint unknowns), which is *linear* in
``lambda`` and of fourth order, giving a sparse generalised eigenproblem ``A w = lambda B w`` solved by
shift-invert Arnoldi (``scipy.sparse.linalg.eigs``). Eigenvalues are dimensionless.

A problem with a continuous symmetry (``symmetry_generator``) has a zero mode; its eigenvalue is removed from
the list.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from dnarod.bvp.discretisation import Discretisation
from dnarod.bvp.solver import BVPResult

__all__ = ["stability", "stability_of", "second_variation_eigenvalues"]


def _pencil(disc: Discretisation, Y: np.ndarray) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    M, n, nl = disc.M, disc.nstate, disc.n_left
    F, Ym, _, g = disc.stages(Y)
    Jn, Jm = disc.local_jacobians(Y)
    Gn, Gm = disc.metric_blocks(Y, Ym)
    N = n * (2 * M - 1)
    I = np.eye(n)

    def node(i: int) -> int:
        return n * 2 * i

    def mid(i: int) -> int:
        return n * (2 * i + 1)

    Ar, Ac, Av, Br, Bc, Bv = [], [], [], [], [], []
    bi, bj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")

    def put(rows: list, cols: list, vals: list, r0: int, c0: int, blk: np.ndarray) -> None:
        rows.append((r0 + bi).ravel()); cols.append((c0 + bj).ravel()); vals.append(blk.ravel())

    Ba, Bb = disc.bc_blocks()
    Ar.append(np.repeat(np.arange(nl), n)); Ac.append(np.tile(np.arange(n), nl)); Av.append(Ba.ravel())
    for i in range(M - 1):
        h = disc.h[i]
        ra = nl + 2 * n * i          # midpoint-definition rows
        rb = ra + n                  # quadrature rows
        put(Ar, Ac, Av, ra, mid(i), I)
        put(Ar, Ac, Av, ra, node(i), -0.5 * I - h / 8 * Jn[i])
        put(Ar, Ac, Av, ra, node(i + 1), -0.5 * I + h / 8 * Jn[i + 1])
        put(Br, Bc, Bv, ra, node(i), h / 8 * Gn[i])
        put(Br, Bc, Bv, ra, node(i + 1), -h / 8 * Gn[i + 1])
        put(Ar, Ac, Av, rb, node(i), -I - h / 6 * Jn[i])
        put(Ar, Ac, Av, rb, mid(i), -4 * h / 6 * Jm[i])
        put(Ar, Ac, Av, rb, node(i + 1), I - h / 6 * Jn[i + 1])
        put(Br, Bc, Bv, rb, node(i), h / 6 * Gn[i])
        put(Br, Bc, Bv, rb, mid(i), 4 * h / 6 * Gm[i])
        put(Br, Bc, Bv, rb, node(i + 1), h / 6 * Gn[i + 1])
    r_end = nl + 2 * n * (M - 1)
    Ar.append(np.repeat(r_end + np.arange(n - nl), n)); Ac.append(np.tile(node(M - 1) + np.arange(n), n - nl))
    Av.append(Bb.ravel())
    A = sp.csc_matrix((np.concatenate(Av), (np.concatenate(Ar), np.concatenate(Ac))), shape=(N, N))
    B = sp.csc_matrix((np.concatenate(Bv), (np.concatenate(Br), np.concatenate(Bc))), shape=(N, N))
    if g is not None:
        A = A + _load_pencil_block(disc, Y, Jm, N)
    return A, B


def _load_pencil_block(disc: Discretisation, Y: np.ndarray, Jm: np.ndarray, N: int) -> sp.csc_matrix:
    """Dense coupling of the source: F_i gets E G_i v, F_m gets E (G_i + G_{i+1}) v / 2."""
    M, n, nl = disc.M, disc.nstate, disc.n_left
    G = disc.load_jacobian_scaled(Y)                            # (M, k, M, k)
    E = disc.source_matrix()
    k = E.shape[1]
    D = np.zeros((N, M, k))
    for i in range(M - 1):
        h = disc.h[i]
        ra = nl + 2 * n * i
        rb = ra + n
        # midpoint rows: -h/8 (E G_i - E G_{i+1}) v
        D[ra:ra + n] += -h / 8 * np.einsum("ab,bjc->ajc", E, G[i] - G[i + 1])
        D[rb:rb + n] += -h / 6 * np.einsum("ab,bjc->ajc", E, 3.0 * (G[i] + G[i + 1]))
    dense = np.zeros((N, 2 * M - 1, n))
    dense[:, 0::2, disc.load_cols] = D
    return sp.csc_matrix(dense.reshape(N, N))


def second_variation_eigenvalues(disc: Discretisation, Y: np.ndarray, k: int = 6, sigma: float = -30.0
                                 ) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` eigenvalues nearest ``sigma`` (dimensionless, ascending) and the nodal parts of their vectors.

    With ``sigma`` below the lowest eigenvalue the nearest ones are the lowest ones.
    """
    A, B = _pencil(disc, Y)
    lu = spla.splu((A - sigma * B).tocsc())
    op = spla.LinearOperator(A.shape, matvec=lambda x: lu.solve(B @ x), dtype=float)
    k = min(k, A.shape[0] - 2)
    theta, vecs = spla.eigs(op, k=k, which="LM", tol=1e-10, maxiter=5000)
    lam = sigma + 1.0 / theta
    order = np.argsort(lam.real)
    lam, vecs = lam[order], vecs[:, order]
    M = disc.M
    nodal = vecs.reshape(2 * M - 1, disc.nstate, -1)[0::2]     # (M, n, k)
    return lam.real, np.transpose(nodal.real, (2, 1, 0))      # (k, n, M)


def stability_of(disc: Discretisation, Y: np.ndarray, k: int = 6, sigma: float = -30.0,
                 tol: float = 1e-6) -> dict[str, Any]:
    """Whether the state Y on ``disc`` is a local energy minimum under its constraints.

    Parameters
    ----------
    disc : Discretisation
    Y : ndarray (n, M)
        Dimensionless equilibrium states.
    k : int
        Number of eigenvalues computed.
    sigma : float
        Shift (dimensionless) below the lowest eigenvalue of interest.
    tol : float
        Eigenvalues with |lambda| < tol count as zero (marginal).

    Returns
    -------
    dict
        ``stable`` (bool: lowest eigenvalue > tol), ``lowest_eigenvalue`` (dimensionless),
        ``eigenvalues`` (ascending), ``index`` (number of negative eigenvalues among those computed),
        ``symmetry_modes`` (eigenvalues dropped as symmetry zero modes),
        ``lowest_mode`` (n, M): dimensionless nodal perturbation of the lowest eigenvalue (branch switching).
    """
    lam, vecs = second_variation_eigenvalues(disc, Y, k=k + 1, sigma=sigma)
    v = disc.symmetry_generator(Y)
    dropped: list[float] = []
    keep = np.ones(len(lam), dtype=bool)
    if v is not None:
        for j in range(len(lam)):
            x = vecs[j]
            c = abs(np.sum(x * v)) / (np.linalg.norm(x) * np.linalg.norm(v) + 1e-300)
            if c > 0.9 and abs(lam[j]) < 1e-2:
                keep[j] = False
                dropped.append(float(lam[j]))
    modes = vecs[keep][:k]
    lam = lam[keep][:k]
    return {
        "stable": bool(lam[0] > tol),
        "lowest_eigenvalue": float(lam[0]),
        "eigenvalues": lam.tolist(),
        "index": int(np.sum(lam < -tol)),
        "symmetry_modes": dropped,
        "lowest_mode": modes[0],
    }


def stability(result: BVPResult, k: int = 6, sigma: float = -30.0, tol: float = 1e-6) -> dict[str, Any]:
    """:func:`stability_of` the state of a solver result on its own mesh."""
    return stability_of(result.discretisation, result.state, k=k, sigma=sigma, tol=tol)
