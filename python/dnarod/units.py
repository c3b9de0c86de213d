"""Physical constants, unit conventions and DNA defaults.

dnarod works in **nm** (length), **ns** (time) and **pN nm** (energy; forces in pN, torques in pN nm).
Thermal energies are given in kT at a stated temperature: ``kT_pN_nm(298.15)`` is 4.116 pN nm.
This is the only module that holds physical constants; every other module imports them from here.

Derived units used across the package
-------------------------------------
* viscosity: 1 mPa s = 1 pN ns / nm^2 (so the default water viscosity is 0.89 or 1.0 in these units)
* diffusion coefficient: nm^2 / ns
* concentration: 1 nm^-3 = 1.66054 M (``PER_NM3_TO_NANOMOLAR`` converts to nM)
"""

from __future__ import annotations

import math

from dnarod._validate import positive

# --- exact SI constants (2019 redefinition) -------------------------------------------------------
BOLTZMANN_J_PER_K = 1.380649e-23
AVOGADRO_PER_MOL = 6.02214076e23
ELEMENTARY_CHARGE_C = 1.602176634e-19
VACUUM_PERMITTIVITY_F_PER_M = 8.8541878188e-12  # CODATA 2022

# --- conversions --------------------------------------------------------------------------------
J_TO_PN_NM = 1e21
"""1 J = 1e21 pN nm."""
MPA_S_TO_PN_NS_PER_NM2 = 1.0
"""1 mPa s = 1e-3 N s m^-2 = 1 pN ns nm^-2."""
PER_NM3_TO_MOLAR = 1e24 / AVOGADRO_PER_MOL
"""Number density 1 nm^-3 expressed in mol/L (1.66054 M)."""
PER_NM3_TO_NANOMOLAR = PER_NM3_TO_MOLAR * 1e9
ANGSTROM_NM = 0.1

# --- defaults of the model (seed paper, section 2) -----------------------------------------------
DEFAULT_TEMPERATURE_K = 298.15
DEFAULT_VISCOSITY_MPA_S = 1.0
"""Water viscosity used by the Brownian dynamics (the paper's solvent; 0.89 mPa s at 25 C is also common)."""
DNA_PERSISTENCE_LENGTH_NM = 50.0
"""Bending persistence length l_p (Strick et al. 2000; Olson 1996), A = kT l_p."""
DNA_TWIST_PERSISTENCE_LENGTH_NM = 75.0
"""Twisting persistence length, C = kT l_twist (A/C = 2/3)."""
DNA_RISE_NM = 0.34
"""Rise per base pair of B-DNA."""
DNA_BP_PER_TURN = 10.5
"""Helical repeat of B-DNA in solution (bp per turn), giving the intrinsic twist 2 pi / (10.5 * 0.34 nm)."""
DNA_HYDRODYNAMIC_DIAMETER_NM = 2.4
"""Hydrodynamic diameter of DNA used for the drag of the bead-rod chain (Klenin et al. 1998)."""

DNA_STERIC_DIAMETER_NM = 2.0
"""Steric diameter of the B-DNA duplex (phosphate to phosphate ~2.0 nm): two parts of a loop whose axes come
closer than this overlap."""
WATER_RELATIVE_PERMITTIVITY_25C = 78.4

# --- atomic DNA structure (Angstrom and degrees, the 3DNA convention used by dnarod.structure) ----------
DNA_O3P_BOND_ANGSTROM = 1.607
"""Ideal O3'-P bond length of the sugar-phosphate backbone (Parkinson et al. 1996, Acta Cryst D52:57)."""


def kT_pN_nm(temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Thermal energy k_B T in pN nm.

    Parameters
    ----------
    temperature_K : float
        Absolute temperature in K, > 0.

    Returns
    -------
    float
        k_B T in pN nm (4.1164 at 298.15 K).

    Examples
    --------
    >>> round(kT_pN_nm(298.15), 4)
    4.1164
    """
    positive("temperature_K", temperature_K)
    return BOLTZMANN_J_PER_K * temperature_K * J_TO_PN_NM


def intrinsic_twist_rad_per_nm(bp_per_turn: float = DNA_BP_PER_TURN, rise_nm: float = DNA_RISE_NM) -> float:
    """Intrinsic twist density omega_0 = 2 pi / (bp_per_turn * rise) of B-DNA in rad/nm (1.76 by default)."""
    positive("bp_per_turn", bp_per_turn)
    positive("rise_nm", rise_nm)
    return 2.0 * math.pi / (bp_per_turn * rise_nm)
