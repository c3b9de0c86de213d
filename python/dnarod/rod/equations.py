"""The 13th-order quaternion form of the static Kirchhoff rod equations (docs/rod_equations.md).

State vector (dimensionless, see :class:`Scales`), 13 components per node::

    y = (r (3), q (4), N (3), M (3))

with the centreline ``r``, the quaternion ``q = (w, x, y, z)`` of the director frame (body -> lab), and the
internal force ``N`` and moment ``M``, both in *lab* components. With ``d_i = R(q) e_i`` and the
constitutive law ``u = B^{-1} R^T M + u0`` (body strains u = (K1, K2, Omega)):

    r' = d3
    q' = 1/2 q (0, u) + c (1 - |q|^2) q
    N' = -f                     (f: external force per length, lab frame)
    M' = -d3 x N

``R(q)`` is evaluated with the quadratic form divided by ``|q|^2``, so the frame is orthonormal and
``q / |q|`` follows the exact kinematics even when ``|q|`` drifts; the ``c`` term makes ``|q| = 1`` an
attracting invariant (``(|q|^2)' = 2 c (1 - |q|^2) |q|^2``). Functions here are pure kernels: vectorised over
the trailing axis, complex-safe (the Jacobian is taken by the complex step, exact to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Scales", "NSTATE", "rhs_local", "jacobian_local", "R_SLICE", "Q_SLICE", "N_SLICE", "M_SLICE"]

NSTATE = 13
R_SLICE = slice(0, 3)
Q_SLICE = slice(3, 7)
N_SLICE = slice(7, 10)
M_SLICE = slice(10, 13)
QUAT_STABILISATION = 1.0
"""Coefficient c of the norm-restoring term (dimensionless: per rod length)."""


@dataclass(frozen=True)
class Scales:
    """Units of the dimensionless problem: length L (nm) and bending rigidity A (pN nm^2).

    ``s = L s~``, ``r = L r~``, ``N = A / L^2 N~`` (pN), ``M = A / L M~`` (pN nm), ``f = A / L^3 f~`` (pN/nm),
    strains ``u = u~ / L``, energies ``A / L``.
    """

    length_nm: float
    rigidity_pN_nm2: float

    @property
    def force_pN(self) -> float:
        return self.rigidity_pN_nm2 / self.length_nm**2

    @property
    def moment_pN_nm(self) -> float:
        return self.rigidity_pN_nm2 / self.length_nm

    @property
    def energy_pN_nm(self) -> float:
        return self.rigidity_pN_nm2 / self.length_nm

    @property
    def load_pN_per_nm(self) -> float:
        return self.rigidity_pN_nm2 / self.length_nm**3

    def to_scaled(self, Y: NDArray) -> NDArray:
        """Physical state (13, M) (nm, -, pN, pN nm) -> dimensionless."""
        Z = np.array(Y, dtype=float)
        Z[R_SLICE] /= self.length_nm
        Z[N_SLICE] /= self.force_pN
        Z[M_SLICE] /= self.moment_pN_nm
        return Z

    def to_physical(self, Z: NDArray) -> NDArray:
        Y = np.array(Z, dtype=float)
        Y[R_SLICE] *= self.length_nm
        Y[N_SLICE] *= self.force_pN
        Y[M_SLICE] *= self.moment_pN_nm
        return Y


def directors(q: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """d1, d2, d3 (each (3, ...)) of quaternion components q (4, ...), normalised by |q|^2."""
    R = frame_matrix(q)
    return R[:, 0], R[:, 1], R[:, 2]


def frame_matrix(q: NDArray) -> NDArray:
    """R (3, 3, ...) with columns d1, d2, d3 (lab) of quaternion components q (4, ...), divided by |q|^2."""
    w, x, y, z = q
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    R = np.empty((3, 3) + q.shape[1:], dtype=q.dtype if np.iscomplexobj(q) else float)
    R[0, 0] = ww + xx - yy - zz
    R[1, 1] = ww - xx + yy - zz
    R[2, 2] = ww - xx - yy + zz
    R[0, 1] = 2 * (xy - wz)
    R[1, 0] = 2 * (xy + wz)
    R[0, 2] = 2 * (xz + wy)
    R[2, 0] = 2 * (xz - wy)
    R[1, 2] = 2 * (yz - wx)
    R[2, 1] = 2 * (yz + wx)
    R /= ww + xx + yy + zz
    return R


def body_strains(Y: NDArray, B: NDArray, u0: NDArray) -> NDArray:
    """Body strains u = (K1, K2, Omega) (3, ...) from the state via the constitutive law."""
    d1, d2, d3 = directors(Y[Q_SLICE])
    M = Y[M_SLICE]
    return np.stack([
        (d1[0] * M[0] + d1[1] * M[1] + d1[2] * M[2]) / B[0] + u0[0],
        (d2[0] * M[0] + d2[1] * M[1] + d2[2] * M[2]) / B[1] + u0[1],
        (d3[0] * M[0] + d3[1] * M[1] + d3[2] * M[2]) / B[2] + u0[2],
    ])


def rhs_local(Y: NDArray, B: NDArray, u0: NDArray) -> NDArray:
    """Right-hand side without the external load.

    Parameters
    ----------
    Y : ndarray, shape (13, ...)
        Dimensionless states (real or complex).
    B : ndarray, shape (3, ...)
        Dimensionless rigidities (A1, A2, C) / A_scale, broadcastable against Y[0].
    u0 : ndarray, shape (3, ...)
        Dimensionless intrinsic strains L (kappa1_0, kappa2_0, omega_0).

    Returns
    -------
    ndarray, shape (13, ...)
        dY/ds~ (the load term -f is added to the N rows by the caller).
    """
    q = Y[Q_SLICE]
    w, x, y, z = q
    R = frame_matrix(q)
    M = Y[M_SLICE]
    N = Y[N_SLICE]
    # body moment R^T M, then the constitutive law
    Mb = R[0] * M[0] + R[1] * M[1] + R[2] * M[2]
    u1, u2, u3 = Mb / B + u0
    d3 = R[:, 2]
    stab = QUAT_STABILISATION * (1.0 - (w * w + x * x + y * y + z * z))
    out = np.empty(Y.shape, dtype=np.result_type(Y, B, float))
    out[0:3] = d3
    out[3] = 0.5 * (-x * u1 - y * u2 - z * u3) + stab * w
    out[4] = 0.5 * (w * u1 + y * u3 - z * u2) + stab * x
    out[5] = 0.5 * (w * u2 - x * u3 + z * u1) + stab * y
    out[6] = 0.5 * (w * u3 + x * u2 - y * u1) + stab * z
    out[7:10] = 0.0
    out[10] = N[1] * d3[2] - N[2] * d3[1]
    out[11] = N[2] * d3[0] - N[0] * d3[2]
    out[12] = N[0] * d3[1] - N[1] * d3[0]
    return out


_CSTEP = 1e-30


def jacobian_local(Y: NDArray, B: NDArray, u0: NDArray) -> NDArray:
    """Jacobian d rhs_local / dY, shape (M, 13, 13).

    The quaternion columns are taken by the complex step (exact to rounding; the four perturbations in one
    vectorised call); the force and moment enter linearly and their columns are written out:
    d(M')/dN = -[d3]x and d(q')/dM = 1/2 Q(q) diag(1/B) R^T with ``q (0, u) = Q(q) u``.
    """
    Y = np.asarray(Y, dtype=float)
    n, m = Y.shape
    J = np.zeros((m, n, n))
    Yc = np.repeat(Y[:, None, :], 4, axis=1).astype(complex)
    Yc[3 + np.arange(4), np.arange(4), :] += 1j * _CSTEP
    F = rhs_local(Yc, B[:, None, :], u0[:, None, :])
    J[:, :, 3:7] = np.transpose(F.imag / _CSTEP, (2, 0, 1))
    d1, d2, d3 = directors(Y[Q_SLICE])
    # d(M')/dN = -[d3]x
    J[:, 10, 8], J[:, 10, 9] = d3[2], -d3[1]
    J[:, 11, 7], J[:, 11, 9] = -d3[2], d3[0]
    J[:, 12, 7], J[:, 12, 8] = d3[1], -d3[0]
    w, x, y, z = Y[Q_SLICE]
    Q = np.stack([np.stack([-x, -y, -z]), np.stack([w, -z, y]), np.stack([z, w, -x]), np.stack([-y, x, w])])
    Rt = np.stack([d1 / B[0], d2 / B[1], d3 / B[2]])          # (3 strain, 3 lab, M): du/dM
    J[:, 3:7, 10:13] = 0.5 * np.einsum("kam,abm->mkb", Q, Rt)
    return J


def jacobian_local_complex_step(Y: NDArray, B: NDArray, u0: NDArray) -> NDArray:
    """Reference Jacobian with all 13 columns by the complex step (tests compare the two)."""
    Y = np.asarray(Y, dtype=float)
    n, m = Y.shape
    Yc = np.repeat(Y[:, None, :], n, axis=1).astype(complex)
    Yc[np.arange(n), np.arange(n), :] += 1j * _CSTEP
    F = rhs_local(Yc, B[:, None, :], u0[:, None, :])
    return np.ascontiguousarray(np.transpose(F.imag / _CSTEP, (2, 0, 1)))


def lab_rotation_matrix(q: NDArray) -> NDArray:
    """Matrices P (M, 3, 4) with delta-theta_lab = P delta-q = 2 vec(delta-q conj(q)) / |q|^2."""
    w, x, y, z = q
    n2 = w * w + x * x + y * y + z * z
    # vec(dq conj(q)) = -dw v + w dv + v x dv, written as a linear map on (dw, dx, dy, dz)
    P = np.zeros((q.shape[1], 3, 4))
    P[:, 0] = np.stack([-x, w, -z, y], axis=1)
    P[:, 1] = np.stack([-y, z, w, -x], axis=1)
    P[:, 2] = np.stack([-z, -y, x, w], axis=1)
    return 2.0 * P / n2[:, None, None]
