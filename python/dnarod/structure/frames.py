"""Base and base-pair reference frames, the six step parameters, and the inverse (frames from parameters).

Conventions (Olson et al. 2001, J Mol Biol 313:229; Lu & Olson 2003, Nucleic Acids Res 31:5108)
------------------------------------------------------------------------------------------------
* A frame is a rotation matrix ``R`` whose **columns** are the axes x, y, z in lab coordinates, plus an origin
  ``o`` (Angstrom). A point with frame coordinates ``p`` sits at ``o + R @ p``.
* Base frame: least-squares superposition of the standard base (ring atoms) on the observed base.
* Base-pair frame: the strand-II base frame is turned 180 deg about its x axis (y, z negated), then the pair frame
  is the *middle frame* of the strand-I frame and that flipped frame; its origin is the mean of the two base
  origins. z runs along strand I 5'->3', y points towards the strand-I backbone, x towards the major groove.
* Step parameters (shift, slide, rise in Angstrom; tilt, roll, twist in degrees) between frames i and i+1 follow the
  CEHS construction: the hinge ``h = z_i x z_{i+1}``, the bend ``Gamma = angle(z_i, z_{i+1})``; rotating frame i
  by +Gamma/2 and frame i+1 by -Gamma/2 about h makes their z axes coincide (z_m); twist is the angle from y_i' to
  y_{i+1}' about z_m; the mid-step frame is frame i' turned by twist/2 about z_m; roll = Gamma (h . y_m),
  tilt = Gamma (h . x_m); the translations are the components of ``o_{i+1} - o_i`` along the mid-step axes, and
  the mid-step origin is ``(o_i + o_{i+1}) / 2``.
* The inverse direction (frames from step parameters) is :mod:`dnarod.steps`, below both this package and
  :mod:`dnarod.sequence`.
* Roll is a rotation about the base-pair y axis and tilt about the x axis: a rod whose directors are
  (d1, d2, d3) = (x, y, z) bends by tilt about d1 (curvature kappa1) and by roll about d2 (kappa2).

All functions are pure array kernels: they neither read files nor print.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from dnarod.steps import rotation_matrix

STEP_PARAMETER_NAMES = ("shift", "slide", "rise", "tilt", "roll", "twist")
"""Order of the six step parameters in every (.., 6) array: Angstrom, Angstrom, Angstrom, deg, deg, deg."""

RING_ATOMS = {
    "purine": ("C4", "N3", "C2", "N1", "C6", "C5", "N7", "C8", "N9"),
    "pyrimidine": ("C4", "N3", "C2", "N1", "C6", "C5"),
}
"""Atoms fitted to get a base frame: the base ring atoms, as in 3DNA's analysis."""

FLIP = np.diag([1.0, -1.0, -1.0])
"""Rotation by 180 deg about x: turns a strand-II base frame into the strand-I sense."""


def ring_atoms(base: str) -> tuple[str, ...]:
    """Names of the ring atoms of base 'A', 'G' (purines) or 'C', 'T' (pyrimidines)."""
    return RING_ATOMS["purine" if base in ("A", "G") else "pyrimidine"]


