"""Building DNA structures on rod solutions: base-pair frames every rise along s, coarse and all-atom PDB models.

Conventions
-----------
* The rod directors (d1, d2, d3) at arclength s are taken as the base-pair axes (x, y, z) of Olson et al. 2001:
  d3 = tangent = strand-I 5'->3' direction, d1 towards the major groove, d2 towards the strand-I backbone
  (an optional ``phase_deg`` turns d1, d2 about d3 first). The rod's own twist is therefore the helical twist of
  the model: a straight rod with omega = 2 pi / (10.5 x 0.34 nm) gives B-DNA with 10.5 bp per turn.
* N base pairs sit at s_k = s_0 + k h, k = 0..N-1, with h = L / (N - 1) (L = s_max - s_0), so the first and last
  pairs sit on the rod ends; h must match the B-DNA rise (``DNA_RISE_NM``) within ``rise_tolerance``.
* Between solution nodes the centreline is a cubic Hermite curve with r' = d3, and the relative rotation of the
  node frames is split into a swing (the minimal turn of d3) and a twist about d3, each interpolated linearly in
  angle. This is exact for uniformly twisted rods that are straight or bent in a plane (circular arcs), where a
  plain quaternion slerp is not (the body curvature of a twisted bent rod turns with the twist).
* All-atom models place the 3DNA B-DNA nucleotide templates in each pair frame (strand II turned 180 deg about
  x): strand I is chain A, residues 1..N 5'->3'; strand II is chain B, residues 1..N 5'->3' (residue j pairs with
  strand-I residue N + 1 - j). The 5'-terminal phosphates are left out.

Geometry functions here take and return arrays; PDB files are written by :func:`dnarod.io.write_pdb`
(structures read and joined by :mod:`dnarod.structure.pdbio`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from dnarod._validate import finite, nonnegative
from dnarod.io import pdb_atom_lines, write_pdb
from dnarod.sequence import COMPLEMENT, validate_sequence
from dnarod.steps import frames_from_step_parameters
from dnarod.structure import frames as fr
from dnarod.structure import pdbio
from dnarod.units import ANGSTROM_NM, DNA_O3P_BOND_ANGSTROM, DNA_RISE_NM

O3P_BOND_A = DNA_O3P_BOND_ANGSTROM
"""Ideal O3'-P bond length, Angstrom (from :mod:`dnarod.units`)."""


@dataclass
class RodBasePairs:
    """Base-pair frames placed along a rod.

    Attributes
    ----------
    s_nm : (N,) arclength of each pair, nm
    R : (N, 3, 3) pair frames (columns x, y, z = d1, d2, d3)
    origin_nm : (N, 3) pair origins on the centreline, nm
    rise_nm : float, spacing of the pairs along s
    sequence : str, strand-I sequence
    closed : bool, whether the pairs form a ring (step N -> 1 exists)
    """

    s_nm: np.ndarray
    R: np.ndarray
    origin_nm: np.ndarray
    rise_nm: float
    sequence: str
    closed: bool = False

    @property
    def origin_A(self) -> np.ndarray:
        """Origins in Angstrom."""
        return self.origin_nm / ANGSTROM_NM


