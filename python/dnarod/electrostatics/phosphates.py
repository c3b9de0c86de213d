"""Phosphates of a PDB/mmCIF structure as fixed point charges (e.g. the DNA bound to a protein).

The structure is read by the public reader :func:`dnarod.structure.pdbio.read_structure`; every nucleic-acid
residue's phosphorus atom becomes a point charge, reduced like the rod's line charge under the chosen charge
model (:func:`dnarod.electrostatics.screening.dna_charge_e_per_nm`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod.electrostatics.screening import dna_charge_e_per_nm
from dnarod.structure.pdbio import read_structure
from dnarod.units import ANGSTROM_NM, DEFAULT_TEMPERATURE_K, DNA_RISE_NM

__all__ = ["phosphate_charges"]

Array = NDArray[np.float64]

_NUCLEOTIDES = frozenset({"A", "C", "G", "T", "U", "DA", "DC", "DG", "DT", "DU"})


def phosphate_charges(pdb_path: str | Path, chains: Any = None, charge_model: str = "manning",
                      temperature_K: float = DEFAULT_TEMPERATURE_K, charge_e_per_nm: float | None = None,
                      ionic_strength_mM: float | None = None) -> tuple[Array, Array]:
    """The phosphorus atoms of the DNA in a PDB/mmCIF file as point charges.

    Each phosphate carries -1 e reduced like the rod's line charge: under ``charge_model`` the rod carries
    nu e/nm of the bare 2 e / 0.34 nm, so each phosphate carries ``-nu / (2 / 0.34 nm)`` e (Manning: -1/xi,
    about -0.24 e at 25 C; ``"bare"``: -1 e).

    Parameters
    ----------
    pdb_path : path
        PDB or mmCIF file (read by :func:`dnarod.structure.pdbio.read_structure`; the first model is used).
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
    # Angstrom -> nm; 1 / ANGSTROM_NM is exactly 10.0 in binary, so this is the correctly rounded x / 10
    x = np.asarray(pos, dtype=float).reshape(-1, 3) / (1.0 / ANGSTROM_NM)
    nu = dna_charge_e_per_nm(charge_model, temperature_K, charge_e_per_nm, ionic_strength_mM)
    q = np.full(len(x), -nu * DNA_RISE_NM / 2.0)
    return x, q
