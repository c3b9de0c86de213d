"""The exact anharmonic correction of the Laplace J: Gaussian importance sampling on the closed set.

The harmonic J of a closed minimum theta* is the leading Laplace term of

    I = int delta^c(xi(theta)) exp(-F(theta)) d^m theta          (F: energy + the Haar term; xi: closure).

Coordinates about theta*: theta = theta* + N u + R w, with R (m x c) an orthonormal basis of the range of
B*^T (B* = d xi / d theta at theta*) and N (m x (m - c)) one of ker B*. For each u the c equations
xi(theta* + N u + R w) = 0 are solved for w (Newton from w = 0); integrating the delta over w gives

    I = int du exp(-F(theta(u))) / |det(B(theta(u)) R)|.

Near u = 0, F(theta(u)) = F* + u^T K u / 2 + O(u^3) with K = N^T H N, H the Lagrangian Hessian (w is O(u^2)
and grad F = B*^T lambda), and det(B* R) = det(B* B*^T)^(1/2): the Gaussian integral of this expansion is the
harmonic estimate I_h. Drawing u from the Gaussian N(0, K^-1), I = I_h E[W] exactly, with the weight

    W(u) = exp(-(F(theta(u)) - F* - u^T K u / 2)) |det(B* R)| / |det(B(theta(u)) R)|,

which is 1 to leading order: E[W] is the anharmonic factor (all orders; the MC error is the only error).

The ring's zero mode (rotation about its own axis, theta_j -> (Rz(a) b_j, tw_j), a symmetry of the isotropic
chain and of an axial closure) is a gauge: the slice z*.(theta - theta*) = 0 through theta* (z* the orbit
generator, unit vector z^) meets each nearby orbit once, and the orbit map (a, slice) -> theta has the
Faddeev-Popov Jacobian |z^ . z(theta)| (z(theta) = (e3 x b_j)_j: the orbit's tangent). So N spans ker B* minus
z^, the integral gets 2 pi (the orbit), and W gets the factor |z^ . z(theta(u))| / |z*| (1 at theta*). This
is the harmonic code's orbit term 2 pi |z*| at leading order.

Anisotropic rings (the orbit is neither a symmetry nor stiff) are not handled: their harmonic orbit term is
an interpolation (:mod:`dnarod.jfactor.harmonic`). Off-axis closures (loops on clamps) have no zero mode.
The free chain's Z is the product of the steps' Laplace integrals in the harmonic J; their quadrature values
differ by 2.4e-6 per step at ds = 0.34 nm (1.2e-3 at 500 bp: below the sampling errors here), not corrected.

Linking-number classes of the frame closure are separate minima; each class's Gaussian is its own proposal
and the classes' corrected J are summed. A draw of class k that reaches another class's region (by a strand
passage, since the chain has no excluded volume) would be counted twice; for rings of <= 3.5 l_p the
Gaussian's fluctuations are far from such a passage (docs/jfactor.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

from dnarod import _validate as V
from dnarod.jfactor.chain import TwistedChain, step_body_derivatives, step_haar_density, step_matrix
from dnarod.jfactor.harmonic import (Target, closed_minimum, closure_functionals, closure_jacobian, constraint_hessian,
                                     free_energy_terms, kinematics)

__all__ = ["AnharmonicFactor", "anharmonic_factor", "batched_closure"]


@dataclass
class AnharmonicFactor:
    """E[W] (the factor multiplying the harmonic J of one class), its standard error and diagnostics."""

    factor: float
    stderr: float
    samples: int
    failed: int                    # draws whose projection onto the closed set did not converge (weight 0)
    ess_fraction: float            # (sum W)^2 / (samples sum W^2): the importance sampler's efficiency
    log_weights: NDArray[np.float64]

    def summary(self) -> dict[str, float | int]:
        return {"factor": self.factor, "stderr": self.stderr, "samples": self.samples, "failed": self.failed,
                "ess_fraction": self.ess_fraction}


def batched_closure(chain: TwistedChain, theta: NDArray[np.float64], constraint: str, target: Target | None
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Closure coordinates xi (S, c), Jacobians B (S, c, 3n) and the closure's cosine (S,) of S strain sets
    theta (S, n, 3). The cosine tells a true closure (1) from the other zeros of xi: cos of the rotation
    angle of Q_c^T Q_n (frame; vee(skew) also vanishes at angle pi), e3 . Q_c^T Q_n e3 (tangent: also zero
    for a reversed tangent), 1 (position).

    The same coordinates as :func:`dnarod.jfactor.harmonic.closure_residual` / ``closure_jacobian``, vectorised
    over the samples: rotation rows tr(L^T hat(w) Q_n) = w . v(Q_n L^T) with v(M) = (M23 - M32, M31 - M13,
    M12 - M21), position rows w x (r_n - r_{a+1}).
    """
    S_, n = theta.shape[0], chain.n_steps
    Sm = step_matrix(theta)
    Q = np.empty((S_, n + 1, 3, 3))
    r = np.zeros((S_, n + 1, 3))
    Q[:, 0] = np.eye(3)
    for j in range(n):
        r[:, j + 1] = r[:, j] + chain.ds_nm * Q[:, j, :, 2]
        Q[:, j + 1] = Q[:, j] @ Sm[:, j]
    w = np.einsum("saij,sakj->saki", Q[:, 1:], step_body_derivatives(theta))   # (S, n, k, 3)
    Qn = Q[:, -1]
    funcs = closure_functionals(constraint, target)
    rc = np.zeros(3) if target is None else target.r_nm
    xi = [np.einsum("ij,sij->s", L, Qn) for L in funcs] + [r[:, -1, i] - rc[i] for i in range(3)]
    rows = []
    for L in funcs:
        M = Qn @ L.T
        v = np.stack([M[:, 1, 2] - M[:, 2, 1], M[:, 2, 0] - M[:, 0, 2], M[:, 0, 1] - M[:, 1, 0]], axis=-1)
        rows.append(np.einsum("saki,si->sak", w, v).reshape(S_, 3 * n))
    pos = np.cross(w, (r[:, -1, None, :] - r[:, 1:])[:, :, None, :])            # (S, n, k, 3)
    rows += [pos[..., i].reshape(S_, 3 * n) for i in range(3)]
    Qr = Qn if target is None else np.einsum("ji,sjk->sik", target.Q, Qn)
    cos = {"frame": 0.5 * (np.trace(Qr, axis1=1, axis2=2) - 1.0), "tangent": Qr[:, 2, 2]}.get(constraint,
                                                                                        np.ones(S_))
    return np.stack(xi, axis=-1), np.stack(rows, axis=1), cos


