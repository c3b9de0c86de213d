"""Rotation-vector calculus on SO(3), vectorised over leading axes.

A rotation vector theta (rad) stands for R = exp(hat(theta)) (Rodrigues); quaternions are stored
component-first (w, x, y, z) so that products vectorise over the trailing axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

_SMALL = 1e-2  # below this angle the closed forms lose digits; use Taylor series instead


def hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Skew matrices (..., 3, 3) with hat(v) w = v x w."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _coefficients(t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3 with series at small t."""
    small = t < _SMALL
    ts = np.where(small, 1.0, t)
    t2 = t * t
    a = np.where(small, 1 - t2 / 6 + t2 * t2 / 120, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - np.cos(ts)) / ts**2)
    c = np.where(small, 1 / 6 - t2 / 120 + t2 * t2 / 5040, (ts - np.sin(ts)) / ts**3)
    return a, b, c


def expm(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """R = exp(hat(theta)) for rotation vectors (..., 3) -> (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    t = np.linalg.norm(theta, axis=-1)
    a, b, _ = _coefficients(t)
    K = hat(theta)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def right_jacobian(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """J_r(theta) with d exp(theta) = exp(theta) hat(J_r(theta) d theta)  (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    t = np.linalg.norm(theta, axis=-1)
    _, b, c = _coefficients(t)
    K = hat(theta)
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)


def rotation_angle(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle in [0, pi] of rotation matrices (..., 3, 3)."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))


def quat_mul(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton product p q of quaternions (4, ...) stored component-first (w, x, y, z)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw])


def quat_to_matrix(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of unit quaternions (4, ...)."""
    w, x, y, z = q
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)
