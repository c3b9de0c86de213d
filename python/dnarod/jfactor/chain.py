"""The discrete twisted chain used for J factors, and exact sampling of its free configurations.

Model
-----
A DNA of ``n`` steps has base-pair frames g_0 .. g_n in SE(3), g_j = (Q_j, r_j) (rotation, position in nm),
with g_0 = identity. Step j (0-based) has the strain vector theta_j = (bend1, bend2, twist) (rad): it
rotates the frame by

    S(theta) = Rz(twist / 2) exp(hat(bend1, bend2, 0)) Rz(twist / 2)

(the symmetric "mid-step" splitting of the base-pair-step convention: bend about an axis in the middle frame,
so the tangent turns by exactly |bend| whatever the twist) and moves it by ``ds`` along the tangent of g_j:

    r_{j+1} = r_j + ds Q_j e3,     Q_{j+1} = Q_j S(theta_j),

i.e. g_{j+1} = g_j h_j with h_j = (S(theta_j), ds e3). The energy (in kT) is

    E = sum_j 1/2 sum_i k_i (theta_ji - theta0_ji)^2,   k = (A1, A2, C) / (kT ds),

with theta0_j = ds (kappa1_0, kappa2_0, omega_0) the intrinsic step (intrinsic twist 2 pi / 10.5 per bp for
DNA). Haar measure of SO(3) (total 8 pi^2) in these coordinates is sin|b| / |b| d^3 theta, b = (bend1,
bend2) (with |b| < pi and the twist in a 2 pi window: S is then one-to-one): S = Rz(a) Rx(|b|) Rz(c) in
Euler angles, whose Haar density is sin|b| d|b| da dc, and d^2 b = |b| d|b| dpsi. Each step's rotation is
distributed on SO(3) with the density exp(-E_j) with respect to Haar measure, i.e. exp(-E_j(theta))
sin|b|/|b| d^3 theta in the strain coordinates. The steps are independent, so free chains are sampled
exactly: a Gaussian proposal N(theta0, diag(1/k)) accepted with probability sin|b|/|b| (<= 1).

Why not plain rotation vectors theta -> exp(hat(theta)): with the DNA twist of 0.6 rad per step, a bend
applied along with the twist turns the tangent by only |b| (2 (1 - cos t) / t^2)^(1/2)-ish, which raises
the tangent persistence length by 1.5 % (measured: <R^2> at 300 bp 1.4 % above the WLC value); the
mid-step splitting keeps the tangent persistence length at the bending one, A / kT (to O(ds / lp)).

A ring of n bp closes when g_n = g_0 (frame n is frame 0 again: n junctions, n steps).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import erf, log, pi, sqrt

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from scipy.special import i0e

from dnarod import _validate as V
from dnarod.jfactor.rotations import expm, quat_mul, quat_to_matrix, right_jacobian
from dnarod.rod.model import split_bending_rigidity
from dnarod.units import (
    DEFAULT_TEMPERATURE_K,
    DNA_BP_PER_TURN,
    DNA_PERSISTENCE_LENGTH_NM,
    DNA_RISE_NM,
    DNA_TWIST_PERSISTENCE_LENGTH_NM,
    kT_pN_nm,
)

__all__ = ["TwistedChain", "dna_chain", "sample_steps", "sample_end_frames", "step_matrix", "step_quaternion",
           "step_body_derivatives", "step_haar_density", "log_haar_derivatives", "step_strains",
           "step_log_normaliser"]


@dataclass(frozen=True)
class TwistedChain:
    """Parameters of the discrete twisted chain (see the module docstring).

    Parameters
    ----------
    n_steps : int
        Number of steps n (a ring of n bp has n steps).
    ds_nm : float
        Step length (nm), 0.34 for one base pair.
    stiffness : ndarray (3,) or (n, 3)
        Dimensionless step stiffnesses k = (A1, A2, C) / (kT ds) per step.
    theta0 : ndarray (3,) or (n, 3)
        Intrinsic step rotation vector (rad) per step, ds (kappa1_0, kappa2_0, omega_0).
    """

    n_steps: int
    ds_nm: float
    stiffness: NDArray[np.float64]
    theta0: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = V.integer("n_steps", self.n_steps, 1)
        V.positive("ds_nm", self.ds_nm, "nm")
        k = np.broadcast_to(np.asarray(self.stiffness, dtype=float), (n, 3)).copy()
        t0 = np.broadcast_to(np.asarray(self.theta0, dtype=float), (n, 3)).copy()
        if not np.all(np.isfinite(k)) or np.any(k <= 0):
            raise ValueError(f"stiffness must be finite and > 0, got {self.stiffness!r}")
        if not np.all(np.isfinite(t0)) or np.any(np.linalg.norm(t0, axis=1) >= np.pi):
            raise ValueError("theta0 must be finite rotation vectors with |theta0| < pi rad")
        object.__setattr__(self, "stiffness", k)
        object.__setattr__(self, "theta0", t0)

    @property
    def length_nm(self) -> float:
        return self.n_steps * self.ds_nm

    @property
    def sigma(self) -> NDArray[np.float64]:
        """Gaussian widths 1/sqrt(k) of the step strains (n, 3), rad."""
        return 1.0 / np.sqrt(self.stiffness)

    def isotropic(self) -> bool:
        """True when A1 = A2 at every step and the intrinsic step has no bend (the ring has a zero mode)."""
        return bool(np.allclose(self.stiffness[:, 0], self.stiffness[:, 1], rtol=1e-12)
                    and np.allclose(self.theta0[:, :2], 0.0, atol=1e-15))

    def energy(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Elastic energy (kT) of step rotation vectors theta (..., n, 3)."""
        d = np.asarray(theta, dtype=float) - self.theta0
        return 0.5 * np.sum(self.stiffness * d * d, axis=(-2, -1))

    def subchain(self, start: int, stop: int) -> "TwistedChain":
        """Steps start .. stop-1 as a chain of their own (for split-chain joining)."""
        return TwistedChain(stop - start, self.ds_nm, self.stiffness[start:stop], self.theta0[start:stop])


