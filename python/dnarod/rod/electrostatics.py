"""Screened electrostatics of the equilibrium rod: the nonlocal Debye-Hueckel load of the BVP (issue 6).

The rod's line charge is discretised at the collocation nodes s_i with the trapezoidal weights w_i of
:func:`dnarod.electrostatics.line_charges`: node i carries the point charge ``q_i = rho(s_i) w_i`` (e),
with ``rho`` the *signed* charge density (e/nm; DNA is negative, default ``-dh.line_charge``). The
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

Closed rings are not supported: the two coincident end nodes of a ring would need a periodic arclength
exclusion (the kernel excludes by ``|s_i - s_j|``); electrostatics is switched on after the end has moved
away, as in the seed paper's schedule (section 3(v)).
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
from dnarod.units import kT_pN_nm

__all__ = ["ElectrostaticForce", "rod_electrostatic_force", "with_electrostatics", "electrostatic_energy_kT",
           "ionic_strength_family", "phosphate_charges", "node_weights", "IONIC_STRENGTH_PARAMETERS"]

Array = NDArray[np.float64]

_NUCLEOTIDES = frozenset({"A", "C", "G", "T", "U", "DA", "DC", "DG", "DT", "DU"})

IONIC_STRENGTH_PARAMETERS = ("ionic_strength_mM", "debye_fraction")
"""Continuation parameters of :func:`ionic_strength_family`."""


def node_weights(s_nm: Array) -> Array:
    """Trapezoidal quadrature weights (nm) of the nodes ``s_nm`` (the weights the collocation balance uses)."""
    return line_charges(s_nm, 1.0)


def exclusion_corrections(s_nm: Array, exclude_nm: float) -> tuple[Array, Array, Array]:
    """Pair-weight corrections (i, j, dw in nm) that make the excluded self-interaction second order in h.

    The kernel sums node pairs with |s_i - s_j| >= b with the full trapezoidal weight w_j: the exclusion
    boundary s_i +- b then falls anywhere inside an interval, an O(h) quadrature error that jumps whenever
    the mesh changes (and defeats the mesh adaptation). On each side of every node i the interval
    [s_{j0-1}, s_j0] holding s_i + b is integrated instead by the trapezoid rule from s_i + b on, with the
    integrand linearly interpolated at s_i + b: with theta = (s_j0 - (s_i + b)) / h', the weight of j0
    changes by -h' (1 - theta)^2 / 2 and the (excluded) node j0-1 gets theta^2 h' / 2 (mirror image on
    the left). The row weights of i and j are averaged in :class:`ElectrostaticForce` (a symmetric pair
    weight, so the discrete functional stays an energy).
    """
    s = np.asarray(s_nm, dtype=float)
    M = len(s)
    I, J, D = [], [], []
    if exclude_nm <= 0 or M < 3:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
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
        left = np.nonzero(np.abs(s[i] - s[:i]) >= exclude_nm)[0]
        if len(left):
            j0 = left[-1]
            hp = s[j0 + 1] - s[j0]
            th = min(max(((s[i] - exclude_nm) - s[j0]) / hp, 0.0), 1.0)
            I.append(i); J.append(j0); D.append(-hp * (1 - th) ** 2 / 2)
            if j0 + 1 != i:
                I.append(i); J.append(j0 + 1); D.append(th**2 * hp / 2)
    return np.asarray(I, int), np.asarray(J, int), np.asarray(D, float)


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
    :class:`~dnarod.rod.model.ExternalForce` protocol (pN/nm, pN/nm^2 as (M, 3, M, 3), pN nm).
    ``dh`` is None for the unscreened-to-zero limit lambda_D = 0 (infinite ionic strength: no load).
    """

    dh: DebyeHuckel | None = None
    charge_profile: Callable[[Array], Any] | None = None
    sources_nm: Array | None = None
    source_charges_e: Array | None = None
    threads: int = 0
    temperature_K: float = 298.15
    electrostatic: bool = True
    _cache: dict = field(default_factory=dict, repr=False)

    # --- the discretised functional ------------------------------------------------------------------
    def charges(self, s_nm: Array) -> tuple[Array, Array]:
        """Node weights w_i (nm) and point charges q_i = rho(s_i) w_i (e)."""
        s = np.asarray(s_nm, dtype=float)
        w = node_weights(s)
        if self.charge_profile is None:
            rho = np.full(s.shape, -self.dh.line_charge if self.dh is not None else 0.0)
        else:
            rho = np.broadcast_to(np.asarray(self.charge_profile(s), dtype=float), s.shape)
            if not np.all(np.isfinite(rho)):
                raise ValueError("charge_profile(s) must be finite on [0, L] (e/nm)")
        return w, rho * w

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
            w, q = self.charges(s)
            e, f = self.dh.self_energy_forces(x, q, s, threads=self.threads)
            I, J, c = self._corrections(s, w, q)
            if len(I):
                e2, f2, _ = _pairs_energy_forces_jacobian(self.dh, x, I, J, c, False)
                e, f = e + e2, f + f2
            if self.sources_nm is not None and len(self.sources_nm):
                e2, f2 = self.dh.external_energy_forces(x, q, self.sources_nm, self.source_charges_e,
                                                        threads=self.threads)
                e, f = e + e2, f + f2
            out = (float(e), np.asarray(f))
        self._cache["ef"] = (s.copy(), x.copy(), *out)
        return out

    def force_jacobian_kT(self, s_nm: Array, r_nm: Array) -> Array:
        """d F_i / d r_j of the node point forces, (M, 3, M, 3) in kT/nm^2."""
        s = np.asarray(s_nm, dtype=float)
        x = np.ascontiguousarray(r_nm, dtype=float)
        M = len(s)
        if self.dh is None:
            return np.zeros((M, 3, M, 3))
        w, q = self.charges(s)
        J = self.dh.self_force_jacobian(x, q, s, threads=self.threads).reshape(M, 3, M, 3).copy()
        I, Jp, c = self._corrections(s, w, q)
        if len(I):
            J += _pairs_energy_forces_jacobian(self.dh, x, I, Jp, c, True)[2]
        if self.sources_nm is not None and len(self.sources_nm):
            Je = _external_jacobian(self.dh, x, q, self.sources_nm, self.source_charges_e)
            J[np.arange(M), :, np.arange(M), :] += Je
        return J

    def _corrections(self, s: Array, w: Array, q: Array) -> tuple[Array, Array, Array]:
        """Directed correction pairs with charge products c (e^2): 1/2 (row i + row j) of each weight change."""
        c = self._cache.get("corr")
        if c is not None and c[0].shape == s.shape and np.array_equal(c[0], s) and np.array_equal(c[1], q):
            return c[2]
        I, J, D = exclusion_corrections(s, self.dh.exclude_nm if self.dh is not None else 0.0)
        rho = np.divide(q, w)
        # the row sum of i is rho_i w_i sum_j rho_j w'_j; each ordered pair carries half of the 1/2 sum_i sum_j
        out = (I, J, 0.5 * q[I] * rho[J] * D)
        self._cache["corr"] = (s.copy(), q.copy(), out)
        return out


