"""Rotations, frames and the topology of space curves: quaternions, slerp, twist, writhe and link.

Conventions
-----------
* A quaternion is an array ``(..., 4)`` in the order ``(w, x, y, z)``; ``w`` is the scalar part.
* A unit quaternion ``q`` describes the director frame of the rod: ``d_i = R(q) e_i``, so the columns of
  the rotation matrix ``R(q)`` are ``d1, d2, d3`` expressed in the lab frame (body -> lab).
* ``q`` and ``-q`` give the same frame. Functions that compare frames are sign-invariant.
* Lengths are in nm, angles in rad, twist/writhe/link in turns (1 turn = 2 pi rad).

Writhe is the Gauss double integral, evaluated exactly for the polygon through the given points with the
solid-angle formula of Klenin & Langowski (Biopolymers 54, 307, 2000). An open curve is closed by the
straight chord from its last point back to its first (documented in docs/rod_equations.md); for a closed
ring no segment is added.

The polygon writhe of a smooth *closed* curve sampled uniformly converges as O(h^2). With the chord closure
the closed curve has two corners (where the chord meets the rod ends), and near a corner the Gauss integrand
of (chord, curve) falls off only as 1/rho: the first polygon segment next to the chord, which carries no
writhe, misses O(h) of it, so uniform sampling converges at *first* order (measured: successive differences
halve with h). :func:`writhe_of_curve_turns` therefore samples an open curve on Chebyshev-Lobatto nodes
(spacing O(h^2) at the ends, O(h) inside), which restores O(h^2), and Richardson-extrapolates n and 2n points
with the factor of second order (docs/sterics.md, measured orders in tests/test_sterics_topology.py).

The linking number of an open, clamped rod needs a closure of its *frame* as well: :func:`chord_closure_twist_turns`
carries d1 from the end s = L around the corner onto the chord by the minimal rotation, along the chord,
around the second corner onto the tangent at s = 0, and adds the uniform twist along the chord that makes the
carried d1 meet d1(0) (angle in (-pi, pi]). The closed ribbon then has the integer linking number
Tw + Wr + Tw_closure (Calugareanu-White; the minimal rotation at a corner is the parallel transport of a
vanishing planar fillet, which adds neither twist nor writhe).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "quat_mul",
    "quat_conj",
    "quat_normalize",
    "quat_to_matrix",
    "quat_from_matrix",
    "quat_from_axis_angle",
    "quat_exp",
    "quat_log",
    "quat_rotate",
    "quat_distance",
    "slerp",
    "frames_from_quaternions",
    "twist_turns",
    "writhe_turns",
    "writhe_of_curve_turns",
    "graded_nodes",
    "minimal_rotation",
    "chord_closure_twist_turns",
    "linking_number",
]

Array = NDArray[np.float64]


def quat_mul(p: ArrayLike, q: ArrayLike) -> Array:
    """Hamilton product ``p q`` of quaternions ``(..., 4)`` (broadcasting)."""
    p = np.asarray(p)
    q = np.asarray(q)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conj(q: ArrayLike) -> Array:
    """Conjugate ``(w, -x, -y, -z)``."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_normalize(q: ArrayLike) -> Array:
    """Return ``q / |q|``; raises ``ValueError`` for a zero quaternion."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def quat_to_matrix(q: ArrayLike) -> NDArray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)``; columns are d1, d2, d3.

    The quaternion need not be normalised: the quadratic form is divided by ``|q|^2``, so the result is
    always orthogonal. Complex input is allowed (used for complex-step derivatives).
    """
    q = np.asarray(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    n2 = w * w + x * x + y * y + z * z
    R = np.empty(q.shape[:-1] + (3, 3), dtype=np.result_type(q, float))
    R[..., 0, 0] = w * w + x * x - y * y - z * z
    R[..., 1, 1] = w * w - x * x + y * y - z * z
    R[..., 2, 2] = w * w - x * x - y * y + z * z
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 1] = 2 * (y * z + w * x)
    return R / n2[..., None, None]