def dna_chain(length_bp: int, *, anisotropy: float = 1.0, lp_nm: float = DNA_PERSISTENCE_LENGTH_NM,
              ltw_nm: float = DNA_TWIST_PERSISTENCE_LENGTH_NM, bp_per_turn: float | None = DNA_BP_PER_TURN,
              ds_nm: float = DNA_RISE_NM, temperature_K: float = DEFAULT_TEMPERATURE_K,
              intrinsic_bend: NDArray[np.float64] | None = None, mean: str = "harmonic") -> TwistedChain:
    """The DNA chain of ``length_bp`` steps of ``ds_nm``: A = kT lp, C = kT ltw, A1/A2 = anisotropy.

    Parameters
    ----------
    length_bp : int
        Number of steps (base pairs for ds = 0.34 nm).
    anisotropy : float
        mu = A1 / A2; the ``mean`` (harmonic by default) of A1, A2 is kT lp
        (:func:`dnarod.rod.model.split_bending_rigidity`).
    lp_nm, ltw_nm : float
        Bending and twist persistence lengths (nm).
    bp_per_turn : float or None
        Helical repeat: intrinsic twist 2 pi / bp_per_turn per step (None: untwisted chain).
    ds_nm : float
        Step length (nm).
    temperature_K : float
        Temperature (K); rigidities are kT times the persistence lengths at this temperature.
    intrinsic_bend : array (n, 2) or (2,), optional
        Intrinsic bend per step (rad) about d1, d2 (e.g. from a sequence model).
    """
    n = V.integer("length_bp", length_bp, 2)
    kT = kT_pN_nm(temperature_K)
    A1, A2 = split_bending_rigidity(kT * V.positive("lp_nm", lp_nm, "nm"), anisotropy, mean)
    C = kT * V.positive("ltw_nm", ltw_nm, "nm")
    ds = V.positive("ds_nm", ds_nm, "nm")
    k = np.array([A1, A2, C]) / (kT * ds)
    theta0 = np.zeros((n, 3))
    if bp_per_turn is not None:
        theta0[:, 2] = 2 * np.pi / V.positive("bp_per_turn", bp_per_turn)
    if intrinsic_bend is not None:
        theta0[:, :2] = np.broadcast_to(np.asarray(intrinsic_bend, dtype=float), (n, 2))
    return TwistedChain(n, ds, k, theta0)


