"""Reading nucleic-acid structures (PDB / mmCIF via gemmi), finding Watson-Crick pairs and duplexes.

This is the I/O module of :mod:`dnarod.structure`: it is the only one that opens structure files
(:func:`read_structure`). PDB text is written by :func:`dnarod.io.write_pdb`; :func:`write_joined_pdb` adds
built chains to a structure read here (gemmi writes it).

Duplex detection
----------------
1. Every nucleotide with at least three base-ring atoms gets a base frame (standard base of Olson et al. 2001 fitted
   to its ring atoms).
2. Watson-Crick pairs: complementary bases (A-T, G-C) whose base normals are antiparallel (angle > 120 deg), whose
   base origins lie within ``max_origin_distance`` (ideal WC pairs put both origins at the same point) and whose
   central N1(purine)-N3(pyrimidine) distance is below ``max_n1n3``; each base keeps its best partner only.
3. Base pairs are chained into duplexes along the sugar-phosphate backbone (O3'(i)-P(i+1) < 2.5 A). A nick in one
   strand (no bond) is bridged when the other strand is continuous and the pair origins lie within 7.5 A, so a
   nicked duplex such as the DNA of 1CGP is one helix.
4. Strand I of a duplex is the strand whose first nucleotide comes first in the file (chain order, then residue
   order); the pairs are listed 5'->3' along it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dnarod.data import bdna_nucleotide, standard_base
from dnarod.io import atomic_path
from dnarod.sequence import COMPLEMENT
from dnarod.structure import frames as fr

_BASE_NAMES = {
    "DA": "A", "A": "A", "ADE": "A", "DC": "C", "C": "C", "CYT": "C",
    "DG": "G", "G": "G", "GUA": "G", "DT": "T", "T": "T", "THY": "T",
}
_O3P_BOND_MAX = 2.5
_NICK_MAX_ORIGIN_DISTANCE = 7.5


@dataclass
class Nucleotide:
    """One nucleotide of a structure with its fitted base frame (Angstrom)."""

    chain: str
    resnum: int
    icode: str
    resname: str
    base: str
    atoms: dict[str, np.ndarray]
    order: int
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fit_rms: float = 0.0

    @property
    def label(self) -> str:
        """``<chain><resnum><icode><base>``, e.g. ``E5T``."""
        return f"{self.chain}{self.resnum}{self.icode.strip()}{self.base}"


@dataclass
class BasePair:
    """A Watson-Crick pair: ``n1`` on strand I, ``n2`` on strand II, with its pair frame."""

    n1: Nucleotide
    n2: Nucleotide
    R: np.ndarray
    origin: np.ndarray

    @property
    def label(self) -> str:
        """``<strand I nucleotide>:<strand II nucleotide>``, e.g. ``E5T:F18A``."""
        return f"{self.n1.label}:{self.n2.label}"


@dataclass
class Duplex:
    """Base pairs of one double helix, 5'->3' along strand I."""

    pairs: list[BasePair]

    @property
    def sequence(self) -> str:
        """Strand-I sequence."""
        return "".join(p.n1.base for p in self.pairs)

    @property
    def R(self) -> np.ndarray:
        """(N, 3, 3) pair frames."""
        return np.array([p.R for p in self.pairs])

    @property
    def origins(self) -> np.ndarray:
        """(N, 3) pair origins, Angstrom."""
        return np.array([p.origin for p in self.pairs])

    def __len__(self) -> int:
        return len(self.pairs)


def _atom_name(name: str) -> str:
    name = name.strip().replace("*", "'")
    return {"O1P": "OP1", "O2P": "OP2", "C5M": "C7"}.get(name, name)


def _base_letter(resname: str) -> str | None:
    name = resname.strip().upper()
    if name in _BASE_NAMES:
        return _BASE_NAMES[name]
    try:
        import gemmi

        info = gemmi.find_tabulated_residue(name)
    except Exception:  # pragma: no cover - gemmi without tables
        return None
    if info is not None and info.is_nucleic_acid():
        letter = info.one_letter_code.upper()
        return letter if letter in "ACGT" else None
    return None


def read_nucleotides(path: str | os.PathLike[str], model_index: int = 0) -> list[Nucleotide]:
    """Read the nucleotides (A, C, G, T and tabulated modified forms) of a PDB or mmCIF file with gemmi.

    Parameters
    ----------
    path : path
        PDB or mmCIF file.
    model_index : int
        Model to read (0 = first).

    Returns
    -------
    list of Nucleotide
        In file order, with base frames fitted.

    Raises
    ------
    ValueError
        When the file is missing or unreadable.
    """
    p = Path(path)
    st = read_structure(p)
    if len(st) == 0:
        raise ValueError(f"structure file {str(p)!r} holds no model")
    if not 0 <= model_index < len(st):
        raise ValueError(f"model_index must lie in [0, {len(st) - 1}], got {model_index}")
    out: list[Nucleotide] = []
    for chain in st[model_index]:
        for res in chain:
            base = _base_letter(res.name)
            if base is None:
                continue
            atoms: dict[str, np.ndarray] = {}
            for atom in res:
                nm = _atom_name(atom.name)
                if nm not in atoms:  # first altloc wins
                    atoms[nm] = np.array([atom.pos.x, atom.pos.y, atom.pos.z])
            names = fr.ring_atoms(base)
            if sum(n in atoms for n in names) < 3:
                continue
            nt = Nucleotide(chain.name, res.seqid.num, res.seqid.icode, res.name, base, atoms, len(out))
            nt.R, nt.origin, nt.fit_rms = fr.base_frame(standard_base(base), atoms, names)
            out.append(nt)
    return out


def find_pairs(nts: Sequence[Nucleotide], max_origin_distance: float = 4.5, max_n1n3: float = 4.0,
               min_normal_angle_deg: float = 120.0) -> list[tuple[Nucleotide, Nucleotide]]:
    """Watson-Crick pairs among ``nts`` (unordered: strand roles are fixed later by :func:`find_duplexes`).

    Parameters
    ----------
    nts : sequence of Nucleotide
    max_origin_distance : float
        Largest distance between the two base origins, Angstrom.
    max_n1n3 : float
        Largest N1(purine)-N3(pyrimidine) distance, Angstrom.
    min_normal_angle_deg : float
        Smallest angle between the two base z axes (antiparallel in a WC pair), degrees.

    Returns
    -------
    list of (Nucleotide, Nucleotide)
    """
    cos_max = np.cos(np.radians(min_normal_angle_deg))
    if not nts:
        return []
    orig = np.array([n.origin for n in nts])
    cands: list[tuple[float, int, int]] = []
    for i, a in enumerate(nts):
        d = np.linalg.norm(orig - a.origin, axis=1)
        for j in np.nonzero(d < max_origin_distance)[0]:
            if j <= i:
                continue
            b = nts[j]
            if COMPLEMENT[a.base] != b.base or a.chain == b.chain and a.resnum == b.resnum:
                continue
            if float(a.R[:, 2] @ b.R[:, 2]) > cos_max:
                continue
            pur, pyr = (a, b) if a.base in "AG" else (b, a)
            if "N1" not in pur.atoms or "N3" not in pyr.atoms:
                continue
            if np.linalg.norm(pur.atoms["N1"] - pyr.atoms["N3"]) > max_n1n3:
                continue
            cands.append((float(d[j]), i, int(j)))
    cands.sort()
    used: set[int] = set()
    pairs = []
    for _, i, j in cands:
        if i in used or j in used:
            continue
        used.update((i, j))
        pairs.append((nts[i], nts[j]))
    return pairs


def _links(nts: Sequence[Nucleotide]) -> tuple[dict[int, int], dict[int, int]]:
    """Backbone links: next[i] = j when O3'(i)-P(j) is a bond."""
    with_p = [(k, n.atoms["P"]) for k, n in enumerate(nts) if "P" in n.atoms]
    if not with_p:
        return {}, {}
    pidx = np.array([k for k, _ in with_p])
    pxyz = np.array([x for _, x in with_p])
    nxt: dict[int, int] = {}
    prv: dict[int, int] = {}
    for i, n in enumerate(nts):
        if "O3'" not in n.atoms:
            continue
        d = np.linalg.norm(pxyz - n.atoms["O3'"], axis=1)
        k = int(np.argmin(d))
        j = int(pidx[k])
        if d[k] < _O3P_BOND_MAX and j != i:
            nxt[i] = j
            prv[j] = i
    return nxt, prv


