"""Package data: step-parameter tables and standard base geometries (see README.md here for citations).

This is the only module that opens the files of ``dnarod/data``; geometry and sequence kernels receive arrays.
"""

from __future__ import annotations

import csv
import io
from functools import lru_cache
from importlib import resources

import numpy as np

from dnarod._validate import choice

STEP_TABLES = {
    "olson1998": "olson1998_step_params_and_force_constants.csv",
    "olson1998_averages": "olson1998_step_averages.csv",
    "wedge_models": "dinucleotide_curvature_models.csv",
}
"""Table name -> file under ``step_tables/``."""


def _text(*parts: str) -> str:
    return resources.files(__name__).joinpath(*parts).read_text()


@lru_cache(maxsize=None)
def read_table(name: str) -> tuple[tuple[str, ...], tuple[dict[str, str], ...], str]:
    """Read a packaged CSV table.

    Parameters
    ----------
    name : str
        One of :data:`STEP_TABLES`.

    Returns
    -------
    (columns, rows, citation)
        Column names, rows as dicts of strings, and the ``#`` header comment (the citation).
    """
    choice("table", name, list(STEP_TABLES))
    text = _text("step_tables", STEP_TABLES[name])
    comments = [ln[1:].strip() for ln in text.splitlines() if ln.startswith("#")]
    body = "\n".join(ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#"))
    reader = csv.DictReader(io.StringIO(body))
    rows = tuple(dict(r) for r in reader)
    return tuple(reader.fieldnames or ()), rows, "\n".join(comments)


def _parse_pdb_atoms(text: str) -> dict[str, np.ndarray]:
    atoms: dict[str, np.ndarray] = {}
    for ln in text.splitlines():
        if ln.startswith(("ATOM", "HETATM")):
            name = ln[12:16].strip().replace("*", "'")
            name = {"O1P": "OP1", "O2P": "OP2"}.get(name, name)
            atoms[name] = np.array([float(ln[30:38]), float(ln[38:46]), float(ln[46:54])])
    return atoms


@lru_cache(maxsize=None)
def standard_base(base: str) -> dict[str, np.ndarray]:
    """Standard base coordinates (Angstrom) in the Olson et al. 2001 reference frame.

    Parameters
    ----------
    base : {'A', 'C', 'G', 'T'}

    Returns
    -------
    dict
        Atom name -> (3,) coordinates in Angstrom, base atoms and C1'.
    """
    choice("base", base, ["A", "C", "G", "T"])
    return _parse_pdb_atoms(_text("standard_bases", f"Atomic_{base}.pdb"))


@lru_cache(maxsize=None)
def bdna_nucleotide(base: str) -> dict[str, np.ndarray]:
    """B-DNA nucleotide template (3DNA ``BDNA_X.pdb``) in the standard base frame, Angstrom.

    Atom names follow the PDB v3 convention (``OP1``, ``OP2``, primes as ``'``); the order is that of the file
    (phosphate first, then sugar, then base).
    """
    choice("base", base, ["A", "C", "G", "T"])
    return _parse_pdb_atoms(_text("standard_bases", f"BDNA_{base}.pdb"))


PACKAGED_STRUCTURES = {"1cgp_dna": "1cgp_dna.pdb"}
"""Structure files shipped with the package (see README.md)."""


def structure_path(name: str) -> str:
    """File-system path of a packaged structure (``'1cgp_dna'``: the DNA of wwPDB 1CGP)."""
    choice("structure", name, list(PACKAGED_STRUCTURES))
    return str(resources.files(__name__).joinpath("structures", PACKAGED_STRUCTURES[name]))