def rod_electrostatic_force(dh: DebyeHuckel | None, *, charge_profile: Callable[[Array], Any] | None = None,
                            sources_nm: Any = None, source_charges_e: Any = None,
                            threads: int = 0) -> ElectrostaticForce:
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
    T = dh.temperature_K if dh is not None else 298.15
    name = "debye_huckel" if dh is None else (f"debye_huckel(I={dh.ionic_strength_mM:g} mM, "
                                                f"{dh.charge_model}, T={dh.temperature_K:g} K)")
    ef = ElectrostaticForce(force=None, jacobian=None, energy=None, name=name, dh=dh,  # type: ignore[arg-type]
                            charge_profile=charge_profile, sources_nm=y, source_charges_e=qy, threads=threads,
                            temperature_K=T)
    kT = kT_pN_nm(T)

    def force(s: Array, r: Array) -> Array:
        w, _ = ef.charges(s)
        return kT * ef.energy_forces_kT(s, r)[1] / w[:, None]

    def jacobian(s: Array, r: Array) -> Array:
        w, _ = ef.charges(s)
        return (kT / w)[:, None, None, None] * ef.force_jacobian_kT(s, r)

    def energy(s: Array, r: Array) -> float:
        return kT * ef.energy_forces_kT(s, r)[0]

    ef.force, ef.jacobian, ef.energy = force, jacobian, energy
    return ef


