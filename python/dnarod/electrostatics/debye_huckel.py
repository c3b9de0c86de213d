"""Screened Coulomb interactions of point charges: the :class:`DebyeHuckel` model and its Rust kernels.

Point charges interact by q q' exp(-r/lambda_D) / (4 pi eps r) = kT l_B q q' exp(-r/lambda_D) / r (charges in e).
A line charge is represented by point charges at quadrature nodes, q_i = nu(s_i) w_i (:func:`line_charges`).
The self-interaction excludes pairs with |s - s'| < ``exclude_nm`` (default: the DNA diameter, 2 nm), where
the line-charge model of a rod of finite thickness is not valid, and pairs beyond ``cutoff_debye`` Debye
lengths (default 6: exp(-6) = 0.25 %). Energies are in kT and forces in kT/nm (multiply by ``kT_pN_nm(T)``
for pN). The sums run in Rust (``src/elec.rs``: a cell list, all cores).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dnarod import _core
from dnarod import _validate as v
from dnarod.electrostatics.chain import chain_kernel_args
from dnarod.electrostatics.screening import DNA_DIAMETER_NM, bjerrum_length_nm, debye_length_nm, dna_charge_e_per_nm
from dnarod.units import DEFAULT_TEMPERATURE_K

__all__ = ["DebyeHuckel", "line_charges"]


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
        """Parameters of the segment-segment interaction of a discrete chain with bonds of ``segment_nm`` (nm).

        See :func:`dnarod.electrostatics.chain.chain_kernel_args`; None at infinite ionic strength.
        """
        return chain_kernel_args(self, segment_nm, exclude_neighbors)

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
        x, q = _points_and_charges(points_nm, charges_e, "points_nm", "charges_e")
        s = None if s_nm is None else np.ascontiguousarray(s_nm, dtype=float)
        return np.asarray(_core.dh_self_jacobian(x, q, s, self.exclude_nm, self.kappa, self.cutoff_nm,
                                                 self.bjerrum_length_nm, v.threads("threads", threads),
                                                 _period(period_nm)))

    def external_energy_forces(self, points_nm: np.ndarray, charges_e: np.ndarray, sources_nm: np.ndarray,
                               source_charges_e: np.ndarray, threads: int = 0) -> tuple[float, np.ndarray]:
        """Interaction with fixed charges (e.g. the phosphates of protein-bound DNA): energy (kT), forces (kT/nm)."""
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
