"""Screened electrostatics of the equilibrium rod: the nonlocal Debye-Hueckel load of the BVP (issue 6).

The rod's line charge is discretised by point charges: on a fixed charge grid (default, below) or at the
collocation nodes s_i with the trapezoidal weights w_i of :func:`dnarod.electrostatics.line_charges`, node i
carrying ``q_i = rho(s_i) w_i`` (e), with ``rho`` the *signed* charge density (e/nm; DNA is negative, default ``-dh.line_charge``). The
discretised electrostatic functional is

    U(r_1 .. r_M) = sum_{i<j, |s_i - s_j| >= b, r_ij < r_c} l_B q_i q_j exp(-r_ij / lambda_D) / r_ij
                    + sum_{i, k, |r_i - y_k| < r_c} l_B q_i Q_k exp(-|r_i - y_k| / lambda_D) / |r_i - y_k|

(kT), with fixed point charges Q_k at y_k (e.g. the phosphates of protein-bound DNA), the arclength
exclusion b (``dh.exclude_nm``) and the cutoff r_c (``dh.cutoff_debye`` Debye lengths).

Force density at the nodes
--------------------------
The node point force is ``F_i = -dU/dr_i`` (kT/nm). The collocation scheme (Hermite-Simpson with the load at
the midpoint taken as the mean of its nodal values) integrates ``N' = -f`` over an interval as
``N_{i+1} - N_i = -h_i (f_i + f_{i+1}) / 2``: the discrete balance of the whole rod sums the load with the
*same* trapezoidal weights w_i. Hence the force density handed to the solver is

    f_i = kT F_i / w_i   (pN/nm)   =  rho(s_i) E(r_i)   (the continuum q(s) (E_self + E_other)),

and the virtual work of the discrete load, ``sum_i w_i f_i . delta r_i = -kT delta U``, is exactly the
variation of the discretised functional: the discrete equations are the stationarity conditions of
elastic + electrostatic energy at the level of the discretisation (tested by finite differences).
The Jacobian is ``d f_i / d r_j = kT / w_i dF_i/dr_j`` from the Rust kernel
(:meth:`DebyeHuckel.self_force_jacobian`) plus the block-diagonal part of the fixed charges (NumPy here).

Charge grid (default)
---------------------
The collocation mesh is set by the elastic problem (intrinsic twist, kinks), not by the electrostatics, and
a charge at every node makes the Newton matrix's load block of rank 3M. By default (``charge_spacing_nm``,
0.34 nm, one per base pair) the line charge is carried instead by K point charges on a uniform grid sigma_k
of the arclength, fixed for the rod (independent of the mesh), placed at hat-function averages of the
centreline,

    A_k = int phi_k(s) r(s) ds / int phi_k(s) ds,   q_k = rho(sigma_k) int phi_k ds,

with r(s) the piecewise-linear interpolant of the nodes and phi_k the hat functions of the grid (the
integrals of products of hats of the two grids are exact: Simpson on the merged breakpoints), corrected
for the inward bias of an average on a curve, x_k = A_k - (A_{k+1} - 2 A_k + A_{k-1}) / 12
(:func:`_unsmoothing`). The node forces are F_j = sum_k P_kj F_k (P the matrix of the map r -> x), so the virtual-work identity above still
holds exactly, and the force density handed to the solver, kT F_j / w_j, is the psi_j-average of the
continuous piecewise-linear density of the grid (smooth in s, whatever the mesh). The load Jacobian
factors as G = (W^-1 P^T) (H P), rank 3K (H the point Jacobian), which the solver uses in its Woodbury
factorisation (``jacobian_factors``). ``charge_spacing_nm=None`` restores the charges at the nodes.

Closed rings
------------
For a closed ring (``period_nm = L``, set by :func:`with_electrostatics` for a closed problem) the arclength
exclusion is periodic, min(|s - s'|, L - |s - s'|) < b, the grid is periodic (K points on [0, L), hats
wrapping across s = 0 = L) and the exclusion corrections wrap too. The two coincident end nodes of the ring
share the grid point at s = 0.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.electrostatics import DebyeHuckel, line_charges
from dnarod.rod.model import DistributedForce
from dnarod.rod.problem import RodProblem
from dnarod.units import DNA_RISE_NM, kT_pN_nm

__all__ = ["ElectrostaticForce", "rod_electrostatic_force", "with_electrostatics", "electrostatic_energy_kT",
           "ionic_strength_family", "phosphate_charges", "node_weights", "IONIC_STRENGTH_PARAMETERS",
           "charge_grid", "hat_overlaps", "load_from_parameters", "DEFAULT_CHARGE_SPACING_NM"]

Array = NDArray[np.float64]

_NUCLEOTIDES = frozenset({"A", "C", "G", "T", "U", "DA", "DC", "DG", "DT", "DU"})

IONIC_STRENGTH_PARAMETERS = ("ionic_strength_mM", "debye_fraction")
"""Continuation parameters of :func:`ionic_strength_family`."""


def node_weights(s_nm: Array) -> Array:
    """Trapezoidal quadrature weights (nm) of the nodes ``s_nm`` (the weights the collocation balance uses)."""
    return line_charges(s_nm, 1.0)


def exclusion_corrections(s_nm: Array, exclude_nm: float, period_nm: float | None = None
                          ) -> tuple[Array, Array, Array]:
    """Pair-weight corrections (i, j, dw in nm) that make the excluded self-interaction second order in h.

    The kernel sums node pairs with |s_i - s_j| >= b with the full trapezoidal weight w_j: the exclusion
    boundary s_i +- b then falls anywhere inside an interval, an O(h) quadrature error that jumps whenever
    the mesh changes (and defeats the mesh adaptation). On each side of every node i the interval
    [s_{j0-1}, s_j0] holding s_i + b is integrated instead by the trapezoid rule from s_i + b on, with the
    integrand linearly interpolated at s_i + b: with theta = (s_j0 - (s_i + b)) / h', the weight of j0
    changes by -h' (1 - theta)^2 / 2 and the (excluded) node j0-1 gets theta^2 h' / 2 (mirror image on
    the left). The row weights of i and j are averaged in :class:`ElectrostaticForce` (a symmetric pair
    weight, so the discrete functional stays an energy).

    With ``period_nm`` (a closed ring: points on [0, period), none repeated) the distance is the periodic
    one, as in the kernel, and the neighbours of i are taken cyclically.
    """
    s = np.asarray(s_nm, dtype=float)
    M = len(s)
    I, J, D = [], [], []
    if exclude_nm <= 0 or M < 3:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    if period_nm is not None:
        P = float(period_nm)
        for i in range(M):
            # the kernel's comparison, bit for bit: d = |s_i - s_j| mod P, excluded if min(d, P - d) < b
            d = np.abs(s[i] - s) % P
            arc = np.minimum(d, P - d)
            for sgn in (1, -1):
                order = (i + sgn * np.arange(M)) % M               # i, then its neighbours on one side
                inc = np.nonzero(arc[order[1:]] >= exclude_nm)[0]
                if not len(inc):
                    continue
                m = inc[0] + 1
                dist = (sgn * (s[order[: m + 1]] - s[i])) % P      # cyclic distance along that side
                hp = dist[m] - dist[m - 1]
                th = min(max((dist[m] - exclude_nm) / hp, 0.0), 1.0)
                I.append(i); J.append(order[m]); D.append(-hp * (1 - th) ** 2 / 2)
                if m - 1 != 0:
                    I.append(i); J.append(order[m - 1]); D.append(th**2 * hp / 2)
                if m + 1 < M:
                    _end_slope(I, D, J, i, order[m - 1] if m - 1 != 0 else order[m], order[m + 1],
                               (sgn * (s[order[m + 1]] - s[i])) % P - (dist[m - 1] if m - 1 != 0 else dist[m]),
                               (sgn * (s[order[m + 1]] - s[i])) % P - dist[m])
        return np.asarray(I, int), np.asarray(J, int), np.asarray(D, float)
    for i in range(M):
        # the same comparison as the kernel, so included/excluded agree bit for bit
        right = np.nonzero(np.abs(s[i] - s[i + 1:]) >= exclude_nm)[0]
        if len(right):
            j0 = i + 1 + right[0]
            hp = s[j0] - s[j0 - 1]
            th = min(max((s[j0] - (s[i] + exclude_nm)) / hp, 0.0), 1.0)
            I.append(i); J.append(j0); D.append(-hp * (1 - th) ** 2 / 2)
            if j0 - 1 != i:
                I.append(i); J.append(j0 - 1); D.append(th**2 * hp / 2)
            if j0 + 1 < M:
                jl = j0 - 1 if j0 - 1 != i else j0
                _end_slope(I, D, J, i, jl, j0 + 1, s[j0 + 1] - s[jl], s[j0 + 1] - s[j0])
        left = np.nonzero(np.abs(s[i] - s[:i]) >= exclude_nm)[0]
        if len(left):
            j0 = left[-1]
            hp = s[j0 + 1] - s[j0]
            th = min(max(((s[i] - exclude_nm) - s[j0]) / hp, 0.0), 1.0)
            I.append(i); J.append(j0); D.append(-hp * (1 - th) ** 2 / 2)
            if j0 + 1 != i:
                I.append(i); J.append(j0 + 1); D.append(th**2 * hp / 2)
            if j0 - 1 >= 0:
                jr = j0 + 1 if j0 + 1 != i else j0
                _end_slope(I, D, J, i, jr, j0 - 1, s[jr] - s[j0 - 1], s[j0] - s[j0 - 1])
    return np.asarray(I, int), np.asarray(J, int), np.asarray(D, float)


def _end_slope(I: list, D: list, J: list, i: int, near: int, far: int, span: float, h: float) -> None:
    """Euler-Maclaurin end correction h^2/12 f'(a) of the trapezoid rule that starts at the first included node a.

    The trapezoid sum over the included side overestimates the integral of the convex, decreasing kernel by
    -(h^2/12) f'(a) (the far end is screened away): f'(a) is taken as the difference of the kernel values at
    ``far`` (one step beyond a) and ``near`` (a's other neighbour), a distance ``span`` apart.
    """
    c = h * h / (12.0 * span)
    I.append(i); J.append(far); D.append(c)
    I.append(i); J.append(near); D.append(-c)


def charge_grid(length_nm: float, spacing_nm: float, period_nm: float | None = None) -> Array:
    """The uniform arclength grid (nm) of the rod's point charges: spacing <= ``spacing_nm``.

    Open rod: K = ceil(L / spacing) + 1 points from 0 to L. Closed ring: K = ceil(L / spacing) points on
    [0, L) (s = L is s = 0).
    """
    L = V.positive("length_nm", length_nm, "nm")
    h = V.positive("charge_spacing_nm", spacing_nm, "nm")
    if period_nm is not None:
        K = max(3, math.ceil(L / h - 1e-9))
        return np.arange(K) * (L / K)
    K = max(2, math.ceil(L / h - 1e-9)) + 1
    return np.linspace(0.0, L, K)


def hat_overlaps(s_nm: Array, sigma_nm: Array, period_nm: float | None = None):
    """Sparse (K, M) matrix S_kj = int phi_k(s) psi_j(s) ds (nm) of the hat functions of two grids.

    psi_j: hats of the mesh s (M nodes, s_0 = 0, s_{M-1} = L); phi_k: hats of the charge grid sigma (with
    ``period_nm`` periodic: the hat of sigma_0 = 0 wraps across s = L). Both are linear on every interval of
    the merged breakpoints, so Simpson's rule there is exact. Row sums are int phi_k, column sums the
    trapezoidal node weights int psi_j.
    """
    import scipy.sparse as sp

    s = np.asarray(s_nm, dtype=float)
    sig = np.asarray(sigma_nm, dtype=float)
    M, K = len(s), len(sig)
    L = s[-1]
    ext = np.append(sig, L) if period_nm is not None else sig
    u = np.unique(np.concatenate([s, ext]))
    a, b = u[:-1], u[1:]
    keep = b - a > 1e-12 * L
    a, b = a[keep], b[keep]
    m = 0.5 * (a + b)
    j = np.clip(np.searchsorted(s, m) - 1, 0, M - 2)
    k = np.clip(np.searchsorted(ext, m) - 1, 0, len(ext) - 2)
    hs, hg = s[j + 1] - s[j], ext[k + 1] - ext[k]
    wts = (b - a)[:, None] * np.array([1.0, 4.0, 1.0]) / 6.0         # Simpson on each merged interval
    pts = np.stack([a, m, b], axis=1)
    psi = [(s[j + 1][:, None] - pts) / hs[:, None], (pts - s[j][:, None]) / hs[:, None]]
    phi = [(ext[k + 1][:, None] - pts) / hg[:, None], (pts - ext[k][:, None]) / hg[:, None]]
    rows, cols, vals = [], [], []
    for dk in (0, 1):
        for dj in (0, 1):
            rows.append((k + dk) % K if period_nm is not None else k + dk)
            cols.append(j + dj)
            vals.append(np.sum(wts * phi[dk] * psi[dj], axis=1))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(K, M))


def _pairs_energy_forces_jacobian(dh: DebyeHuckel, x: Array, I: Array, J: Array, c: Array, jacobian: bool
                                  ) -> tuple[float, Array, Array | None]:
    """sum_p l_B c_p exp(-k r)/r over directed pairs (I, J) (c in e^2): energy (kT), forces, dense Jacobian."""
    kappa, rc, lb = dh.kappa, dh.cutoff_nm, dh.bjerrum_length_nm
    M = len(x)
    d = x[I] - x[J]
    r = np.linalg.norm(d, axis=1)
    inside = r < rc
    r_ = np.where(inside, r, 1.0)
    e = np.exp(-kappa * r_)
    cc = np.where(inside, lb * c, 0.0)
    U = float(np.sum(cc * e / r_))
    phi = e * (1 + kappa * r_) / r_**3
    fp = (cc * phi)[:, None] * d                              # force on I; minus on J
    F = np.zeros((M, 3))
    np.add.at(F, I, fp)
    np.add.at(F, J, -fp)
    G = None
    if jacobian:
        dphi = -e * (3 + 3 * kappa * r_ + (kappa * r_) ** 2) / r_**4
        B = (cc * phi)[:, None, None] * np.eye(3) + (cc * dphi / r_)[:, None, None] * d[:, :, None] * d[:, None, :]
        G = np.zeros((M, 3, M, 3))
        for a, b, sgn in ((I, I, 1.0), (I, J, -1.0), (J, I, -1.0), (J, J, 1.0)):
            np.add.at(G, (a, slice(None), b, slice(None)), sgn * B)
    return U, F, G


def _external_jacobian(dh: DebyeHuckel, x: Array, q: Array, y: Array, qy: Array) -> Array:
    """Block-diagonal dF_i/dx_i (M, 3, 3) in kT/nm^2 of the interaction with fixed charges (same cutoff)."""
    kappa, rc, lb = dh.kappa, dh.cutoff_nm, dh.bjerrum_length_nm
    out = np.zeros((len(x), 3, 3))
    chunk = max(1, 2_000_000 // max(1, len(y)))
    for a in range(0, len(x), chunk):
        d = x[a:a + chunk, None, :] - y[None, :, :]                   # (m, K, 3)
        r = np.linalg.norm(d, axis=2)
        inside = r < rc
        r_ = np.where(inside, r, 1.0)
        e = np.exp(-kappa * r_)
        # F = C q Q phi(r) d with phi = e (1 + k r) / r^3; d(phi d)/dx = phi I + phi'(r) d d^T / r
        phi = e * (1 + kappa * r_) / r_**3
        dphi = -e * (3 + 3 * kappa * r_ + (kappa * r_) ** 2) / r_**4
        c = np.where(inside, lb * q[a:a + chunk, None] * qy[None, :], 0.0)
        out[a:a + chunk] = (np.einsum("mk,ab->mab", c * phi, np.eye(3))
                            + np.einsum("mk,mka,mkb->mab", c * dphi / r_, d, d))
    return out


@dataclass
class ElectrostaticForce(DistributedForce):
    """The Debye-Hueckel load of a rod (a :class:`DistributedForce` that knows its physics).

    Built by :func:`rod_electrostatic_force`; ``force``/``jacobian``/``energy`` follow the
    :class:`~dnarod.rod.model.ExternalForce` protocol (pN/nm, pN/nm^2 as (M, 3, M, 3), pN nm), and
    ``jacobian_factors`` gives the Jacobian as a product of rank 3K (charge grid only; None at the nodes).
    ``dh`` is None for the unscreened-to-zero limit lambda_D = 0 (infinite ionic strength: no load).
    """

    dh: DebyeHuckel | None = None
    charge_profile: Callable[[Array], Any] | None = None
    sources_nm: Array | None = None
    source_charges_e: Array | None = None
    threads: int = 0
    temperature_K: float = 298.15
    charge_spacing_nm: float | None = None
    period_nm: float | None = None
    jacobian_factors: Callable[[Array, Array], tuple[Array, Array]] | None = None
    electrostatic: bool = True
    _cache: dict = field(default_factory=dict, repr=False)

    # --- the discretised functional ------------------------------------------------------------------
    def record(self, s_nm: Array | None = None) -> dict | None:
        """JSON-ready parameters that rebuild this load (:func:`load_from_parameters`); a callable charge profile
        is stored as its values on the charge points of the mesh ``s_nm``."""
        return None if self.dh is None else _charge_record(self.dh, self, s_nm)

    def _rho(self, s: Array) -> Array:
        if self.charge_profile is None:
            return np.full(s.shape, -self.dh.line_charge if self.dh is not None else 0.0)
        rho = np.broadcast_to(np.asarray(self.charge_profile(s), dtype=float), s.shape)
        if not np.all(np.isfinite(rho)):
            raise ValueError("charge_profile(s) must be finite on [0, L] (e/nm)")
        return rho

    def charges(self, s_nm: Array) -> tuple[Array, Array]:
        """Node weights w_i (nm) and the point charges (e): at the nodes, or on the charge grid."""
        g = self._geometry(np.asarray(s_nm, dtype=float))
        return g["w"], g["q"]

    def _geometry(self, s: Array) -> dict:
        """Charge positions' map from the nodes (P, None at the nodes), arclengths, charges; cached by mesh."""
        c = self._cache.get("geom")
        if c is not None and c["s"].shape == s.shape and np.array_equal(c["s"], s):
            return c
        w = node_weights(s)
        if self.charge_spacing_nm is None:
            if self.period_nm is not None:
                raise ValueError("a closed ring needs the charge grid (charge_spacing_nm > 0): its coincident end "
                                 "nodes cannot both carry a charge")
            g = {"s": s.copy(), "w": w, "P": None, "sigma": s.copy(), "q": self._rho(s) * w}
        else:
            sig = charge_grid(s[-1], self.charge_spacing_nm, self.period_nm)
            S = hat_overlaps(s, sig, self.period_nm)
            c_k = np.asarray(S.sum(axis=1)).ravel()                       # int phi_k
            A = (S.multiply(1.0 / c_k[:, None])).tocsr()                  # hat averages of the centreline
            P = (_unsmoothing(len(sig), self.period_nm is not None) @ A).tocsr()   # x_k = sum_j P_kj r_j
            g = {"s": s.copy(), "w": w, "P": P, "PT": P.T.tocsr(), "sigma": sig, "q": self._rho(sig) * c_k}
        self._cache["geom"] = g
        return g

    def _points(self, g: dict, r: Array) -> Array:
        return np.ascontiguousarray(r if g["P"] is None else g["P"] @ r)

    def _point_energy_forces(self, g: dict, x: Array) -> tuple[float, Array]:
        s, q = g["sigma"], g["q"]
        e, f = self.dh.self_energy_forces(x, q, s, threads=self.threads, period_nm=self.period_nm)
        I, J, c = self._corrections(g)
        if len(I):
            e2, f2, _ = _pairs_energy_forces_jacobian(self.dh, x, I, J, c, False)
            e, f = e + e2, f + f2
        if self.sources_nm is not None and len(self.sources_nm):
            e2, f2 = self.dh.external_energy_forces(x, q, self.sources_nm, self.source_charges_e,
                                                    threads=self.threads)
            e, f = e + e2, f + f2
        return float(e), np.asarray(f)

    def _point_jacobian(self, g: dict, x: Array) -> Array:
        """dF_k/dx_l of the point charges, (K, 3, K, 3) in kT/nm^2."""
        s, q = g["sigma"], g["q"]
        K = len(s)
        H = self.dh.self_force_jacobian(x, q, s, threads=self.threads,
                                        period_nm=self.period_nm).reshape(K, 3, K, 3).copy()
        I, Jp, c = self._corrections(g)
        if len(I):
            H += _pairs_energy_forces_jacobian(self.dh, x, I, Jp, c, True)[2]
        if self.sources_nm is not None and len(self.sources_nm):
            He = _external_jacobian(self.dh, x, q, self.sources_nm, self.source_charges_e)
            H[np.arange(K), :, np.arange(K), :] += He
        return H

    def energy_forces_kT(self, s_nm: Array, r_nm: Array) -> tuple[float, Array]:
        """Energy U (kT) and node point forces -dU/dr_i (kT/nm), (M, 3); cached for the last (s, r)."""
        s = np.asarray(s_nm, dtype=float)
        x = np.ascontiguousarray(r_nm, dtype=float)
        c = self._cache.get("ef")
        if c is not None and c[0].shape == s.shape and c[1].shape == x.shape and np.array_equal(c[0], s) \
                and np.array_equal(c[1], x):
            return c[2], c[3]
        if self.dh is None:
            out = (0.0, np.zeros_like(x))
        else:
            g = self._geometry(s)
            e, f = self._point_energy_forces(g, self._points(g, x))
            out = (e, f if g["P"] is None else np.asarray(g["PT"] @ f))
        self._cache["ef"] = (s.copy(), x.copy(), *out)
        return out

    def force_jacobian_kT(self, s_nm: Array, r_nm: Array) -> Array:
        """d F_i / d r_j of the node point forces, (M, 3, M, 3) in kT/nm^2."""
        s = np.asarray(s_nm, dtype=float)
        x = np.ascontiguousarray(r_nm, dtype=float)
        M = len(s)
        if self.dh is None:
            return np.zeros((M, 3, M, 3))
        g = self._geometry(s)
        H = self._point_jacobian(g, self._points(g, x))
        if g["P"] is None:
            return H
        L, R = self._factors(g, H)
        return (L.reshape(3 * M, -1) @ R.reshape(-1, 3 * M)).reshape(M, 3, M, 3)

    def _factors(self, g: dict, H: Array) -> tuple[Array, Array]:
        """dF/dr = Lf Rf with Lf = P^T (x) I3, (M, 3, 3K), and Rf = H P, (3K, M, 3) (kT/nm^2)."""
        P = g["P"]
        K, M = P.shape
        Pd = P.toarray()
        Lf = np.zeros((M, 3, K, 3))
        for a in range(3):
            Lf[:, a, :, a] = Pd.T
        H2 = H.reshape(3 * K, K, 3)
        # BLAS products (3K x K)(K x M), one per component b: Rf[(k a), m, b] = sum_l H[(k a), l, b] P[l, m]
        Rf = np.stack([H2[:, :, b] @ Pd for b in range(3)], axis=-1)
        return Lf.reshape(M, 3, 3 * K), Rf

    def force_jacobian_factors_kT(self, s_nm: Array, r_nm: Array) -> tuple[Array, Array]:
        """The node-force Jacobian as Lf (M, 3, R) times Rf (R, M, 3), R = 3K (charge grid only)."""
        s = np.asarray(s_nm, dtype=float)
        x = np.ascontiguousarray(r_nm, dtype=float)
        g = self._geometry(s)
        if g["P"] is None:
            raise ValueError("jacobian factors need the charge grid (charge_spacing_nm)")
        M, K = len(s), len(g["sigma"])
        if self.dh is None:
            return np.zeros((M, 3, 3)), np.zeros((3, M, 3))
        return self._factors(g, self._point_jacobian(g, self._points(g, x)))

    def _corrections(self, g: dict) -> tuple[Array, Array, Array]:
        """Directed correction pairs with charge products c (e^2): 1/2 (row i + row j) of each weight change."""
        s, q = g["sigma"], g["q"]
        c = self._cache.get("corr")
        if c is not None and c[0].shape == s.shape and np.array_equal(c[0], s) and np.array_equal(c[1], q):
            return c[2]
        I, J, D = exclusion_corrections(s, self.dh.exclude_nm if self.dh is not None else 0.0, self.period_nm)
        w = node_weights(s) if g["P"] is None else _grid_weights(s, self.period_nm)   # q = rho w
        rho = np.divide(q, w)
        # the row sum of i is rho_i w_i sum_j rho_j w'_j; each ordered pair carries half of the 1/2 sum_i sum_j
        out = (I, J, 0.5 * q[I] * rho[J] * D)
        self._cache["corr"] = (s.copy(), q.copy(), out)
        return out


def _unsmoothing(K: int, periodic: bool):
    """Sparse (K, K) map from hat averages A_k of the centreline to r(sigma_k) + O(h^4).

    A hat average is r(sigma_k) + (h^2 / 12) r''(sigma_k) + O(h^4): on a curved rod it lies inside the curve
    (0.004 nm at h = 0.34 nm, R = 2.5 nm, which raised U of a lac-like loop by 1.4e-3). Interior points get
    A_k - (A_{k+1} - 2 A_k + A_{k-1}) / 12. The end half-hats are kept: a charge c_0 = h/2 at the centroid of
    its half-hat (h/3 from the end) integrates a linear integrand exactly, and measured on straight rods it
    is more accurate than the trapezoid's charge at the end itself. The map is linear and fixed, so the node
    forces remain its transpose applied to the point forces (virtual work unchanged).
    """
    import scipy.sparse as sp

    k = np.arange(K)
    rows = np.concatenate([k, k, k])
    cols = np.concatenate([k, (k - 1) % K, (k + 1) % K])
    vals = np.concatenate([np.full(K, 7.0 / 6.0), np.full(K, -1.0 / 12.0), np.full(K, -1.0 / 12.0)])
    B = sp.lil_matrix(sp.csr_matrix((vals, (rows, cols)), shape=(K, K)))
    if not periodic:
        B[0, :] = 0.0
        B[K - 1, :] = 0.0
        B[0, 0] = B[K - 1, K - 1] = 1.0
    return B.tocsr()


def _grid_weights(sigma: Array, period_nm: float | None) -> Array:
    """int phi_k of the charge grid's hats (trapezoidal weights; all equal on a periodic grid)."""
    if period_nm is None:
        return node_weights(sigma)
    return np.full(len(sigma), period_nm / len(sigma))


DEFAULT_CHARGE_SPACING_NM = DNA_RISE_NM
"""Default spacing of the rod's charge grid (nm): one point charge per base pair (0.34 nm); measured error of U
below 1e-3 (docs/electrostatics.md)."""


def rod_electrostatic_force(dh: DebyeHuckel | None, *, charge_profile: Callable[[Array], Any] | None = None,
                            sources_nm: Any = None, source_charges_e: Any = None, threads: int = 0,
                            charge_spacing_nm: float | None = DEFAULT_CHARGE_SPACING_NM,
                            period_nm: float | None = None) -> ElectrostaticForce:
    """The screened electrostatic load of a rod, for ``RodModel(external_force=...)``.

    Parameters
    ----------
    dh : DebyeHuckel or None
        Screening, charge model, cutoff and arclength exclusion. None means lambda_D = 0 (no interaction).
    charge_profile : callable, optional
        ``rho(s_nm) -> signed charge density (e/nm)`` along the rod; default ``-dh.line_charge`` (DNA is
        negative). Use it to switch the charge off inside a protein footprint (rho = 0 there).
    sources_nm : array (K, 3), optional
        Fixed point charges (nm), e.g. the phosphates of :func:`phosphate_charges`.
    source_charges_e : array (K,), optional
        Their *signed* charges (e); required with ``sources_nm`` and only with it.
    threads : int
        Threads of the Rust kernels (0: all cores).
    charge_spacing_nm : float or None
        Spacing (nm) of the uniform arclength grid that carries the line charge (default 0.34 nm, one per bp; see the module
        notes); None puts the charges at the collocation nodes.
    period_nm : float, optional
        Contour length of a closed ring (periodic exclusion and grid); set by :func:`with_electrostatics`.

    Returns
    -------
    ElectrostaticForce
        ``force(s_nm, r_nm)`` the force density f_i = kT F_i / w_i (pN/nm, (M, 3)), ``jacobian`` its exact
        derivative (M, 3, M, 3) in pN/nm^2 and ``energy`` the discretised functional U (pN nm); see the
        module notes for why the node force is divided by the trapezoidal weight.

    Raises
    ------
    ValueError
        Charges without positions (or the reverse), mismatched shapes, non-finite values.
    """
    if (sources_nm is None) != (source_charges_e is None):
        raise ValueError("source_charges_e needs sources_nm (charges need positions) and vice versa; got "
                         f"sources_nm={'None' if sources_nm is None else 'array'}, "
                         f"source_charges_e={'None' if source_charges_e is None else 'array'}")
    y = qy = None
    if sources_nm is not None:
        y = np.ascontiguousarray(sources_nm, dtype=float).reshape(-1, 3) if np.size(sources_nm) else np.zeros((0, 3))
        qy = np.ascontiguousarray(source_charges_e, dtype=float).reshape(-1)
        if qy.shape != (len(y),):
            raise ValueError(f"source_charges_e must have shape ({len(y)},) to match sources_nm, got {qy.shape}")
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(qy))):
            raise ValueError("sources_nm and source_charges_e must be finite")
    if charge_profile is not None and not callable(charge_profile):
        raise TypeError(f"charge_profile must be callable s_nm -> e/nm, got {charge_profile!r}")
    V.threads("threads", threads)
    if charge_spacing_nm is not None:
        V.positive("charge_spacing_nm", charge_spacing_nm, "nm")
    if period_nm is not None:
        V.positive("period_nm", period_nm, "nm")
        if charge_spacing_nm is None:
            raise ValueError("a closed ring (period_nm) needs the charge grid: charge_spacing_nm must be > 0 nm, "
                             "got None (charges at the nodes)")
    T = dh.temperature_K if dh is not None else 298.15
    name = "debye_huckel" if dh is None else (f"debye_huckel(I={dh.ionic_strength_mM:g} mM, "
                                                f"{dh.charge_model}, T={dh.temperature_K:g} K)")
    ef = ElectrostaticForce(force=None, jacobian=None, energy=None, name=name, dh=dh,  # type: ignore[arg-type]
                            charge_profile=charge_profile, sources_nm=y, source_charges_e=qy, threads=threads,
                            temperature_K=T, charge_spacing_nm=charge_spacing_nm, period_nm=period_nm)
    kT = kT_pN_nm(T)

    def force(s: Array, r: Array) -> Array:
        w, _ = ef.charges(s)
        return kT * ef.energy_forces_kT(s, r)[1] / w[:, None]

    def jacobian(s: Array, r: Array) -> Array:
        w, _ = ef.charges(s)
        return (kT / w)[:, None, None, None] * ef.force_jacobian_kT(s, r)

    def energy(s: Array, r: Array) -> float:
        return kT * ef.energy_forces_kT(s, r)[0]

    def factors(s: Array, r: Array) -> tuple[Array, Array]:
        # jacobian = Lf @ Rf with the 1/w_i of the force density in the left factor (rank 3K)
        w, _ = ef.charges(s)
        Lf, Rf = ef.force_jacobian_factors_kT(s, r)
        return (kT / w)[:, None, None] * Lf, Rf

    ef.force, ef.jacobian, ef.energy = force, jacobian, energy
    ef.jacobian_factors = factors if charge_spacing_nm is not None else None
    return ef


