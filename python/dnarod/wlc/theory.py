"""Exact results for the phantom discrete worm-like chain, used as independent references.

All results follow from the chain being a Markov chain of tangents whose joint kernel is isotropic
about the previous tangent: <t_i . t_j> = a^|i-j| with a = <cos theta>.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dnarod import _validate as v
from dnarod.units import PER_NM3_TO_NANOMOLAR
from dnarod.wlc.chain import DiscreteWLC


def r2_exact(n_segments: int, segment_nm: float, mean_cos: float) -> float:
    """Exact mean squared end-to-end distance <R^2> in nm^2 of the discrete chain.

    <R^2> = N b^2 (1 + a)/(1 - a) - 2 b^2 a (1 - a^N)/(1 - a)^2, a = <cos theta>.
    """
    n = v.integer("n_segments", n_segments, 1)
    b = v.positive("segment_nm", segment_nm, "nm")
    a = v.in_range("mean_cos", mean_cos, -1.0, 1.0, hi_open=True)
    return n * b * b * (1 + a) / (1 - a) - 2 * b * b * a * (1 - a**n) / (1 - a) ** 2


def r2_continuous(length_nm: float, lp_nm: float) -> float:
    """<R^2> of the continuous worm-like chain, 2 l_p l - 2 l_p^2 (1 - exp(-l / l_p)), in nm^2."""
    length = v.positive("length_nm", length_nm, "nm")
    lp = v.positive("lp_nm", lp_nm, "nm")
    return 2 * lp * length - 2 * lp * lp * (1 - math.exp(-length / lp))


def rg2_exact(n_segments: int, segment_nm: float, mean_cos: float) -> float:
    """Exact mean squared radius of gyration (nm^2) of the N+1 vertices.

    <Rg^2> = (1 / (N+1)^2) sum_{i<j} <|x_j - x_i|^2>, with <|x_j - x_i|^2> = r2_exact(j - i).
    """
    n = v.integer("n_segments", n_segments, 1)
    total = sum((n + 1 - k) * r2_exact(k, segment_nm, mean_cos) for k in range(1, n + 1))
    return total / (n + 1) ** 2


def three_segment_cdf(chain: DiscreteWLC, r_nm: np.ndarray, n_theta: int = 800) -> np.ndarray:
    """P(R <= r) for a 3-segment chain by direct numerical integration (no sampling).

    With the middle tangent along z, the outer tangents make angles theta1, theta3 with it and the
    relative azimuth phi is uniform, so |R|^2 / b^2 = A + B cos(phi) with
    A = (1 + c1 + c3)^2 + s1^2 + s3^2 and B = 2 s1 s3. The phi-measure of {|R| <= r} is then analytic,
    (1/pi) arccos(clip((r^2/b^2 - A) / B)), leaving a 2D integral over the joint angles done with
    Gauss-Legendre quadrature.
    """
    if chain.n_segments != 3:
        raise ValueError(f"three_segment_cdf needs a chain with 3 segments, got {chain.n_segments}")
    r = np.atleast_1d(np.asarray(r_nm, dtype=float))
    b = chain.segment_nm
    # Gauss-Legendre nodes on [0, pi] split at the kernel's width for accuracy at high stiffness
    split = min(math.pi, 6.0 / math.sqrt(max(chain.g, 1e-9)))
    xs, ws = [], []
    for lo, hi in ((0.0, split), (split, math.pi)):
        if hi > lo:
            x, w = np.polynomial.legendre.leggauss(n_theta)
            xs.append(0.5 * (hi - lo) * x + 0.5 * (hi + lo))
            ws.append(0.5 * (hi - lo) * w)
    th = np.concatenate(xs)
    w = np.concatenate(ws) * chain.bend_angle_pdf(th)
    c, s = np.cos(th), np.sin(th)
    A = (1 + c[:, None] + c[None, :]) ** 2 + s[:, None] ** 2 + s[None, :] ** 2
    B = 2 * s[:, None] * s[None, :]
    W = w[:, None] * w[None, :]
    out = np.empty_like(r)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i, ri in enumerate(r):
            q = ri * ri / (b * b)
            z = np.where(B > 0, (q - A) / np.where(B > 0, B, 1.0), np.where(q >= A, 1.0, -1.0))
            frac = np.arccos(np.clip(z, -1.0, 1.0)) / math.pi
            # frac is the measure of phi with A + B cos(phi) <= q: cos(phi) <= z
            frac = 1.0 - frac
            out[i] = float(np.sum(W * frac))
    return out


def j_factor_nM(p_within: float, radius_nm: float) -> float:
    """J factor P(R < a) / (4 pi a^3 / 3) converted from nm^-3 to nM."""
    a = v.positive("radius_nm", radius_nm, "nm")
    return p_within / (4.0 * math.pi * a**3 / 3.0) * PER_NM3_TO_NANOMOLAR


def sss_mfpt(r_edges_nm: np.ndarray, cdf: np.ndarray, a_reac_nm: float, d_rel_nm2_per_ns: float,
             d_rel_profile: Callable[[np.ndarray], np.ndarray] | None = None) -> float:
    """Szabo-Schulten-Schulten mean first-passage time (ns) to R = a from an equilibrium start with R > a.

    One-dimensional diffusion in R with the equilibrium radial density p(R), reflecting at the largest R
    and absorbing at a (Szabo, Schulten & Schulten 1980):

        tau = 1 / (D S(a)) * integral_a^Rmax S(x)^2 / p(x) dx,   S(x) = integral_x^Rmax p(y) dy.

    Parameters
    ----------
    r_edges_nm : ndarray
        Increasing radii (nm) from a (first edge) to the largest R.
    cdf : ndarray
        P(R < r) at those radii (absolute probabilities; the last one is 1).
    a_reac_nm : float
        Reaction radius; must equal the first edge.
    d_rel_nm2_per_ns : float
        Relative diffusion coefficient of the chain ends.
    d_rel_profile : callable, optional
        D_rel(R) in nm^2/ns (replaces the constant; evaluated at the interval midpoints), e.g. with
        hydrodynamic interactions between the end beads. The formula becomes
        tau = 1 / S(a) integral S^2 / (p D) dx.

    Returns
    -------
    float
        tau in ns. The density is taken piecewise constant between edges (midpoint rule for the integral).
    """
    r = np.asarray(r_edges_nm, dtype=float)
    F = np.asarray(cdf, dtype=float)
    a = v.positive("a_reac_nm", a_reac_nm, "nm")
    D0 = v.positive("d_rel_nm2_per_ns", d_rel_nm2_per_ns, "nm^2/ns")
    if r.ndim != 1 or r.shape != F.shape or len(r) < 2:
        raise ValueError("r_edges_nm and cdf must be 1D arrays of equal length >= 2")
    if abs(r[0] - a) > 1e-9 * max(a, 1.0):
        raise ValueError(f"the first edge must be a_reac_nm = {a:g}, got {r[0]:g}")
    if np.any(np.diff(r) <= 0):
        raise ValueError("r_edges_nm must increase")
    total = F[-1]
    mass = np.diff(F)
    if np.any(mass <= 0):
        raise ValueError("the density must be positive in every interval (use wider intervals or more samples)")
    width = np.diff(r)
    p = mass / width
    s_right = total - F[1:]               # S at the right edge of each interval
    # S is linear inside an interval with constant density: integral of S^2 exactly
    s_left = s_right + mass
    D = D0 if d_rel_profile is None else np.asarray(d_rel_profile(0.5 * (r[1:] + r[:-1])), dtype=float)
    if np.any(~np.isfinite(D)) or np.any(D <= 0):
        raise ValueError("d_rel_profile must be finite and positive on [a, Rmax]")
    integral = np.sum(width * (s_left**2 + s_left * s_right + s_right**2) / 3.0 / (p * D))
    return float(integral / (total - F[0]))
