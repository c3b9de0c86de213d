"""Hydrodynamic interactions of the bead-rod chain: Rotne-Prager-Yamakawa (RPY) beads, the Kirkwood
centre-of-mass diffusion coefficient and the default bead radius.

RPY pair mobility of beads of radius a (viscosity eta), r = |x_i - x_j|:

    r >= 2a:  M_ij = 1/(8 pi eta r) [(1 + 2a^2/(3r^2)) I + (1 - 2a^2/r^2) rr/r^2],   tr(M_ij)/3 = 1/(6 pi eta r)
    r <  2a:  M_ij = 1/(6 pi eta a) [(1 - 9r/(32a)) I + (3r/(32a)) rr/r^2],         tr(M_ij)/3 = (1 - r/(4a))/(6 pi eta a)

The short-time centre-of-mass diffusion coefficient of a configuration is the Kirkwood value
D_K = kT / (N+1)^2 sum_ij tr(M_ij) / 3 (exact for the Ermak-McCammon noise configuration by configuration);
its equilibrium average needs <1/r_ij> only (all pairs at r >= 2a).

Default bead radius (Klenin et al.'s criterion carried over to HI): the straight chain's Kirkwood D equals the
translational diffusion coefficient of the cylinder of the DNA hydrodynamic diameter (Tirado & Garcia de la
Torre), as the freely draining bead friction does without HI:

    kT / (6 pi eta (N+1)^2) [(N+1)/a + S] = kT / zeta_cyl,   S = sum_{i != j} 1 / (b |i - j|)
    =>  a = (N + 1) / ((N + 1) / r_fric - S),   r_fric = zeta_cyl / (6 pi eta (N + 1)).
"""

from __future__ import annotations

import math

import numpy as np

from dnarod import _validate as v
from dnarod.stats import Estimate
from dnarod.units import MPA_S_TO_PN_NS_PER_NM2


def cylinder_friction(length_nm: float, diameter_nm: float, viscosity_mPa_s: float) -> float:
    """Orientation-averaged translational friction (pN ns/nm) of a cylinder (Tirado & Garcia de la Torre 1979)."""
    L = v.positive("length_nm", length_nm, "nm")
    d = v.positive("hydrodynamic_diameter_nm", diameter_nm, "nm")
    eta = v.positive("viscosity_mPa_s", viscosity_mPa_s, "mPa s") * MPA_S_TO_PN_NS_PER_NM2
    p = L / d
    if p < 2.0:
        raise ValueError(f"the cylinder drag formula needs length/diameter >= 2, got {p:.3g} "
                         f"(length_nm={L:g}, hydrodynamic_diameter_nm={d:g})")
    nu = 0.312 + 0.565 / p - 0.100 / p**2
    return 3.0 * math.pi * eta * L / (math.log(p) + nu)


HYDRODYNAMICS = ("none", "rpy")
NOISE_METHODS = ("auto", "cholesky", "lanczos")
LANCZOS_FROM_BEADS = 50
"""``noise_method="auto"`` uses the Lanczos square root from this many beads on (the measured crossover with
the Cholesky factor, benchmarks/bench_bd.py)."""


def rpy_trace_third(r_nm: np.ndarray, radius_nm: float, viscosity_pN_ns_per_nm2: float) -> np.ndarray:
    """tr(M_ij) / 3 (nm / (pN ns)) of the RPY pair mobility at separations r (both branches)."""
    r = np.asarray(r_nm, dtype=float)
    a, eta = radius_nm, viscosity_pN_ns_per_nm2
    far = 1.0 / (6.0 * math.pi * eta * np.maximum(r, 1e-300))
    near = (1.0 - r / (4.0 * a)) / (6.0 * math.pi * eta * a)
    return np.where(r >= 2.0 * a, far, near)