def _orbit_generator(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """z(theta) = (e3 x b_j, 0)_j flattened (..., 3n): the tangent of the rotation about the ring's axis."""
    z = np.zeros_like(theta)
    z[..., 0], z[..., 1] = -theta[..., 1], theta[..., 0]
    return z.reshape(theta.shape[:-2] + (-1,))


class _Coordinates:
    """Strain coordinates x of the sampler: the model's theta = (b, tw) (``transported=False``) or the
    transported bends x = (c, tw), c_j = Rz(psi_j) b_j with psi_j = sum_{i<j} tw_i + tw_j / 2.

    Moving the twist halves of every step to the end, prod_j S_j = [prod_j exp(hat(c_j))] Rz(sum tw): the
    tangents and positions depend on c only and the end rotation on c and the total twist. |c_j| = |b_j|, so
    the isotropic energy and the Haar term keep their form, and the map is block triangular with rotation
    blocks (det 1 everywhere): the integral is the same in either coordinates, but in x the twist enters the
    closure only through its sum, so the twist fluctuations (Gaussian) no longer swing the downstream chain
    about its tangents, which the linear (Gaussian) parametrisation of the closed set represents poorly.
    The orbit about the ring's axis is c_j -> Rz(a) c_j (its generator has the same form in x).
    """

    def __init__(self, transported: bool) -> None:
        self.transported = transported

    @staticmethod
    def _psi(tw: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.cumsum(tw, axis=-1) - 0.5 * tw

    @staticmethod
    def _rot(b1: NDArray[np.float64], b2: NDArray[np.float64], a: NDArray[np.float64]):
        c, s = np.cos(a), np.sin(a)
        return c * b1 - s * b2, s * b1 + c * b2

    def to_theta(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.transported:
            return x
        th = x.copy()
        th[..., 0], th[..., 1] = self._rot(x[..., 0], x[..., 1], -self._psi(x[..., 2]))
        return th

    def from_theta(self, th: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.transported:
            return th
        x = th.copy()
        x[..., 0], x[..., 1] = self._rot(th[..., 0], th[..., 1], self._psi(th[..., 2]))
        return x

    def right_jacobian(self, M: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
        """M J for M (..., rows, 3n) of derivatives w.r.t. theta at x (..., n, 3): derivatives w.r.t. x.

        d b_j / d c_j = Rz(-psi_j); d b_j / d psi_j = (b2, -b1)_j; d psi_j / d tw_i = 1 (i < j), 1/2 (i = j)."""
        if not self.transported:
            return M
        th = self.to_theta(x)
        psi = self._psi(x[..., 2])[..., None, :]
        Mb = M.reshape(M.shape[:-1] + (-1, 3))
        out = np.empty_like(Mb)
        c, s = np.cos(psi), np.sin(psi)                     # row . Rz(-psi): (m1 c - m2 s, m1 s + m2 c)
        out[..., 0] = Mb[..., 0] * c - Mb[..., 1] * s
        out[..., 1] = Mb[..., 0] * s + Mb[..., 1] * c
        d = Mb[..., 0] * th[..., None, :, 1] - Mb[..., 1] * th[..., None, :, 0]
        after = np.cumsum(d[..., ::-1], axis=-1)[..., ::-1] - d
        out[..., 2] = Mb[..., 2] + 0.5 * d + after
        return out.reshape(M.shape)


def _project(chain: TwistedChain, constraint: str, target: Target | None, base: NDArray[np.float64],
             R: NDArray[np.float64], tol: float, max_iter: int, coords: _Coordinates,
             w0: NDArray[np.float64] | None = None):
    """Solve xi(base + R w) = 0 for w (S, c) by damped Newton per sample (a step that does not lower the
    residual is halved, up to 20 times), from w = w0 (default 0); base and R in the sampler's coordinates. Returns the
    points x (S, n, 3), xi, B R (derivatives w.r.t. x) and the converged mask."""
    s, nc = base.shape[0], R.shape[1]

    def at(w, idx):
        x = (base[idx] + w @ R.T).reshape(idx.size, chain.n_steps, 3)
        xi, B, cos = batched_closure(chain, coords.to_theta(x), constraint, target)
        with np.errstate(invalid="ignore"):
            return x, xi, coords.right_jacobian(B, x) @ R, np.where(cos > 0, np.linalg.norm(xi, axis=1), np.inf)

    wv = np.zeros((s, nc)) if w0 is None else w0.copy()
    x, xi, BR, res = at(wv, np.arange(s))
    for _ in range(max_iter):
        act = np.flatnonzero(~(res < tol) & np.isfinite(res))
        if act.size == 0:
            break
        with np.errstate(all="ignore"):
            step = np.linalg.solve(BR[act], xi[act][..., None])[..., 0]
        t = 1.0
        improved = np.zeros(s, dtype=bool)
        for _h in range(20):
            if act.size == 0:
                break
            cand = wv[act] - t * step
            x_c, xi_c, BR_c, res_c = at(cand, act)
            better = res_c < res[act]
            idx = act[better]
            wv[idx], x[idx], xi[idx], BR[idx], res[idx] = cand[better], x_c[better], xi_c[better], \
                BR_c[better], res_c[better]
            improved[idx] = True
            keep = ~better
            act, step = act[keep], step[keep]
            t *= 0.5
        if not improved.any():
            break
    return x, xi, BR, res < tol, wv


def _project_along_ray(chain: TwistedChain, constraint: str, target: Target | None, x0: NDArray[np.float64],
                       v: NDArray[np.float64], R: NDArray[np.float64], tol: float, max_iter: int,
                       coords: _Coordinates, pieces: int = 8):
    """The root w of xi(x0 + v + R w) = 0 continued from w = 0 at v = 0: direct Newton first, then, for the
    draws where it fails (far from theta*, the closed set bends away from its tangent plane), Newton along
    x0 + t v, t = 1/pieces, 2/pieces, .., 1, each from the previous root."""
    x, xi, BR, ok, wv = _project(chain, constraint, target, x0 + v, R, tol, max_iter, coords)
    bad = np.flatnonzero(~ok)
    if bad.size:
        w = np.zeros((bad.size, R.shape[1]))
        alive = np.ones(bad.size, dtype=bool)
        for k in range(1, pieces + 1):
            xb, xib, BRb, okb, w = _project(chain, constraint, target, x0 + (k / pieces) * v[bad], R, tol,
                                            max_iter, coords, w)
            alive &= okb
        x[bad], xi[bad], BR[bad] = xb, xib, BRb
        ok[bad] = alive & okb
    return x, xi, BR, ok


def anharmonic_factor(chain: TwistedChain, constraint: str, theta_star: NDArray[np.float64], *,
                      target: Target | None = None, samples: int = 2000, seed: int = 0, batch: int = 250,
                      newton_tol: float = 1e-11, max_newton: int = 30, transported: bool | None = None
                      ) -> AnharmonicFactor:
    """E[W] for the closed minimum ``theta_star`` (n, 3) of ``chain`` (see the module docstring).

    Parameters
    ----------
    chain : TwistedChain
    constraint : {"position", "tangent", "frame"}
    theta_star : ndarray (n, 3)
        A closed minimum (e.g. :attr:`HarmonicClass.theta`); refined by Newton here (and its multipliers found).
    target : Target, optional
        Closure frame (default the ring). An axial closure of an isotropic chain gets the zero-mode slice;
        an axial closure of an anisotropic chain is refused (its orbit is not a symmetry).
    samples, batch : int
        Gaussian draws in all and per vectorised batch.
    seed : int
        Seed of the draws (numpy PCG64).
    newton_tol : float
        Closure residual (rad, nm) at which the projection onto the closed set stops.
    transported : bool, optional
        Sample in the transported bends (c, tw) (:class:`_Coordinates`) or in the model's strains (theta).
        The expectation is the same, the variance is not: default (None) is (c, tw) for the position and
        tangent closures (measured at 300 bp, tangent: effective sample fraction 0.80 vs 0.11 in theta) and
        theta for the frame (500 bp: 0.66 and no failed projection vs 0.65 and 8 % failed in (c, tw)).

    Returns
    -------
    AnharmonicFactor
        ``factor`` = E[W], ``stderr`` = std(W) / sqrt(samples) (independent draws), ``failed`` projections
        (counted with W = 0), ``ess_fraction``.
    """
    samples = V.integer("samples", samples, 2)
    batch = V.integer("batch", batch, 1)
    axial = target is None or target.axial(constraint)
    if axial and not chain.isotropic():
        raise ValueError("anharmonic_factor: an axial closure (the ring) of an anisotropic chain or one with "
                         "intrinsic bend has a soft orbit that is not a symmetry; the importance-sampling "
                         "correction handles isotropic rings and off-axis closures only")
    th, lam, _ = closed_minimum(chain, constraint, theta_star, target=target)
    coords = _Coordinates(constraint != "frame" if transported is None else bool(transported))
    x0 = coords.from_theta(th)
    cl = kinematics(chain, th)
    Bs = coords.right_jacobian(closure_jacobian(constraint, cl, target), x0)
    F0, _, hb = free_energy_terms(chain, th)
    nc, m = Bs.shape
    H = -constraint_hessian(constraint, chain, th, cl, lam, target)
    for a in range(chain.n_steps):
        H[3 * a:3 * a + 3, 3 * a:3 * a + 3] += hb[a]
    # the Lagrangian Hessian in x: J^T H J (its gradient term vanishes at the KKT point)
    H = coords.right_jacobian(coords.right_jacobian(H, x0).T.copy(), x0)
    cols = [Bs.T]
    z0 = _orbit_generator(x0)
    zn = float(np.linalg.norm(z0))
    if axial:
        cols.append(z0[:, None] / zn)
    Qf, _ = np.linalg.qr(np.hstack(cols), mode="complete")
    R = Qf[:, :nc]                                   # orthonormal basis of range(B*^T)
    zh = Qf[:, nc] if axial else None
    if axial:
        zh = zh * np.sign(zh @ z0)
    N = Qf[:, nc + (1 if axial else 0):]
    K = N.T @ H @ N
    try:
        Lk = np.linalg.cholesky(0.5 * (K + K.T))
    except np.linalg.LinAlgError:
        raise ValueError("anharmonic_factor: theta_star is not a minimum on the closed set (K not positive "
                         "definite)") from None
    log_det0 = float(np.linalg.slogdet(Bs @ R)[1])
    rng = np.random.default_rng(V.integer("seed", seed, 0))
    logw = np.empty(samples)
    failed = 0
    done = 0
    while done < samples:
        s = min(batch, samples - done)
        g = rng.standard_normal((s, N.shape[1]))
        u = solve_triangular(Lk.T, g.T, lower=False).T              # u ~ N(0, K^-1); u K u = |g|^2
        x, xi, BR, ok = _project_along_ray(chain, constraint, target, x0.ravel(), u @ N.T, R, newton_tol,
                                           max_newton, coords)
        theta = coords.to_theta(x)
        finite = np.isfinite(xi).all(axis=1) & ok
        failed += int(np.sum(~finite))
        with np.errstate(all="ignore"):
            bend = np.hypot(theta[..., 0], theta[..., 1])
            in_chart = np.all(bend < np.pi, axis=1) & np.all(np.abs(theta[..., 2] - chain.theta0[:, 2]) < np.pi,
                                                               axis=1)
            Fth = chain.energy(theta) - np.sum(np.log(step_haar_density(theta)), axis=1)
            lw = -(Fth - F0 - 0.5 * np.sum(g * g, axis=1)) + log_det0 - np.linalg.slogdet(BR)[1]
            if axial:
                lw += np.log(np.abs(_orbit_generator(x) @ zh) / zn)
        logw[done:done + s] = np.where(finite & in_chart, lw, -np.inf)
        done += s
    wmax = float(np.max(logw[np.isfinite(logw)])) if np.isfinite(logw).any() else 0.0
    w = np.exp(logw - wmax)
    mean, sd = float(w.mean()), float(w.std(ddof=1))
    ess = float(w.sum() ** 2 / (samples * np.sum(w * w))) if np.any(w > 0) else 0.0
    return AnharmonicFactor(mean * np.exp(wmax), sd * np.exp(wmax) / np.sqrt(samples), samples, failed, ess, logw)


@dataclass
class AnharmonicResult:
    """Harmonic J corrected class by class: J = sum_k J_harm,k E[W_k] (nm^-3), its standard error."""

    constraint: str
    j_per_nm3: float
    stderr_per_nm3: float
    harmonic_j_per_nm3: float
    classes: list[dict]            # per class: lk, weight (harmonic share), factor, stderr, failed, ess_fraction
    uncorrected_weight: float      # harmonic share of the classes left uncorrected (weight < min_weight)


def anharmonic_j(chain: TwistedChain, constraint: str = "frame", *, samples: int = 1000, seed: int = 0,
                 min_weight: float = 0.01, harmonic=None) -> AnharmonicResult:
    """Ring-closure J (nm^-3): the harmonic J of each closed class times its anharmonic factor E[W].

    ``harmonic``: a :class:`dnarod.jfactor.harmonic.HarmonicResult` of the same chain and constraint (computed
    when None). Classes whose harmonic share is below ``min_weight`` keep their harmonic value (their share is
    reported as ``uncorrected_weight``). Each class draws ``samples`` Gaussian fluctuations from the stream
    (seed, class index).
    """
    from dnarod.jfactor.harmonic import harmonic_j
    from dnarod.jfactor.mc import orientation_factor
    h = harmonic if harmonic is not None else harmonic_j(chain, constraint)
    f = orientation_factor(constraint)
    rows, total, var, unc = [], 0.0, 0.0, 0.0
    for i, (c, row) in enumerate(zip(h.classes, h.class_rows())):
        jc = f * float(np.exp(c.log_p))
        if row["weight"] < min_weight:
            total += jc
            unc += row["weight"]
            continue
        a = anharmonic_factor(chain, constraint, c.theta, samples=samples, seed=int(seed) * 1009 + i)
        total += jc * a.factor
        var += (jc * a.stderr) ** 2
        rows.append({"lk": c.lk, "weight": row["weight"], "energy_kT": c.energy_kT, **a.summary()})
    return AnharmonicResult(constraint, total, float(np.sqrt(var)), h.j_per_nm3, rows, unc)
