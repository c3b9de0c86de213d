"""The Kirchhoff rod model: length, rigidities, intrinsic shape and an optional external load.

Every material property may be a constant, a function of arclength ``s`` (nm) or a table ``(s_nm, values)``
(linearly interpolated). Units: rigidities A1, A2, C in pN nm^2 (``kT * persistence length``); intrinsic
curvatures and twist in rad/nm; the external load in pN/nm.

The external distributed force is the hook for electrostatics: it sees the whole discretised centreline,
so it may be nonlocal (self-interaction), and may supply its Jacobian (a dense block coupling all nodes).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, Union, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.units import (
    DEFAULT_TEMPERATURE_K,
    DNA_PERSISTENCE_LENGTH_NM,
    DNA_TWIST_PERSISTENCE_LENGTH_NM,
    kT_pN_nm,
)

Profile = Union[float, Callable[[NDArray[np.float64]], Any], tuple]
"""A constant, a callable ``f(s_nm) -> values`` or a table ``(s_nm, values)``."""

__all__ = ["RodModel", "ExternalForce", "DistributedForce", "Profile", "dna_model", "split_bending_rigidity",
           "bending_mean", "BENDING_MEANS"]

BENDING_MEANS = ("harmonic", "arithmetic")
"""The means of (A1, A2) that :func:`split_bending_rigidity` can hold fixed; the first is the default."""


def bending_mean(A1: Any, A2: Any, mean: str = "harmonic") -> Any:
    """The ``mean`` ("harmonic" or "arithmetic") of bending rigidities A1, A2 (pN nm^2; floats or arrays).

    The inverse of :func:`split_bending_rigidity`; where A1 == A2 it is A1 exactly (an isotropic rod).
    """
    V.choice("mean", mean, list(BENDING_MEANS))
    a1, a2 = np.asarray(A1, dtype=float), np.asarray(A2, dtype=float)
    if mean == "arithmetic":
        out = 0.5 * (a1 + a2)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(a1 == a2, a1, 2 * a1 * a2 / (a1 + a2))
    return float(out) if out.ndim == 0 else out


def split_bending_rigidity(A_pN_nm2: float, anisotropy: float, mean: str = "harmonic") -> tuple[float, float]:
    """Bending rigidities (A1, A2) (pN nm^2) with A1 / A2 = ``anisotropy`` and the chosen mean equal to A.

    Parameters
    ----------
    A_pN_nm2 : float
        The bending rigidity to keep (pN nm^2), e.g. ``kT * 50 nm``.
    anisotropy : float
        mu = A1 / A2 > 0 (1: isotropic).
    mean : {"harmonic", "arithmetic"}
        ``"harmonic"`` (default) keeps ``2 A1 A2 / (A1 + A2) = A``: the tangent persistence length of a rod
        whose intrinsic twist averages the two bending directions (a fast-twisting anisotropic rod such as
        DNA) stays ``A / kT``. ``"arithmetic"`` keeps ``(A1 + A2) / 2 = A`` (the paper's section 3(iv) and
        the rod solve configs written before the choice existed).

    Returns
    -------
    (A1, A2) : tuple of float
        pN nm^2.
    """
    mu = V.positive("anisotropy", anisotropy)
    V.choice("mean", mean, list(BENDING_MEANS))
    A = float(A_pN_nm2)
    if mean == "harmonic":
        A2 = A * (1 + mu) / (2 * mu)
    else:
        A2 = 2 * A / (1 + mu)
    return mu * A2, A2


def _eval_profile(name: str, p: Profile, s: NDArray[np.float64]) -> NDArray[np.float64]:
    if callable(p):
        v = np.asarray(p(s), dtype=float)
        v = np.broadcast_to(v, s.shape).astype(float)
    elif isinstance(p, tuple):
        st, vt = (np.asarray(a, dtype=float) for a in p)
        v = np.interp(s, st, vt)
    else:
        v = np.full(s.shape, float(p))
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}(s) is not finite on [0, L]")
    return v


def _profile_json(p: Profile) -> Any:
    if callable(p):
        return f"callable:{getattr(p, '__qualname__', repr(p))}"
    if isinstance(p, tuple):
        return {"s_nm": np.asarray(p[0]).tolist(), "values": np.asarray(p[1]).tolist()}
    return float(p)


@runtime_checkable
class ExternalForce(Protocol):
    """A distributed external force acting on the centreline (pN/nm), possibly nonlocal.

    ``__call__(s_nm, r_nm)`` gets the arclength nodes (M,) and centreline (M, 3) and returns the force per
    unit length (M, 3) at the nodes. ``jacobian(s_nm, r_nm)``, if not None, returns d f_i / d r_j as an
    array (M, 3, M, 3) in pN/nm^2; without it the solver uses finite differences (3M evaluations).
    ``energy(s_nm, r_nm)`` (optional) returns the potential energy in pN nm for reporting.
    """

    def __call__(self, s_nm: NDArray[np.float64], r_nm: NDArray[np.float64]) -> NDArray[np.float64]: ...


@dataclass
class DistributedForce:
    """Wrap plain callables as an :class:`ExternalForce` (force, optional Jacobian and energy)."""

    force: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
    jacobian: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]] | None = None
    energy: Callable[[NDArray[np.float64], NDArray[np.float64]], float] | None = None
    name: str = "distributed_force"

    def __call__(self, s_nm: NDArray[np.float64], r_nm: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(self.force(s_nm, r_nm), dtype=float)


@dataclass
class RodModel:
    """An inextensible, unshearable Kirchhoff rod (seed paper, eqs. 2.1-2.6).

    Parameters
    ----------
    length_nm : float
        Contour length L (nm), > 0.
    A1, A2 : Profile
        Bending rigidities (pN nm^2) about d1 and d2; default ``kT * 50 nm``.
    C : Profile
        Twisting rigidity (pN nm^2); default ``kT * 75 nm`` (A/C = 2/3).
    kappa1_0, kappa2_0, omega_0 : Profile
        Intrinsic curvatures and twist (rad/nm); default 0 (a straight, untwisted reference state).
        DNA's helical twist is ``dnarod.units.intrinsic_twist_rad_per_nm()``; for an isotropic rod it does
        not change the energy and only relabels the material frame.
    temperature_K : float
        Temperature at which energies are reported in kT.
    external_force : ExternalForce or None
        Distributed load on the centreline (electrostatics hook), see :class:`ExternalForce`.

    Notes
    -----
    The energy is ``U = 1/2 int (A1 kappa1^2 + A2 kappa2^2 + C omega^2) ds`` with the deviations
    ``kappa_i = K_i - kappa_i^0``, ``omega = Omega - omega^0`` (eq. 2.5), so the moment in the body frame
    is ``(A1 kappa1, A2 kappa2, C omega)``: A1 is paired with the strain about d1 (the paper's eq. 2.4 writes
    the same law with the director labels of its figure 2).
    """

    length_nm: float
    A1: Profile = field(default_factory=lambda: kT_pN_nm() * DNA_PERSISTENCE_LENGTH_NM)
    A2: Profile = field(default_factory=lambda: kT_pN_nm() * DNA_PERSISTENCE_LENGTH_NM)
    C: Profile = field(default_factory=lambda: kT_pN_nm() * DNA_TWIST_PERSISTENCE_LENGTH_NM)
    kappa1_0: Profile = 0.0
    kappa2_0: Profile = 0.0
    omega_0: Profile = 0.0
    temperature_K: float = DEFAULT_TEMPERATURE_K
    external_force: Any = None

    def __post_init__(self) -> None:
        self.length_nm = V.positive("length_nm", self.length_nm, "nm")
        self.temperature_K = V.positive("temperature_K", self.temperature_K, "K")
        for name in ("A1", "A2", "C"):
            p = getattr(self, name)
            if not callable(p) and not isinstance(p, tuple):
                setattr(self, name, V.positive(name, p, "pN nm^2"))
            elif isinstance(p, tuple) and np.any(np.asarray(p[1], dtype=float) <= 0):
                raise ValueError(f"{name} table must hold values > 0 pN nm^2")
        for name in ("kappa1_0", "kappa2_0", "omega_0"):
            p = getattr(self, name)
            if not callable(p) and not isinstance(p, tuple):
                setattr(self, name, V.finite(name, p))
        if self.external_force is not None and not callable(self.external_force):
            raise TypeError(f"external_force must be callable (s_nm, r_nm) -> (M, 3), got {self.external_force!r}")

    # --- evaluation -------------------------------------------------------------------------------
    def rigidities(self, s_nm: NDArray[np.float64]) -> NDArray[np.float64]:
        """Array (3, M) of (A1, A2, C) in pN nm^2 at arclengths ``s_nm``; raises if any is <= 0."""
        s = np.asarray(s_nm, dtype=float)
        B = np.stack([_eval_profile(n, getattr(self, n), s) for n in ("A1", "A2", "C")])
        if np.any(B <= 0):
            raise ValueError("rigidities A1(s), A2(s), C(s) must be > 0 pN nm^2 on [0, L]")
        return B

    def intrinsic_strains(self, s_nm: NDArray[np.float64]) -> NDArray[np.float64]:
        """Array (3, M) of (kappa1_0, kappa2_0, omega_0) in rad/nm at ``s_nm``."""
        s = np.asarray(s_nm, dtype=float)
        return np.stack([_eval_profile(n, getattr(self, n), s) for n in ("kappa1_0", "kappa2_0", "omega_0")])

    @property
    def kT(self) -> float:
        """Thermal energy (pN nm) at the model temperature."""
        return kT_pN_nm(self.temperature_K)

    def bending_scale(self) -> float:
        """Representative bending rigidity (pN nm^2) used to make the equations dimensionless."""
        s = np.linspace(0.0, self.length_nm, 33)
        B = self.rigidities(s)
        return float(np.mean(0.5 * (B[0] + B[1])))

    def is_uniform_isotropic(self) -> bool:
        """True if A1 = A2 and C are constants and there is no intrinsic curvature (the exact ring applies)."""
        consts = [getattr(self, n) for n in ("A1", "A2", "C", "kappa1_0", "kappa2_0", "omega_0")]
        if any(callable(c) or isinstance(c, tuple) for c in consts):
            return False
        return self.A1 == self.A2 and self.kappa1_0 == 0.0 and self.kappa2_0 == 0.0

    # --- modification -----------------------------------------------------------------------------
    def replace(self, **changes: Any) -> "RodModel":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def parameters(self) -> dict[str, Any]:
        """JSON-serialisable description of the model (callables are named, not serialised)."""
        ef = self.external_force
        return {
            "length_nm": self.length_nm,
            "A1_pN_nm2": _profile_json(self.A1),
            "A2_pN_nm2": _profile_json(self.A2),
            "C_pN_nm2": _profile_json(self.C),
            "kappa1_0_per_nm": _profile_json(self.kappa1_0),
            "kappa2_0_per_nm": _profile_json(self.kappa2_0),
            "omega_0_per_nm": _profile_json(self.omega_0),
            "temperature_K": self.temperature_K,
            "external_force": None if ef is None else getattr(ef, "name", type(ef).__name__),
        }

    def parameters_json(self) -> str:
        return json.dumps(self.parameters())


def dna_model(length_nm: float, *, a_over_c: float | None = None, anisotropy: float = 1.0, mean: str = "harmonic",
              temperature_K: float = DEFAULT_TEMPERATURE_K, **kw: Any) -> RodModel:
    """DNA defaults of the seed paper: A = kT 50 nm, C = kT 75 nm.

    Parameters
    ----------
    length_nm : float
        Contour length (nm).
    a_over_c : float, optional
        If given, C is set to A / a_over_c (A kept at kT 50 nm).
    anisotropy : float
        mu = A1 / A2 (the paper uses mu = 4 in section 3(iv)).
    mean : {"harmonic", "arithmetic"}
        Which mean of (A1, A2) stays A, see :func:`split_bending_rigidity`.
    """
    kT = kT_pN_nm(temperature_K)
    A = kT * DNA_PERSISTENCE_LENGTH_NM
    C = kT * DNA_TWIST_PERSISTENCE_LENGTH_NM if a_over_c is None else A / V.positive("a_over_c", a_over_c)
    A1, A2 = split_bending_rigidity(A, anisotropy, mean)
    return RodModel(length_nm=length_nm, A1=A1, A2=A2, C=C, temperature_K=temperature_K, **kw)