def kirkwood_diffusion(x_nm: np.ndarray, radius_nm: float, viscosity_pN_ns_per_nm2: float, kT_pN_nm: float) -> np.ndarray:
    """Kirkwood centre-of-mass diffusion coefficient (nm^2/ns) of each configuration of x (..., n, 3)."""
    x = np.asarray(x_nm, dtype=float)
    n = x.shape[-2]
    d = np.linalg.norm(x[..., :, None, :] - x[..., None, :, :], axis=-1)
    off = ~np.eye(n, dtype=bool)
    pair = np.where(off, rpy_trace_third(np.where(off, d, 1.0), radius_nm, viscosity_pN_ns_per_nm2), 0.0)
    self_term = n / (6.0 * math.pi * viscosity_pN_ns_per_nm2 * radius_nm)
    return kT_pN_nm * (self_term + pair.sum(axis=(-1, -2))) / n**2


def straight_chain_kirkwood(n_beads: int, spacing_nm: float, radius_nm: float, viscosity_pN_ns_per_nm2: float,
                            kT_pN_nm: float) -> float:
    """The analytic Kirkwood D (nm^2/ns) of a straight chain of n beads at the given spacing (>= 2a):
    kT / (6 pi eta n^2) [n / a + 2 sum_{k=1}^{n-1} (n - k) / (k b)]."""
    if spacing_nm < 2.0 * radius_nm:
        raise ValueError(f"the straight-chain formula needs spacing_nm >= 2 radius_nm, got {spacing_nm:g} and {radius_nm:g}")
    k = np.arange(1, n_beads)
    s = 2.0 * float(np.sum((n_beads - k) / (k * spacing_nm)))
    return kT_pN_nm * (n_beads / radius_nm + s) / (6.0 * math.pi * viscosity_pN_ns_per_nm2 * n_beads**2)


def matched_bead_radius(n_segments: int, segment_nm: float, stokes_radius_nm: float) -> float:
    """The RPY bead radius (nm) whose straight chain has the Kirkwood D of the freely draining chain of beads of
    Stokes radius ``stokes_radius_nm`` (the cylinder's D); see the module docstring."""
    nb = n_segments + 1
    k = np.arange(1, nb)
    s = 2.0 * float(np.sum((nb - k) / (k * segment_nm)))
    denom = nb / stokes_radius_nm - s
    if denom <= 0 or nb / denom > 0.5 * segment_nm:
        raise ValueError(f"no RPY bead radius <= b/2 = {0.5 * segment_nm:g} nm reproduces the cylinder drag of this "
                         f"chain (Stokes radius {stokes_radius_nm:.3g} nm); pass hydro_radius_nm explicitly")
    return nb / denom


def kirkwood_average(configurations_nm: np.ndarray, radius_nm: float, viscosity_pN_ns_per_nm2: float,
                     kT_pN_nm: float) -> Estimate:
    """Equilibrium average of the Kirkwood D over independent configurations (n_conf, n, 3), with its
    standard error."""
    dk = kirkwood_diffusion(configurations_nm, radius_nm, viscosity_pN_ns_per_nm2, kT_pN_nm)
    return Estimate(float(dk.mean()), float(dk.std(ddof=1) / math.sqrt(len(dk))) if len(dk) > 1 else float("nan"))


