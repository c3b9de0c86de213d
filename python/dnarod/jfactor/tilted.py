"""Split-chain Monte Carlo J with exponentially tilted half chains: closures at 18-30 kT (protein loops).

The plain split estimator (:func:`dnarod.jfactor.mc.mc_j`) samples free half chains, so a closure that costs
E* ~ 20 kT is seen in e^-20 of the pairs. Here each step's strains are drawn from the free law with its
Gaussian centred on the strains theta*_j of a closed minimum (the U or O loop) instead of theta0_j:

    q_j(theta) ~ exp(-(theta - theta*_j)^T k_j (theta - theta*_j) / 2) sin|b|/|b|      (exact rejection sampler)

and every chain carries its exact likelihood ratio, a product over the steps,

    p / q = exp(sum_j lambda_j . theta_j + sum_j k_j (|theta*_j|^2 - |theta0_j|^2) / 2) prod_j Z_q,j / Z_p,j,

lambda_j = k_j (theta0_j - theta*_j) (the exponential tilt; Z the steps' normalisers on the chart, by
quadrature). The pairs (a, b) of the split estimator are chains drawn from the product of the tilted laws, so
J(eps) = f sum_{pairs in W_eps} (p/q)_a (p/q)_b / (N^2 vol(W_eps)), extrapolated to zero window per batch as in
:mod:`dnarod.jfactor.mc`. On the closed set the tilt's linear term is stationary (lambda = -grad E(theta*) =
-B^T mu, orthogonal to the closed set's tangent space), so the weights of the closing pairs vary only at second
order and the variance stays small; the estimate itself is exact for any tilt.

Classes (U, O, ... minima) are partitioned by the total strain twist sum_j tw_j, which differs by about 2 pi
between classes one end turn apart and fluctuates by (L / l_tw)^(1/2) rad within one: class c takes the pairs
whose total twist lies between the midpoints to its neighbours' minima, with the proposal tilted to its own
minimum, and J is the sum over the classes (an exact partition, whatever the boundaries).
Frame closure uses the rotation-angle window (not the Fourier twist estimator: a class's twist range is cut).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from dnarod import _validate as V
from dnarod.jfactor.chain import TwistedChain, sample_end_frames, step_log_normaliser
from dnarod.jfactor.harmonic import Target
from dnarod.jfactor.mc import CONSTRAINTS, orientation_factor, window_volume

__all__ = ["TiltedResult", "tilted_mc_j", "log_likelihood_constant"]


@dataclass
class TiltedResult:
    """Class-summed J (nm^-3) of the tilted split estimator, its batch-means standard error, per class rows."""

    constraint: str
    j_per_nm3: float
    stderr_per_nm3: float
    classes: list[dict[str, Any]]     # per class: label, j_per_nm3, stderr_per_nm3, pairs (in the largest window)
    samples: int
    batches: int


def _log_normalisers(chain: TwistedChain) -> NDArray[np.float64]:
    """ln Z_j per step by quadrature, computed once per distinct (stiffness, theta0) row."""
    out = np.empty(chain.n_steps)
    cache: dict[bytes, float] = {}
    for j in range(chain.n_steps):
        key = np.concatenate([chain.stiffness[j], chain.theta0[j]]).tobytes()
        if key not in cache:
            cache[key] = step_log_normaliser(chain, j)
        out[j] = cache[key]
    return out


def _step_constants(chain: TwistedChain, mean: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per step: k_j (|mean_j|^2 - |theta0_j|^2) / 2 + ln Z_q,j - ln Z_p,j (the theta-independent part of
    ln(p / q) of the step; q the law with the Gaussian centred on ``mean``)."""
    tilted = TwistedChain(chain.n_steps, chain.ds_nm, chain.stiffness, mean)
    quad = 0.5 * np.sum(chain.stiffness * (mean**2 - chain.theta0**2), axis=1)
    return quad + _log_normalisers(tilted) - _log_normalisers(chain)


def log_likelihood_constant(chain: TwistedChain, theta_star: NDArray[np.float64]) -> float:
    """The theta-independent part of ln(p / q) of the whole chain: sum_j k_j (|theta*_j|^2 - |theta0_j|^2) / 2
    + sum_j (ln Z_q,j - ln Z_p,j) (see the module docstring)."""
    return float(np.sum(_step_constants(chain, np.asarray(theta_star, dtype=float))))