def find_duplexes(nts: Sequence[Nucleotide], min_pairs: int = 2, **pair_options: float) -> list[Duplex]:
    """Duplexes (chains of stacked Watson-Crick pairs) among ``nts``; see the module notes for the rules.

    Parameters
    ----------
    nts : sequence of Nucleotide
    min_pairs : int
        Smallest number of base pairs for a duplex to be reported.
    **pair_options
        Passed to :func:`find_pairs`.

    Returns
    -------
    list of Duplex
        Ordered by the file position of their first strand-I nucleotide.
    """
    pairs = find_pairs(nts, **pair_options)
    nxt, prv = _links(nts)
    partner: dict[int, int] = {}
    for a, b in pairs:
        partner[a.order] = b.order
        partner[b.order] = a.order
    origin_of = {}
    for a, b in pairs:
        o = 0.5 * (a.origin + b.origin)
        origin_of[a.order] = origin_of[b.order] = o

    def successor(i: int) -> int | None:
        """Strand-I nucleotide of the pair after the pair of strand-I nucleotide i (None at a helix end)."""
        j = partner[i]
        c = nxt.get(i)
        if c is not None and c in partner:
            d = partner[c]
            if prv.get(j) == d:
                return c
            if prv.get(j) is None and nxt.get(d) is None and \
                    np.linalg.norm(origin_of[c] - origin_of[i]) < _NICK_MAX_ORIGIN_DISTANCE:
                return c
            return None
        if c is None and j in prv:
            d = prv[j]
            if d in partner and partner[d] not in prv and partner[d] != i:
                c2 = partner[d]
                if np.linalg.norm(origin_of[c2] - origin_of[i]) < _NICK_MAX_ORIGIN_DISTANCE:
                    return c2
        return None

    pred = {}
    for i in partner:
        s = successor(i)
        if s is not None:
            pred[s] = i
    seen: set[int] = set()
    duplexes: list[Duplex] = []
    for a, b in sorted(pairs, key=lambda p: min(p[0].order, p[1].order)):
        if a.order in seen:
            continue
        # walk backwards to the helix start in a's orientation, then forwards
        start = a.order
        guard = 0
        while start in pred and pred[start] != a.order and guard < len(nts):
            start = pred[start]
            guard += 1
        if pred.get(start) == a.order:  # a closed ring of pairs: start at the first pair in the file
            start = a.order
        path = [start]
        while True:
            s = successor(path[-1])
            if s is None or s in path:
                break
            path.append(s)
        seen.update(path)
        seen.update(partner[i] for i in path)
        strand1 = path
        strand2_first = partner[path[-1]]
        # strand I is the strand whose 5' end of the helix comes first in the file
        if strand2_first < strand1[0]:
            strand1 = [partner[i] for i in reversed(path)]
        if len(strand1) < min_pairs:
            continue
        bps = []
        for i in strand1:
            n1, n2 = nts[i], nts[partner[i]]
            R, o = fr.pair_frame(n1.R, n1.origin, n2.R, n2.origin)
            bps.append(BasePair(n1, n2, R, o))
        duplexes.append(Duplex(bps))
    duplexes.sort(key=lambda d: d.pairs[0].n1.order)
    return duplexes