def _check_open(problem: RodProblem) -> None:
    if problem.closed:
        raise ValueError("electrostatics needs an open rod: a closed ring's coincident end nodes would need a "
                         "periodic arclength exclusion; move the end first (e.g. continuation.move_end)")
    if problem.bc.end is not None and np.linalg.norm(problem.bc.end.r_nm - problem.bc.start.r_nm) < 1e-9:
        raise ValueError("electrostatics needs the ends apart: both ends are at "
                         f"{problem.bc.start.r_nm.tolist()} nm (a ring); move the end first")


def with_electrostatics(problem: RodProblem, dh: DebyeHuckel | None, **kw: Any) -> RodProblem:
    """A copy of ``problem`` whose model carries the electrostatic load (``kw``: :func:`rod_electrostatic_force`).

    ``dh=None`` gives the lambda_D = 0 limit (an electrostatic load that vanishes identically). Any previous
    external force is replaced.
    """
    _check_open(problem)
    if dh is not None and abs(dh.temperature_K - problem.model.temperature_K) > 1e-9:
        raise ValueError(f"dh.temperature_K = {dh.temperature_K:g} K differs from the rod model's "
                         f"temperature_K = {problem.model.temperature_K:g} K")
    ef = rod_electrostatic_force(dh, **kw)
    ef.temperature_K = problem.model.temperature_K
    out = problem.with_model(external_force=ef)
    # JSON-ready record (saved in the HDF5 parameters_json); callables are named, fixed charges counted
    prof = kw.get("charge_profile")
    out.meta = {**problem.meta, "electrostatics": None if dh is None else {
        "ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
        "temperature_K": dh.temperature_K, "charge_model": dh.charge_model, "line_charge_e_per_nm": dh.line_charge,
        "cutoff_debye": dh.cutoff_debye, "exclude_nm": dh.exclude_nm,
        "charge_profile": None if prof is None else f"callable:{getattr(prof, '__qualname__', repr(prof))}",
        "fixed_charges": 0 if ef.sources_nm is None else len(ef.sources_nm)}}
    return out


def electrostatic_energy_kT(solution: Any, dh: DebyeHuckel, **kw: Any) -> float:
    """Electrostatic energy (kT) of a solved rod's centreline under ``dh`` (same discretised functional).

    Works for any solution (with or without electrostatics in its model): it evaluates U on the solution's
    nodes. ``kw``: ``charge_profile``, ``sources_nm``, ``source_charges_e``, ``threads``.
    """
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
        An open rod problem (its external force is replaced).
    dh_template : DebyeHuckel
        Charge model, temperature, cutoff and exclusion; for ``"debye_fraction"`` also the target ionic strength.
    parameter : {"debye_fraction", "ionic_strength_mM"}
        ``"debye_fraction"``: p = lambda_D / lambda_D(target) in [0, 1] (p = 0: infinite ionic strength, no
        interaction, the plain elastic problem; p = 1: the target). The Debye length grows linearly with p
        and the ionic strength is I_target / p^2. ``"ionic_strength_mM"``: p is the ionic strength (mM, > 0).
    kw
        Passed to :func:`rod_electrostatic_force` (charge profile, fixed charges, threads).
    """
    V.choice("parameter", parameter, IONIC_STRENGTH_PARAMETERS)
    _check_open(problem)

    def fam(p: float) -> RodProblem:
        p = float(p)
        if parameter == "ionic_strength_mM":
            dh = dataclasses.replace(dh_template, ionic_strength_mM=V.positive("ionic_strength_mM", p, "mM"))
        else:
            V.nonnegative("debye_fraction", p)
            dh = None if p == 0.0 else _dh_with_debye_length(dh_template, p * dh_template.debye_length_nm)
        return with_electrostatics(problem, dh, **kw)

    return fam


def phosphate_charges(pdb_path: str | Path, chains: Any = None, charge_model: str = "manning",
                      temperature_K: float = 298.15, charge_e_per_nm: float | None = None
                      ) -> tuple[Array, Array]:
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
    charge_model, temperature_K, charge_e_per_nm
        As for :class:`dnarod.electrostatics.DebyeHuckel`.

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

    from dnarod.structure.pdbio import _read_gemmi

    path = Path(pdb_path)
    if isinstance(chains, str):
        chains = [chains]
    want = None if chains is None else {str(c) for c in chains}
    # the project's reader: falls back to 72-column PDB records for old files with junk in the charge columns
    st = _read_gemmi(path)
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
    nu = dna_charge_e_per_nm(charge_model, temperature_K, charge_e_per_nm)
    q = np.full(len(x), -nu * DNA_RISE_NM / 2.0)
    return x, q
