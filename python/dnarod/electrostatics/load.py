"""The Debye-Hueckel load of the equilibrium rod: the discretised functional, its force density and Jacobian.

The rod's line charge is discretised by point charges: on a fixed charge grid (default) or at the
collocation nodes s_i with the trapezoidal weights w_i (:mod:`dnarod.electrostatics.quadrature`), charge k
carrying ``q_k = rho(sigma_k) c_k`` (e), with ``rho`` the *signed* charge density (e/nm; DNA is negative,
default ``-dh.line_charge``). The discretised electrostatic functional is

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
(:func:`~dnarod.electrostatics.quadrature.unsmoothing_matrix`). The node forces are F_j = sum_k P_kj F_k
(P the matrix of the map r -> x), so the virtual-work identity above still holds exactly, and the force
density handed to the solver, kT F_j / w_j, is the psi_j-average of the continuous piecewise-linear density
of the grid (smooth in s, whatever the mesh). The load Jacobian factors as G = (W^-1 P^T) (H P), rank 3K
(H the point Jacobian), which the solver uses in its Woodbury factorisation (``jacobian_factors``).
``charge_spacing_nm=None`` restores the charges at the nodes.

Closed rings
------------
For a closed ring (``period_nm = L``, set by :func:`~dnarod.electrostatics.with_electrostatics` for a closed
problem) the arclength exclusion is periodic, min(|s - s'|, L - |s - s'|) < b, the grid is periodic (K points
on [0, L), hats wrapping across s = 0 = L) and the exclusion corrections wrap too. The two coincident end
nodes of the ring share the grid point at s = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.electrostatics.debye_huckel import DebyeHuckel
from dnarod.electrostatics.quadrature import (DEFAULT_CHARGE_SPACING_NM, charge_grid, exclusion_corrections,
                                              grid_weights, hat_overlaps, node_weights, unsmoothing_matrix)
from dnarod.units import DEFAULT_TEMPERATURE_K, kT_pN_nm

__all__ = ["ElectrostaticForce", "rod_electrostatic_force"]

Array = NDArray[np.float64]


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


@dataclass(eq=False)
class ElectrostaticForce:
    """The Debye-Hueckel load of a rod: an :class:`~dnarod.rod.model.ExternalForce` that knows its physics.

    Built by :func:`rod_electrostatic_force`. Calling it, or :meth:`force`, gives the force density (pN/nm,
    (M, 3)); :meth:`jacobian` its derivative (pN/nm^2, (M, 3, M, 3)); :meth:`energy` the discretised functional
    (pN nm); ``jacobian_factors`` the Jacobian as a product of rank 3K (:meth:`factored_jacobian`, charge grid
    only; None with the charges at the nodes). ``dh`` is None for the limit lambda_D = 0 (infinite ionic
    strength: no load). Energies and forces are converted from kT with the temperature of ``dh``.
    Results are cached for the last mesh and centreline: build a new load rather than changing the fields.
    """

    dh: DebyeHuckel | None = None
    charge_profile: Callable[[Array], Any] | None = None
    sources_nm: Array | None = None
    source_charges_e: Array | None = None
    threads: int = 0
    temperature_K: float = DEFAULT_TEMPERATURE_K
    charge_spacing_nm: float | None = None
    period_nm: float | None = None
    name: str = "debye_huckel"
    electrostatic: bool = True
    _cache: dict = field(default_factory=dict, repr=False)

    # --- the ExternalForce protocol (pN) --------------------------------------------------------------
    @property
    def kT(self) -> float:
        """k_B T (pN nm) of the conversion from kT: at ``dh.temperature_K`` (``temperature_K`` without ``dh``)."""
        return kT_pN_nm(self.dh.temperature_K if self.dh is not None else self.temperature_K)

    def __call__(self, s_nm: Array, r_nm: Array) -> Array:
        return np.asarray(self.force(s_nm, r_nm), dtype=float)

    def force(self, s_nm: Array, r_nm: Array) -> Array:
        """Force density f_i = kT F_i / w_i (pN/nm), (M, 3): the node force over its trapezoidal weight."""
        w, _ = self.charges(s_nm)
        return self.kT * self.energy_forces_kT(s_nm, r_nm)[1] / w[:, None]

    def jacobian(self, s_nm: Array, r_nm: Array) -> Array:
        """d f_i / d r_j (pN/nm^2), (M, 3, M, 3)."""
        w, _ = self.charges(s_nm)
        return (self.kT / w)[:, None, None, None] * self.force_jacobian_kT(s_nm, r_nm)

    def energy(self, s_nm: Array, r_nm: Array) -> float:
        """The discretised functional U (pN nm)."""
        return self.kT * self.energy_forces_kT(s_nm, r_nm)[0]

    def factored_jacobian(self, s_nm: Array, r_nm: Array) -> tuple[Array, Array]:
        """:meth:`jacobian` as Lf (M, 3, 3K) times Rf (3K, M, 3), the 1/w_i of the density in Lf (charge grid only)."""
        w, _ = self.charges(s_nm)
        Lf, Rf = self.force_jacobian_factors_kT(s_nm, r_nm)
        return (self.kT / w)[:, None, None] * Lf, Rf

    @property
    def jacobian_factors(self) -> Callable[[Array, Array], tuple[Array, Array]] | None:
        """:meth:`factored_jacobian` on the charge grid, None with the charges at the nodes (the solver's hook)."""
        return None if self.charge_spacing_nm is None else self.factored_jacobian

    # --- the discretised functional (kT) --------------------------------------------------------------
    def record(self, s_nm: Array | None = None) -> dict | None:
        """JSON-ready parameters that rebuild this load (:func:`dnarod.electrostatics.load_from_parameters`);
        None without ``dh``.

        A callable charge profile cannot be stored: its values where the discrete functional samples it (the
        charge grid, or the nodes of the mesh ``s_nm``) are, and on the same mesh they rebuild the same load
        exactly.
        """
        dh = self.dh
        if dh is None:
            return None
        prof = self.charge_profile
        rec: dict[str, Any] = {
            "ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
            "temperature_K": dh.temperature_K, "charge_model": dh.charge_model, "charge_e_per_nm": dh.charge_e_per_nm,
            "line_charge_e_per_nm": dh.line_charge, "cutoff_debye": dh.cutoff_debye, "exclude_nm": dh.exclude_nm,
            "charge_spacing_nm": self.charge_spacing_nm, "period_nm": self.period_nm,
            "charge_profile": None if prof is None else f"callable:{getattr(prof, '__qualname__', repr(prof))}",
            "fixed_charges": 0 if self.sources_nm is None else len(self.sources_nm),
            "sources_nm": None if self.sources_nm is None else self.sources_nm.tolist(),
            "source_charges_e": None if self.source_charges_e is None else self.source_charges_e.tolist()}
        if prof is not None and s_nm is not None:
            g = self._geometry(np.asarray(s_nm, dtype=float))
            rec["charge_profile_table"] = {"s_nm": g["sigma"].tolist(), "values": self._rho(g["sigma"]).tolist()}
        return rec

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
            P = (unsmoothing_matrix(len(sig), self.period_nm is not None) @ A).tocsr()   # x_k = sum_j P_kj r_j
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
        w = node_weights(s) if g["P"] is None else grid_weights(s, self.period_nm)   # q = rho w
        rho = np.divide(q, w)
        # the row sum of i is rho_i w_i sum_j rho_j w'_j; each ordered pair carries half of the 1/2 sum_i sum_j
        out = (I, J, 0.5 * q[I] * rho[J] * D)
        self._cache["corr"] = (s.copy(), q.copy(), out)
        return out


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
        Fixed point charges (nm), e.g. the phosphates of :func:`dnarod.electrostatics.phosphate_charges`.
    source_charges_e : array (K,), optional
        Their *signed* charges (e); required with ``sources_nm`` and only with it.
    threads : int
        Threads of the Rust kernels (0: all cores).
    charge_spacing_nm : float or None
        Spacing (nm) of the uniform arclength grid that carries the line charge (default 0.34 nm, one per bp; see the module
        notes); None puts the charges at the collocation nodes.
    period_nm : float, optional
        Contour length of a closed ring (periodic exclusion and grid); set by
        :func:`dnarod.electrostatics.with_electrostatics`.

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
    name = "debye_huckel" if dh is None else (f"debye_huckel(I={dh.ionic_strength_mM:g} mM, "
                                                f"{dh.charge_model}, T={dh.temperature_K:g} K)")
    return ElectrostaticForce(dh=dh, charge_profile=charge_profile, sources_nm=y, source_charges_e=qy, threads=threads,
                              temperature_K=dh.temperature_K if dh is not None else DEFAULT_TEMPERATURE_K,
                              charge_spacing_nm=charge_spacing_nm, period_nm=period_nm, name=name)
