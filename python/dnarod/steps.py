"""Base-pair step geometry: the rigid-body transform of the six step parameters and frames built from them.

The 3DNA CEHS construction (Olson et al. 2001; Lu & Olson 2003) in the rebuild direction: a step's shift, slide,
rise (Angstrom) and tilt, roll, twist (deg) give the rotation and translation of pair i+1 relative to pair i
(:func:`step_transform`), and a list of steps gives the frames of a whole duplex
(:func:`frames_from_step_parameters`). The analysis direction (step parameters of observed frames) and the frame
conventions are in :mod:`dnarod.structure.frames`. These are pure array kernels below both
:mod:`dnarod.sequence` (intrinsic shapes of sequences) and :mod:`dnarod.structure` (atomic models).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rotation_matrix", "step_transform", "frames_from_step_parameters", "rotation_vector"]


def rotation_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about the unit vector ``axis`` (right-handed), as a 3x3 matrix."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n == 0.0:
        return np.eye(3)
    x, y, z = a / n
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    C = 1.0 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


def _rz(a: float) -> np.ndarray:
    return rotation_matrix(np.array([0.0, 0.0, 1.0]), a)


def _ry(a: float) -> np.ndarray:
    return rotation_matrix(np.array([0.0, 1.0, 0.0]), a)


def step_transform(params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local transform of one step: frame i+1 and the mid-step frame expressed in frame i.

    The inverse of :func:`middle_frame`: with Gamma = sqrt(roll^2 + tilt^2) and phase phi = atan2(tilt, roll),
    frame i+1 = Rz(twist/2 - phi) Ry(Gamma) Rz(twist/2 + phi), mid-step = Rz(twist/2 - phi) Ry(Gamma/2) Rz(phi),
    and the origin moves by mid-step @ (shift, slide, rise).

    Parameters
    ----------
    params : (6,) array
        shift, slide, rise (Angstrom), tilt, roll, twist (deg).

    Returns
    -------
    T : (3, 3) array
        Rotation of frame i+1 relative to frame i.
    Tm : (3, 3) array
        Mid-step frame relative to frame i.
    d : (3,) array
        Origin displacement in frame-i coordinates, Angstrom.
    """
    shift, slide, rise, tilt, roll, twist = (float(x) for x in params)
    tilt, roll, twist = math.radians(tilt), math.radians(roll), math.radians(twist)
    gamma = math.hypot(roll, tilt)
    phi = math.atan2(tilt, roll) if gamma > 0 else 0.0
    T = _rz(0.5 * twist - phi) @ _ry(gamma) @ _rz(0.5 * twist + phi)
    Tm = _rz(0.5 * twist - phi) @ _ry(0.5 * gamma) @ _rz(phi)
    return T, Tm, Tm @ np.array([shift, slide, rise])


def frames_from_step_parameters(params: np.ndarray, R0: np.ndarray | None = None, o0: np.ndarray | None = None
                                ) -> tuple[np.ndarray, np.ndarray]:
    """Base-pair frames from step parameters (the 3DNA 'rebuild' direction).

    Parameters
    ----------
    params : (N-1, 6) array
        shift, slide, rise (Angstrom), tilt, roll, twist (deg).
    R0 : (3, 3) array, optional
        Frame of the first base pair (identity by default).
    o0 : (3,) array, optional
        Origin of the first base pair, Angstrom (zero by default).

    Returns
    -------
    R : (N, 3, 3) array
    o : (N, 3) array, Angstrom
    """
    p = np.atleast_2d(np.asarray(params, float))
    if p.shape[-1] != 6:
        raise ValueError(f"params must have shape (n_steps, 6), got {p.shape}")
    n = len(p) + 1
    R = np.zeros((n, 3, 3))
    o = np.zeros((n, 3))
    R[0] = np.eye(3) if R0 is None else np.asarray(R0, float)
    o[0] = np.zeros(3) if o0 is None else np.asarray(o0, float)
    for i, row in enumerate(p):
        T, _, d = step_transform(row)
        R[i + 1] = R[i] @ T
        o[i + 1] = o[i] + R[i] @ d
    return R, o



def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of the rotation ``R`` (the matrix logarithm as a vector); angle in [0, pi]."""
    R = np.asarray(R, float)
    c = float(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
    ang = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if ang < 1e-8:
        return 0.5 * v
    if math.pi - ang < 1e-6:
        # near pi the antisymmetric part vanishes; take the axis from the symmetric part
        M = 0.5 * (R + np.eye(3))
        axis = M[:, int(np.argmax(np.diag(M)))]
        return ang * axis / np.linalg.norm(axis)
    return ang / (2.0 * math.sin(ang)) * v
