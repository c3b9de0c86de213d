"""Exact equilibrium expectations of the discrete rod with free ends (the references of the BD tests).

With free ends the N - 1 relative rotations ``exp(theta_j) = q_j^* q_{j+1}`` are independent under the
Boltzmann distribution on the product of Haar measures (the change of variables (q_0, .., q_{N-1}) ->
(q_0, exp(theta_0), ..) preserves Haar measure). In rotation-vector coordinates the Haar density is
``2 (1 - cos|theta|) / |theta|^2`` (= 1 - |theta|^2/12 + ...), so each joint has the density

    p(theta) ~ exp(-ds/(2 kT) sum_a K_a (theta_a/ds - kappa0_a)^2) 2 (1 - cos|theta|) / |theta|^2,  |theta| < pi,

and ``<(kappa_a - kappa0_a)^2> = kT / (K_a ds) (1 + O(kT ds / K))``. :func:`strain_mean_square` integrates
it exactly (tensor Gauss-Hermite quadrature about the Gaussian; the cut at |theta| = pi is many standard
deviations away for the stiffnesses of DNA at ds up to 10 bp, and is applied as an indicator).
"""

from __future__ import annotations

import math

import numpy as np

from dnarod.geometry import quat_exp, quat_mul, quat_normalize, quat_to_matrix
from dnarod.rodbd.model import RodModel, positions_from_frames

__all__ = ["haar_density", "strain_mean_square", "twist_variance_turns2", "leading_mean_square",
           "sample_joint_rotations", "equilibrium_states", "clamped_equilibrium_states"]


def haar_density(t: np.ndarray) -> np.ndarray:
    """Haar density of SO(3) in rotation-vector coordinates, 2 (1 - cos t) / t^2 (1 at t = 0)."""
    t = np.asarray(t, dtype=float)
    small = t < 1e-3
    ts = np.where(small, 1.0, t)
    return np.where(small, 1.0 - t**2 / 12.0, 2.0 * (1.0 - np.cos(ts)) / ts**2)


def leading_mean_square(model: RodModel) -> np.ndarray:
    """kT / (K_a ds) for (bend1, bend2, twist), nm^-2: the equipartition value without the Haar factor."""
    return model.kT / (model.stiffness * model.ds_nm)


