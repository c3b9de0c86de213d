"""Screened (Debye-Hueckel) electrostatics of DNA (seed paper section 2(b)(ii); Balaeff et al. 2003).

Physical model
--------------
* **Screening.** Debye length of a 1:1 salt of ionic strength I at temperature T,
  ``lambda_D = (8 pi l_B N_A I)^(-1/2)``, with the Bjerrum length ``l_B = e^2 / (4 pi eps0 eps_r k_B T)`` and
  the permittivity of water eps_r(T) of Malmberg & Maryott (1956). At 25 C: l_B = 0.7135 nm and
  lambda_D = 0.304 / sqrt(I / M) nm (0.96 nm at 100 mM, 1.92 nm at 25 mM, 3.04 nm at 10 mM).
* **Charge.** The bare charge of DNA is 2 e per base pair, 2 / 0.34 = 5.88 e/nm. The default
  (``charge_model="manning"``) reduces it by counterion condensation to the Manning value 1 / xi of the bare
  charge, with xi = l_B / (0.17 nm) = 4.2: nu = e / l_B = 1.40 e/nm (Manning 1978). ``"bare"`` keeps
  5.88 e/nm; ``"user"`` takes ``charge_e_per_nm``. ``"stigter"`` is the effective Debye-Hueckel charge of
  Stigter (1977): the line charge whose screened potential 2 l_B nu K0(kappa r) equals the far field of the
  nonlinear Poisson-Boltzmann potential of a cylinder of radius 1 nm carrying the bare charge; it depends on
  the ionic strength (:func:`stigter_charge_e_per_nm`). A charge density profile q(s) may be passed (zero
  inside a protein footprint, for example).
* **Interaction.** Point charges interact by q q' exp(-r/lambda_D) / (4 pi eps r) = kT l_B q q' exp(-r/lambda_D) / r
  (charges in e). A line charge is represented by point charges at quadrature nodes, q_i = nu(s_i) w_i.
  The self-interaction excludes pairs with |s - s'| < ``exclude_nm`` (default: the DNA diameter, 2 nm),
  where the line-charge model of a rod of finite thickness is not valid, and pairs beyond
  ``cutoff_debye`` Debye lengths (default 6: exp(-6) = 0.25 %).

Energies are in kT and forces in kT/nm (multiply by ``kT_pN_nm(T)`` for pN).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dnarod import _validate as v
from dnarod.units import (
    AVOGADRO_PER_MOL,
    BOLTZMANN_J_PER_K,
    DEFAULT_TEMPERATURE_K,
    DNA_RISE_NM,
    ELEMENTARY_CHARGE_C,
    VACUUM_PERMITTIVITY_F_PER_M,
)

import functools

CHARGE_MODELS = ("manning", "bare", "stigter", "user")
DNA_DIAMETER_NM = 2.0
"""Diameter of the DNA double helix used for the near-diagonal exclusion of the self-interaction."""
STIGTER_RADIUS_NM = DNA_DIAMETER_NM / 2
"""Radius of the charged cylinder in Stigter's (1977) Poisson-Boltzmann model of DNA (1.0 nm)."""