def read_duplexes(path: str | os.PathLike[str], model_index: int = 0, min_pairs: int = 2) -> list[Duplex]:
    """Duplexes of a structure file.

    Parameters
    ----------
    path : path
        PDB or mmCIF file.
    model_index : int
        Model to analyse.
    min_pairs : int
        Smallest duplex length (base pairs).

    Returns
    -------
    list of Duplex

    Raises
    ------
    ValueError
        When the file is missing, unreadable, or holds no duplex of at least ``min_pairs`` Watson-Crick pairs.
    """
    nts = read_nucleotides(path, model_index)
    dup = find_duplexes(nts, min_pairs=min_pairs)
    if not dup:
        raise ValueError(f"structure {str(path)!r} holds no DNA duplex: found {len(nts)} nucleotides and no "
                         f"chain of >= {min_pairs} stacked Watson-Crick pairs (need paired A-T/G-C bases)")
    return dup


# --- structure files ---------------------------------------------------------------------------

def chain_names(path: str | os.PathLike[str], model_index: int = 0) -> set[str]:
    """Chain names of one model of a structure file."""
    return {ch.name for ch in read_structure(path)[model_index]}


def read_structure(path: str | os.PathLike[str]):  # noqa: ANN201 - gemmi.Structure
    """Read a PDB or mmCIF file with gemmi: the one structure reader of dnarod.

    Old PDB entries with junk in the columns beyond 72 (e.g. 1CGP) are read again as 72-column records.

    Parameters
    ----------
    path : path
        PDB or mmCIF file.

    Returns
    -------
    gemmi.Structure
        Coordinates in Angstrom, as in the file.

    Raises
    ------
    ValueError
        When the file is missing or cannot be read as PDB/mmCIF.
    """
    import gemmi

    p = Path(path)
    if p.is_dir():
        raise ValueError(f"structure file {str(p)!r} is a directory, not a PDB or mmCIF file")
    if not p.is_file():
        raise ValueError(f"structure file {str(p)!r} does not exist (give a PDB or mmCIF file)")
    check_structure_text(p)
    try:
        st = gemmi.read_structure(str(p))
    except Exception as exc:
        try:
            st = gemmi.read_pdb(str(p), max_line_length=72)
        except Exception:
            raise ValueError(f"structure file {str(p)!r} could not be read as PDB/mmCIF: {exc}") from None
    n_atoms = sum(1 for m in st for ch in m for r in ch for _ in r)
    if n_atoms == 0:
        raise ValueError(f"structure file {str(p)!r} holds no atoms (is it a PDB or mmCIF file?)")
    for m in st:
        for ch in m:
            for r in ch:
                for a in r:
                    if not (np.isfinite(a.pos.x) and np.isfinite(a.pos.y) and np.isfinite(a.pos.z)):
                        raise ValueError(f"structure file {str(p)!r}: atom {a.name} of {ch.name}{r.seqid.num} "
                                         f"{r.name} has non-finite coordinates ({a.pos.x}, {a.pos.y}, {a.pos.z})")
    return st