def quat_from_matrix(R: ArrayLike) -> Array:
    """Unit quaternion(s) ``(..., 4)`` with ``w >= 0`` of rotation matrices ``(..., 3, 3)``.

    Uses the largest of the four diagonal combinations (Shepperd's method) for numerical stability.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {R.shape}")
    shp = R.shape[:-2]
    Rf = R.reshape(-1, 3, 3)
    out = np.empty((Rf.shape[0], 4))
    tr = np.trace(Rf, axis1=1, axis2=2)
    diag = np.stack([tr, Rf[:, 0, 0], Rf[:, 1, 1], Rf[:, 2, 2]], axis=1)
    k = np.argmax(diag, axis=1)
    for n in range(Rf.shape[0]):
        m = Rf[n]
        if k[n] == 0:
            t = np.sqrt(1.0 + tr[n]) * 2
            out[n] = [0.25 * t, (m[2, 1] - m[1, 2]) / t, (m[0, 2] - m[2, 0]) / t, (m[1, 0] - m[0, 1]) / t]
        elif k[n] == 1:
            t = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            out[n] = [(m[2, 1] - m[1, 2]) / t, 0.25 * t, (m[0, 1] + m[1, 0]) / t, (m[0, 2] + m[2, 0]) / t]
        elif k[n] == 2:
            t = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            out[n] = [(m[0, 2] - m[2, 0]) / t, (m[0, 1] + m[1, 0]) / t, 0.25 * t, (m[1, 2] + m[2, 1]) / t]
        else:
            t = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            out[n] = [(m[1, 0] - m[0, 1]) / t, (m[0, 2] + m[2, 0]) / t, (m[1, 2] + m[2, 1]) / t, 0.25 * t]
    out *= np.where(out[:, :1] < 0, -1.0, 1.0)
    out = quat_normalize(out)
    return out.reshape(shp + (4,))


def quat_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Quaternion of the rotation by ``angle`` (rad) about ``axis`` (normalised here)."""
    axis = np.asarray(axis, dtype=float)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("rotation axis must be non-zero")
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis / n], axis=-1)


def quat_exp(rotvec: ArrayLike) -> Array:
    """Unit quaternion ``exp(rotvec / 2)`` of the rotation vector ``rotvec`` (..., 3) (angle = norm)."""
    v = np.asarray(rotvec, dtype=float)
    th = np.linalg.norm(v, axis=-1, keepdims=True)
    # sin(th/2)/th -> 1/2 as th -> 0
    sinc = np.where(th > 1e-12, np.sin(0.5 * th) / np.where(th > 1e-12, th, 1.0), 0.5 - th**2 / 48.0)
    return np.concatenate([np.cos(0.5 * th), sinc * v], axis=-1)


def quat_log(q: ArrayLike) -> Array:
    """Rotation vector (..., 3) of unit quaternion(s), angle in [0, pi] (sign of ``q`` ignored)."""
    q = quat_normalize(q)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(s, q[..., :1])
    fac = np.where(s > 1e-15, ang / np.where(s > 1e-15, s, 1.0), 2.0)
    return fac * v