def _orbit(theta: NDArray[np.float64], alpha: float) -> NDArray[np.float64]:
    """Strains of the chain turned about its start tangent by alpha (bends rotated, twist kept)."""
    out = theta.copy()
    c, s = np.cos(alpha), np.sin(alpha)
    out[:, 0], out[:, 1] = c * theta[:, 0] - s * theta[:, 1], s * theta[:, 0] + c * theta[:, 1]
    return out


def _half_samples(chain: TwistedChain, means: list[NDArray[np.float64]], consts: NDArray[np.float64], size: int,
                  rng: np.random.Generator):
    """End frames, log(p / q_mix) and total twist of ``size`` half chains from the equal mixture of the laws
    centred on ``means`` (size split between the components); consts (K,) the halves' constants."""
    lam = np.stack([chain.stiffness * (chain.theta0 - m) for m in means], axis=1)          # (n, K, 3)
    e_tw = np.zeros((chain.n_steps, 1, 3))
    e_tw[:, 0, 2] = 1.0
    lin = np.concatenate([lam, e_tw], axis=1)
    Qs, rs, ss = [], [], []
    for m, part in zip(means, np.array_split(np.arange(size), len(means))):
        if part.size:
            Q, r, st = sample_end_frames(TwistedChain(chain.n_steps, chain.ds_nm, chain.stiffness, m), part.size,
                                         rng, lin)
            Qs.append(Q), rs.append(r), ss.append(st)
    st = np.concatenate(ss)
    K = len(means)
    # ln(p / q_mix) = -ln((1/K) sum_k q_k / p), q_k / p = exp(-(lam_k . theta + c_k))
    e = -(st[:, :K] + consts[None, :])
    mx = e.max(axis=1, keepdims=True)
    logw = -(mx[:, 0] + np.log(np.mean(np.exp(e - mx), axis=1)))
    return np.concatenate(Qs), np.concatenate(rs), logw, st[:, K]


def _class_bounds(totals: list[float]) -> list[tuple[float, float]]:
    """Intervals of the total twist per class (sorted by its minimum's total twist): midpoints between
    neighbours, unbounded at the ends."""
    order = np.argsort(totals)
    t = np.asarray(totals)[order]
    mids = 0.5 * (t[1:] + t[:-1])
    edges = np.concatenate([[-np.inf], mids, [np.inf]])
    out: list[tuple[float, float]] = [(0.0, 0.0)] * len(totals)
    for rank, c in enumerate(order):
        out[c] = (float(edges[rank]), float(edges[rank + 1]))
    return out


