"""Harmonic (Laplace) J factors about the closed minima of the discrete twisted chain.

p(g = e) = int delta(xi(theta)) exp(-F(theta)) d theta / Z, F = E - sum_j ln(sin|b_j| / |b_j|) (energy plus
the Haar density of the strain coordinates), xi the closure coordinates (frame: vee(skew Q_n) and r_n;
tangent: (Q_n e3)_{1,2} and r_n; position: r_n), which carry the measure d^3r dR (d^3r dOmega) at the closed
state with Jacobian 1. By the coarea formula delta(xi) d theta = d sigma / sqrt(det B B^T) on the closed
set, B = d xi / d theta; Laplace on that set (dimension m - c) with the Hessian of F restricted to it,
N^T H N (H: the Lagrangian Hessian d^2 (F - lambda . xi), N: an orthonormal basis of ker B):

    p = exp(-F*) (2 pi)^((m - c)/2) det(N^T H N)^(-1/2) det(B B^T)^(-1/2) / Z,

Z the product of the steps' Laplace partition functions. The ring's rotation about its start tangent,
theta_j -> (Rz(alpha) b_j, tw_j), keeps the closure for any rigidities and the energy when A1 = A2: that
one coordinate is integrated exactly, int_0^2pi |z| exp(-(F(alpha) - F*)) d alpha with |z| the norm of the
generator (e3 x theta_j)_j, and the Gaussian covers the other m - c - 1 directions. With A1 != A2 the
orbit profile is scaled by s / h_zz (the transverse-relaxed over the bare curvature along the orbit), which
gives the full Laplace result when the profile is stiff and stays continuous as A1 / A2 -> 1 (an
interpolation: exact in both limits). See docs/jfactor.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

from dnarod import _validate as V
from dnarod._blas import single_threaded_blas
from dnarod.jfactor.fastlaplace import restricted_logdet, semiseparable_ldl, semiseparable_matvec
from dnarod.jfactor.chain import TwistedChain, log_haar_derivatives, step_body_derivatives, step_haar_density, step_matrix
from dnarod.jfactor.mc import CONSTRAINTS, orientation_factor
from dnarod.jfactor.rotations import hat

__all__ = ["Closure", "Target", "closure_functionals", "HarmonicClass", "kinematics", "closure_residual", "closure_jacobian",
           "constraint_hessian", "constraint_hessian_blocks", "free_energy_terms", "closed_minimum", "harmonic_class", "ring_guess",
           "UnstableMinimum", "HarmonicResult", "harmonic_j", "free_chain_log_partition"]

_ROT_FUNCTIONALS = {
    "frame": [0.5 * hat(np.eye(3)[i]) for i in range(3)],           # tr(L^T R) = e_i . vee(skew R)
    "tangent": [np.outer(np.eye(3)[i], np.eye(3)[2]) for i in range(2)],  # e_i . R e3
    "position": [],
}


@dataclass(frozen=True)
class Target:
    """The closure frame g_c = (Q, r): the chain closes when g_n = g_c (the ring: Q = I, r = 0).

    The closure coordinates are then vee(skew(Q^T Q_n)) (or (Q^T Q_n e3)_{1,2}) and r_n - r, which carry the
    measure d^3r dR (d^3r dOmega) at g_n = g_c with Jacobian 1, as at the identity.
    """

    Q: NDArray[np.float64]
    r_nm: NDArray[np.float64]

    def __post_init__(self) -> None:
        Q = np.asarray(self.Q, dtype=float)
        r = np.asarray(self.r_nm, dtype=float)
        if Q.shape != (3, 3) or r.shape != (3,) or not np.all(np.isfinite(Q)) or not np.all(np.isfinite(r)):
            raise ValueError(f"Target needs a finite 3x3 rotation Q and a 3-vector r_nm, got shapes {Q.shape}, "
                             f"{r.shape}")
        if np.abs(Q.T @ Q - np.eye(3)).max() > 1e-8 or np.linalg.det(Q) < 0:
            raise ValueError("Target.Q must be a proper rotation matrix (Q^T Q = I to 1e-8, det Q = +1)")
        object.__setattr__(self, "Q", Q)
        object.__setattr__(self, "r_nm", r)

    @classmethod
    def identity(cls) -> "Target":
        return cls(np.eye(3), np.zeros(3))

    def axial(self, constraint: str) -> bool:
        """True when the closure is kept by the rotation g -> Rz(a) g Rz(-a) of the chain about e3 (the
        ring's zero mode): r on the e3 axis and (frame) Q = Rz(phi), (tangent) Q e3 = e3."""
        on_axis = bool(np.hypot(self.r_nm[0], self.r_nm[1]) < 1e-12 * max(1.0, float(np.linalg.norm(self.r_nm))))
        if constraint == "position":
            return on_axis
        if constraint == "tangent":
            return on_axis and bool(np.allclose(self.Q[:, 2], [0.0, 0.0, 1.0], atol=1e-12))
        return on_axis and bool(np.allclose(self.Q[2], [0.0, 0.0, 1.0], atol=1e-12)
                                and np.allclose(self.Q[:, 2], [0.0, 0.0, 1.0], atol=1e-12))


def closure_functionals(constraint: str, target: "Target | None") -> list[NDArray[np.float64]]:
    """The matrices L_i of the rotation closure coordinates tr(L_i^T Q_n) for the target's rotation Q_c:
    e_i . vee(skew(Q_c^T Q_n)) and e_i . Q_c^T Q_n e3 are tr((Q_c L0_i)^T Q_n)."""
    base = _ROT_FUNCTIONALS[constraint]
    if target is None:
        return base
    return [target.Q @ L for L in base]


@dataclass(frozen=True)
class Closure:
    """Frames Q (n+1, 3, 3), positions r (n+1, 3) nm and space-frame step derivatives w (n, 3, 3)."""

    Q: NDArray[np.float64]
    r: NDArray[np.float64]
    w: NDArray[np.float64]   # w[a, k] = Q_{a+1} omega_k(theta_a): dQ_n/dtheta_ak = hat(w[a, k]) Q_n


def kinematics(chain: TwistedChain, theta: NDArray[np.float64]) -> Closure:
    """Frames, positions and derivative vectors of the chain with strains theta (n, 3) from g_0 = e."""
    S = step_matrix(theta)
    n = chain.n_steps
    Q = np.empty((n + 1, 3, 3))
    r = np.zeros((n + 1, 3))
    Q[0] = np.eye(3)
    for j in range(n):
        r[j + 1] = r[j] + chain.ds_nm * Q[j, :, 2]
        Q[j + 1] = Q[j] @ S[j]
    om = step_body_derivatives(theta)                        # (n, k, 3) body
    w = np.einsum("aij,akj->aki", Q[1:], om)
    return Closure(Q, r, w)


def closure_residual(constraint: str, cl: Closure, target: Target | None = None) -> NDArray[np.float64]:
    """xi: the closure coordinates (rotation functionals of Q_n, then r_n - r_c in nm); zero when closed."""
    Qn = cl.Q[-1]
    rot = [float(np.sum(L * Qn)) for L in closure_functionals(constraint, target)]
    return np.concatenate([rot, cl.r[-1] - (0.0 if target is None else target.r_nm)])


def closure_jacobian(constraint: str, cl: Closure, target: Target | None = None) -> NDArray[np.float64]:
    """B = d xi / d theta, (c, 3n): rotation rows tr(L^T hat(w) Q_n), position rows w x (r_n - r_{a+1})."""
    Qn = cl.Q[-1]
    c = cl.r[-1] - cl.r[1:]                                   # (n, 3)
    W = hat(cl.w) @ Qn                                        # (n, k, 3, 3)
    rows = [np.einsum("ij,akij->ak", L, W).ravel() for L in closure_functionals(constraint, target)]
    pos = np.cross(cl.w, c[:, None, :])                       # (n, k, 3)
    rows += [pos[:, :, i].ravel() for i in range(3)]
    return np.array(rows)


def _second_step_derivatives(theta: NDArray[np.float64], h: float = 1e-5) -> NDArray[np.float64]:
    """d^2 S / dtheta_k dtheta_l (n, 3, 3, 3, 3) by central differences of the analytic dS = S hat(omega)."""
    def first(th: NDArray[np.float64]) -> NDArray[np.float64]:
        return step_matrix(th)[:, None] @ hat(step_body_derivatives(th))   # (n, k, 3, 3)
    out = np.empty(theta.shape[:1] + (3, 3, 3, 3))
    for l in range(3):
        e = np.zeros(3)
        e[l] = h
        out[:, :, l] = (first(theta + e) - first(theta - e)) / (2 * h)
    return 0.5 * (out + np.swapaxes(out, 1, 2))


def constraint_hessian_blocks(constraint: str, chain: TwistedChain, theta: NDArray[np.float64], cl: Closure,
                              lam: NDArray[np.float64], target: Target | None = None
                              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The structure of d^2 (lambda . xi) / dtheta^2: diagonal blocks (n, 3, 3) and generators X, Y (n, 3, 12)
    with block (a, b) = X_a Y_b^T for a < b (its transpose below): X_a = W_a [P, G_1, G_2, G_3],
    Y_b = [W_b, c_b1 W_b, c_b2 W_b, c_b3 W_b], W_a the rows w_ak, P = M - tr(M) I, G_p = e_p lam_r^T - lam_rp I
    (the (a, b) block W_a (P + c_b lam_r^T - (lam_r . c_b) I) W_b^T of :func:`constraint_hessian`)."""
    funcs = closure_functionals(constraint, target)
    nr = len(funcs)
    L = sum((lam[i] * funcs[i] for i in range(nr)), np.zeros((3, 3)))
    lr = lam[nr:]
    Qn = cl.Q[-1]
    M = Qn @ L.T
    Mp = M - np.trace(M) * np.eye(3)
    c = cl.r[-1] - cl.r[1:]
    G = [Mp] + [np.outer(np.eye(3)[p], lr) - lr[p] * np.eye(3) for p in range(3)]
    W = cl.w                                                   # (n, k, 3)
    X = np.concatenate([W @ g for g in G], axis=2)             # (n, 3, 12)
    Y = np.concatenate([W] + [c[:, p, None, None] * W for p in range(3)], axis=2)
    d2S = _second_step_derivatives(theta)                     # (n, k, l, 3, 3)
    T = np.einsum("aij,akljm,anm->aklin", cl.Q[:-1], d2S, cl.Q[1:])   # Q_a d2S Q_{a+1}^T
    diag = np.einsum("ij,aklin,nj->akl", L, T, Qn) + np.einsum("i,aklin,an->akl", lr, T, c)
    return diag, X, Y


def constraint_hessian(constraint: str, chain: TwistedChain, theta: NDArray[np.float64], cl: Closure,
                       lam: NDArray[np.float64], target: Target | None = None) -> NDArray[np.float64]:
    """d^2 (lambda . xi) / dtheta^2 (3n, 3n), analytic off the diagonal blocks.

    For steps a < b: d^2 Q_n = hat(w_a) hat(w_b) Q_n and d^2 r_n = w_a x (w_b x c_b), c_b = r_n - r_{b+1}, so the
    (a k, b l) entry is w_ak^T (M - tr(M) I + c_b lam_r^T - (lam_r . c_b) I) w_bl with M = Q_n L^T,
    L = sum_i lam_i L_i. The diagonal blocks use d^2 S_a (finite differences of the analytic dS_a).
    """
    n = chain.n_steps
    diag, X, Y = constraint_hessian_blocks(constraint, chain, theta, cl, lam, target)
    H = X.reshape(3 * n, 12) @ Y.reshape(3 * n, 12).T
    blk = np.arange(3 * n) // 3
    H = np.where(blk[:, None] < blk[None, :], H, 0.0)
    H = H + H.T
    for a in range(n):
        H[3 * a:3 * a + 3, 3 * a:3 * a + 3] = diag[a]
    return H


def free_energy_terms(chain: TwistedChain, theta: NDArray[np.float64]
                      ) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """F = E - sum ln(sin|b|/|b|) (kT), its gradient (3n,) and block-diagonal Hessian (n, 3, 3)."""
    d = theta - chain.theta0
    g_mu, h_mu = log_haar_derivatives(theta)
    F = float(0.5 * np.sum(chain.stiffness * d * d) - np.sum(np.log(step_haar_density(theta))))
    grad = (chain.stiffness * d - g_mu).ravel()
    hess = -h_mu + chain.stiffness[:, :, None] * np.eye(3)
    return F, grad, hess


def _full_hessian(blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    n = blocks.shape[0]
    H = np.zeros((3 * n, 3 * n))
    for a in range(n):
        H[3 * a:3 * a + 3, 3 * a:3 * a + 3] = blocks[a]
    return H


def ring_guess(chain: TwistedChain, lk: float | None) -> NDArray[np.float64]:
    """Planar regular n-gon with uniform twist: bend 2 pi / n per step in a fixed plane, twist 2 pi lk / n
    (lk None: the intrinsic twist); the bend direction turns back by the twist in the mid-step frames."""
    n = chain.n_steps
    tw = np.full(n, 2 * np.pi * lk / n) if lk is not None else chain.theta0[:, 2].copy()
    psi = np.pi / 2 - (np.cumsum(tw) - 0.5 * tw)
    beta = 2 * np.pi / n
    return np.stack([beta * np.cos(psi), beta * np.sin(psi), tw], axis=1)


def _kkt_step_semiseparable(hb: NDArray[np.float64], blocks: tuple, B: NDArray[np.float64],
                            z: NDArray[np.float64] | None, res: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Newton step of the KKT system [H, -B^T; B, 0] step = -res in O(n).

    H = blocks' block-diagonal-plus-semiseparable Lagrangian Hessian (+ z z^T, the gauge penalty of the zero
    mode); it is augmented to H + rho B^T B (separable: r + c generators), which changes the first block row by
    rho B^T times the second (so the right-hand side gets -rho B^T r2), and the multipliers' step comes from
    the c x c Schur complement B H_aug^-1 B^T."""
    diag, X, Y = blocks
    n, nc = hb.shape[0], B.shape[0]
    C = B.T.reshape(n, 3, nc)
    D = hb - diag
    rho = float(np.trace(D.sum(axis=0))) / max(float(np.sum(B * B)), 1e-300)
    gens_u, gens_v = [-X, rho * C], [Y, C]
    Da = D + rho * np.einsum("aic,ajc->aij", C, C)
    if z is not None:
        zb = z.reshape(n, 3, 1)
        Da = Da + np.einsum("aic,ajc->aij", zb, zb)
        gens_u.append(zb)
        gens_v.append(zb)
    fact = semiseparable_ldl(Da, np.concatenate(gens_u, axis=2), np.concatenate(gens_v, axis=2))
    r1, r2 = res[:3 * n], res[3 * n:]
    sol = fact.solve(np.concatenate([(-r1 - rho * (B.T @ r2))[:, None], B.T], axis=1))
    x0, X1 = sol[:, 0], sol[:, 1:]
    dlam = np.linalg.solve(B @ X1, -r2 - B @ x0)
    return np.concatenate([x0 + X1 @ dlam, dlam])


def closed_minimum(chain: TwistedChain, constraint: str, theta_start: NDArray[np.float64], *,
                   tol: float = 1e-9, max_iter: int = 60, target: Target | None = None,
                   lam_start: NDArray[np.float64] | None = None, fast: bool | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Newton on the KKT system of min F subject to xi = 0 from ``theta_start`` (n, 3).

    Returns (theta*, lambda*, iterations). For the isotropic ring the Newton matrix gets a unit penalty along
    the zero mode (a gauge choice for the step; the converged point still solves the KKT equations); a step
    that raises the KKT residual is halved (up to 20 times). ``fast``: the Newton step in O(n) (the
    semiseparable LDL^T of the Lagrangian Hessian and a c x c Schur complement, :func:`_kkt_step_semiseparable`)
    instead of the dense (3n + c)^2 solve; default (None) from 150 steps on. A failed O(n) step falls back to
    the dense one.
    """
    V.choice("constraint", constraint, list(CONSTRAINTS))
    th = np.array(theta_start, dtype=float)
    n = chain.n_steps
    nc = len(_ROT_FUNCTIONALS[constraint]) + 3
    lam = np.zeros(nc)
    iso = chain.isotropic() and (target is None or target.axial(constraint))
    use_fast = n >= 150 if fast is None else bool(fast)

    def residual(th: NDArray[np.float64], lam: NDArray[np.float64]):
        cl = kinematics(chain, th)
        B = closure_jacobian(constraint, cl, target)
        with np.errstate(invalid="ignore"):  # a trial step past |b| = pi gives NaN: the step is then halved
            F, g, hb = free_energy_terms(chain, th)
        return cl, B, g, hb, np.concatenate([g - B.T @ lam, closure_residual(constraint, cl, target)])

    cl, B, g, hb, res = residual(th, lam)
    if lam_start is None:
        lam = np.linalg.lstsq(B.T, g, rcond=None)[0]       # the best multipliers for the start
    else:
        lam = np.array(lam_start, dtype=float)
    cl, B, g, hb, res = residual(th, lam)
    for it in range(1, max_iter + 1):
        norm = np.linalg.norm(res)
        if norm < tol:
            return th, lam, it - 1
        z = None
        if iso:  # the orbit direction is a zero mode: a penalty on it fixes the gauge of the Newton step only
            z = np.zeros_like(th)
            z[:, 0], z[:, 1] = -th[:, 1], th[:, 0]
            z = z.ravel() / max(np.linalg.norm(z), 1e-300)
        step = None
        if use_fast:
            try:
                step = _kkt_step_semiseparable(hb, constraint_hessian_blocks(constraint, chain, th, cl, lam, target),
                                               B, z, res)
                if not np.all(np.isfinite(step)):
                    step = None
            except np.linalg.LinAlgError:
                step = None
        if step is None:
            H = _full_hessian(hb) - constraint_hessian(constraint, chain, th, cl, lam, target)
            if z is not None:
                H = H + np.outer(z, z)
            KKT = np.block([[H, -B.T], [B, np.zeros((nc, nc))]])
            try:
                step = np.linalg.solve(KKT, -res)
            except np.linalg.LinAlgError:
                step = np.linalg.lstsq(KKT, -res, rcond=None)[0]
        t = 1.0
        for _ in range(20):
            th_new = th + t * step[:3 * n].reshape(n, 3)
            lam_new = lam + t * step[3 * n:]
            out = residual(th_new, lam_new)
            if np.linalg.norm(out[-1]) < norm or t < 1e-5:
                break
            t *= 0.5
        th, lam = th_new, lam_new
        cl, B, g, hb, res = out
    if np.linalg.norm(res) >= 1e-6:
        raise RuntimeError(f"closed_minimum: Newton did not converge (KKT residual {np.linalg.norm(res):.3g})")
    return th, lam, max_iter


def _step_log_partition(chain: TwistedChain) -> NDArray[np.float64]:
    """Laplace ln Z_j of each step, Z_j = int exp(-E_j) sin|b|/|b| d^3 theta (maximiser by Newton)."""
    th = chain.theta0.copy()
    for _ in range(30):
        _, g, h = free_energy_terms(chain, th)
        dth = np.linalg.solve(h, g.reshape(-1, 3)[..., None])[..., 0]
        th -= dth
        if np.max(np.abs(dth)) < 1e-14:
            break
    d = th - chain.theta0
    Fj = 0.5 * np.sum(chain.stiffness * d * d, axis=1) - np.log(step_haar_density(th))
    _, _, h = free_energy_terms(chain, th)
    return 1.5 * np.log(2 * np.pi) - 0.5 * np.linalg.slogdet(h)[1] - Fj


def free_chain_log_partition(chain: TwistedChain) -> float:
    """sum_j ln Z_j of the free chain (Laplace per step, as in the closed-state estimate)."""
    return float(np.sum(_step_log_partition(chain)))


@dataclass
class HarmonicClass:
    """One closed minimum: its linking-number label, energies (kT) and ln p (p in nm^-3 per Haar unit)."""

    lk: int | None
    energy_kT: float          # elastic energy E* of the minimum
    log_p: float              # ln of the closure density contributed by this class
    zero_mode: bool
    min_eigenvalue: float     # nan for a stable minimum (Cholesky succeeded); see UnstableMinimum
    iterations: int
    theta: NDArray[np.float64]


def harmonic_class(chain: TwistedChain, constraint: str, lk: int | None, *, log_z: float | None = None,
                   theta_start: NDArray[np.float64] | None = None, orbit_points: int = 64,
                   target: Target | None = None, dense: bool = False) -> HarmonicClass:
    """Laplace estimate of one class (see the module docstring); log_z: sum_j ln Z_j (computed if None).

    ``target``: the closure frame (default the ring's identity). When it is not kept by the rotation about e3
    (:meth:`Target.axial`) there is no zero mode and the Gaussian covers all m - c directions of the closed set.
    ``dense``: the O(n^3) Householder/Cholesky path on the dense Hessian (the reference) instead of the O(n)
    semiseparable LDL^T with the bordered-determinant identity (:mod:`dnarod.jfactor.fastlaplace`).
    """
    start = ring_guess(chain, lk) if theta_start is None else theta_start
    th, lam, its = closed_minimum(chain, constraint, start, target=target)
    cl = kinematics(chain, th)
    B = closure_jacobian(constraint, cl, target)
    F, _, hb = free_energy_terms(chain, th)
    nc, m = B.shape
    axial = target is None or target.axial(constraint)
    z = np.zeros_like(th)
    z[:, 0], z[:, 1] = -th[:, 1], th[:, 0]                   # e3 x b_j: the ring's rotation about e3
    z = z.ravel()
    zn = np.linalg.norm(z) if axial else 1.0
    log_z = float(np.sum(_step_log_partition(chain))) if log_z is None else log_z
    if not dense:
        diag, X, Y = constraint_hessian_blocks(constraint, chain, th, cl, lam, target)
        D = hb - diag
        logdet_bb = float(np.linalg.slogdet(B @ B.T)[1])
        if not axial:
            logdet, neg = restricted_logdet(D, -X, Y, B)
            if neg:
                raise UnstableMinimum(lk, float(chain.energy(th)), float("nan"))
            log_p = -F + 0.5 * (m - nc) * np.log(2 * np.pi) - 0.5 * logdet - 0.5 * logdet_bb - log_z
            return HarmonicClass(lk, float(chain.energy(th)), float(log_p), False, float("nan"), its, th)
        zu = z / zn
        logdet_t, neg = restricted_logdet(D, -X, Y, np.vstack([B, zu]))
        if neg:
            raise UnstableMinimum(lk, float(chain.energy(th)), float("nan"))
        h_zz = float(zu @ semiseparable_matvec(D, -X, Y, zu))
        if h_zz <= 1e-9 * float(np.trace(D.sum(axis=0))) / m:
            relax = 1.0
        else:  # s = det(N^T H N) / det(N'^T H N'): the Schur complement of the orbit direction
            logdet_b, neg_b = restricted_logdet(D, -X, Y, B)  # neg_b > 0: s < 0, clipped to 0 as in dense
            relax = 0.0 if neg_b else max(min(float(np.exp(logdet_b - logdet_t)) / h_zz, 1.0), 0.0)
        return _orbit_class(chain, lk, th, F, zn, relax, logdet_t, logdet_bb, log_z, m, nc, orbit_points, its)
    H = _full_hessian(hb) - constraint_hessian(constraint, chain, th, cl, lam, target)
    # Householder QR of B^T, Q = I - V T V^T (compact WY): Q^T H Q's trailing block is N^T H N and
    # prod R_ii^2 = det B B^T; Q^T H Q = H - U V^T - V (U - V S)^T, U = H V T, S = T^T V^T H V T (one
    # rank-2c update instead of c two-sided reflections)
    A = B.T.copy()
    Vh = np.zeros((m, nc))
    T = np.zeros((nc, nc))
    logdet_bb = 0.0
    for i in range(nc):
        v = _householder(A[i:, i])
        logdet_bb += 2 * np.log(abs(A[i, i] - 2 * v[0] * (v @ A[i:, i])))
        A[i:, i:] -= 2 * np.outer(v, v @ A[i:, i:])
        Vh[i:, i] = v
        T[:i, i] = -2 * T[:i, :i] @ (Vh[:, :i].T @ Vh[:, i])
        T[i, i] = 2.0
    U = (H @ Vh) @ T
    S = T.T @ (Vh.T @ U)
    W = U - Vh @ S
    Hp = H[nc:, nc:] - U[nc:] @ Vh[nc:].T - Vh[nc:] @ W[nc:].T
    zq = z / zn
    zq = zq - Vh @ (T.T @ (Vh.T @ zq))
    log_z = float(np.sum(_step_log_partition(chain))) if log_z is None else log_z
    if not axial:
        try:
            Lc = np.linalg.cholesky(0.5 * (Hp + Hp.T))
        except np.linalg.LinAlgError:
            raise UnstableMinimum(lk, float(chain.energy(th)), float("nan")) from None
        logdet = 2 * float(np.sum(np.log(np.diag(Lc))))
        log_p = -F + 0.5 * (m - nc) * np.log(2 * np.pi) - 0.5 * logdet - 0.5 * logdet_bb - log_z
        return HarmonicClass(lk, float(chain.energy(th)), float(log_p), False, float("nan"), its, th)
    zt = zq[nc:] / np.linalg.norm(zq[nc:])
    Hr = _reflect(Hp, _householder(zt))                      # zt -> first basis vector
    Ht = Hr[1:, 1:]                                            # the compression of N^T H N to z-perp
    log_z = float(np.sum(_step_log_partition(chain))) if log_z is None else log_z
    try:
        Lc = np.linalg.cholesky(0.5 * (Ht + Ht.T))
        min_ev = float("nan")
    except np.linalg.LinAlgError:  # not positive definite: not a minimum on the closed set
        raise UnstableMinimum(lk, float(chain.energy(th)), float("nan")) from None
    logdet_t = 2 * float(np.sum(np.log(np.diag(Lc))))
    # soft mode: the orbit profile is softened by the transverse relaxation, s / h_zz (Schur complement over
    # the bare curvature; 1 when the orbit is a zero mode, and the full Laplace result when it is stiff)
    h_zz = float(Hr[0, 0])
    y = solve_triangular(Lc, Hr[1:, 0], lower=True)
    relax = 1.0 if h_zz <= 1e-9 * np.trace(Ht) / Ht.shape[0] else max(min((h_zz - float(y @ y)) / h_zz, 1.0), 0.0)
    return _orbit_class(chain, lk, th, F, zn, relax, logdet_t, logdet_bb, log_z, m, nc, orbit_points, its)


def _orbit_class(chain: TwistedChain, lk: int | None, th: NDArray[np.float64], F: float, zn: float, relax: float,
                 logdet_t: float, logdet_bb: float, log_z: float, m: int, nc: int, orbit_points: int,
                 its: int) -> HarmonicClass:
    """The class's ln p with the orbit about e3 integrated exactly and the Gaussian over the other directions."""
    alpha = np.linspace(0.0, 2 * np.pi, orbit_points, endpoint=False)
    ca, sa = np.cos(alpha)[:, None], np.sin(alpha)[:, None]
    orbit = np.empty((orbit_points,) + th.shape)             # all orbit points at once (energy only)
    orbit[:, :, 0] = ca * th[None, :, 0] - sa * th[None, :, 1]
    orbit[:, :, 1] = sa * th[None, :, 0] + ca * th[None, :, 1]
    orbit[:, :, 2] = th[None, :, 2]
    Fa = chain.energy(orbit) - np.sum(np.log(step_haar_density(orbit)), axis=1)
    if Fa.min() < F - 1e-7:
        raise RuntimeError(f"closed_minimum found a saddle: the orbit reaches F = {Fa.min():.6g} < F* = {F:.6g} kT")
    log_orbit = np.log(zn * 2 * np.pi * np.mean(np.exp(-relax * (Fa - F))))
    log_p = (log_orbit - F + 0.5 * (m - nc - 1) * np.log(2 * np.pi) - 0.5 * logdet_t - 0.5 * logdet_bb - log_z)
    E = float(chain.energy(th))
    return HarmonicClass(lk, E, float(log_p), bool(chain.isotropic()), float("nan"), its, th)


class UnstableMinimum(RuntimeError):
    """The closed state of a class is not a minimum on the closed set (e.g. a planar ring past the writhing
    instability): the harmonic estimate does not apply to it."""

    def __init__(self, lk: int | None, energy_kT: float, min_eigenvalue: float) -> None:
        super().__init__(f"closed state of class lk={lk} (E = {energy_kT:.4g} kT) is unstable: its transverse "
                         "Hessian is not positive definite")
        self.lk, self.energy_kT, self.min_eigenvalue = lk, energy_kT, min_eigenvalue


def _householder(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit v with (I - 2 v v^T) x = -sign(x_0) |x| e_0."""
    v = x.astype(float).copy()
    v[0] += np.copysign(np.linalg.norm(x), x[0] if x[0] != 0 else 1.0)
    return v / np.linalg.norm(v)


def _reflect(H: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """P H P for the reflection P = I - 2 v v^T (symmetric H), O(m^2)."""
    Hv = H @ v
    return H - 2 * np.outer(v, Hv) - 2 * np.outer(Hv, v) + 4 * float(v @ Hv) * np.outer(v, v)


@dataclass
class HarmonicResult:
    """Topoisomer-summed harmonic J (nm^-3) and the classes that entered (or were skipped as unstable)."""

    constraint: str
    j_per_nm3: float
    classes: list[HarmonicClass]
    skipped: list[dict[str, Any]]

    @property
    def energy_min_kT(self) -> float:
        return min(c.energy_kT for c in self.classes)

    def class_rows(self) -> list[dict[str, Any]]:
        """Per class: ``lk``, ``energy_kT`` and ``weight`` (its share of the summed J)."""
        lp = np.array([c.log_p for c in self.classes])
        w = np.exp(lp - lp.max())
        w /= w.sum()
        return [{"lk": c.lk, "energy_kT": c.energy_kT, "weight": float(wi)} for c, wi in zip(self.classes, w)]


@single_threaded_blas()
def harmonic_j(chain: TwistedChain, constraint: str = "frame", *, lk_classes: list[int] | None = None,
               lk_span: int = 2, energy_window_kT: float = 15.0, unstable_window_kT: float = 10.0,
               starts: dict[int | None, NDArray[np.float64]] | None = None) -> HarmonicResult:
    """Harmonic J (nm^-3) of ring closure, summed over the linking-number classes of the frame constraint.

    Parameters
    ----------
    chain : TwistedChain
    constraint : {"position", "tangent", "frame"}
        Only ``frame`` fixes the twist and so has topoisomers (lk = total turns of the closed ring); the
        others have one class (label None).
    lk_classes : list of int, optional
        Classes to sum; default round(Lk0) +- lk_span with Lk0 = sum(intrinsic twist) / 2 pi.
    energy_window_kT : float
        Classes whose planar-ring energy is this far above the lowest one are not solved (weight < e^-15).
    unstable_window_kT : float
        A class whose planar ring is unstable (past the writhing threshold, dLk > ~sqrt(3) A / C) is skipped
        if its energy is this far above the lowest class (its writhed minimum, not computed, lies slightly
        lower near the threshold); closer ones raise UnstableMinimum.
    starts : dict, optional
        Newton starts per class label (e.g. the previous length's minima resampled by
        :func:`dnarod.jfactor.loops.continue_length`); the others start from the planar ring.
    """
    V.choice("constraint", constraint, list(CONSTRAINTS))
    if constraint == "frame":
        lk0 = float(np.sum(chain.theta0[:, 2]) / (2 * np.pi))
        labels = lk_classes if lk_classes is not None else list(range(int(round(lk0)) - lk_span,
                                                                         int(round(lk0)) + lk_span + 1))
    else:
        labels = [None]
    log_z = float(np.sum(_step_log_partition(chain)))
    classes, unstable, skipped = [], [], []
    guess_e = {lk: float(chain.energy(ring_guess(chain, lk))) for lk in labels}
    e_guess_min = min(guess_e.values())
    for lk in labels:
        if guess_e[lk] > e_guess_min + energy_window_kT:  # weight < e^-window of the best class: not solved
            skipped.append({"lk": lk, "energy_kT": guess_e[lk], "reason": "planar-ring energy above the window"})
            continue
        try:
            th0 = None if starts is None else starts.get(lk)
            classes.append(harmonic_class(chain, constraint, lk, log_z=log_z, theta_start=th0))
        except UnstableMinimum as e:
            unstable.append(e)
    if not classes:
        raise RuntimeError(f"no stable closed minimum among the classes {labels}")
    e_min = min(c.energy_kT for c in classes)
    for e in unstable:
        if e.energy_kT < e_min + unstable_window_kT:
            raise e
        skipped.append({"lk": e.lk, "energy_kT": e.energy_kT, "reason": "unstable planar ring"})
    lp = np.array([c.log_p for c in classes])
    j = orientation_factor(constraint) * float(np.exp(lp.max()) * np.sum(np.exp(lp - lp.max())))
    return HarmonicResult(constraint, j, classes, skipped)
