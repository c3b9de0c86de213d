"""O(n) Laplace determinants of the closed chain: the Lagrangian Hessian is block diagonal plus semiseparable.

H = d^2 (F - lambda . xi) has 3x3 diagonal blocks D_a and, for a < b, blocks H_ab = U_a V_b^T with 3 x 12
generators (:func:`dnarod.jfactor.harmonic.constraint_hessian_blocks`: U = -X, V = Y). Such a matrix has a
block LDL^T factorisation with L_ba = V_b Q_a (a < b) and 3x3 pivots S_a:

    S_a = D_a - V_a P_a V_a^T,   Q_a = (U_a^T - P_a V_a^T) S_a^-1,   P_{a+1} = P_a + Q_a S_a Q_a^T,

O(n r^2) with r = 12 (no pivoting: the pivots are the chain's local stiffness blocks, far from singular). The
Laplace estimate needs det(N^T H N) on ker B, and by the bordered-determinant identity

    det(N^T H N) det(B B^T) = det(H) det(B H^-1 B^T),

with the inertia (the number of negative eigenvalues of N^T H N is neg(H) + pos(B H^-1 B^T) - c, from the
inertia of the KKT matrix two ways) telling whether the closed state is a minimum. The ring's zero mode is
removed by adding its unit generator z to B. Tested against the dense Householder/Cholesky path of
:func:`dnarod.jfactor.harmonic.harmonic_class` (tests/test_jfactor_loops.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["SemiseparableLDL", "semiseparable_ldl", "bordered_logdet", "semiseparable_matvec", "restricted_logdet"]


@dataclass
class SemiseparableLDL:
    """Block LDL^T of a symmetric block-diagonal-plus-semiseparable matrix (see the module docstring)."""

    S: NDArray[np.float64]        # (n, 3, 3) pivots
    Sinv: NDArray[np.float64]     # (n, 3, 3)
    Q: NDArray[np.float64]        # (n, r, 3)
    V: NDArray[np.float64]        # (n, 3, r)
    logabsdet: float
    negative: int                 # eigenvalues < 0 of the whole matrix (Sylvester: those of the pivots)

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """H^-1 b for b (3n, p)."""
        n = self.S.shape[0]
        p = b.shape[1]
        bb = b.reshape(n, 3, p)
        y = np.empty_like(bb)
        R = np.zeros((self.Q.shape[1], p))
        for a in range(n):                      # L y = b: y_a = b_a - V_a sum_{k<a} Q_k y_k
            y[a] = bb[a] - self.V[a] @ R
            R += self.Q[a] @ y[a]
        z = np.einsum("aij,ajp->aip", self.Sinv, y)
        x = np.empty_like(z)
        T = np.zeros((self.Q.shape[1], p))
        for a in range(n - 1, -1, -1):          # L^T x = z: x_a = z_a - Q_a^T sum_{b>a} V_b^T x_b
            x[a] = z[a] - self.Q[a].T @ T
            T += self.V[a].T @ x[a]
        return x.reshape(3 * n, p)


def semiseparable_ldl(D: NDArray[np.float64], U: NDArray[np.float64], V: NDArray[np.float64]) -> SemiseparableLDL:
    """Factorise H with diagonal blocks D (n, 3, 3) and H_ab = U_a V_b^T for a < b (U, V (n, 3, r))."""
    n, _, r = U.shape
    P = np.zeros((r, r))
    S = np.empty((n, 3, 3))
    Sinv = np.empty((n, 3, 3))
    Q = np.empty((n, r, 3))
    logdet, neg = 0.0, 0
    for a in range(n):
        VP = V[a] @ P
        Sa = D[a] - VP @ V[a].T
        Sa = 0.5 * (Sa + Sa.T)
        ev = np.linalg.eigvalsh(Sa)
        if np.any(ev == 0.0):
            raise np.linalg.LinAlgError(f"semiseparable_ldl: singular pivot at block {a}")
        logdet += float(np.sum(np.log(np.abs(ev))))
        neg += int(np.sum(ev < 0))
        Si = np.linalg.inv(Sa)
        Qa = (U[a].T - VP.T) @ Si
        P = P + Qa @ Sa @ Qa.T
        S[a], Sinv[a], Q[a] = Sa, Si, Qa
    return SemiseparableLDL(S, Sinv, Q, V, logdet, neg)


def bordered_logdet(fact: SemiseparableLDL, B: NDArray[np.float64]) -> tuple[float, int]:
    """ln det(N^T H N) on ker B (B (c, 3n) of full rank) and the number of its negative eigenvalues."""
    X = fact.solve(B.T)
    M = B @ X
    M = 0.5 * (M + M.T)
    ev = np.linalg.eigvalsh(M)
    s_bb, ld_bb = np.linalg.slogdet(B @ B.T)
    logdet = fact.logabsdet + float(np.sum(np.log(np.abs(ev)))) - ld_bb
    return logdet, fact.negative + int(np.sum(ev > 0)) - B.shape[0]


def semiseparable_matvec(D: NDArray[np.float64], U: NDArray[np.float64], V: NDArray[np.float64],
                         x: NDArray[np.float64]) -> NDArray[np.float64]:
    """H x for H with diagonal blocks D and H_ab = U_a V_b^T (a < b), x (3n,): O(n r)."""
    n, _, r = U.shape
    xb = x.reshape(n, 3)
    out = np.einsum("aij,aj->ai", D, xb)
    vx = np.einsum("air,ai->ar", V, xb)                  # V_b^T x_b
    ux = np.einsum("air,ai->ar", U, xb)                  # U_a^T x_a
    after = np.cumsum(vx[::-1], axis=0)[::-1] - vx       # sum over b > a
    before = np.cumsum(ux, axis=0) - ux                  # sum over k < a
    out += np.einsum("air,ar->ai", U, after) + np.einsum("air,ar->ai", V, before)
    return out.ravel()


def restricted_logdet(D: NDArray[np.float64], U: NDArray[np.float64], V: NDArray[np.float64],
                      B: NDArray[np.float64]) -> tuple[float, int]:
    """ln det(N^T H N) on ker B and its number of negative eigenvalues, via the augmented H + rho B^T B.

    B^T B is separable (block (a, b) = B_a^T B_b), so the augmented matrix keeps the structure with r + c
    generators; it has the same restriction to ker B, and for rho of the order of H's diagonal over B's it
    is positive definite whenever the restriction is: the pivots then carry no sign ambiguity from a nearly
    singular H (a strongly twisted ring).
    """
    n = D.shape[0]
    Bb = B.T.reshape(n, 3, B.shape[0])                    # B_a^T blocks (n, 3, c)
    rho = float(np.trace(D.sum(axis=0))) / max(float(np.sum(B * B)), 1e-300)
    Da = D + rho * np.einsum("aic,ajc->aij", Bb, Bb)
    Ua = np.concatenate([U, rho * Bb], axis=2)
    Va = np.concatenate([V, Bb], axis=2)
    return bordered_logdet(semiseparable_ldl(Da, Ua, Va), B)