def tilted_mc_j(chain: TwistedChain, constraint: str, minima: dict[str, NDArray[np.float64]], *,
                target: Target | None = None, samples: int = 20_000, batches: int = 8,
                eps_r_nm: Any = None, eps_t_rad: Any = None, seed: int = 0, tilt: bool = True,
                orbit_points: int = 1) -> TiltedResult:
    """Split-chain MC J (nm^-3) of ``chain`` closing on ``target`` with the half chains tilted to each minimum.

    Parameters
    ----------
    chain : TwistedChain
    constraint : {"position", "tangent", "frame"}
    minima : dict
        Class label -> strains (n, 3) of its closed minimum (e.g. the U and O loops of
        :func:`dnarod.jfactor.loops.loop_j`); the classes partition the chains by total twist.
    target : Target, optional
        Closure frame (default the ring's identity).
    samples, batches : int
        Half chains of each half per batch and class; independent batches (>= 2) for the error.
    eps_r_nm, eps_t_rad : sequences of float
        Paired windows (nm, rad); default 4 from 0.3 to 1 nm and 0.05 to 0.15 rad.
    seed : int
    tilt : bool
        False: the free law (the plain split estimator with the class partition; for validation).
    orbit_points : int
        K > 1: each half is drawn from the equal mixture of K tilts towards the minimum turned about the start
        tangent by 2 pi i / K (the ring's zero-mode orbit: a single tilt covers one point of it), weighted by
        p / q_mix (exact for any K).
    """
    orbit_points = V.integer("orbit_points", orbit_points, 1)
    V.choice("constraint", constraint, list(CONSTRAINTS))
    samples = V.integer("samples", samples, 2)
    batches = V.integer("batches", batches, 2)
    if not minima:
        raise ValueError("minima must name at least one closed minimum (label -> strains (n, 3))")
    er = np.asarray(eps_r_nm if eps_r_nm is not None else np.linspace(0.3, 1.0, 4), dtype=float)
    et = np.asarray(eps_t_rad if eps_t_rad is not None else np.linspace(0.05, 0.15, er.size), dtype=float)
    if er.shape != et.shape or er.ndim != 1 or np.any(er <= 0) or np.any(et <= 0) or np.any(et > np.pi):
        raise ValueError(f"eps_r_nm (> 0 nm) and eps_t_rad (in (0, pi]) must be paired 1-d sequences, got "
                         f"{er.tolist()} and {et.tolist()}")
    n = chain.n_steps
    if n < 3:
        raise ValueError(f"the split method needs n_steps >= 3, got {n}")
    labels = list(minima)
    stars = [np.asarray(minima[c], dtype=float) for c in labels]
    for c, th in zip(labels, stars):
        if th.shape != (n, 3) or not np.all(np.isfinite(th)):
            raise ValueError(f"minima[{c!r}] must be finite strains of shape ({n}, 3), got {th.shape}")
    bounds = _class_bounds([float(np.sum(th[:, 2])) for th in stars])
    vol = window_volume(constraint, er, et)
    f = orientation_factor(constraint)
    Qc = np.eye(3) if target is None else target.Q
    rc = np.zeros(3) if target is None else target.r_nm
    kh = n // 2
    streams = np.random.SeedSequence(V.integer("seed", seed, 0)).spawn(len(labels))
    rows, total, var = [], 0.0, 0.0
    for c, th, (lo, hi), ss in zip(labels, stars, bounds, streams):
        if tilt:
            means = [_orbit(th, 2 * np.pi * i / orbit_points) for i in range(orbit_points)]
        else:
            means = [chain.theta0]
        cst = [(_step_constants(chain, m) if tilt else np.zeros(n)) for m in means]
        ca = np.array([x[:kh].sum() for x in cst])
        cb = np.array([x[kh:].sum() for x in cst])
        jb = np.empty((batches, er.size))
        pairs_max = 0
        for b, sb in enumerate(ss.spawn(batches)):
            rng = np.random.default_rng(sb)
            Qa, ra, la, ta = _half_samples(chain.subchain(0, kh), [m[:kh] for m in means], ca, samples, rng)
            Qb, rb, lb, tb = _half_samples(chain.subchain(kh, n), [m[kh:] for m in means], cb, samples, rng)
            Qa = np.einsum("ji,njk->nik", Qc, Qa)                                  # G^-1 g_a
            ra = (ra - rc) @ Qc
            ya = -np.einsum("nji,nj->ni", Qa, ra)
            prs = cKDTree(ya).sparse_distance_matrix(cKDTree(rb), float(er.max()), output_type="ndarray")
            i, j, d = prs["i"], prs["j"], prs["v"]
            tw = ta[i] + tb[j]
            keep = (tw >= lo) & (tw < hi)
            i, j, d = i[keep], j[keep], d[keep]
            if constraint == "position":
                ang = np.zeros(d.size)
            elif constraint == "tangent":
                ang = np.arccos(np.clip(np.einsum("pk,pk->p", Qa[i, 2, :], Qb[j, :, 2]), -1.0, 1.0))
            else:
                tr = np.einsum("pkl,plk->p", Qa[i], Qb[j])
                ang = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
            ok = (d[:, None] < er[None, :]) & (ang[:, None] < et[None, :])
            shift = float(np.median(la) + np.median(lb))
            wgt = np.exp(la[i] + lb[j] - shift)
            pairs_max += int(ok[:, -1].sum())
            cnt = (ok * wgt[:, None]).sum(axis=0)
            jb[b] = f * cnt * np.exp(shift) / (float(samples) ** 2 * vol)
        scale = float(er.max())
        X = np.stack([np.ones_like(er), (er / scale) ** 2], axis=1)
        sw = np.sqrt(vol / vol.max())
        icpt = np.array([np.linalg.lstsq(X * sw[:, None], jb[bb] * sw, rcond=None)[0][0] if er.size > 1
                         else jb[bb, 0] for bb in range(batches)])
        jc, sc = float(icpt.mean()), float(icpt.std(ddof=1) / np.sqrt(batches))
        total += jc
        var += sc * sc
        rows.append({"label": c, "j_per_nm3": jc, "stderr_per_nm3": sc, "pairs": pairs_max,
                     "twist_range_rad": [lo, hi], "j_window_per_nm3": jb.mean(axis=0).tolist()})
    return TiltedResult(constraint, total, float(np.sqrt(var)), rows, samples, batches)
