"""The discrete worm-like chain of the seed paper (section 4(b), eq. 4.2).

A chain of contour length ``l`` is made of ``N = l / b`` rigid segments of length ``b`` joined at ``N - 1``
joints. The energy of a joint with bending angle theta (the angle between consecutive segments) is, in kT,

* ``"quadratic"`` -- ``E = (g / 2) theta^2``. This is the paper's eq. (4.2) with ``g = l_p_tilde / b``;
* ``"kratky-porod"`` -- ``E = g (1 - cos theta)``, the classical freely rotating Kratky-Porod form.

Discretisation correction
-------------------------
A joint's angle is distributed as ``p(theta) ~ sin(theta) exp(-E(theta))`` on [0, pi], independently of all
others (the phantom chain is a Markov chain of tangents). Tangent correlations then decay exactly as
``<t_0 . t_k> = <cos theta>^k``, so the discrete chain has the persistence length ``l_p`` when

    <cos theta>(g) = exp(-b / l_p).

By default ``g`` is the root of that equation (Klenin et al. 1998's "modified persistence length"
``l_p_tilde = g b``). For b = 10 nm and l_p = 50 nm it gives g = 4.8226 for the quadratic law (not
l_p / b = 5) and g = 5.5157 for Kratky-Porod. ``g`` may also be given directly.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import integrate, optimize
from scipy.special import eval_legendre

from dnarod import _validate as v
from dnarod.units import DNA_PERSISTENCE_LENGTH_NM

LAWS = ("quadratic", "kratky-porod")
MAX_SEGMENTS = 10_000_000
"""Most segments of a chain: one configuration is then 240 MB, and every sampler keeps one per thread."""
MIN_SEGMENT_OVER_LP = 1e-7
MAX_SEGMENT_OVER_LP = 30.0
"""Range of b / l_p: outside it exp(-b / l_p) is 1 (or 0) to double precision and g has no root."""
MAX_STIFFNESS_KT = 1e9
"""Largest joint stiffness g (kT): theta ~ 1/sqrt(g) is then 3e-5 rad, the end of double-precision cos."""
_LAW_CODE = {"quadratic": 0, "kratky-porod": 1}


def mean_cos_bend(g: float, law: str = "quadratic") -> float:
    """Exact <cos theta> of one joint with stiffness ``g`` (kT) under the bending ``law``.

    Parameters
    ----------
    g : float
        Joint stiffness in kT (>= 0).
    law : {"quadratic", "kratky-porod"}
        Bending energy (g/2) theta^2 or g (1 - cos theta).

    Returns
    -------
    float
        <cos theta> for p(theta) ~ sin(theta) exp(-E(theta)) on [0, pi].
    """
    g = v.nonnegative("g", g)
    v.choice("law", law, LAWS)
    if law == "kratky-porod":
        if g < 1e-4:
            return g / 3.0 - g**3 / 45.0  # Langevin function, series near 0
        return 1.0 / math.tanh(g) - 1.0 / g
    return _joint_average(np.cos, g, law)


@functools.lru_cache(maxsize=4)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    # an eigenvalue problem of size n: computed once, not at every root-finding step of the stiffness
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def _joint_average(f, g: float, law: str) -> float:
    """<f(theta)> over p(theta) ~ sin(theta) exp(-E(theta)) by Gauss-Legendre quadrature.

    The weight is smooth on [0, pi]; splitting at a few kernel widths 1/sqrt(g) resolves its peak, and
    2 x 256 nodes give round-off-level accuracy for every g used in practice.
    """
    split = min(math.pi, 8.0 / math.sqrt(max(g, 1e-12)))
    x, w = _gauss_legendre(256)
    th, wt = [], []
    for lo, hi in ((0.0, split), (split, math.pi)):
        if hi > lo:
            th.append(0.5 * (hi - lo) * x + 0.5 * (hi + lo))
            wt.append(0.5 * (hi - lo) * w)
    t = np.concatenate(th)
    e = 0.5 * g * t * t if law == "quadratic" else g * (1.0 - np.cos(t))
    weight = np.concatenate(wt) * np.sin(t) * np.exp(-(e - e.min()))
    return float(np.sum(weight * f(t)) / np.sum(weight))


def mean_legendre_bend(g: float, law: str, degree: int) -> float:
    """<P_l(cos theta)> of one joint: the eigenvalue of the joint's transfer kernel for harmonic ``degree``."""
    g = v.nonnegative("g", g)
    v.choice("law", law, LAWS)
    deg = v.integer("degree", degree, 0)
    return _joint_average(lambda t: eval_legendre(deg, np.cos(t)), g, law)