def _joint_moments(model: RodModel, kappa0: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    ds = model.ds_nm
    sig = np.sqrt(model.kT * ds / model.stiffness)  # rad, per component of theta
    x, w = np.polynomial.hermite_e.hermegauss(order)
    X = np.stack(np.meshgrid(x, x, x, indexing="ij"), -1).reshape(-1, 3)
    W = (w[:, None, None] * w[None, :, None] * w[None, None, :]).reshape(-1)
    theta = kappa0 * ds + sig * X
    t = np.linalg.norm(theta, axis=1)
    wt = W * haar_density(t) * (t < math.pi)
    z = wt.sum()
    m2 = (wt[:, None] * (sig * X / ds) ** 2).sum(0) / z
    m4 = (wt[:, None] * (sig * X / ds) ** 4).sum(0) / z
    return m2, m4


def strain_mean_square(model: RodModel, order: int = 48) -> np.ndarray:
    """Exact ``<(kappa_a - kappa0_a)^2>`` per joint, array (N - 1, 3) in nm^-2 (bend1, bend2, twist)."""
    rows, inv = np.unique(model.kappa0, axis=0, return_inverse=True)
    vals = np.array([_joint_moments(model, r, order)[0] for r in rows])
    return vals[np.asarray(inv).reshape(-1)]


def strain_fourth_moment(model: RodModel, order: int = 48) -> np.ndarray:
    """Exact ``<(kappa_a - kappa0_a)^4>`` per joint (N - 1, 3), nm^-4 (gives the variance of the squares)."""
    rows, inv = np.unique(model.kappa0, axis=0, return_inverse=True)
    vals = np.array([_joint_moments(model, r, order)[1] for r in rows])
    return vals[np.asarray(inv).reshape(-1)]


def twist_variance_turns2(model: RodModel) -> tuple[float, float]:
    """Variance of the total twist ``Tw = sum_j theta_j3 / (2 pi)`` of a free rod (turns^2): (exact for the
    discrete measure, the continuum value L / (4 pi^2 l_tw) with l_tw = C / kT over the N - 1 joints)."""
    ds = model.ds_nm
    exact = float(strain_mean_square(model)[:, 2].sum() * ds**2 / (4 * math.pi**2))
    lead = (model.n_segments - 1) * ds / (4 * math.pi**2 * model.C_pN_nm2 / model.kT)
    return exact, lead


def sample_joint_rotations(model: RodModel, count: int, rng: np.random.Generator) -> np.ndarray:
    """Exact draws of the joint rotation vectors theta (count, N - 1, 3) of a free rod at equilibrium:
    Gaussian proposals about ``kappa0 ds`` accepted with probability ``haar_density(|theta|)`` (<= 1)."""
    ds = model.ds_nm
    sig = np.sqrt(model.kT * ds / model.stiffness)
    mean = model.kappa0 * ds
    out = np.empty((count, model.n_segments - 1, 3))
    todo = np.ones(out.shape[:2], dtype=bool)
    while todo.any():
        idx = np.nonzero(todo)
        th = mean[idx[1]] + sig * rng.normal(size=(len(idx[0]), 3))
        t = np.linalg.norm(th, axis=1)
        ok = (rng.random(len(t)) < haar_density(t)) & (t < math.pi)
        out[idx[0][ok], idx[1][ok]] = th[ok]
        todo[idx[0][ok], idx[1][ok]] = False
    return out


def equilibrium_states(model: RodModel, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` exact equilibrium states of the free rod: (positions (count, N + 1, 3), frames (count, N, 4)),
    a Haar-random first frame and exact joint rotations (:func:`sample_joint_rotations`); first node at 0."""
    rng = np.random.default_rng(seed)
    steps = quat_exp(sample_joint_rotations(model, count, rng))
    q = np.empty((count, model.n_segments, 4))
    q[:, 0] = quat_normalize(rng.normal(size=(count, 4)))  # uniform on S^3: Haar on SO(3)
    for j in range(model.n_segments - 1):
        q[:, j + 1] = quat_mul(q[:, j], steps[:, j])
    return positions_from_frames(model, q), q


def mean_joint_rotation(model: RodModel, joint: int = 0, order: int = 40) -> np.ndarray:
    """Exact ``M = <exp([theta_j]x)>`` (3 x 3, body frame of segment j) of one joint of the free rod."""
    ds = model.ds_nm
    sig = np.sqrt(model.kT * ds / model.stiffness)
    x, w = np.polynomial.hermite_e.hermegauss(order)
    X = np.stack(np.meshgrid(x, x, x, indexing="ij"), -1).reshape(-1, 3)
    W = (w[:, None, None] * w[None, :, None] * w[None, None, :]).reshape(-1)
    theta = model.kappa0[joint] * ds + sig * X
    t = np.linalg.norm(theta, axis=1)
    wt = W * haar_density(t) * (t < math.pi)
    wt /= wt.sum()
    R = quat_to_matrix(quat_exp(theta))
    return np.einsum("n,nab->ab", wt, R)


def tangent_correlation_exact(model: RodModel, kmax: int) -> np.ndarray:
    """Exact ``<d3_j . d3_{j+k}>`` for k = 0..kmax of a free rod with uniform intrinsic strains: the joints are
    independent, so it is ``(M^k)_{33}`` with M the mean joint rotation (:func:`mean_joint_rotation`)."""
    if not np.allclose(model.kappa0, model.kappa0[0]):
        raise ValueError("tangent_correlation_exact needs uniform intrinsic strains")
    M = mean_joint_rotation(model)
    out = np.empty(kmax + 1)
    P = np.eye(3)
    for k in range(kmax + 1):
        out[k] = P[2, 2]
        P = P @ M
    return out


def persistence_length_twisted_nm(model: RodModel) -> float:
    """Continuum tangent persistence length of an anisotropic rod with fast intrinsic twist,
    2 A1 A2 / ((A1 + A2) kT) (the harmonic mean of the two bending persistence lengths)."""
    a1, a2 = model.A1_pN_nm2, model.A2_pN_nm2
    return 2 * a1 * a2 / ((a1 + a2) * model.kT)


def clamped_equilibrium_states(model: RodModel, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` exact equilibrium states of a rod clamped at the start only (``model.clamp_start`` set, the
    other end free): the half joint (length ds/2, stiffness K) and the N - 1 joints are independent, each
    drawn from its Haar-weighted Gaussian; first node at the clamp. Returns (positions, frames)."""
    c = model.clamp_start
    if c is None or model.clamp_end is not None or model.ring:
        raise ValueError("clamped_equilibrium_states needs clamp_start set and a free end")
    rng = np.random.default_rng(seed)
    h = 0.5 * model.ds_nm
    sig = np.sqrt(model.kT * h / model.stiffness)
    half = np.empty((count, 3))
    todo = np.ones(count, dtype=bool)
    while todo.any():
        th = model.kappa0[0] * h + sig * rng.normal(size=(int(todo.sum()), 3))
        t = np.linalg.norm(th, axis=1)
        ok = (rng.random(len(t)) < haar_density(t)) & (t < math.pi)
        idx = np.nonzero(todo)[0][ok]
        half[idx] = th[ok]
        todo[idx] = False
    steps = quat_exp(sample_joint_rotations(model, count, rng))
    q = np.empty((count, model.n_segments, 4))
    q[:, 0] = quat_mul(np.broadcast_to(np.asarray(c.q), (count, 4)), quat_exp(half))
    for j in range(model.n_segments - 1):
        q[:, j + 1] = quat_mul(q[:, j], steps[:, j])
    return positions_from_frames(model, q, c.r_nm), q
