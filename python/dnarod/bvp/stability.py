"""Stability of a rod equilibrium: the lowest eigenvalues of the constrained second variation.

The second variation of the energy, restricted to perturbations that keep the rod inextensible and the
clamped ends fixed, is probed through its Jacobi (linearised equilibrium) equations. Adding
``-(lambda / 2) int |delta theta|^2 ds`` to the energy (``delta theta``: lab-frame rotation of the
cross-section) adds the distributed torque ``lambda delta theta`` to the linearised moment balance; the
clamped linear problem has a non-trivial solution exactly when ``lambda`` is an eigenvalue of the
second variation in the L2 metric of rotations. An equilibrium is a strict local energy minimum when the
lowest eigenvalue is positive.

Discretisation: Hermite-Simpson in separated form (nodal and midpoint unknowns), which is *linear* in
``lambda`` and of fourth order, giving a sparse generalised eigenproblem ``A w = lambda B w`` solved by
shift-invert Arnoldi (``scipy.sparse.linalg.eigs``). The quaternion's radial component is not a rotation
(``delta theta = 2 vec(delta q conj(q)) / |q|^2`` ignores it) and is pinned by ``|q(0)| = 1``.
Eigenvalues are dimensionless, in units of A / L^2 (A: the model's bending scale, L: length).

A symmetric ring (closed, isotropic, no intrinsic curvature) has a zero mode (see
:meth:`dnarod.bvp.collocation.Discretisation.symmetry_generator`); its eigenvalue is removed from the list.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from dnarod.bvp.collocation import Discretisation
from dnarod.rod.equations import NSTATE, lab_rotation_matrix

__all__ = ["stability", "second_variation_eigenvalues"]


def _pencil(disc: Discretisation, Y: np.ndarray) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    M, n = disc.M, NSTATE
    F, Ym, _, g = disc.stages(Y)
    Jn, Jm = disc.local_jacobians(Y)
    Gn = np.zeros((M, n, n))
    Gn[:, 10:13, 3:7] = -lab_rotation_matrix(Y[3:7])
    Gm = np.zeros((M - 1, n, n))
    Gm[:, 10:13, 3:7] = -lab_rotation_matrix(Ym[3:7])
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

    Ba, Bb = disc._bc_blocks()
    Ar.append(np.repeat(np.arange(7), n)); Ac.append(np.tile(np.arange(n), 7)); Av.append(Ba.ravel())
    for i in range(M - 1):
        h = disc.h[i]
        ra = 7 + 2 * n * i           # midpoint-definition rows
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
    r_end = 7 + 2 * n * (M - 1)
    Ar.append(np.repeat(r_end + np.arange(6), n)); Ac.append(np.tile(node(M - 1) + np.arange(n), 6))
    Av.append(Bb.ravel())
    A = sp.csc_matrix((np.concatenate(Av), (np.concatenate(Ar), np.concatenate(Ac))), shape=(N, N))
    B = sp.csc_matrix((np.concatenate(Bv), (np.concatenate(Br), np.concatenate(Bc))), shape=(N, N))
    if g is not None:
        A = A + _load_pencil_block(disc, Y, Jm, N)
    return A, B


def _load_pencil_block(disc: Discretisation, Y: np.ndarray, Jm: np.ndarray, N: int) -> sp.csc_matrix:
    """Dense coupling of the load: F_i gets E G_i v_r, F_m gets E (G_i + G_{i+1}) v_r / 2."""
    M, n = disc.M, NSTATE
    G = disc.load_jacobian_scaled(Y)                            # (M, 3, M, 3)
    E = np.zeros((n, 3)); E[7:10] = -np.eye(3)
    D = np.zeros((N, M, 3))
    for i in range(M - 1):
        h = disc.h[i]
        ra = 7 + 2 * n * i
        rb = ra + n
        # midpoint rows: -h/8 (E G_i - E G_{i+1}) v_r
        D[ra:ra + n] += -h / 8 * np.einsum("ab,bjc->ajc", E, G[i] - G[i + 1])
        D[rb:rb + n] += -h / 6 * np.einsum("ab,bjc->ajc", E, 3.0 * (G[i] + G[i + 1]))
    dense = np.zeros((N, 2 * M - 1, n))
    dense[:, 0::2, 0:3] = D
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
    nodal = vecs.reshape(2 * M - 1, NSTATE, -1)[0::2]           # (M, 13, k)
    return lam.real, np.transpose(nodal.real, (2, 1, 0))      # (k, 13, M)


def stability(solution: Any, k: int = 6, sigma: float = -30.0, tol: float = 1e-6) -> dict[str, Any]:
    """Whether an equilibrium is a local energy minimum under its constraints.

    Parameters
    ----------
    solution : RodSolution
        Produced by the solver (it carries the mesh and dimensionless states).
    k : int
        Number of eigenvalues computed.
    sigma : float
        Shift (dimensionless, units A/L^2) below the lowest eigenvalue of interest.
    tol : float
        Eigenvalues with |lambda| < tol count as zero (marginal).

    Returns
    -------
    dict
        ``stable`` (bool: lowest eigenvalue > tol), ``lowest_eigenvalue`` (units A/L^2),
        ``eigenvalues`` (ascending), ``index`` (number of negative eigenvalues among those computed),
        ``symmetry_modes`` (eigenvalues dropped as symmetry zero modes), ``eigenvalue_unit_pN`` (A/L^2 in pN),
        ``lowest_mode`` (13, M): dimensionless nodal perturbation of the lowest eigenvalue (branch switching).
        The result is also stored in ``solution.stability``.
    """
    if solution.scaled_mesh is None:
        raise ValueError("stability needs a solution produced by dnarod.bvp.solve (with its mesh)")
    disc = Discretisation(solution.problem, solution.scaled_mesh)
    Y = solution.scaled_state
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
    out = {
        "stable": bool(lam[0] > tol),
        "lowest_eigenvalue": float(lam[0]),
        "eigenvalues": lam.tolist(),
        "index": int(np.sum(lam < -tol)),
        "symmetry_modes": dropped,
        "eigenvalue_unit_pN": disc.scales.force_pN,
        "lowest_mode": modes[0],
    }
    solution.stability = out
    return out