def water_relative_permittivity(temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Relative permittivity of water, Malmberg & Maryott (1956), valid 0-100 C (78.41 at 25 C)."""
    T = v.positive("temperature_K", temperature_K, "K")
    t = T - 273.15
    if not -10.0 <= t <= 110.0:
        raise ValueError(f"temperature_K must lie in [263.15, 383.15] K for water's permittivity, got {T:g} K")
    return 87.740 - 0.40008 * t + 9.398e-4 * t**2 - 1.410e-6 * t**3


def bjerrum_length_nm(temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Bjerrum length e^2 / (4 pi eps0 eps_r k_B T) of water in nm (0.7135 nm at 25 C)."""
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


def _pb_far_field(kappa_a: float, surface_field: float) -> float:
    """Amplitude A of the far field y -> A K0(x) of the cylindrical Poisson-Boltzmann equation.

    Solves y'' + y'/x = sinh y (x = kappa r, y = e psi / kT) outside x = kappa a with the Gauss condition
    y'(kappa a) = -surface_field (= 2 l_B nu / (kappa a)) by shooting inwards from x_f = kappa a + 30, where
    the solution is the linear tail A K0(x) (|y| < 1e-9 there); integrating inwards the growing solution is K0,
    the decaying one I0, so the integration is stable. A is found by bisection in log A (y'(kappa a) increases
    monotonically with A).
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq
    from scipy.special import k0, k1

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
    A = _pb_far_field(kappa * radius_nm, 2.0 * lb * bare_e_per_nm / (kappa * radius_nm))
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
    equation is solved here (:func:`_pb_far_field`) at the requested ionic strength and temperature, so the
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


@dataclass(frozen=True)
class DebyeHuckel:
    """Screened electrostatics at a given ionic strength and temperature.

    Parameters
    ----------
    ionic_strength_mM : float
        Ionic strength of a 1:1 salt in mM (>= 0; 0 means no screening).
    temperature_K : float
    charge_model : {"manning", "bare", "stigter", "user"}
        Linear charge density: Manning's 1/xi of the bare charge (default), the bare 2 e / 0.34 nm, Stigter's
        (1977) effective charge at this ionic strength (:func:`stigter_charge_e_per_nm`), or ``charge_e_per_nm``.
    charge_e_per_nm : float, optional
        Charge density for ``charge_model="user"``.
    cutoff_debye : float
        Interactions beyond this many Debye lengths are neglected (default 6).
    exclude_nm : float
        Self-interaction pairs closer than this in arclength are excluded (default 2 nm, the DNA diameter).
    """

    ionic_strength_mM: float
    temperature_K: float = DEFAULT_TEMPERATURE_K
    charge_model: str = "manning"
    charge_e_per_nm: float | None = None
    cutoff_debye: float = 6.0
    exclude_nm: float = DNA_DIAMETER_NM

    def __post_init__(self) -> None:
        v.nonnegative("ionic_strength_mM", self.ionic_strength_mM, "mM")
        v.positive("temperature_K", self.temperature_K, "K")
        v.positive("cutoff_debye", self.cutoff_debye)
        v.nonnegative("exclude_nm", self.exclude_nm, "nm")
        self.line_charge  # noqa: B018 (validates the charge model)

    @property
    def debye_length_nm(self) -> float:
        return debye_length_nm(self.ionic_strength_mM, self.temperature_K)

    @property
    def bjerrum_length_nm(self) -> float:
        return bjerrum_length_nm(self.temperature_K)

    @property
    def line_charge(self) -> float:
        """DNA linear charge density in e/nm (magnitude)."""
        return dna_charge_e_per_nm(self.charge_model, self.temperature_K, self.charge_e_per_nm,
                                   self.ionic_strength_mM)

    @property
    def kappa(self) -> float:
        lam = self.debye_length_nm
        return 0.0 if math.isinf(lam) else 1.0 / lam

    @property
    def cutoff_nm(self) -> float:
        return self.cutoff_debye * self.debye_length_nm

    def chain_kernel_args(self, segment_nm: float, exclude_neighbors: int = 1) -> tuple | None:
        """Parameters of the segment-segment interaction of a discrete chain with bonds of ``segment_nm``.

        Each segment's charge nu b is split into nq = clamp(ceil(2 b / lambda_D), 2, 32) equal point charges
        (midpoint rule, spacing at most half a Debye length); segments closer than ``exclude_neighbors + 1``
        in index do not interact (bonded neighbours: their interaction belongs to the bending stiffness).
        Returns None at infinite ionic strength (no interaction).
        """
        b = v.positive("segment_nm", segment_nm, "nm")
        ex = v.integer("exclude_neighbors", exclude_neighbors, 0)
        if self.kappa == math.inf:
            return None
        lam = self.debye_length_nm
        nq = 32 if math.isinf(lam) else int(min(32, max(2, math.ceil(2.0 * b / lam))))
        cutoff = self.cutoff_nm if math.isfinite(self.cutoff_nm) else 1e300
        return (nq, self.line_charge * b / nq, self.kappa, cutoff, self.bjerrum_length_nm, ex)

    def describe(self) -> dict:
        return {"ionic_strength_mM": self.ionic_strength_mM, "debye_length_nm": self.debye_length_nm,
                "charge_model": self.charge_model, "charge_e_per_nm": self.charge_e_per_nm,
                "line_charge_e_per_nm": self.line_charge,
                "bjerrum_length_nm": self.bjerrum_length_nm, "cutoff_debye": self.cutoff_debye,
                "exclude_nm": self.exclude_nm}

    def self_energy_forces(self, points_nm: np.ndarray, charges_e: np.ndarray, s_nm: np.ndarray | None = None,
                           threads: int = 0, period_nm: float | None = None) -> tuple[float, np.ndarray]:
        """Self-interaction of point charges: energy (kT) and forces (kT/nm), shape (M, 3).

        Parameters
        ----------
        points_nm : ndarray, shape (M, 3)
        charges_e : ndarray, shape (M,)
            Charges in e (for a line charge: density times quadrature weight).
        s_nm : ndarray, shape (M,), optional
            Arclength of each point; pairs with |s - s'| < ``exclude_nm`` are excluded.
        period_nm : float, optional
            Contour length of a closed ring: the arclength distance is then periodic,
            min(|s - s'|, period - |s - s'|), so that points on both sides of s = 0 = L are neighbours.
        """
        from dnarod import _core

        x, q = _points_and_charges(points_nm, charges_e, "points_nm", "charges_e")
        s = None if s_nm is None else np.ascontiguousarray(s_nm, dtype=float)
        if s is not None and s.shape != (len(x),):
            raise ValueError(f"s_nm must have shape ({len(x)},), got {s.shape}")
        if self.kappa == math.inf:
            return 0.0, np.zeros_like(x)
        e, f = _core.dh_self(x, q, s, self.exclude_nm, self.kappa, self.cutoff_nm, self.bjerrum_length_nm,
                             v.threads("threads", threads), _period(period_nm))
        return float(e), np.asarray(f)

    def self_force_jacobian(self, points_nm: np.ndarray, charges_e: np.ndarray, s_nm: np.ndarray | None = None,
                            threads: int = 0, period_nm: float | None = None) -> np.ndarray:
        """Dense Jacobian dF/dx (3M, 3M) of :meth:`self_energy_forces` (kT/nm^2), for Newton solvers."""
        from dnarod import _core

        x, q = _points_and_charges(points_nm, charges_e, "points_nm", "charges_e")
        s = None if s_nm is None else np.ascontiguousarray(s_nm, dtype=float)
        return np.asarray(_core.dh_self_jacobian(x, q, s, self.exclude_nm, self.kappa, self.cutoff_nm,
                                                 self.bjerrum_length_nm, v.threads("threads", threads),
                                                 _period(period_nm)))

    def external_energy_forces(self, points_nm: np.ndarray, charges_e: np.ndarray, sources_nm: np.ndarray,
                               source_charges_e: np.ndarray, threads: int = 0) -> tuple[float, np.ndarray]:
        """Interaction with fixed charges (e.g. the phosphates of protein-bound DNA): energy (kT), forces (kT/nm)."""
        from dnarod import _core

        x, q = _points_and_charges(points_nm, charges_e, "points_nm", "charges_e")
        y, qy = _points_and_charges(sources_nm, source_charges_e, "sources_nm", "source_charges_e")
        if self.kappa == math.inf or len(y) == 0:
            return 0.0, np.zeros_like(x)
        e, f = _core.dh_external(x, q, y, qy, self.kappa, self.cutoff_nm, self.bjerrum_length_nm,
                                 v.threads("threads", threads))
        return float(e), np.asarray(f)


def _period(period_nm: float | None) -> float:
    """The kernel's period argument: 0 for an open rod."""
    return 0.0 if period_nm is None else v.positive("period_nm", period_nm, "nm")


def _points_and_charges(points, charges, pname: str, qname: str) -> tuple[np.ndarray, np.ndarray]:
    if points is None:
        raise ValueError(f"{pname} is required: charges need positions")
    x = np.ascontiguousarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{pname} must have shape (n, 3), got {x.shape}")
    q = np.ascontiguousarray(charges, dtype=float)
    if q.shape != (len(x),):
        raise ValueError(f"{qname} must have shape ({len(x)},) to match {pname}, got {q.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(q))):
        raise ValueError(f"{pname} and {qname} must be finite")
    return x, q


def line_charges(s_nm: np.ndarray, density_e_per_nm: float | np.ndarray) -> np.ndarray:
    """Point charges (e) of a line charge sampled at nodes s (trapezoidal weights), for any density profile."""
    s = np.asarray(s_nm, dtype=float)
    if s.ndim != 1 or len(s) < 2 or np.any(np.diff(s) <= 0):
        raise ValueError("s_nm must be an increasing 1D array of at least 2 nodes")
    w = np.empty_like(s)
    d = np.diff(s)
    w[0], w[-1] = d[0] / 2, d[-1] / 2
    w[1:-1] = (d[:-1] + d[1:]) / 2
    return w * np.broadcast_to(np.asarray(density_e_per_nm, dtype=float), s.shape)