_COORD_COLUMNS = ((30, 38, "x"), (38, 46, "y"), (46, 54, "z"))


def check_structure_text(path: str | os.PathLike[str]) -> None:
    """Refuse what gemmi would read leniently: a binary file, or a PDB ATOM/HETATM record whose coordinate
    columns (31-54) are not numbers (gemmi reads 'abc' as 0, which silently moves the atom).

    Raises
    ------
    ValueError
        Naming the file, the line and the field.
    """
    p = Path(path)
    data = p.read_bytes()
    nul = data.find(b"\x00")
    if nul >= 0:
        raise ValueError(f"structure file {str(p)!r} is a binary file (NUL byte at {nul}), not a PDB or mmCIF file")
    # old PDB entries carry latin-1 bytes in their remarks: only the coordinate records are checked
    text = data.decode("utf-8", errors="replace")
    lines = text.splitlines()
    if any(ln.startswith("data_") for ln in lines[:50]):
        return  # mmCIF: gemmi's CIF parser is strict
    for k, ln in enumerate(lines, start=1):
        if ln.startswith(("ATOM  ", "HETATM")):
            for lo, hi, axis in _COORD_COLUMNS:
                field = ln[lo:hi]
                try:
                    x = float(field)
                except ValueError:
                    raise ValueError(f"structure file {str(p)!r} line {k}: coordinate {axis} (columns {lo + 1}-{hi}) "
                                     f"is {field.strip()!r}, not a number") from None
                if not np.isfinite(x):
                    raise ValueError(f"structure file {str(p)!r} line {k}: coordinate {axis} is {field.strip()!r}")