def fit_frame(standard_xyz: np.ndarray, observed_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares superposition of standard coordinates on observed ones (Kabsch / quaternion-equivalent).

    Parameters
    ----------
    standard_xyz, observed_xyz : (n, 3) arrays, Angstrom
        Matching atoms (n >= 3) in the standard frame and in the structure.

    Returns
    -------
    R : (3, 3) array
        Rotation whose columns are the fitted frame axes in lab coordinates.
    origin : (3,) array
        Position of the standard frame origin in the structure (Angstrom).
    rms : float
        Root-mean-square deviation of the fit (Angstrom).
    """
    S = np.asarray(standard_xyz, dtype=float)
    E = np.asarray(observed_xyz, dtype=float)
    cs, ce = S.mean(axis=0), E.mean(axis=0)
    H = (S - cs).T @ (E - ce)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    origin = ce - R @ cs
    rms = float(np.sqrt(np.mean(np.sum((S @ R.T + origin - E) ** 2, axis=1))))
    return R, origin, rms


def base_frame(standard: Mapping[str, np.ndarray], atoms: Mapping[str, np.ndarray],
               names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, float]:
    """Frame of one base: fit the standard base atoms ``names`` onto the observed ``atoms``.

    Parameters
    ----------
    standard : mapping atom name -> (3,) Angstrom
        Standard base in its reference frame.
    atoms : mapping atom name -> (3,) Angstrom
        Observed atoms of the nucleotide.
    names : tuple of str
        Atom names to fit; those missing from ``atoms`` are skipped (at least 3 must remain).

    Returns
    -------
    (R, origin, rms) as :func:`fit_frame`.
    """
    common = [n for n in names if n in atoms and n in standard]
    if len(common) < 3:
        raise ValueError(f"base has only {len(common)} of the ring atoms {names}; need at least 3 to fit a frame")
    return fit_frame(np.array([standard[n] for n in common]), np.array([atoms[n] for n in common]))


def middle_frame(R1: np.ndarray, o1: np.ndarray, R2: np.ndarray, o2: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CEHS step parameters and mid-step frame between frame 1 (lower) and frame 2 (upper).

    Parameters
    ----------
    R1, R2 : (3, 3) arrays
        Frames (columns = axes).
    o1, o2 : (3,) arrays
        Origins, Angstrom.

    Returns
    -------
    params : (6,) array
        shift, slide, rise (Angstrom), tilt, roll, twist (degrees).
    Rm : (3, 3) array
        Mid-step frame.
    om : (3,) array
        Mid-step origin, Angstrom.
    """
    z1, z2 = R1[:, 2], R2[:, 2]
    cos_g = float(np.clip(z1 @ z2, -1.0, 1.0))
    gamma = math.acos(cos_g)
    hinge = np.cross(z1, z2)
    hn = np.linalg.norm(hinge)
    if hn < 1e-12:
        # z axes parallel: no bend, the hinge is arbitrary and drops out (Gamma = 0)
        hinge = R1[:, 0].copy()
        gamma = 0.0
    else:
        hinge = hinge / hn
    R1p = rotation_matrix(hinge, +0.5 * gamma) @ R1
    R2p = rotation_matrix(hinge, -0.5 * gamma) @ R2
    zm = R1p[:, 2]
    y1, y2 = R1p[:, 1], R2p[:, 1]
    twist = math.atan2(float(np.cross(y1, y2) @ zm), float(y1 @ y2))
    Rm = rotation_matrix(zm, 0.5 * twist) @ R1p
    xm, ym = Rm[:, 0], Rm[:, 1]
    roll = gamma * float(hinge @ ym)
    tilt = gamma * float(hinge @ xm)
    dor = np.asarray(o2, float) - np.asarray(o1, float)
    params = np.array([dor @ xm, dor @ ym, dor @ zm, math.degrees(tilt), math.degrees(roll), math.degrees(twist)])
    return params, Rm, 0.5 * (np.asarray(o1, float) + np.asarray(o2, float))


def pair_frame(R_strand1: np.ndarray, o_strand1: np.ndarray, R_strand2: np.ndarray, o_strand2: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Base-pair frame from the base frames of strand I and strand II (Olson et al. 2001).

    Returns
    -------
    R : (3, 3) array
        Pair frame (z along strand I 5'->3').
    origin : (3,) array
        Mean of the two base origins, Angstrom.
    """
    _, Rm, om = middle_frame(R_strand2 @ FLIP, o_strand2, R_strand1, o_strand1)
    return Rm, om


def step_parameters(R: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step parameters along a sequence of base-pair frames.

    Parameters
    ----------
    R : (N, 3, 3) array
        Base-pair frames in 5'->3' order of strand I.
    o : (N, 3) array
        Base-pair origins, Angstrom.

    Returns
    -------
    params : (N-1, 6) array
        shift, slide, rise (Angstrom), tilt, roll, twist (deg) of each step.
    Rm : (N-1, 3, 3) array
        Mid-step frames.
    om : (N-1, 3) array
        Mid-step origins (Angstrom).
    """
    R = np.asarray(R, float)
    o = np.asarray(o, float)
    n = len(R)
    params = np.zeros((max(n - 1, 0), 6))
    Rm = np.zeros((max(n - 1, 0), 3, 3))
    om = np.zeros((max(n - 1, 0), 3))
    for i in range(n - 1):
        params[i], Rm[i], om[i] = middle_frame(R[i], o[i], R[i + 1], o[i + 1])
    return params, Rm, om


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of the rotation taking lab axes to the columns of ``R``."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (deg) of the rotation taking frame ``Ra`` to frame ``Rb``."""
    M = np.asarray(Ra, float).T @ np.asarray(Rb, float)
    # atan2 of sine and cosine stays accurate for small angles and for slightly non-orthogonal (rounded) input
    sin = 0.5 * math.hypot(M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1])
    return math.degrees(math.atan2(sin, 0.5 * (np.trace(M) - 1.0)))
