"""Screening and charge of DNA in a 1:1 salt: Bjerrum and Debye lengths, and the four charge models.

* **Screening.** Debye length of a 1:1 salt of ionic strength I at temperature T,
  ``lambda_D = (8 pi l_B N_A I)^(-1/2)``, with the Bjerrum length ``l_B = e^2 / (4 pi eps0 eps_r k_B T)`` and
  the permittivity of water eps_r(T) of Malmberg & Maryott (1956). At 25 C: eps_r = 78.30, l_B = 0.7158 nm
  and lambda_D = 0.3038 / sqrt(I / M) nm (0.961 nm at 100 mM, 1.922 nm at 25 mM, 3.038 nm at 10 mM);
  docs/electrostatics.md quotes these numbers and tests/test_electrostatics.py checks them against this code.
* **Charge.** The bare charge of DNA is 2 e per base pair, 2 / 0.34 = 5.88 e/nm. ``"manning"`` (the default)
  reduces it by counterion condensation to 1 / xi of the bare charge, xi = l_B / (0.17 nm) = 4.21:
  nu = e / l_B = 1.397 e/nm (Manning 1978). ``"bare"`` keeps 5.88 e/nm; ``"user"`` takes ``charge_e_per_nm``.
  ``"stigter"`` is the effective Debye-Hueckel charge of Stigter (1977): the line charge whose screened
  potential 2 l_B nu K0(kappa r) equals the far field of the nonlinear Poisson-Boltzmann potential of a
  cylinder of radius 1 nm carrying the bare charge; it depends on the ionic strength
  (:func:`stigter_charge_e_per_nm`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import k0, k1

from dnarod import _validate as v
from dnarod.units import (
    AVOGADRO_PER_MOL,
    BOLTZMANN_J_PER_K,
    DEFAULT_TEMPERATURE_K,
    DNA_RISE_NM,
    DNA_STERIC_DIAMETER_NM,
    ELEMENTARY_CHARGE_C,
    VACUUM_PERMITTIVITY_F_PER_M,
)

__all__ = ["CHARGE_MODELS", "DNA_DIAMETER_NM", "STIGTER_RADIUS_NM", "water_relative_permittivity",
           "bjerrum_length_nm", "debye_length_nm", "pb_far_field_amplitude", "stigter_charge_e_per_nm",
           "dna_charge_e_per_nm"]

CHARGE_MODELS = ("manning", "bare", "stigter", "user")
"""Names of the charge models of :func:`dna_charge_e_per_nm`."""
DNA_DIAMETER_NM = DNA_STERIC_DIAMETER_NM
"""Diameter of the double helix (``dnarod.units.DNA_STERIC_DIAMETER_NM``, 2 nm): the default arclength exclusion
of the self-interaction and twice Stigter's cylinder radius."""
STIGTER_RADIUS_NM = DNA_DIAMETER_NM / 2
"""Radius of the charged cylinder in Stigter's (1977) Poisson-Boltzmann model of DNA (1.0 nm)."""