def quat_rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vector(s) ``v`` (..., 3) from body to lab by quaternion(s) ``q``: ``R(q) v``."""
    R = quat_to_matrix(q)
    return np.einsum("...ij,...j->...i", R, np.asarray(v, dtype=float))


def quat_distance(p: ArrayLike, q: ArrayLike) -> Array:
    """Rotation angle (rad, in [0, pi]) between the frames of ``p`` and ``q`` (sign-invariant)."""
    d = np.abs(np.sum(quat_normalize(p) * quat_normalize(q), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> Array:
    """Spherical linear interpolation between unit quaternions along the shorter arc.

    Parameters
    ----------
    q0, q1 : array_like, shape (4,)
        End quaternions; ``q1`` is replaced by ``-q1`` if that is closer to ``q0`` (same frame).
    t : array_like
        Interpolation parameter(s); 0 gives ``q0``, 1 gives the frame of ``q1``.

    Returns
    -------
    ndarray, shape t.shape + (4,)
        Rotation about a fixed axis at constant angular rate.
    """
    q0 = quat_normalize(q0)
    q1 = quat_normalize(q1)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    rel = quat_mul(quat_conj(q0), q1)
    v = quat_log(rel)
    t = np.asarray(t, dtype=float)
    return quat_mul(q0, quat_exp(t[..., None] * v))


def frames_from_quaternions(q: ArrayLike) -> tuple[Array, Array, Array]:
    """Director vectors ``d1, d2, d3`` (each (..., 3), lab frame) of quaternions ``(..., 4)``."""
    R = quat_to_matrix(np.asarray(q, dtype=float))
    return R[..., :, 0], R[..., :, 1], R[..., :, 2]


def twist_turns(s: ArrayLike, omega: ArrayLike) -> float:
    """Total twist ``Tw = (1 / 2 pi) int omega ds`` (turns) by the trapezoidal rule.

    Parameters
    ----------
    s : array_like, shape (M,)
        Arclength nodes (nm), increasing.
    omega : array_like, shape (M,)
        Twist density (rad/nm) at the nodes (the total twist ``Omega = d2' . d1``-rate, for topology).
    """
    s = np.asarray(s, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if s.shape != omega.shape or s.ndim != 1:
        raise ValueError(f"s and omega must be 1-D of equal length, got {s.shape} and {omega.shape}")
    return float(np.trapezoid(omega, s) / (2 * np.pi))


def _solid_angles(a0: Array, a1: Array, b0: Array, b1: Array) -> Array:
    """Signed Gauss-integral contribution Omega/(4 pi) of segment pairs (a0->a1) x (b0->b1)."""
    r13 = b0 - a0
    r14 = b1 - a0
    r23 = b0 - a1
    r24 = b1 - a1

    def unit_cross(u: Array, v: Array) -> Array:
        c = np.cross(u, v)
        n = np.linalg.norm(c, axis=-1, keepdims=True)
        return np.where(n > 1e-300, c / np.where(n > 1e-300, n, 1.0), 0.0)

    n1 = unit_cross(r13, r14)
    n2 = unit_cross(r14, r24)
    n3 = unit_cross(r24, r23)
    n4 = unit_cross(r23, r13)

    def asin_dot(u: Array, v: Array) -> Array:
        return np.arcsin(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0))

    om = asin_dot(n1, n2) + asin_dot(n2, n3) + asin_dot(n3, n4) + asin_dot(n4, n1)
    sgn = np.sign(np.sum(np.cross(b1 - b0, a1 - a0) * r13, axis=-1))
    return om * sgn / (4 * np.pi)


def _polygon(r: ArrayLike, closed: bool) -> Array:
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 3:
        raise ValueError(f"curve must be an (M, 3) array with M >= 3, got shape {r.shape}")
    if closed:
        # a closed ring may repeat its first point at the end; drop the duplicate
        if np.allclose(r[0], r[-1], atol=1e-12 * (1 + np.abs(r).max())):
            r = r[:-1]
    return np.vstack([r, r[:1]])  # the chord closure for an open curve is this added segment


def writhe_turns(r: ArrayLike, closed: bool = False, chunk: int = 256) -> float:
    """Writhe of a space curve by the Gauss double integral, exact for the polygon through ``r``.

    Parameters
    ----------
    r : array_like, shape (M, 3)
        Points of the centreline (nm).
    closed : bool
        True for a closed ring (``r[-1]`` may repeat ``r[0]``). For an open rod (False) the polygon is
        closed by the straight chord from ``r[-1]`` to ``r[0]``: the writhe of an open rod depends on a
        closure and this is the one dnarod uses.
    chunk : int
        Rows of the segment-pair matrix evaluated at once (memory control).

    Returns
    -------
    float
        Writhe in turns (dimensionless).
    """
    P = _polygon(r, closed)
    a0, a1 = P[:-1], P[1:]
    n = len(a0)
    total = 0.0
    idx = np.arange(n)
    for start in range(0, n, chunk):
        i = idx[start : start + chunk]
        om = _solid_angles(a0[i, None], a1[i, None], a0[None], a1[None])
        # segments sharing a vertex (and a segment with itself) are coplanar: no contribution
        d = np.abs(i[:, None] - idx[None, :])
        d = np.minimum(d, n - d)
        om[d <= 1] = 0.0
        total += om.sum()
    return float(total)


def linking_number(r1: ArrayLike, r2: ArrayLike, chunk: int = 256) -> float:
    """Gauss linking number of two closed polygons (each (M, 3); closed implicitly).

    Used to check Calugareanu-White (``Lk = Tw + Wr``) with ``r2 = r1 + eps d1``.
    """
    P = _polygon(r1, True)
    Q = _polygon(r2, True)
    a0, a1 = P[:-1], P[1:]
    b0, b1 = Q[:-1], Q[1:]
    total = 0.0
    for start in range(0, len(a0), chunk):
        sl = slice(start, start + chunk)
        total += _solid_angles(a0[sl, None], a1[sl, None], b0[None], b1[None]).sum()
    return float(total)


def graded_nodes(n: int) -> Array:
    """Chebyshev-Lobatto nodes ``(1 - cos(pi k / (n - 1))) / 2`` on [0, 1]: end spacing O(1/n^2)."""
    if int(n) != n or n < 3:
        raise ValueError(f"n must be an integer >= 3, got {n!r}")
    return 0.5 * (1.0 - np.cos(np.pi * np.linspace(0.0, 1.0, int(n))))


def writhe_of_curve_turns(curve, closed: bool = False, points: int = 400) -> float:
    """Writhe (turns) of a smooth curve given as a function, converged at second order and extrapolated.

    Parameters
    ----------
    curve : callable
        ``curve(t) -> (k, 3)`` points (nm) for parameters ``t`` in [0, 1] (any regular parametrisation).
    closed : bool
        A closed ring (uniform sampling, no chord) or an open curve closed by its chord (Chebyshev-Lobatto
        sampling, see the module notes).
    points : int
        n: the polygon writhes at n and 2n points are combined as (4 W_2n - W_n) / 3.

    Returns
    -------
    float
        Writhe in turns; error O(n^-3) or better (measured 3e-7 turns at n = 400 on the lac loops).
    """
    if int(points) != points or points < 8:
        raise ValueError(f"points must be an integer >= 8, got {points!r}")
    w = []
    for k in (int(points), 2 * int(points)):
        # a ring: k distinct points (t = 1 repeats t = 0 only to the solver's tolerance, and the near-zero
        # segment it would leave makes its neighbours' solid angle ill-conditioned: errors of 1e-2 turns)
        t = np.linspace(0.0, 1.0, k, endpoint=False) if closed else graded_nodes(k)
        w.append(writhe_turns(np.asarray(curve(t), dtype=float), closed=closed))
    return float((4.0 * w[1] - w[0]) / 3.0)


def superpose(a: ArrayLike, b: ArrayLike) -> tuple[NDArray, NDArray]:
    """Least-squares rigid motion of point set ``a`` onto ``b`` (Kabsch): rotation R and translation t
    minimising sum |R a_i + t - b_i|^2 over proper rotations (det R = +1; a reflection is never returned).

    Parameters
    ----------
    a, b : array_like, shape (n, 3)
        Corresponding points (rows), any one length unit.

    Returns
    -------
    R : ndarray, shape (3, 3)
    t : ndarray, shape (3,)
        In the unit of the points.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


def minimal_rotation(a: ArrayLike, b: ArrayLike) -> Array:
    """The rotation matrix (3, 3) of least angle taking unit vector ``a`` to unit vector ``b``.

    Raises ``ValueError`` when ``a`` and ``b`` are antiparallel (a cusp: the axis is undefined).
    """
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        raise ValueError("minimal rotation between antiparallel vectors is undefined (a cusp in the closure)")
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def chord_closure_twist_turns(r_start: ArrayLike, q_start: ArrayLike, r_end: ArrayLike, q_end: ArrayLike) -> float:
    """Twist (turns) of the chord closure's frame from the end frame at s = L back to the frame at s = 0.

    d1(L) is carried onto the chord ``c = (r_start - r_end) / |.|`` by the minimal rotation d3(L) -> c, along
    the chord unchanged, and onto d3(0) by the minimal rotation c -> d3(0); the closure's twist is the angle
    phi in (-pi, pi] about d3(0) from the carried vector to d1(0), spread uniformly along the chord.
    Tw + Wr (chord closure) + this is the integer linking number of the closed ribbon (module notes).

    Parameters
    ----------
    r_start, q_start : position (nm) and frame quaternion at s = 0.
    r_end, q_end : the same at s = L.
    """
    Rs = quat_to_matrix(quat_normalize(q_start))
    Re = quat_to_matrix(quat_normalize(q_end))
    chord = np.asarray(r_start, dtype=float) - np.asarray(r_end, dtype=float)
    n = np.linalg.norm(chord)
    if n == 0:
        raise ValueError("the chord closure needs distinct end points (a ring is closed already)")
    c = chord / n
    u = minimal_rotation(c, Rs[:, 2]) @ (minimal_rotation(Re[:, 2], c) @ Re[:, 0])
    t0 = Rs[:, 2]
    phi = np.arctan2(np.dot(np.cross(u, Rs[:, 0]), t0), np.dot(u, Rs[:, 0]))
    return float(phi / (2 * np.pi))
