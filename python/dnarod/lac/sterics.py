"""Steric checks of lac loops against the repressor model: all-atom loop vs. protein and operator DNA atoms.

The LacA tetramer model (GPL-3.0) is not shipped; functions that need atoms take its path. Without it,
:func:`envelope_clearance_nm` uses the derived chain centroids and radii of gyration embedded in
:mod:`dnarod.lac.frames` (uniform spheres of the same radius of gyration, R = sqrt(5/3) Rg).

Distances: Angstrom for atoms (the PDB convention), nm for the centreline. A *clash* is a pair of heavy atoms
closer than ``clash_cutoff_A`` (default 2.5 A: non-bonded heavy atoms in crystal structures stay above about
3 A; covalent bonds are 1.3-1.6 A, so 2.5 A separates overlap from contact without counting bonds, and the
loop is not bonded to the model's atoms because the strands are built separately).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from dnarod import _validate as V
from dnarod.lac.frames import PROTEIN_CHAIN_CENTROIDS_A, PROTEIN_CHAIN_RG_A
from dnarod.lac.pipeline import loop_base_pairs
from dnarod.structure.rebuild import atomic_records
from dnarod.units import ANGSTROM_NM, DNA_STERIC_DIAMETER_NM

__all__ = ["PROTEIN_CHAINS", "CLASH_CUTOFF_A", "DNA_RADIUS_NM", "structure_atoms", "loop_atoms",
           "contact_report", "envelope_clearance_nm"]

PROTEIN_CHAINS = ("A", "B", "C", "D")
"""Repressor chains of the LacA model (the operator DNA is chains E-H, :data:`dnarod.lac.stages.OPERATOR_CHAINS`)."""
CLASH_CUTOFF_A = 2.5
DNA_RADIUS_NM = DNA_STERIC_DIAMETER_NM / 2
"""Radius of the B-DNA duplex (phosphate radius ~ 0.9-1.0 nm) for centreline clearances: half
:data:`dnarod.units.DNA_STERIC_DIAMETER_NM` (1 nm)."""


def structure_atoms(path: Any, chains: Any) -> np.ndarray:
    """Heavy-atom coordinates (Angstrom, (N, 3)) of the given chains of model 0 of a PDB/mmCIF file.

    Raises
    ------
    ValueError
        If the file cannot be read or holds none of the chains.
    """
    from dnarod.structure.pdbio import read_structure

    want = set(chains)
    st = read_structure(path)
    xyz = [(a.pos.x, a.pos.y, a.pos.z) for ch in st[0] if ch.name in want for res in ch for a in res
           if a.element.name not in ("H", "D")]
    if not xyz:
        raise ValueError(f"chains must be present in {str(path)!r}: none of {sorted(want)} found")
    return np.asarray(xyz, dtype=float)


def loop_atoms(solution: Any, sequence: str | None = None) -> tuple[np.ndarray, list[tuple[str, int, str]]]:
    """All-atom B-DNA of the loop on its base-pair frames (as :func:`dnarod.lac.write_all_atom_pdb`).

    Returns
    -------
    xyz : (N, 3) heavy-atom coordinates, Angstrom
    labels : list of (chain, residue number, atom name)
    """
    seq, bp = loop_base_pairs(solution, sequence)
    recs, _ = atomic_records(bp.R, bp.origin_A, seq)
    keep = [r for r in recs if r[5] not in ("H", "D")]
    return np.array([r[4] for r in keep]), [(r[0], r[2], r[3]) for r in keep]


def _min_pair(a: np.ndarray, b: np.ndarray, cutoff: float) -> tuple[float, int, int, int]:
    """Smallest distance between point sets a, b, its indices, and the number of a-points within ``cutoff``."""
    tree = cKDTree(b)
    d, j = tree.query(a)
    i = int(np.argmin(d))
    return float(d[i]), i, int(j[i]), int(np.sum(d < cutoff))


def contact_report(solution: Any, structure_pdb: Any, *, protein_chains: Any = PROTEIN_CHAINS,
                   dna_chains: Any = ("E", "F", "G", "H"), clash_cutoff_A: float = CLASH_CUTOFF_A,
                   sequence: str | None = None, end_bp: int = 3) -> dict[str, Any]:
    """Distances between a loop and the repressor model's atoms.

    Parameters
    ----------
    solution : RodSolution
        A lac loop in the model's coordinates (nm).
    structure_pdb : path
        The LacA model file.
    protein_chains, dna_chains : sequence of str
        Chains of the repressor and of the bound operator DNA.
    clash_cutoff_A : float
        Heavy-atom distance below which a pair counts as a clash (Angstrom, > 0).
    end_bp : int
        The ``body_*`` distances leave out the nucleotides of this many base pairs at each end: those stack on
        the operators by construction, so their distances are set by the clamps, not by the loop's shape.

    Returns
    -------
    dict
        ``min_atom_distance_to_operator_dna_A`` and ``..._to_protein_A`` (all-atom loop, heavy atoms),
        ``clashing_loop_atoms_operator_dna`` / ``..._protein`` (loop atoms within the cutoff), the closest loop
        atom of each (``closest_..._loop_atom``: chain, residue, atom), ``centreline_to_protein_atom_nm``
        (loop axis to the nearest protein atom: below :data:`DNA_RADIUS_NM` the duplex overlaps the protein)
        ``body_min_atom_distance_to_operator_dna_A`` / ``..._protein_A`` (without the ``end_bp`` terminal pairs)
        and ``clash_cutoff_A``.
    """
    cut = V.positive("clash_cutoff_A", clash_cutoff_A, "Angstrom")
    xyz, labels = loop_atoms(solution, sequence)
    n_bp = max(lab[1] for lab in labels)
    e = V.integer("end_bp", end_bp, 0, n_bp // 2 - 1)
    # base-pair index of each atom: strand I (chain A) residue k is pair k, strand II residue j pairs with N + 1 - j
    pair = np.array([lab[1] if lab[0] == "A" else n_bp + 1 - lab[1] for lab in labels])
    body = (pair > e) & (pair <= n_bp - e)
    out: dict[str, Any] = {"clash_cutoff_A": cut, "end_bp_left_out_of_body": e}
    for name, chains in (("operator_dna", dna_chains), ("protein", protein_chains)):
        other = structure_atoms(structure_pdb, chains)
        d, i, _, n = _min_pair(xyz, other, cut)
        out[f"min_atom_distance_to_{name}_A"] = d
        out[f"clashing_loop_atoms_{name}"] = n
        out[f"closest_{name}_loop_atom"] = list(labels[i])
        out[f"body_min_atom_distance_to_{name}_A"] = _min_pair(xyz[body], other, cut)[0]
        if name == "protein":
            s = np.linspace(0.0, solution.s_nm[-1], 400)
            r, _ = solution.at(s)
            dc, _, _, _ = _min_pair(r / ANGSTROM_NM, other, 0.0)
            out["centreline_to_protein_atom_nm"] = dc * ANGSTROM_NM
    return out


def envelope_clearance_nm(solution: Any) -> dict[str, float]:
    """Coarse clearance (nm) of the loop from the repressor without its atoms: each chain a uniform sphere of
    its radius of gyration (R = sqrt(5/3) Rg) at its centroid, the loop a tube of :data:`DNA_RADIUS_NM`.

    Returns ``{chain: gap}`` and ``min``; a negative gap means the tube enters the sphere.
    """
    s = np.linspace(0.0, solution.s_nm[-1], 400)
    r, _ = solution.at(s)
    out = {}
    for k, c in PROTEIN_CHAIN_CENTROIDS_A.items():
        R = math.sqrt(5.0 / 3.0) * PROTEIN_CHAIN_RG_A[k] * ANGSTROM_NM
        out[k] = float(np.min(np.linalg.norm(r - np.asarray(c) * ANGSTROM_NM, axis=1)) - R - DNA_RADIUS_NM)
    out["min"] = min(out.values())
    return out