def water_relative_permittivity(temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Relative permittivity of water, Malmberg & Maryott (1956), valid 0-100 C (78.30 at 25 C)."""
    T = v.positive("temperature_K", temperature_K, "K")
    t = T - 273.15
    if not -10.0 <= t <= 110.0:
        raise ValueError(f"temperature_K must lie in [263.15, 383.15] K for water's permittivity, got {T:g} K")
    return 87.740 - 0.40008 * t + 9.398e-4 * t**2 - 1.410e-6 * t**3


def bjerrum_length_nm(temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Bjerrum length e^2 / (4 pi eps0 eps_r k_B T) of water in nm (0.7158 nm at 25 C)."""
    T = v.positive("temperature_K", temperature_K, "K")
    eps = water_relative_permittivity(T)
    lb_m = ELEMENTARY_CHARGE_C**2 / (4 * math.pi * VACUUM_PERMITTIVITY_F_PER_M * eps * BOLTZMANN_J_PER_K * T)
    return lb_m * 1e9


def debye_length_nm(ionic_strength_mM: float, temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Debye screening length in nm of a 1:1 electrolyte of ionic strength ``ionic_strength_mM`` (mM).

    Returns ``inf`` for zero ionic strength (no screening).

    Examples
    --------
    >>> round(debye_length_nm(100.0), 3)
    0.961
    """
    I = v.nonnegative("ionic_strength_mM", ionic_strength_mM, "mM")
    if I == 0.0:
        return math.inf
    n_per_nm3 = I * 1e-3 * AVOGADRO_PER_MOL / 1e24  # mol/L -> ions pairs per nm^3
    return 1.0 / math.sqrt(8 * math.pi * bjerrum_length_nm(temperature_K) * n_per_nm3)


def pb_far_field_amplitude(kappa_a: float, surface_field: float) -> float:
    """Amplitude A of the far field y -> A K0(x) of the cylindrical Poisson-Boltzmann equation (dimensionless).

    Solves y'' + y'/x = sinh y (x = kappa r, y = e psi / kT) outside x = kappa a with the Gauss condition
    y'(kappa a) = -surface_field (= 2 l_B nu / (kappa a)) by shooting inwards from x_f = kappa a + 30, where
    the solution is the linear tail A K0(x) (|y| < 1e-9 there); integrating inwards the growing solution is K0,
    the decaying one I0, so the integration is stable. A is found by bisection in log A (y'(kappa a) increases
    monotonically with A).
    """
    xa, xf = kappa_a, kappa_a + 30.0

    def slope(logA: float) -> float:
        A = math.exp(logA)
        # y is clipped in sinh: a trial A far too large overshoots (|y| -> 60, beyond any physical surface
        # potential) and is reported as such instead of overflowing
        sol = solve_ivp(lambda x, y: [y[1], math.sinh(min(max(y[0], -60.0), 60.0)) - y[1] / x], (xf, xa),
                        [A * k0(xf), -A * k1(xf)], method="LSODA", rtol=1e-11, atol=1e-13 * A * k0(xf))
        if sol.status != 0 or not np.all(np.isfinite(sol.y)) or np.abs(sol.y[0]).max() >= 60.0:
            return 1e6
        return -sol.y[1, -1] - surface_field

    lo, hi = -30.0, 25.0
    return math.exp(brentq(slope, lo, hi, xtol=1e-13, rtol=1e-12))


@functools.lru_cache(maxsize=512)
def _stigter(ionic_strength_mM: float, temperature_K: float, bare_e_per_nm: float, radius_nm: float) -> float:
    lb = bjerrum_length_nm(temperature_K)
    kappa = 1.0 / debye_length_nm(ionic_strength_mM, temperature_K)
    A = pb_far_field_amplitude(kappa * radius_nm, 2.0 * lb * bare_e_per_nm / (kappa * radius_nm))
    return A / (2.0 * lb)


def stigter_charge_e_per_nm(ionic_strength_mM: float, temperature_K: float = DEFAULT_TEMPERATURE_K, *,
                            bare_e_per_nm: float = 2.0 / DNA_RISE_NM, radius_nm: float = STIGTER_RADIUS_NM) -> float:
    """Effective Debye-Hueckel line charge of DNA (e/nm) after Stigter (1977).

    Stigter, D. (1977) Biopolymers 16, 1435-1448, "Interactions of highly charged colloidal cylinders with
    applications to double-stranded DNA": DNA is a cylinder of radius a = 1.0 nm with its bare charge
    (2 e per 0.34 nm) on the surface, in a 1:1 electrolyte described by the nonlinear Poisson-Boltzmann
    equation. Far from the cylinder the potential is screened, psi -> A K0(kappa r) kT/e, exactly as around a
    Debye-Hueckel line charge nu_eff, whose potential is 2 l_B nu_eff K0(kappa r). The effective charge
    ``nu_eff = A / (2 l_B)`` is what the line-charge Debye-Hueckel model of this module needs to reproduce
    the PB interaction of distant segments (Stigter's effective charge; used for DNA simulations by, e.g.,
    Vologodskii & Cozzarelli 1995 and Klenin et al. 1998). No tabulated literature numbers are used: the PB
    equation is solved here (:func:`pb_far_field_amplitude`) at the requested ionic strength and temperature, so the
    charge follows the salt in a continuation.

    For a weakly charged cylinder PB is linear and nu_eff = nu / (kappa a K1(kappa a)) (the linear
    Debye-Hueckel cylinder; tested). For DNA the nonlinear screening near the surface (counterion
    condensation) makes nu_eff far smaller than the bare charge: 2.38 e/nm at 10 mM, 3.08 at 25 mM and 5.62 at
    100 mM at 25 C (computed), against Manning's salt-independent 1.40 e/nm.

    Parameters
    ----------
    ionic_strength_mM : float
        Ionic strength (mM, > 0: the effective charge is a property of the screened far field).
    temperature_K : float
        Temperature (K).
    bare_e_per_nm, radius_nm : float
        Bare charge density (e/nm, default 2 e / 0.34 nm) and radius (nm, default 1.0) of the cylinder.
    """
    I = v.positive("ionic_strength_mM", ionic_strength_mM, "mM")
    return _stigter(I, v.positive("temperature_K", temperature_K, "K"),
                    v.positive("bare_e_per_nm", bare_e_per_nm, "e/nm"), v.positive("radius_nm", radius_nm, "nm"))


def dna_charge_e_per_nm(charge_model: str = "manning", temperature_K: float = DEFAULT_TEMPERATURE_K,
                        charge_e_per_nm: float | None = None, ionic_strength_mM: float | None = None) -> float:
    """Linear charge density (e/nm, magnitude) of DNA under the chosen charge model.

    ``"stigter"`` needs ``ionic_strength_mM`` (> 0); ``"user"`` needs ``charge_e_per_nm``.
    """
    model = v.choice("charge_model", charge_model, CHARGE_MODELS)
    bare = 2.0 / DNA_RISE_NM
    if model == "bare":
        return bare
    if model == "manning":
        xi = bjerrum_length_nm(temperature_K) * bare
        return bare / xi
    if model == "stigter":
        if ionic_strength_mM is None or not ionic_strength_mM > 0:
            raise ValueError(f"charge_model='stigter' needs ionic_strength_mM > 0 mM (the effective charge is that "
                             f"of the screened far field), got ionic_strength_mM={ionic_strength_mM}")
        return stigter_charge_e_per_nm(ionic_strength_mM, temperature_K)
    if charge_e_per_nm is None:
        raise ValueError("charge_model='user' needs charge_e_per_nm (e/nm)")
    return v.nonnegative("charge_e_per_nm", charge_e_per_nm, "e/nm")