def _check_ends(problem: RodProblem) -> None:
    if not problem.closed and problem.bc.end is not None and \
            np.linalg.norm(problem.bc.end.r_nm - problem.bc.start.r_nm) < 1e-9:
        raise ValueError("electrostatics needs the ends apart or a closed ring (closed=True): both ends are at "
                         f"{problem.bc.start.r_nm.tolist()} nm but the problem is open")


def _ring_period(problem: RodProblem, kw: dict) -> dict:
    """``kw`` with the period of a closed ring (the exclusion and the charge grid wrap across s = 0 = L)."""
    if problem.closed:
        return {**kw, "period_nm": problem.model.length_nm}
    return kw


def _charge_record(dh: DebyeHuckel, ef: ElectrostaticForce, s_nm: Array | None = None) -> dict:
    """JSON-ready parameters of the load: enough to rebuild it (:func:`load_from_parameters`)."""
    prof = ef.charge_profile
    rec: dict[str, Any] = {
        "ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
        "temperature_K": dh.temperature_K, "charge_model": dh.charge_model, "charge_e_per_nm": dh.charge_e_per_nm,
        "line_charge_e_per_nm": dh.line_charge, "cutoff_debye": dh.cutoff_debye, "exclude_nm": dh.exclude_nm,
        "charge_spacing_nm": ef.charge_spacing_nm, "period_nm": ef.period_nm,
        "charge_profile": None if prof is None else f"callable:{getattr(prof, '__qualname__', repr(prof))}",
        "fixed_charges": 0 if ef.sources_nm is None else len(ef.sources_nm),
        "sources_nm": None if ef.sources_nm is None else ef.sources_nm.tolist(),
        "source_charges_e": None if ef.source_charges_e is None else ef.source_charges_e.tolist()}
    if prof is not None and s_nm is not None:
        # a callable cannot be stored: its values where the discrete functional samples it (the charge grid, or
        # the nodes) are, and on the same mesh they rebuild the same load exactly
        g = ef._geometry(np.asarray(s_nm, dtype=float))
        rec["charge_profile_table"] = {"s_nm": g["sigma"].tolist(), "values": ef._rho(g["sigma"]).tolist()}
    return rec