def _frames_from_directors(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> np.ndarray:
    M = np.stack([d1, d2, d3], axis=-1)
    # nearest rotation (polar decomposition) absorbs round-off in the solver's directors
    U, _, Vt = np.linalg.svd(M)
    D = np.ones((len(M), 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[:, None, :]) @ Vt


def _swing_twist(Q: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Split a relative rotation Q = Swing(axis, angle) Rz(twist), the swing being the minimal turn of z to Q z."""
    z = Q[:, 2]
    axis = np.array([-z[1], z[0], 0.0])  # e_z x z
    n = float(np.linalg.norm(axis))
    angle = math.atan2(n, float(z[2]))
    axis = axis / n if n > 1e-15 else np.array([1.0, 0.0, 0.0])
    M = fr.rotation_matrix(axis, angle).T @ Q
    return axis, angle, math.atan2(M[1, 0], M[0, 0])


def frames_on_rod(s_nm: np.ndarray, r_nm: np.ndarray, d1: np.ndarray, d2: np.ndarray, d3: np.ndarray,
                  sequence: str, rise_nm: float | None = None, rise_tolerance: float = 0.05,
                  phase_deg: float = 0.0, omega_per_nm: np.ndarray | None = None,
                  closed: bool = False) -> RodBasePairs:
    """Base-pair frames every rise along a rod solution.

    Parameters
    ----------
    s_nm : (M,) array
        Arclength of the solution nodes, nm, strictly increasing.
    r_nm : (M, 3) array
        Centreline, nm.
    d1, d2, d3 : (M, 3) arrays
        Directors (orthonormal, d3 = tangent).
    sequence : str
        Strand-I sequence (ACGT), N >= 2 base pairs.
    rise_nm : float, optional
        Pair spacing. Default: L / (N - 1), which must lie within ``rise_tolerance`` of ``DNA_RISE_NM``; when given,
        L must equal (N - 1) rise_nm within that tolerance.
    rise_tolerance : float
        Relative tolerance of the rise check.
    phase_deg : float
        Rotation of (d1, d2) about d3 before they become the pair x, y axes, degrees.
    omega_per_nm : (M,) array, optional
        The solution's twist density (rad/nm). Needed only when nodes are so far apart that the twist between two
        of them may exceed 180 deg (about 1.7 nm for B-DNA): it fixes the number of full turns.
    closed : bool
        A closed rod (ring; the last node repeats the first): N pairs at spacing h = L / N, the last pair one step
        before the end, so that the ring closes with step N -> 1.

    Returns
    -------
    RodBasePairs

    Raises
    ------
    ValueError
        For bad sequences, array shapes, non-increasing s, rods whose length does not fit the sequence, or tangents
        that turn by more than 150 deg between nodes (too coarse to interpolate).
    """
    seq = validate_sequence(sequence)
    if len(seq) < 2:
        raise ValueError(f"sequence must have at least 2 bp to be built on a rod, got {len(seq)}")
    s = np.asarray(s_nm, float).ravel()
    m = len(s)
    arrs = {}
    for name, a in (("r_nm", r_nm), ("d1", d1), ("d2", d2), ("d3", d3)):
        a = np.asarray(a, float)
        if a.shape != (m, 3):
            raise ValueError(f"{name} must have shape ({m}, 3) to match s_nm, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} holds non-finite values")
        arrs[name] = a
    if m < 2 or np.any(np.diff(s) <= 0):
        raise ValueError("s_nm must hold >= 2 strictly increasing arclengths (nm)")
    tol = nonnegative("rise_tolerance", rise_tolerance)
    length = float(s[-1] - s[0])
    n = len(seq)
    ref_rise = DNA_RISE_NM if rise_nm is None else float(rise_nm)
    steps = n if closed else n - 1
    h = length / steps
    if abs(h - ref_rise) > tol * ref_rise:
        extra = 0 if closed else 1
        lo = math.ceil(length / (ref_rise * (1 + tol))) + extra
        hi = math.floor(length / (ref_rise * (1 - tol))) + extra if tol < 1 else n
        raise ValueError(f"sequence length {n} bp does not fit the {'closed ' if closed else ''}rod: length "
                         f"{length:.4g} nm over {steps} steps "
                         f"gives a rise of {h:.4g} nm, not {ref_rise:g} nm +- {100 * tol:g}%; valid lengths for this "
                         f"rod are {lo}..{hi} bp")
    Rn = _frames_from_directors(arrs["d1"], arrs["d2"], arrs["d3"])
    om = None
    if omega_per_nm is not None:
        om = np.asarray(omega_per_nm, float).ravel()
        if om.shape != (m,):
            raise ValueError(f"omega_per_nm must have shape ({m},) to match s_nm, got {om.shape}")
    # per interval: bending swing of d3 and twist about it; with omega the twist is unwrapped to the full turns
    swing = []
    for i in range(m - 1):
        axis, ang, tw = _swing_twist(Rn[i].T @ Rn[i + 1])
        if math.degrees(ang) > 150.0:
            raise ValueError(f"rod tangent turns by {math.degrees(ang):.0f} deg between nodes {i} and {i + 1} "
                             f"(s = {s[i]:.4g}, {s[i + 1]:.4g} nm); need < 150 deg to interpolate: give a finer "
                             f"solution")
        if om is not None:
            expect = 0.5 * (om[i] + om[i + 1]) * (s[i + 1] - s[i])
            tw += 2.0 * math.pi * round((expect - tw) / (2.0 * math.pi))
        swing.append((axis, ang, tw))
    sk = s[0] + h * np.arange(n)
    if not closed:
        sk[-1] = s[-1]
    idx = np.clip(np.searchsorted(s, sk, side="right") - 1, 0, m - 2)
    Rk = np.zeros((n, 3, 3))
    ok = np.zeros((n, 3))
    ph = math.radians(finite("phase_deg", phase_deg))
    Rphase = fr.rotation_matrix(np.array([0.0, 0.0, 1.0]), ph)
    ez = np.array([0.0, 0.0, 1.0])
    r, t = arrs["r_nm"], Rn[:, :, 2]
    for k in range(n):
        i = idx[k]
        ds = s[i + 1] - s[i]
        u = (sk[k] - s[i]) / ds
        axis, ang, tw = swing[i]
        Rk[k] = Rn[i] @ fr.rotation_matrix(axis, u * ang) @ fr.rotation_matrix(ez, u * tw) @ Rphase
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        ok[k] = h00 * r[i] + h10 * ds * t[i] + h01 * r[i + 1] + h11 * ds * t[i + 1]
    return RodBasePairs(sk, Rk, ok, h, seq, bool(closed))


def ideal_bdna_frames(n_bp: int, twist_deg: float = 36.0, rise_A: float = 3.38) -> tuple[np.ndarray, np.ndarray]:
    """Frames (R, origins in Angstrom) of a straight ideal B-DNA: constant twist and rise, other steps zero."""
    p = np.zeros((n_bp - 1, 6))
    p[:, 2] = rise_A
    p[:, 5] = twist_deg
    return frames_from_step_parameters(p)


def atomic_records(R: np.ndarray, origin_A: np.ndarray, sequence: str, chains: tuple[str, str] = ("A", "B"),
                   first_resnum: int = 1, keep_5p_phosphate: bool = False, closed: bool = False
                   ) -> tuple[list[tuple[str, str, int, str, np.ndarray, str]], dict[str, Any]]:
    """All-atom B-DNA of both strands on given base-pair frames.

    Parameters
    ----------
    R : (N, 3, 3) array
        Base-pair frames.
    origin_A : (N, 3) array
        Pair origins, Angstrom.
    sequence : str
        Strand-I sequence (N letters ACGT).
    chains : (str, str)
        Chain identifiers of strand I and strand II.
    first_resnum : int
        Number of the first residue of each chain.
    keep_5p_phosphate : bool
        Keep the phosphate of the 5'-terminal nucleotides (for joining to other DNA); dropped by default.
    closed : bool
        Covalently closed circle: every nucleotide keeps its phosphate and the links N -> 1 of both strands are
        included in the O3'-P statistics.

    Returns
    -------
    records : list of (chain, resname, resnum, atom, xyz (Angstrom), element)
        Strand I then strand II, each 5'->3'.
    o3p : dict
        ``distances`` (list, Angstrom, strand I then strand II; with ``closed`` each strand ends with its N -> 1
        link), ``min``, ``max``, ``mean``, ``rms_dev`` from the ideal bond (``O3P_BOND_A``), ``n``.
    """
    seq = validate_sequence(sequence)
    R = np.asarray(R, float)
    o = np.asarray(origin_A, float)
    n = len(seq)
    if R.shape != (n, 3, 3) or o.shape != (n, 3):
        raise ValueError(f"need {n} frames for a sequence of {n} bp, got R {R.shape} and origins {o.shape}")
    records: list[tuple[str, str, int, str, np.ndarray, str]] = []
    dists: list[float] = []
    for strand, chain in enumerate(chains):
        prev_o3 = None
        for j in range(n):
            k = j if strand == 0 else n - 1 - j
            base = seq[k] if strand == 0 else COMPLEMENT[seq[k]]
            Rb = R[k] if strand == 0 else R[k] @ fr.FLIP
            tpl = pdbio.nucleotide_template(base)
            resnum = first_resnum + j
            for name, xyz in tpl.items():
                if j == 0 and not (keep_5p_phosphate or closed) and name in ("P", "OP1", "OP2"):
                    continue
                records.append((chain, f"D{base}", resnum, name, o[k] + Rb @ xyz, name[0]))
            if j == 0:
                first_p = o[k] + Rb @ tpl["P"]
            if prev_o3 is not None:
                dists.append(float(np.linalg.norm(o[k] + Rb @ tpl["P"] - prev_o3)))
            prev_o3 = o[k] + Rb @ tpl["O3'"]
        if closed:
            dists.append(float(np.linalg.norm(first_p - prev_o3)))
    d = np.array(dists)
    stats = {"distances": d.tolist(), "n": len(d), "min": float(d.min()) if len(d) else math.nan,
             "max": float(d.max()) if len(d) else math.nan, "mean": float(d.mean()) if len(d) else math.nan,
             "rms_dev": float(np.sqrt(np.mean((d - O3P_BOND_A) ** 2))) if len(d) else math.nan,
             "ideal": O3P_BOND_A}
    return records, stats


def write_atomic_pdb(path: str | os.PathLike[str], bp: RodBasePairs, sequence: str | None = None) -> dict[str, Any]:
    """Write an all-atom model of ``bp`` (see :func:`atomic_records`) and return a report with O3'-P statistics."""
    seq = bp.sequence if sequence is None else sequence
    records, stats = atomic_records(bp.R, bp.origin_A, seq, closed=bp.closed)
    lines = pdb_atom_lines(records)
    write_pdb(path, lines, remarks=[
        "dnarod all-atom B-DNA built on a rod solution (3DNA B-DNA templates, Olson 2001 frames)",
        f"{len(seq)} bp{' closed circle' if bp.closed else ''}, rise {bp.rise_nm / ANGSTROM_NM:.3f} A; "
        f"strand I chain A, strand II chain B",
        f"O3'-P min {stats['min']:.3f} mean {stats['mean']:.3f} max {stats['max']:.3f} A",
    ])
    return {"file": str(path), "n_bp": len(seq), "sequence": seq, "rise_A": bp.rise_nm / ANGSTROM_NM,
            "closed": bp.closed, "n_atoms": len(records), "o3p_distance": stats}


def coarse_records(bp: RodBasePairs, axes: bool = False, axis_length_A: float = 3.0
                   ) -> tuple[list[tuple[str, str, int, str, np.ndarray, str]], list[tuple[int, int]]]:
    """One pseudo-atom ``BP`` per base pair at its origin; with ``axes`` also ``D1``, ``D2``, ``D3`` tips.

    Returns
    -------
    records : list of PDB records (chain A, residue names DA/DC/DG/DT by strand-I base)
    bonds : list of (serial, serial) pairs for CONECT records (chain trace and axis sticks)
    """
    recs = []
    bonds = []
    serial = 0
    prev = None
    o = bp.origin_A
    for k, base in enumerate(bp.sequence):
        serial += 1
        recs.append(("A", f"D{base}", k + 1, "BP", o[k], "C"))
        me = serial
        if prev is not None:
            bonds.append((prev, me))
        prev = me
        if axes:
            for c, nm in enumerate(("D1", "D2", "D3")):
                serial += 1
                recs.append(("A", f"D{base}", k + 1, nm, o[k] + axis_length_A * bp.R[k][:, c], "O"))
                bonds.append((me, serial))
    return recs, bonds


def write_coarse_pdb(path: str | os.PathLike[str], bp: RodBasePairs, sequence: str | None = None,
                     axes: bool = False) -> dict[str, Any]:
    """Write the coarse model (:func:`coarse_records`) with CONECT records; returns a small report."""
    recs, bonds = coarse_records(bp, axes)
    write_pdb(path, pdb_atom_lines(recs, hetatm=True),
                    remarks=["dnarod coarse model: one pseudo-atom per base pair"
                             + (" with frame axes D1 D2 D3 (3 A)" if axes else "")],
                    conect=bonds)
    return {"file": str(path), "n_bp": len(bp.sequence), "rise_A": bp.rise_nm / ANGSTROM_NM, "coarse": True,
            "axes": axes}


def _junctions(records: list[tuple[str, str, int, str, np.ndarray, str]], chains: tuple[str, str],
               nts: list[pdbio.Nucleotide]) -> list[dict[str, Any]]:
    """Backbone gaps between the ends of the built strands and the nearest nucleotides of a structure."""
    o3 = [(n, n.atoms["O3'"]) for n in nts if "O3'" in n.atoms]
    p_or_o5 = [(n, n.atoms["P"], "P") if "P" in n.atoms else (n, n.atoms["O5'"], "O5'")
               for n in nts if "P" in n.atoms or "O5'" in n.atoms]
    out = []
    for ch in chains:
        res = [r for r in records if r[0] == ch]
        first, last = res[0][2], res[-1][2]
        p5 = next((r[4] for r in res if r[2] == first and r[3] == "P"), None)
        o3_end = next((r[4] for r in res if r[2] == last and r[3] == "O3'"), None)
        if p5 is not None and o3:
            d = [float(np.linalg.norm(x - p5)) for _, x in o3]
            k = int(np.argmin(d))
            out.append({"built": f"{ch}{first} P", "structure": f"{o3[k][0].label} O3'", "distance_A": d[k]})
        if o3_end is not None and p_or_o5:
            d = [float(np.linalg.norm(x - o3_end)) for _, x, _ in p_or_o5]
            k = int(np.argmin(d))
            n, _, kind = p_or_o5[k]
            out.append({"built": f"{ch}{last} O3'", "structure": f"{n.label} {kind}", "distance_A": d[k],
                        **({"note": "partner has no 5' phosphate; O3'-O5' is about 2.6 A when joined"}
                           if kind == "O5'" else {})})
    return out


def join_to_structure(path: str | os.PathLike[str], structure: str | os.PathLike[str], bp: RodBasePairs,
                      trim_ends: bool = True, chains: tuple[str, str] | None = None) -> dict[str, Any]:
    """Write a structure (e.g. protein with bound DNA segments) together with all-atom DNA built on ``bp``.

    Parameters
    ----------
    path : path
        Output PDB file.
    structure : path
        PDB/mmCIF file whose model 0 is copied unchanged.
    bp : RodBasePairs
        Pairs along the rod, in the structure's coordinates (nm).
    trim_ends : bool
        Leave out the first and last pair: use it when the rod's end frames are the terminal pairs of the bound
        segments (as from ``structure ends``), so that the built strands continue those segments.
    chains : (str, str), optional
        Chain names of the built strands (default: the first two names not used in the structure).

    Returns
    -------
    dict
        The :func:`write_atomic_pdb` report plus ``chains`` and ``junctions`` (distances between the built
        strand ends and the nearest backbone atoms of the structure, Angstrom).
    """
    R, o, seq = bp.R, bp.origin_A, bp.sequence
    if trim_ends:
        if len(seq) < 3:
            raise ValueError(f"trim_ends needs at least 3 bp, got {len(seq)}")
        R, o, seq = R[1:-1], o[1:-1], seq[1:-1]
    used = pdbio.chain_names(structure)
    if chains is None:
        free = [c for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789" if c not in used]
        if len(free) < 2:
            raise ValueError(f"structure {str(structure)!r} uses every single-character chain name")
        chains = (free[0], free[1])
    elif any(c in used for c in chains):
        raise ValueError(f"chains {chains} are already used in {str(structure)!r} (used: {sorted(used)})")
    records, stats = atomic_records(R, o, seq, chains=chains, keep_5p_phosphate=trim_ends)
    pdbio.write_joined_pdb(path, structure, records, remarks=[
        f"dnarod: {len(seq)} bp built on a rod solution, chains {chains[0]} (strand I) and {chains[1]} (strand II)"])
    junctions = _junctions(records, chains, pdbio.read_nucleotides(structure))
    return {"file": str(path), "n_bp": len(seq), "sequence": seq, "rise_A": bp.rise_nm / ANGSTROM_NM,
            "n_atoms": len(records), "o3p_distance": stats, "chains": list(chains), "trim_ends": trim_ends,
            "junctions": junctions}