def step_matrix(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Step rotations S(theta) (..., 3, 3) = Rz(twist/2) exp(hat(b1, b2, 0)) Rz(twist/2)."""
    theta = np.asarray(theta, dtype=float)
    Z = _rz(0.5 * theta[..., 2])
    b = theta.copy()
    b[..., 2] = 0.0
    return Z @ expm(b) @ Z


def _rz(a: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def step_quaternion(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions (4, ...) of S(theta) for strains theta (..., 3).

    Rz(tw/2) exp(b) Rz(tw/2) multiplies out to (cos(x/2) cos(tw/2), sin(x/2) b/x, cos(x/2) sin(tw/2)),
    x = |b|: the twist halves commute through the in-plane bend's quaternion.
    """
    theta = np.asarray(theta, dtype=float)
    return _step_quaternion_t(np.moveaxis(theta, -1, 0))


def _step_quaternion_t(th: NDArray[np.float64]) -> NDArray[np.float64]:
    """step_quaternion for component-first strains (3, ...)."""
    b1, b2, tw = th
    beta = np.hypot(b1, b2)
    tiny = beta < 1e-8
    sh = np.where(tiny, 0.5, np.sin(0.5 * beta) / np.where(tiny, 1.0, beta))
    w = np.cos(0.5 * beta)
    return np.stack([w * np.cos(0.5 * tw), sh * b1, sh * b2, w * np.sin(0.5 * tw)])


def step_body_derivatives(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Body angular derivatives omega (..., 3 (k), 3): dS/dtheta_k = S hat(omega_k).

    For the bends, S^T dS/db_k = Z^T hat(J_r(b) e_k) Z = hat(Z^T J_r(b) e_k), Z = Rz(twist/2); for the twist,
    dS/dtw = (hat(e3) S + S hat(e3)) / 2, so omega_3 = (S^T e3 + e3) / 2.
    """
    theta = np.asarray(theta, dtype=float)
    b = theta.copy()
    b[..., 2] = 0.0
    Zt = np.swapaxes(_rz(0.5 * theta[..., 2]), -1, -2)
    ZJ = Zt @ right_jacobian(b)  # columns: Z^T J_r e_k
    S = step_matrix(theta)
    om3 = 0.5 * (S[..., 2, :] + np.array([0.0, 0.0, 1.0]))  # S^T e3 is the third row of S
    return np.stack([ZJ[..., :, 0], ZJ[..., :, 1], om3], axis=-2)


def step_haar_density(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Haar density sin|b| / |b| of the strain coordinates (1 at zero bend; total 8 pi^2)."""
    theta = np.asarray(theta, dtype=float)
    beta = np.hypot(theta[..., 0], theta[..., 1])
    return np.where(beta < 1e-8, 1.0, np.sin(beta) / np.where(beta < 1e-8, 1.0, beta))


def log_haar_derivatives(theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient (..., 3) and Hessian (..., 3, 3) of ln(sin|b| / |b|) in the strain coordinates.

    Radial in b: f'(x) = cot x - 1/x, f''(x) = 1/x^2 - 1/sin^2 x; at small x f'/x = -1/3 - x^2/45 and
    f'' = -1/3 - x^2/15.
    """
    theta = np.asarray(theta, dtype=float)
    b = theta[..., :2]
    x = np.linalg.norm(b, axis=-1)
    small = x < 5e-2
    xs = np.where(small, 1.0, x)
    fp_over_x = np.where(small, -1 / 3 - x * x / 45, (1 / np.tan(xs) - 1 / xs) / xs)
    fpp = np.where(small, -1 / 3 - x * x / 15, 1 / xs**2 - 1 / np.sin(xs) ** 2)
    grad = np.zeros(theta.shape)
    grad[..., :2] = fp_over_x[..., None] * b
    u = b / np.where(x > 0, x, 1.0)[..., None]
    uu = u[..., :, None] * u[..., None, :]
    hess = np.zeros(theta.shape + (3,))
    hess[..., :2, :2] = fpp[..., None, None] * uu + fp_over_x[..., None, None] * (np.eye(2) - uu)
    return grad, hess


def sample_steps(chain: TwistedChain, step: int, size: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``size`` exact draws (size, 3) of step ``step``'s strains from exp(-E_j) x Haar.

    Rejection from the Gaussian N(theta0, diag(1/k)) with acceptance sin|b|/|b| * [|b| < pi] *
    [|twist - twist0| < pi] (<= 1): the accepted draws have the density exp(-E_j) sin|b|/|b| on the chart.
    """
    return _sample_steps_t(chain, step, size, rng).T.copy()


def _sample_steps_t(chain: TwistedChain, step: int, size: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """sample_steps, component-first (3, size) for the vectorised loops."""
    mu0, sig = chain.theta0[step][:, None], chain.sigma[step][:, None]
    out = mu0 + sig * rng.standard_normal((3, size))
    todo = np.arange(size)
    th = out
    while True:
        beta = np.hypot(th[0], th[1])
        ok = (beta < np.pi) & (np.abs(th[2] - mu0[2]) < np.pi)
        acc_p = np.where(ok, np.sin(beta) / np.where(beta > 0, beta, 1.0), 0.0)
        rej = rng.random(todo.size) >= np.where(beta > 0, acc_p, 1.0)
        if not rej.any():
            return out
        todo = todo[rej]
        th = mu0 + sig * rng.standard_normal((3, todo.size))
        out[:, todo] = th


def sample_end_frames(chain: TwistedChain, size: int, rng: np.random.Generator,
                      linear: NDArray[np.float64] | None = None):
    """End frames (Q_n (size, 3, 3), r_n (size, 3) nm) of ``size`` independent free chains from g_0 = e.

    Vectorised over the chains (quaternion products), sequential over the steps (memory O(size)).
    ``linear`` (n, p, 3): also return the p linear statistics sum_j linear[j, i] . theta_j of each chain's
    strains (size, p) (e.g. the log likelihood ratio of an exponentially tilted law, the total twist).
    """
    size = V.integer("size", size, 1)
    q = np.zeros((4, size))
    q[0] = 1.0
    r = np.zeros((3, size))
    ds = chain.ds_nm
    lin = None if linear is None else np.asarray(linear, dtype=float)
    if lin is not None and (lin.ndim != 3 or lin.shape[0] != chain.n_steps or lin.shape[2] != 3):
        raise ValueError(f"linear must have the shape (n_steps, p, 3) = ({chain.n_steps}, p, 3), got {lin.shape}")
    stats = None if lin is None else np.zeros((lin.shape[1], size))
    for j in range(chain.n_steps):
        w, x, y, z = q
        r[0] += 2 * ds * (x * z + w * y)  # the tangent d3 = Q e3 of frame j
        r[1] += 2 * ds * (y * z - w * x)
        r[2] += ds * (1 - 2 * (x * x + y * y))
        th = _sample_steps_t(chain, j, size, rng)
        if stats is not None:
            stats += lin[j] @ th
        q = quat_mul(q, _step_quaternion_t(th))
    q /= np.linalg.norm(q, axis=0)
    if stats is None:
        return quat_to_matrix(q), r.T.copy()
    return quat_to_matrix(q), r.T.copy(), stats.T.copy()


def step_strains(R: NDArray[np.float64], theta0: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The inverse of :func:`step_matrix`: strains (..., 3) with S(theta) = R, on the chart around theta0.

    From the quaternion (cos(x/2) cos(tw/2), sin(x/2) b/x, cos(x/2) sin(tw/2)): tw = 2 atan2(q3, q0),
    x = 2 atan2(|(q1, q2)|, |(q0, q3)|); the sign of q is chosen so that |tw - tw0| <= pi (q and -q give
    (b, tw) and (-b, tw + 2 pi), the same rotation).
    """
    R = np.asarray(R, dtype=float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.moveaxis(xyzw[:, [3, 0, 1, 2]], 0, -1).reshape((4,) + R.shape[:-2])
    tw = 2 * np.arctan2(q[3], q[0])
    x = 2 * np.arctan2(np.hypot(q[1], q[2]), np.hypot(q[0], q[3]))
    u = np.hypot(q[1], q[2])
    u = np.where(u > 0, u, 1.0)
    b1, b2 = x * q[1] / u, x * q[2] / u
    t0 = 0.0 if theta0 is None else np.asarray(theta0, dtype=float)[..., 2]
    flip = np.abs(tw - t0) > np.pi
    while np.any(flip):  # (b, tw) ~ (-b, tw +- 2 pi)
        tw = np.where(flip, tw - np.sign(tw - t0) * 2 * np.pi, tw)
        b1, b2 = np.where(flip, -b1, b1), np.where(flip, -b2, b2)
        flip = np.abs(tw - t0) > np.pi
    return np.stack([b1, b2, tw], axis=-1)


def step_log_normaliser(chain: TwistedChain, step: int, n_beta: int = 3000, n_psi: int = 256) -> float:
    """ln Z_j, Z_j = int exp(-E_j) sin|b|/|b| d^3 theta over the chart (quadrature; twist Gaussian exact).

    With A1 = A2 the bend direction integral is exact, int exp(k beta b0 cos psi) dpsi = 2 pi I0(k beta b0)
    (b0 = |intrinsic bend|), leaving a 1-d quadrature in beta; otherwise beta x psi on a grid.
    """
    k1, k2, k3 = chain.stiffness[step]
    b01, b02, _ = chain.theta0[step]
    tw = sqrt(2 * pi / k3) * erf(pi * sqrt(k3 / 2))
    if k1 == k2:
        b0 = float(np.hypot(b01, b02))
        beta = np.linspace(0.0, np.pi, n_beta + 1)
        # exp(-k (beta^2 + b0^2) / 2) I0(k beta b0) = exp(-k (beta - b0)^2 / 2) i0e(k beta b0)
        f = np.exp(-0.5 * k1 * (beta - b0) ** 2) * i0e(k1 * beta * b0) * 2 * np.pi * np.sin(beta)
        return float(log(np.trapezoid(f, beta)) + log(tw))
    beta = np.linspace(0.0, np.pi, n_beta + 1)[:, None]
    psi = np.linspace(0.0, 2 * np.pi, n_psi, endpoint=False)[None, :]
    e = 0.5 * (k1 * (beta * np.cos(psi) - b01) ** 2 + k2 * (beta * np.sin(psi) - b02) ** 2)
    bend = np.trapezoid(np.mean(np.exp(-e), axis=1) * 2 * np.pi * np.sin(beta[:, 0]), beta[:, 0])
    return float(log(bend) + log(tw))