def with_electrostatics(problem: RodProblem, dh: DebyeHuckel | None, **kw: Any) -> RodProblem:
    """A copy of ``problem`` whose model carries the electrostatic load (``kw``: :func:`rod_electrostatic_force`).

    ``dh=None`` gives the lambda_D = 0 limit (an electrostatic load that vanishes identically). Any previous
    external force is replaced. A closed ring (``problem.closed``) gets the periodic exclusion and charge grid.
    """
    _check_ends(problem)
    if dh is not None and abs(dh.temperature_K - problem.model.temperature_K) > 1e-9:
        raise ValueError(f"dh.temperature_K = {dh.temperature_K:g} K differs from the rod model's "
                         f"temperature_K = {problem.model.temperature_K:g} K")
    ef = rod_electrostatic_force(dh, **_ring_period(problem, kw))
    ef.temperature_K = problem.model.temperature_K
    out = problem.with_model(external_force=ef)
    # JSON-ready record (saved in the HDF5 parameters_json, from which RodSolution.load_hdf5 rebuilds the load)
    out.meta = {**problem.meta, "electrostatics": None if dh is None else _charge_record(dh, ef)}
    return out


def load_from_parameters(problem: RodProblem, rec: dict | None, s_nm: Array | None = None) -> RodProblem:
    """``problem`` with the electrostatic load described by a saved record (``parameters()['electrostatics']``).

    The inverse of the record :func:`with_electrostatics` stores: the screening, charge model, cutoff, exclusion,
    charge grid, fixed charges and (as the table of its sampled values, interpolated linearly) the charge
    profile. ``rec=None`` returns ``problem`` unchanged.
    """
    if not rec:
        return problem
    keys = ("ionic_strength_mM", "temperature_K", "charge_model", "cutoff_debye", "exclude_nm")
    missing = [k for k in keys if k not in rec]
    if missing:
        raise ValueError(f"electrostatics record lacks {missing}")
    dh = DebyeHuckel(float(rec["ionic_strength_mM"]), float(rec["temperature_K"]), rec["charge_model"],
                     rec.get("charge_e_per_nm"), float(rec["cutoff_debye"]), float(rec["exclude_nm"]))
    # records written before the charge grid existed had the charges at the nodes
    kw: dict[str, Any] = {"charge_spacing_nm": rec.get("charge_spacing_nm")}
    if rec.get("sources_nm") is not None:
        kw["sources_nm"] = np.asarray(rec["sources_nm"], dtype=float).reshape(-1, 3)
        kw["source_charges_e"] = np.asarray(rec["source_charges_e"], dtype=float)
    elif rec.get("fixed_charges"):
        raise ValueError(f"the record counts {rec['fixed_charges']} fixed charges but does not store them")
    tab = rec.get("charge_profile_table")
    if tab is not None:
        ts, tv = np.asarray(tab["s_nm"], dtype=float), np.asarray(tab["values"], dtype=float)
        kw["charge_profile"] = lambda s: np.interp(s, ts, tv)
    elif rec.get("charge_profile") is not None:
        raise ValueError(f"charge profile {rec['charge_profile']} was not stored as a table")
    return with_electrostatics(problem, dh, **kw)