def rpy_matrix(x_nm: np.ndarray, radius_nm: float, viscosity_pN_ns_per_nm2: float) -> np.ndarray:
    """Dense RPY mobility (..., 3n, 3n) in nm / (pN ns) of configurations x (..., n, 3), NumPy (the reference
    of the compiled one and of the NumPy Ermak-McCammon baseline in benchmarks/bench_bd.py)."""
    x = np.asarray(x_nm, dtype=float)
    n = x.shape[-2]
    a, eta = radius_nm, viscosity_pN_ns_per_nm2
    rv = x[..., :, None, :] - x[..., None, :, :]
    r = np.linalg.norm(rv, axis=-1)
    eye_n = np.eye(n, dtype=bool)
    rs = np.where(eye_n, 1.0, r)
    rr = rv[..., :, :, :, None] * rv[..., :, :, None, :] / (rs * rs)[..., None, None]
    c = 1.0 / (8.0 * math.pi * eta * rs)
    far_a, far_b = c * (1 + 2 * a * a / (3 * rs * rs)), c * (1 - 2 * a * a / (rs * rs))
    s = 1.0 / (6.0 * math.pi * eta * a)
    near_a, near_b = s * (1 - 9 * rs / (32 * a)), s * 3 * rs / (32 * a)
    far = rs >= 2 * a
    A = np.where(eye_n, s, np.where(far, far_a, near_a))
    B = np.where(eye_n, 0.0, np.where(far, far_b, near_b))
    blocks = A[..., None, None] * np.eye(3) + B[..., None, None] * rr
    return np.swapaxes(blocks, -3, -2).reshape(*x.shape[:-2], 3 * n, 3 * n)


def constrained_kirkwood(configurations_nm: np.ndarray, radius_nm: float, viscosity_pN_ns_per_nm2: float,
                         kT_pN_nm: float, chunk: int = 256) -> Estimate:
    """Short-time centre-of-mass diffusion coefficient of the bead-rod chain with RPY (nm^2/ns), averaged over
    independent configurations: D = kT / (3 n^2) sum_alpha e_alpha^T M_S e_alpha, M_S = M - M C^T K^-1 C M,
    K = C M C^T (e_alpha: unit translation of every bead along alpha).

    The bond constraints' forces sum to zero but, through the pair mobilities, move the centre of mass, so
    the constrained chain's short-time D lies slightly below the Kirkwood value of the same configurations
    (:func:`kirkwood_diffusion`); freely draining they coincide.
    """
    xs = np.asarray(configurations_nm, dtype=float)
    n = xs.shape[1]
    out = []
    for k in range(0, len(xs), chunk):
        x = xs[k:k + chunk]
        M = rpy_matrix(x, radius_nm, viscosity_pN_ns_per_nm2)
        u = np.diff(x, axis=1)                                  # (m, n-1, 3)
        C = np.zeros((len(x), n - 1, 3 * n))
        for i in range(n - 1):
            C[:, i, 3 * i:3 * i + 3] = -u[:, i]
            C[:, i, 3 * i + 3:3 * i + 6] = u[:, i]
        CM = C @ M
        K = CM @ np.swapaxes(C, -1, -2)
        e = np.zeros((3 * n, 3))
        for al in range(3):
            e[al::3, al] = 1.0
        Me = M @ e                                              # (m, 3n, 3)
        CMe = C @ Me
        q = np.einsum("mia,mia->m", CMe, np.linalg.solve(K, CMe))
        out.append(kT_pN_nm * (np.einsum("ia,mia->m", e, Me) - q) / (3 * n * n))
    d = np.concatenate(out)
    return Estimate(float(d.mean()), float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan"))


def relative_diffusion(r_nm: np.ndarray, radius_nm: float, viscosity_pN_ns_per_nm2: float, kT_pN_nm: float) -> np.ndarray:
    """Relative diffusion coefficient (nm^2/ns) along the line of centres of two RPY beads at distance r:
    2 kT (1/(6 pi eta a) - M_par(r)), M_par = (1 - 2a^2/(3 r^2)) / (4 pi eta r) for r >= 2a and
    (1 - 3r/(16a)) / (6 pi eta a) for r < 2a."""
    r = np.asarray(r_nm, dtype=float)
    a, eta = radius_nm, viscosity_pN_ns_per_nm2
    s = 1.0 / (6.0 * math.pi * eta * a)
    rs = np.maximum(r, 1e-300)
    par = np.where(r >= 2 * a, (1 - 2 * a * a / (3 * rs * rs)) / (4 * math.pi * eta * rs), s * (1 - 3 * r / (16 * a)))
    return 2.0 * kT_pN_nm * (s - par)
