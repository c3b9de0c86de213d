"""Closed-form positional J factors of the continuum worm-like chain (independent references for the MC).

All functions take lengths in nm and return number densities in nm^-3 (times ``units.PER_NM3_TO_MOLAR``
for mol/L).
"""

from __future__ import annotations

import math

import numpy as np

from dnarod import _validate as V
from dnarod.jfactor.chain import TwistedChain

__all__ = ["shimada_yamakawa_j", "daniels_j", "gaussian_j", "discrete_persistence_length"]


def shimada_yamakawa_j(length_nm: float, lp_nm: float) -> float:
    """Shimada & Yamakawa (1984) ring-closure density of the stiff worm-like chain (nm^-3).

    J = 112.04 k^2 exp(0.246 / k - 14.054 k) / L^3, k = l_p / L, valid for k > 1/8 (L < 8 l_p); the
    form of methods-finite-temperature.md. Shimada & Yamakawa write 896.32 L^-5 exp(-14.054 / L + 0.246 L)
    in reduced units; 112.04 = 896.32 / 8 is the prefactor in nm^-3 with k = l_p / L that the exact MC of
    the discrete chain (tests/test_jfactor_mc.py) reproduces to ~3 % at L = 2 l_p (896.32 is 8x off).
    """
    L = V.positive("length_nm", length_nm, "nm")
    k = V.positive("lp_nm", lp_nm, "nm") / L
    return 112.04 * k * k * math.exp(0.246 / k - 14.054 * k) / L**3


def gaussian_j(length_nm: float, lp_nm: float) -> float:
    """Jacobson-Stockmayer Gaussian J = (3 / (2 pi <R^2>))^(3/2) with the WLC <R^2> (nm^-3)."""
    L = V.positive("length_nm", length_nm, "nm")
    lp = V.positive("lp_nm", lp_nm, "nm")
    r2 = 2 * lp * L * (1 - (lp / L) * (1 - math.exp(-L / lp)))
    return (3 / (2 * math.pi * r2)) ** 1.5


def daniels_j(length_nm: float, lp_nm: float) -> float:
    """Daniels' first correction to the Gaussian at R = 0: (3 / (2 pi L b))^(3/2) (1 - 5 b / (8 L)), b = 2 l_p.

    (Yamakawa, Helical Wormlike Chains in Polymer Solutions, the Daniels distribution at R = 0; error
    O((b / L)^2).)
    """
    L = V.positive("length_nm", length_nm, "nm")
    b = 2 * V.positive("lp_nm", lp_nm, "nm")
    return (3 / (2 * math.pi * L * b)) ** 1.5 * (1 - 5 * b / (8 * L))


def discrete_persistence_length(chain: TwistedChain, n_quad: int = 4000) -> float:
    """Tangent persistence length -ds / ln<cos beta> (nm) of step 0 of a chain with isotropic bending.

    The bend angle beta of a step has the density exp(-k beta^2 / 2) sin(beta) on [0, pi] (Haar measure in
    the strain coordinates), so <cos beta> is a 1-d quadrature. It is A / kT to O(ds / l_p).
    """
    k = float(chain.stiffness[0, 0])
    beta = np.linspace(0.0, math.pi, V.integer("n_quad", n_quad, 10) + 1)
    w = np.exp(-0.5 * k * beta**2) * np.sin(beta)
    mean_cos = float(np.trapezoid(w * np.cos(beta), beta) / np.trapezoid(w, beta))
    return -chain.ds_nm / math.log(mean_cos)