def electrostatic_energy_kT(solution: Any, dh: DebyeHuckel, **kw: Any) -> float:
    """Electrostatic energy (kT) of a solved rod's centreline under ``dh`` (same discretised functional).

    Works for any solution (with or without electrostatics in its model): it evaluates U on the solution's
    nodes (periodically for a closed ring). ``kw``: as :func:`rod_electrostatic_force`.
    """
    prob = getattr(solution, "problem", None)
    if prob is not None:
        kw = _ring_period(prob, kw)
    ef = rod_electrostatic_force(dh, **kw)
    return ef.energy_forces_kT(np.asarray(solution.s_nm, dtype=float), np.asarray(solution.r_nm, dtype=float))[0]


def _dh_with_debye_length(dh: DebyeHuckel, lam_nm: float) -> DebyeHuckel:
    """``dh`` with the ionic strength that gives Debye length ``lam_nm`` (I proportional to 1/lambda^2)."""
    lam_t = dh.debye_length_nm
    if math.isinf(lam_t):
        raise ValueError("debye_fraction continuation needs a finite target Debye length (ionic_strength_mM > 0)")
    return dataclasses.replace(dh, ionic_strength_mM=dh.ionic_strength_mM * (lam_t / lam_nm) ** 2)


def ionic_strength_family(problem: RodProblem, dh_template: DebyeHuckel, parameter: str = "debye_fraction",
                          **kw: Any) -> Callable[[float], RodProblem]:
    """A continuation family (``p -> RodProblem``) in the salt, for :func:`dnarod.bvp.continuation.continuation`.

    Parameters
    ----------
    problem : RodProblem
        A rod problem, open or a closed ring (its external force is replaced).
    dh_template : DebyeHuckel
        Charge model, temperature, cutoff and exclusion; for ``"debye_fraction"`` also the target ionic strength.
    parameter : {"debye_fraction", "ionic_strength_mM"}
        ``"debye_fraction"``: p = lambda_D / lambda_D(target) in [0, 1] (p = 0: infinite ionic strength, no
        interaction, the plain elastic problem; p = 1: the target). The Debye length grows linearly with p
        and the ionic strength is I_target / p^2; a salt-dependent charge (``"stigter"``) is held at its target
        value for p < 1. ``"ionic_strength_mM"``: p is the ionic strength (mM, > 0), the charge follows it.
    kw
        Passed to :func:`rod_electrostatic_force` (charge profile, fixed charges, threads).
    """
    V.choice("parameter", parameter, IONIC_STRENGTH_PARAMETERS)
    _check_ends(problem)
    frozen = dh_template
    if parameter == "debye_fraction" and dh_template.charge_model == "stigter":
        # Stigter's charge grows like exp(kappa a) at high salt, so that nu^2 exp(-b kappa) would not vanish as
        # lambda_D -> 0 (b = 2a): along this homotopy the charge is held at its target value, and the path
        # still starts from no interaction and ends at the physical point (p = 1 uses the template itself)
        frozen = dataclasses.replace(dh_template, charge_model="user", charge_e_per_nm=dh_template.line_charge)

    def fam(p: float) -> RodProblem:
        p = float(p)
        if parameter == "ionic_strength_mM":
            dh = dataclasses.replace(dh_template, ionic_strength_mM=V.positive("ionic_strength_mM", p, "mM"))
        else:
            V.nonnegative("debye_fraction", p)
            dh = None if p == 0.0 else (dh_template if p == 1.0 else
                                        _dh_with_debye_length(frozen, p * dh_template.debye_length_nm))
        return with_electrostatics(problem, dh, **kw)

    return fam