def write_joined_pdb(path: str | os.PathLike[str], structure: str | os.PathLike[str],
                     records: Sequence[tuple[str, str, int, str, np.ndarray, str]], remarks: Sequence[str] = ()) -> Path:
    """Write model 0 of ``structure`` followed by the new chains of ``records`` (see :func:`dnarod.io.pdb_atom_lines`).

    The structure is copied by gemmi (it knows every record of the input); the new chains are added to it.
    """
    import gemmi

    st = read_structure(path=structure)
    for i in range(len(st) - 1, 0, -1):
        del st[i]
    model = st[0]
    by_chain: dict[str, list] = {}
    for rec in records:
        by_chain.setdefault(rec[0], []).append(rec)
    for name, recs in by_chain.items():
        ch = gemmi.Chain(name)
        res = None
        for _, resname, resnum, atom, xyz, element in recs:
            if res is None or res.seqid.num != resnum:
                if res is not None:
                    ch.add_residue(res)
                res = gemmi.Residue()
                res.name = resname
                res.seqid = gemmi.SeqId(resnum, " ")
                res.het_flag = "A"
            a = gemmi.Atom()
            a.name = atom
            a.element = gemmi.Element(element)
            a.pos = gemmi.Position(*map(float, xyz))
            a.occ = 1.0
            res.add_atom(a)
        if res is not None:
            ch.add_residue(res)
        model.add_chain(ch)
    st.setup_entities()
    for r in remarks:
        st.raw_remarks.append(f"REMARK   1 {r}"[:80])
    with atomic_path(path) as tmp:
        st.write_pdb(str(tmp))
    return Path(path)


def nucleotide_template(base: str) -> dict[str, np.ndarray]:
    """B-DNA nucleotide template (Angstrom, standard base frame) of ``base``; see :func:`dnarod.data.bdna_nucleotide`."""
    return bdna_nucleotide(base)


def read_rod_solution(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read the ``solution`` group of a rod-solver HDF5 file.

    Returns
    -------
    dict
        ``s_nm`` (M,), ``r_nm`` (M, 3), ``d1``, ``d2``, ``d3`` (M, 3) and, when present, ``omega_per_nm`` and
        ``quaternion`` (w, x, y, z), and ``closed`` (bool, from the group attribute; False when absent). Without
        director datasets the directors come from the quaternions.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"rod solution file {str(p)!r} does not exist")
    try:
        with h5py.File(p, "r") as f:
            if "solution" not in f:
                raise ValueError(f"rod solution file {str(p)!r} has no group 'solution' (groups: {list(f)})")
            g = f["solution"]
            need = ["s_nm", "r_nm", "d1", "d2", "d3"]
            if "quaternion" in g:  # directors can be rebuilt from the quaternions
                need = ["s_nm", "r_nm"]
            missing = [k for k in need if k not in g]
            if missing:
                raise ValueError(f"rod solution file {str(p)!r}: group 'solution' lacks datasets {missing}")
            out = {k: np.asarray(g[k][()], float) for k in g if k in
                   ("s_nm", "r_nm", "d1", "d2", "d3", "omega_per_nm", "quaternion")}
            out["closed"] = bool(g.attrs.get("closed", False))
    except OSError as exc:
        raise ValueError(f"rod solution file {str(p)!r} is not a readable HDF5 file: {exc}") from None
    if "d1" not in out or "d2" not in out or "d3" not in out:
        R = np.array([fr.quaternion_to_rotation(q) for q in out["quaternion"]])
        out["d1"], out["d2"], out["d3"] = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    return out