def stiffness_for_persistence(segment_nm: float, lp_nm: float, law: str = "quadratic") -> float:
    """Joint stiffness g (kT) for which the discrete chain has persistence length ``lp_nm`` exactly.

    Solves <cos theta>(g) = exp(-b / l_p).

    Examples
    --------
    >>> round(stiffness_for_persistence(10.0, 50.0), 4)
    4.8226
    """
    b = v.positive("segment_nm", segment_nm, "nm")
    lp = v.positive("lp_nm", lp_nm, "nm")
    v.choice("law", law, LAWS)
    target = math.exp(-b / lp)
    f = lambda g: mean_cos_bend(g, law) - target  # noqa: E731
    hi = max(4.0, 4.0 * lp / b)
    while f(hi) < 0:
        hi *= 2.0
    return float(optimize.brentq(f, 1e-12, hi, xtol=1e-13, rtol=1e-14))


@dataclass(frozen=True)
class DiscreteWLC:
    """A discrete worm-like chain: ``n_segments`` rigid segments of length ``segment_nm``.

    Parameters
    ----------
    length_nm : float
        Contour length l in nm; must be a whole multiple of ``segment_nm``.
    segment_nm : float
        Segment (bond) length b in nm. Default 10 nm, the paper's resolution.
    lp_nm : float
        Persistence length l_p in nm (default 50 nm).
    law : {"quadratic", "kratky-porod"}
        Joint energy: (g/2) theta^2 (the paper's eq. 4.2) or g (1 - cos theta).
    stiffness : float, optional
        Joint stiffness g in kT. By default it is chosen so that <cos theta> = exp(-b / l_p)
        (see the module docstring); giving it overrides ``lp_nm`` for the energy, while ``lp_nm`` stays the
        nominal value reported.

    Examples
    --------
    >>> c = DiscreteWLC(length_nm=150.0)
    >>> c.n_segments, round(c.g, 3), round(c.mean_cos_bend, 4)
    (15, 4.823, 0.8187)
    """

    length_nm: float
    segment_nm: float = 10.0
    lp_nm: float = DNA_PERSISTENCE_LENGTH_NM
    law: str = "quadratic"
    stiffness: float | None = None
    _n: int = field(init=False, repr=False, compare=False, default=0)

    def __post_init__(self) -> None:
        length = v.positive("length_nm", self.length_nm, "nm")
        b = v.positive("segment_nm", self.segment_nm, "nm")
        lp = v.positive("lp_nm", self.lp_nm, "nm")
        v.choice("law", self.law, LAWS)
        if b > length * (1 + 1e-12):
            raise ValueError(f"segment_nm must be <= length_nm; got segment_nm={b:g} nm > length_nm={length:g} nm")
        ratio = length / b
        if ratio > MAX_SEGMENTS + 0.5:
            raise ValueError(f"length_nm / segment_nm = {ratio:.4g} segments is more than the {MAX_SEGMENTS:.0e} "
                             f"a chain may have (length_nm={length:g} nm, segment_nm={b:g} nm): use longer segments "
                             "or a shorter chain")
        n = round(ratio)
        if abs(n * b - length) > 1e-9 * length:
            lo, hi = max(1, math.floor(ratio)), math.ceil(ratio)
            raise ValueError(
                f"segment_nm must divide length_nm; got length_nm={length!r} nm, segment_nm={b!r} nm: "
                f"{ratio:.12g} segments, not a whole number (nearest lengths {lo * b:.12g} or {hi * b:.12g} nm)")
        if not MIN_SEGMENT_OVER_LP <= b / lp <= MAX_SEGMENT_OVER_LP:
            raise ValueError(f"segment_nm / lp_nm must lie in [{MIN_SEGMENT_OVER_LP:g}, {MAX_SEGMENT_OVER_LP:g}], got "
                             f"{b / lp:.3g} (segment_nm={b:g} nm, lp_nm={lp:g} nm): beyond it a joint's <cos theta> "
                             "is 1 or 0 to double precision")
        if self.stiffness is not None:
            g = v.nonnegative("stiffness", self.stiffness, "kT")
            if g > MAX_STIFFNESS_KT:
                raise ValueError(f"stiffness must be <= {MAX_STIFFNESS_KT:g} kT, got {g:g} kT")
        object.__setattr__(self, "_n", int(n))

    @property
    def n_segments(self) -> int:
        """Number of segments N (N + 1 vertices, N - 1 joints)."""
        return self._n

    @property
    def length_lp(self) -> float:
        """Contour length in units of the persistence length."""
        return self.length_nm / self.lp_nm

    @cached_property
    def g(self) -> float:
        """Joint stiffness in kT (given, or corrected so that the persistence length is exact)."""
        if self.stiffness is not None:
            return float(self.stiffness)
        return stiffness_for_persistence(self.segment_nm, self.lp_nm, self.law)

    @property
    def law_code(self) -> int:
        return _LAW_CODE[self.law]

    @cached_property
    def mean_cos_bend(self) -> float:
        """Exact <cos theta> of a joint."""
        return mean_cos_bend(self.g, self.law)

    @property
    def effective_lp_nm(self) -> float:
        """Persistence length actually realised, -b / ln <cos theta> (equals lp_nm unless g is given)."""
        return -self.segment_nm / math.log(self.mean_cos_bend)

    def joint_energy(self, theta: np.ndarray | float) -> np.ndarray:
        """Energy (kT) of joints with bending angles ``theta`` (rad)."""
        th = np.asarray(theta, dtype=float)
        if self.law == "quadratic":
            return 0.5 * self.g * th**2
        return self.g * (1.0 - np.cos(th))

    def energy(self, positions_nm: np.ndarray) -> float:
        """Bending energy (kT) of a configuration given by its (N+1, 3) vertex positions in nm."""
        x = np.asarray(positions_nm, dtype=float)
        if x.shape != (self.n_segments + 1, 3):
            raise ValueError(f"positions_nm must have shape ({self.n_segments + 1}, 3), got {x.shape}")
        t = np.diff(x, axis=0)
        t /= np.linalg.norm(t, axis=1)[:, None]
        c = np.einsum("ij,ij->i", t[:-1], t[1:])
        s = np.linalg.norm(np.cross(t[:-1], t[1:]), axis=1)
        return float(self.joint_energy(np.arctan2(s, c)).sum())

    def bend_angle_pdf(self, theta: np.ndarray) -> np.ndarray:
        """Normalised density of one joint's bending angle theta (rad) on [0, pi]."""
        th = np.asarray(theta, dtype=float)
        w = lambda t: np.sin(t) * np.exp(-self.joint_energy(t))  # noqa: E731
        z = integrate.quad(w, 0, math.pi, epsabs=0, epsrel=1e-12, limit=200)[0]
        return np.where((th >= 0) & (th <= math.pi), w(th) / z, 0.0)

    def describe(self) -> dict[str, float | int | str]:
        return {
            "length_nm": self.length_nm,
            "length_lp": self.length_lp,
            "segment_nm": self.segment_nm,
            "n_segments": self.n_segments,
            "lp_nm": self.lp_nm,
            "law": self.law,
            "stiffness_kT": self.g,
            "mean_cos_bend_exact": self.mean_cos_bend,
        }