def phosphate_charges(pdb_path: str | Path, chains: Any = None, charge_model: str = "manning",
                      temperature_K: float = 298.15, charge_e_per_nm: float | None = None,
                      ionic_strength_mM: float | None = None) -> tuple[Array, Array]:
    """The phosphorus atoms of the DNA in a PDB/mmCIF file as point charges.

    Each phosphate carries -1 e reduced like the rod's line charge: under ``charge_model`` the rod carries
    nu e/nm of the bare 2 e / 0.34 nm, so each phosphate carries ``-nu / (2 / 0.34 nm)`` e (Manning: -1/xi,
    about -0.24 e at 25 C; ``"bare"``: -1 e).

    Parameters
    ----------
    pdb_path : path
        PDB or mmCIF file (read with gemmi; the first model is used).
    chains : str or sequence of str, optional
        Chain names to keep (default: every chain); only nucleic-acid residues (as tabulated by gemmi:
        DA, DC, DG, DT, and the one-letter names A, C, G, T, U of old entries) contribute.
    charge_model, temperature_K, charge_e_per_nm, ionic_strength_mM
        As for :class:`dnarod.electrostatics.DebyeHuckel` (``"stigter"`` needs the ionic strength).

    Returns
    -------
    positions_nm : ndarray (K, 3)
        Phosphorus positions in nm (the file's frame; PDB coordinates are in Angstrom).
    charges_e : ndarray (K,)
        Signed charges (e), all equal.
    """
    import gemmi

    from dnarod.electrostatics import dna_charge_e_per_nm
    from dnarod.units import DNA_RISE_NM

    from dnarod.structure.pdbio import read_structure

    path = Path(pdb_path)
    if isinstance(chains, str):
        chains = [chains]
    want = None if chains is None else {str(c) for c in chains}
    # the project's reader: falls back to 72-column PDB records for old files with junk in the charge columns
    st = read_structure(path)
    if len(st) == 0:
        raise ValueError(f"{path}: no model in the structure")
    model = st[0]
    if want is not None:
        missing = want - {ch.name for ch in model}
        if missing:
            raise ValueError(f"chains {sorted(missing)} not in {path.name}; present: {[ch.name for ch in model]}")
    pos = []
    for ch in model:
        if want is not None and ch.name not in want:
            continue
        for res in ch:
            # old PDB entries (e.g. 1CGP) name DNA residues A, C, G, T, which gemmi tabulates as RNA: any
            # nucleic-acid residue's phosphate is taken (protein P atoms, e.g. phospho-residues, are not)
            # (gemmi does not tabulate "T" at all)
            info = gemmi.find_tabulated_residue(res.name)
            if res.name.strip() not in _NUCLEOTIDES and (info is None or not info.is_nucleic_acid()):
                continue
            for atom in res:
                if atom.name == "P" and (atom.altloc in ("\0", " ", "A")):
                    pos.append([atom.pos.x, atom.pos.y, atom.pos.z])
    x = np.asarray(pos, dtype=float).reshape(-1, 3) / 10.0
    nu = dna_charge_e_per_nm(charge_model, temperature_K, charge_e_per_nm, ionic_strength_mM)
    q = np.full(len(x), -nu * DNA_RISE_NM / 2.0)
    return x, q
