"""One all-atom model of a loop and the structure that clamps it: protein, bound DNA and loop as continuous strands.

Joining (docs/md.md)
--------------------
* The rod's clamp points lie on the axes of two bound duplexes of the structure, a whole or half-integer number
  ``e`` of B-DNA rises beyond their terminal base pairs (``e = 0`` for the lac ``"ends"`` convention, 1.5 for
  ``"extend"``). Each end is extended back to its terminal pair by the ideal B-DNA continuation that made it
  (straight along d3, 360/10.5 deg of twist per rise); the composite centreline (extension + rod + extension)
  then spans a whole number ``N`` of rises between the two terminal pairs, and new base pairs are placed on it
  every rise (:func:`dnarod.structure.rebuild.frames_on_rod`): ``N - 1`` of them, the terminal pairs being the
  structure's own. With ``e = 0`` this is the rod's own pairs without its first and last.
* Strands: loop strand I continues the bound strand whose 3' end is in the start pair and runs into the strand
  whose 5' end is in the end pair; strand II the other way round. Each continuous strand is one chain named
  after the chain it starts in, residues renumbered 1..n 5'->3'; the map from the old labels is reported.
  A 5'-terminal nucleotide that is joined gets its phosphate (P, OP1, OP2) from the B-DNA template superposed
  on its sugar.
* DNA is written with PDB v3 names (DA/DC/DG/DT, O3', OP1, C7); hydrogens and waters are left out (OpenMM's
  Modeller adds hydrogens); other hetero residues are dropped and listed. A protein chain's C-terminal residue
  without OXT gets one (in the carboxylate plane, 1.25 A from C), so that the terminal templates match; a
  residue with an incomplete side chain is truncated to ALA (CB present) or GLY and listed (``truncated``):
  the force field needs whole residues, and missing atoms are not modelled here (PDBFixer does that).

Everything here is geometry on arrays and gemmi; no OpenMM (that is :mod:`dnarod.md.system`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dnarod.lac.ends import STEP_TWIST_RAD
from dnarod.lac.pipeline import LOOP_SEQUENCE_76
from dnarod.sequence import COMPLEMENT, validate_sequence
from dnarod.steps import rotation_matrix
from dnarod.structure import frames as fr
from dnarod.structure import pdbio
from dnarod.structure.rebuild import atomic_records, frames_on_rod
from dnarod.units import ANGSTROM_NM, DNA_RISE_NM

__all__ = ["LAC_JOINED_SEQUENCE", "Complex", "join_loop", "o3p_report", "protein_records", "pair_origins",
           "pair_frames",
           "clamped_complex", "duplex_complex"]

LAC_JOINED_SEQUENCE = "A" + LOOP_SEQUENCE_76
"""The 78 new base pairs between the LacA operators' terminal pairs with the ``extend`` convention (79 steps):
J01636.1 bp 1171-1248, one more bp on the O3 side than :data:`dnarod.lac.pipeline.LOOP_SEQUENCE_76`."""

Record = tuple[str, str, int, str, np.ndarray, str]
_SKIP = {"HOH", "WAT", "DOD"}
_SUGAR_FIT = ("C1'", "C2'", "C3'", "C4'", "O4'", "C5'", "O5'")
_SIDE_CHAIN = {
    "ALA": "CB", "ARG": "CB CG CD NE CZ NH1 NH2", "ASN": "CB CG OD1 ND2", "ASP": "CB CG OD1 OD2", "CYS": "CB SG",
    "GLN": "CB CG CD OE1 NE2", "GLU": "CB CG CD OE1 OE2", "GLY": "", "HIS": "CB CG ND1 CD2 CE1 NE2",
    "ILE": "CB CG1 CG2 CD1", "LEU": "CB CG CD1 CD2", "LYS": "CB CG CD CE NZ", "MET": "CB CG SD CE",
    "PHE": "CB CG CD1 CD2 CE1 CE2 CZ", "PRO": "CB CG CD", "SER": "CB OG", "THR": "CB OG1 CG2",
    "TRP": "CB CG CD1 CD2 NE1 CE2 CE3 CZ2 CZ3 CH2", "TYR": "CB CG CD1 CD2 CE1 CE2 CZ OH", "VAL": "CB CG1 CG2",
}
"""Heavy side-chain atoms of the standard amino acids (PDB names)."""


@dataclass
class Complex:
    """A joined all-atom model.

    Attributes
    ----------
    records : list of (chain, resname, resnum, atom, xyz (Angstrom), element)
        Protein chains first (file order), then the DNA strands, each 5'->3'.
    pairs : list of dict
        Every base pair of the DNA: ``strand1`` / ``strand2`` as (chain, resnum), ``base`` (strand-I letter),
        ``target_A`` (pair origin on the rod or in the input structure, Angstrom), ``part``
        (``bound_start``, ``loop``, ``bound_end`` or ``other``).
    clamps : list of dict
        Per rod end: ``pair`` index into ``pairs`` (the terminal pair of the bound segment), ``point_nm``,
        ``force_pN``, ``torque_pN_nm`` (the load the rod end exerts on the bound DNA), ``extension_steps``.
    dna_chains : list of str
        Chains of the DNA strands (strand I first for the joined ones).
    report : dict
        ``sequence`` (loop strand I), ``n_loop_bp``, ``residue_map`` (old label -> new chain/resnum),
        ``dropped`` (residues left out), ``end_mismatch`` (rod end vs structure pair: distance A, angle deg),
        ``o3p`` (:func:`o3p_report`).
    """

    records: list[Record]
    pairs: list[dict[str, Any]]
    clamps: list[dict[str, Any]]
    dna_chains: list[str]
    report: dict[str, Any] = field(default_factory=dict)


def _terminal_pairs(duplexes: list[pdbio.Duplex]) -> list[tuple[int, int, pdbio.BasePair]]:
    return [(k, i, d.pairs[i]) for k, d in enumerate(duplexes) for i in (0, len(d) - 1)]


def _match_end(point_A: np.ndarray, d3: np.ndarray, ends: list[tuple[int, int, pdbio.BasePair]], sign: float,
               which: str) -> tuple[int, int, pdbio.BasePair, float]:
    """The terminal pair a rod end extends, and the number of rises between them (checked)."""
    best = min(ends, key=lambda e: np.linalg.norm(e[2].origin - point_A))
    along = sign * float((point_A - best[2].origin) @ d3)
    perp = float(np.linalg.norm(point_A - best[2].origin - sign * along * d3))
    e = along / (DNA_RISE_NM / ANGSTROM_NM)
    if perp > 1.0 or e < -0.05 or abs(2 * e - round(2 * e)) > 0.1:
        raise ValueError(f"the rod's {which} point is not on the axis of a bound duplex: nearest terminal pair "
                         f"{best[2].label} is {along:.2f} A along d3 and {perp:.2f} A off it (need < 1 A off, "
                         f"a whole or half number of 3.4-A rises along)")
    # snap to the half-number checked above: a rounding-level e would put a duplicate node on the rod
    return best[0], best[1], best[2], max(0.0, round(2 * e) / 2)


def _last_in_chain(nts: list[pdbio.Nucleotide]) -> dict[str, int]:
    last: dict[str, int] = {}
    for n in nts:
        last[n.chain] = max(last.get(n.chain, n.resnum), n.resnum)
    return last


def _with_phosphate(nt: pdbio.Nucleotide) -> dict[str, np.ndarray]:
    """Atoms of ``nt`` plus P, OP1, OP2 from the B-DNA template superposed on its sugar when it has no P."""
    atoms = {k: v for k, v in nt.atoms.items() if not k.startswith("H")}
    if "P" in atoms:
        return atoms
    tpl = pdbio.nucleotide_template(nt.base)
    names = [n for n in _SUGAR_FIT if n in atoms and n in tpl]
    R, o, _ = fr.fit_frame(np.array([tpl[n] for n in names]), np.array([atoms[n] for n in names]))
    for n in ("P", "OP1", "OP2"):
        atoms[n] = o + R @ tpl[n]
    return atoms


def _add_oxt(res: list[Record]) -> None:
    """Append OXT to a C-terminal residue that lacks it (carboxylate plane, 1.25 A from C, 120 deg)."""
    at = {r[3]: r[4] for r in res}
    if "OXT" in at or not all(k in at for k in ("C", "O", "CA")):
        return
    c, o, ca = at["C"], at["O"], at["CA"]
    u = -((o - c) / np.linalg.norm(o - c) + (ca - c) / np.linalg.norm(ca - c))
    chain, resname, resnum = res[0][:3]
    res.append((chain, resname, resnum, "OXT", c + 1.25 * u / np.linalg.norm(u), "O"))


def _truncate(recs: list[Record], truncated: list[str]) -> list[Record]:
    """A residue with an incomplete side chain becomes ALA (CB present) or GLY: the force field needs whole
    residues, and dnarod does not model missing atoms (use PDBFixer for that)."""
    name = recs[0][1]
    have = {r[3] for r in recs}
    need = set(_SIDE_CHAIN.get(name, "").split())
    if name not in _SIDE_CHAIN or need <= have:
        return recs
    new = "ALA" if "CB" in have else "GLY"
    truncated.append(f"{recs[0][0]}{recs[0][2]}{name}->{new}")
    keep = {"N", "CA", "C", "O", "OXT"} | ({"CB"} if new == "ALA" else set())
    return [(r[0], new, r[2], r[3], r[4], r[5]) for r in recs if r[3] in keep]


def protein_records(path: str | os.PathLike[str]) -> tuple[list[Record], list[str], list[str]]:
    """Amino-acid residues of a structure file, prepared for the force field as in :func:`join_loop` (OXT
    added, incomplete side chains truncated); returns ``(records, dropped, truncated)``."""
    nts = pdbio.read_nucleotides(path)
    dropped: list[str] = []
    truncated: list[str] = []
    recs = _protein_records(pdbio.read_structure(path), {(n.chain, n.resnum) for n in nts}, dropped, truncated)
    return recs, dropped, truncated


def _protein_records(structure: Any, dna_keys: set[tuple[str, int]], dropped: list[str],
                     truncated: list[str]) -> list[Record]:
    import gemmi

    out: list[Record] = []
    for ch in structure[0]:
        chain_res: list[list[Record]] = []
        for res in ch:
            if (ch.name, res.seqid.num) in dna_keys or res.name in _SKIP:
                continue
            info = gemmi.find_tabulated_residue(res.name)
            if info is None or not info.is_amino_acid() or res.het_flag == "H":
                dropped.append(f"{ch.name}{res.seqid.num}{res.name}")
                continue
            recs = [(ch.name, res.name, res.seqid.num, a.name, np.array([a.pos.x, a.pos.y, a.pos.z]),
                     a.element.name) for a in res if a.element.name not in ("H", "D") and a.altloc in ("\0", "A")]
            chain_res.append(_truncate(recs, truncated))
        if chain_res:
            _add_oxt(chain_res[-1])
            out.extend(r for res in chain_res for r in res)
    return out


def _nt_records(chain: str, resnum: int, base: str, atoms: dict[str, np.ndarray], drop_p: bool) -> list[Record]:
    return [(chain, f"D{base}", resnum, name, xyz, name[0]) for name, xyz in atoms.items()
            if not name.startswith("H") and not (drop_p and name in ("P", "OP1", "OP2"))]


def _on_circle(p: np.ndarray, o3: np.ndarray, o5: np.ndarray, r3: float = 1.607, r5: float = 1.593) -> np.ndarray:
    """The point nearest ``p`` at distances ``r3`` from O3' and ``r5`` from O5' (on their line if too far apart)."""
    d = float(np.linalg.norm(o5 - o3))
    u = (o5 - o3) / d
    if d >= r3 + r5:
        return o3 + u * d * r3 / (r3 + r5)
    a = (d * d + r3 * r3 - r5 * r5) / (2 * d)
    c = o3 + a * u
    v = (p - c) - ((p - c) @ u) * u
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        v, n = np.cross(u, [1.0, 0.0, 0.0]), 1.0
        n = float(np.linalg.norm(v))
    return c + v * math.sqrt(max(r3 * r3 - a * a, 0.0)) / n


def _close_junctions(dna: list[Record], loop_ids: set[tuple[str, int]]) -> list[Record]:
    """Move the phosphate group (P, OP1, OP2) of each junction nucleotide rigidly so that P sits at bond length
    from both the O3' before it and its own O5' (the template P of a rigid base pair cannot meet a crystal
    backbone; the minimisation then repairs the angles)."""
    at = {(r[0], r[2], r[3]): i for i, r in enumerate(dna)}
    out = list(dna)
    for (ch, num, name), i in at.items():
        if name != "P" or (ch, num - 1, "O3'") not in at or (ch, num, "O5'") not in at:
            continue
        if ((ch, num) in loop_ids) == ((ch, num - 1) in loop_ids):
            continue
        p = dna[i][4]
        new = _on_circle(p, dna[at[(ch, num - 1, "O3'")]][4], dna[at[(ch, num, "O5'")]][4])
        for nm in ("P", "OP1", "OP2"):
            j = at.get((ch, num, nm))
            if j is not None:
                r = dna[j]
                out[j] = (r[0], r[1], r[2], r[3], r[4] + (new - p), r[5])
    return out


def join_loop(structure_path: str | os.PathLike[str], solution: Any, sequence: str | None = None) -> Complex:
    """Join the all-atom loop built on ``solution`` to the bound duplexes of a structure.

    Parameters
    ----------
    structure_path : path
        PDB/mmCIF with (at least) two DNA duplexes whose terminal pairs the rod ends extend (e.g. the LacA
        model with a lac loop from :func:`dnarod.lac.solve_loop`, both in the model's frame).
    solution : RodSolution
        The rod (nm, the structure's frame): ``s_nm``, ``r_nm``, ``frames`` and the end loads.
    sequence : str, optional
        Strand-I sequence of the new pairs (``N - 1`` letters, see the module notes). Default:
        :data:`LAC_JOINED_SEQUENCE` when 78 pairs are new, otherwise poly-A.

    Returns
    -------
    Complex

    Raises
    ------
    ValueError
        When the structure has fewer than two duplexes, a rod end is not on a duplex axis, the composite rod is
        not a whole number of rises long, or the sequence length is wrong.
    """
    nts = pdbio.read_nucleotides(structure_path)
    dup = pdbio.find_duplexes(nts)
    if len(dup) < 2:
        raise ValueError(f"structure {str(structure_path)!r} needs two DNA duplexes to join a loop to, found "
                         f"{len(dup)}")
    rise_A = DNA_RISE_NM / ANGSTROM_NM
    s = np.asarray(solution.s_nm, float)
    r_A = np.asarray(solution.r_nm, float) / ANGSTROM_NM
    d1, d2, d3 = (np.asarray(d, float) for d in solution.frames)
    Rn = np.stack([d1, d2, d3], axis=2)
    ends = _terminal_pairs(dup)
    k0, i0, p0, e0 = _match_end(r_A[0], d3[0], ends, +1.0, "start")
    k1, i1, p1, e1 = _match_end(r_A[-1], d3[-1], ends, -1.0, "end")
    if k0 == k1:
        raise ValueError("both rod ends extend the same duplex; need two bound duplexes")
    h = DNA_RISE_NM
    total = e0 + (s[-1] - s[0]) / h + e1
    n_steps = round(total)
    if abs(total - n_steps) > 0.05 or n_steps < 2:
        raise ValueError(f"the rod plus its extensions spans {total:.3f} rises between the terminal pairs, not a "
                         f"whole number: no base-pair lattice fits both bound duplexes")
    # composite nodes: the terminal pairs (ideal continuation of the rod ends backwards) + the rod's nodes
    ez = np.array([0.0, 0.0, 1.0])
    ss, rr, RR = [s], [r_A], [Rn]
    if e0 > 0:
        ss.insert(0, [s[0] - e0 * h])
        rr.insert(0, [r_A[0] - e0 * rise_A * d3[0]])
        RR.insert(0, [Rn[0] @ rotation_matrix(ez, -e0 * STEP_TWIST_RAD)])
    if e1 > 0:
        ss.append([s[-1] + e1 * h])
        rr.append([r_A[-1] + e1 * rise_A * d3[-1]])
        RR.append([Rn[-1] @ rotation_matrix(ez, e1 * STEP_TWIST_RAD)])
    S, Rr, Rm = np.concatenate(ss), np.concatenate(rr), np.concatenate(RR)
    m = n_steps - 1
    seq = validate_sequence(sequence) if sequence else (LAC_JOINED_SEQUENCE if m == len(LAC_JOINED_SEQUENCE)
                                                        else "A" * m)
    if len(seq) != m:
        raise ValueError(f"sequence must have {m} letters (new pairs between the terminal pairs), got {len(seq)}")
    bp = frames_on_rod(S, Rr * ANGSTROM_NM, Rm[:, :, 0], Rm[:, :, 1], Rm[:, :, 2], "A" + seq + "A")
    R_new, o_new = bp.R[1:-1], bp.origin_nm[1:-1] / ANGSTROM_NM
    mismatch = []
    for p, Rk, ok in ((p0, bp.R[0], bp.origin_nm[0]), (p1, bp.R[-1], bp.origin_nm[-1])):
        Rp = p.R if p.R[:, 2] @ Rk[:, 2] > 0 else p.R @ fr.FLIP
        ang = math.degrees(math.acos(np.clip((np.trace(Rp.T @ Rk) - 1) / 2, -1, 1)))
        mismatch.append({"pair": p.label, "distance_A": float(np.linalg.norm(ok / ANGSTROM_NM - p.origin)),
                         "angle_deg": ang})
    # strand roles at the junctions
    last = _last_in_chain(nts)

    def split(p: pdbio.BasePair) -> tuple[pdbio.Nucleotide, pdbio.Nucleotide]:
        """(the nucleotide at its chain's 3' end, the one at its chain's 5' end)."""
        a, b = p.n1, p.n2
        return (a, b) if last[a.chain] == a.resnum else (b, a)

    s0_3p, s0_5p = split(p0)  # loop strand I leaves s0_3p's chain; loop strand II enters s0_5p's chain
    s1_3p, s1_5p = split(p1)  # loop strand I enters s1_5p's chain; loop strand II leaves s1_3p's chain
    loop_recs, _ = atomic_records(R_new, o_new, seq, chains=("1", "2"), keep_5p_phosphate=True)
    by_chain = {c: [r for r in loop_recs if r[0] == c] for c in ("1", "2")}
    chain_nts: dict[str, list[pdbio.Nucleotide]] = {}
    for n in nts:
        chain_nts.setdefault(n.chain, []).append(n)
    residue_map: dict[str, str] = {}
    dna: list[Record] = []
    new_id: dict[tuple[str, int], tuple[str, int]] = {}

    def emit(name: str, parts: list[tuple[str, Any]]) -> None:
        k = 0
        for kind, item in parts:
            if kind == "bound":
                for j, n in enumerate(chain_nts[item]):
                    k += 1
                    atoms = _with_phosphate(n) if j == 0 and kind == "bound" and item == parts[-1][1] else n.atoms
                    dna.extend(_nt_records(name, k, n.base, atoms, drop_p=j == 0 and item == parts[0][1]))
                    residue_map[n.label] = f"{name}{k}"
                    new_id[(n.chain, n.resnum)] = (name, k)
            else:
                nums = sorted({r[2] for r in by_chain[item]})
                for j in nums:
                    k += 1
                    dna.extend((name, r[1], k, r[3], r[4], r[5]) for r in by_chain[item] if r[2] == j)
                    new_id[("loop" + item, j)] = (name, k)

    c1, c2 = s0_3p.chain, s1_3p.chain
    emit(c1, [("bound", s0_3p.chain), ("loop", "1"), ("bound", s1_5p.chain)])
    emit(c2, [("bound", s1_3p.chain), ("loop", "2"), ("bound", s0_5p.chain)])
    loop_ids = {v for k, v in new_id.items() if k[0].startswith("loop")}
    dna = _close_junctions(dna, loop_ids)
    used = {s0_3p.chain, s0_5p.chain, s1_3p.chain, s1_5p.chain}
    for ch, lst in chain_nts.items():  # DNA not taking part in the join is kept as it was
        if ch not in used:
            for j, n in enumerate(lst):
                dna.extend(_nt_records(ch, n.resnum, n.base, n.atoms, drop_p=j == 0))
                new_id[(ch, n.resnum)] = (ch, n.resnum)
    pairs: list[dict[str, Any]] = []
    for k, d in enumerate(dup):
        part = "bound_start" if k == k0 else "bound_end" if k == k1 else "other"
        for p in d.pairs:
            pairs.append({"strand1": new_id[(p.n1.chain, p.n1.resnum)], "strand2": new_id[(p.n2.chain, p.n2.resnum)],
                          "base": p.n1.base, "target_A": p.origin.copy(), "target_R": p.R.copy(), "part": part,
                          "label": p.label})
    for j in range(m):
        pairs.append({"strand1": new_id[("loop1", j + 1)], "strand2": new_id[("loop2", m - j)], "base": seq[j],
                      "target_A": o_new[j].copy(), "target_R": R_new[j].copy(), "part": "loop",
                      "label": f"loop{j + 1}"})
    st = pdbio.read_structure(structure_path)
    dropped: list[str] = []
    truncated: list[str] = []
    protein = _protein_records(st, {(n.chain, n.resnum) for n in nts}, dropped, truncated)
    F, T = solution.end_forces_pN(), solution.end_torques_pN_nm()
    labels = [p["label"] for p in pairs]
    clamps = [{"pair": labels.index(p0.label), "point_nm": np.asarray(solution.r_nm[0], float), "force_pN": F[0],
               "torque_pN_nm": T[0], "extension_steps": e0},
              {"pair": labels.index(p1.label), "point_nm": np.asarray(solution.r_nm[-1], float), "force_pN": F[1],
               "torque_pN_nm": T[1], "extension_steps": e1}]
    cx = Complex(protein + dna, pairs, clamps, [c1, c2] + [c for c in chain_nts if c not in used])
    cx.report = {"sequence": seq, "n_loop_bp": m, "n_steps_between_terminal_pairs": n_steps,
                 "extension_steps": [e0, e1], "residue_map": residue_map, "dropped": dropped,
                 "truncated": truncated,
                 "end_mismatch": mismatch, "o3p": o3p_report(cx.records, cx.pairs)}
    return cx


def o3p_report(records: list[Record], pairs: list[dict[str, Any]]) -> dict[str, Any]:
    """O3'(i)-P(i+1) distances of consecutive nucleotides in each DNA chain, split into loop / junction / bound.

    A link is ``loop`` when both nucleotides are loop pairs, ``junction`` when one is, ``bound`` otherwise.
    Returns per class ``n``, ``min``, ``mean``, ``max`` (Angstrom), and ``all`` over every link.
    """
    part = {}
    for p in pairs:
        part[p["strand1"]] = part[p["strand2"]] = p["part"] == "loop"
    o3: dict[tuple[str, int], np.ndarray] = {}
    ph: dict[tuple[str, int], np.ndarray] = {}
    for ch, _, num, name, xyz, _ in records:
        if (ch, num) in part:
            if name == "O3'":
                o3[(ch, num)] = xyz
            elif name == "P":
                ph[(ch, num)] = xyz
    groups: dict[str, list[float]] = {"loop": [], "junction": [], "bound": []}
    for (ch, num), x in o3.items():
        nxt = (ch, num + 1)
        if nxt in ph:
            a, b = part[(ch, num)], part[nxt]
            groups["loop" if a and b else "junction" if a or b else "bound"].append(float(np.linalg.norm(ph[nxt] - x)))

    def stats(v: list[float]) -> dict[str, Any]:
        q = np.percentile(v, [5, 50, 95]).tolist() if v else [None] * 3
        return {"n": len(v), "min": min(v) if v else None, "mean": float(np.mean(v)) if v else None,
                "max": max(v) if v else None, "sd": float(np.std(v)) if v else None, "p5": q[0], "median": q[1],
                "p95": q[2]}

    out = {k: stats(v) for k, v in groups.items()}
    out["all"] = stats(sum(groups.values(), []))
    out["junction_distances"] = groups["junction"]
    return out


def pair_frames(records: list[Record], pairs: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Base-pair frames fitted to the atoms of ``records`` (Olson 2001, as in :mod:`dnarod.structure.pdbio`):
    ``(R (P, 3, 3), origins (P, 3) Angstrom)`` in the order of ``pairs``."""
    from dnarod.data import standard_base

    atoms: dict[tuple[str, int], dict[str, np.ndarray]] = {}
    for ch, _, num, name, xyz, _ in records:
        atoms.setdefault((ch, num), {})[name] = np.asarray(xyz, float)
    R = np.zeros((len(pairs), 3, 3))
    out = np.zeros((len(pairs), 3))
    for k, p in enumerate(pairs):
        b1, b2 = p["base"], COMPLEMENT[p["base"]]
        R1, o1, _ = fr.base_frame(standard_base(b1), atoms[p["strand1"]], fr.ring_atoms(b1))
        R2, o2, _ = fr.base_frame(standard_base(b2), atoms[p["strand2"]], fr.ring_atoms(b2))
        R[k], out[k] = fr.pair_frame(R1, o1, R2, o2)
    return R, out


def pair_origins(records: list[Record], pairs: list[dict[str, Any]]) -> np.ndarray:
    """(P, 3) base-pair origins (Angstrom) fitted to the atoms of ``records`` (:func:`pair_frames`)."""
    return pair_frames(records, pairs)[1]


def clamped_complex(structure_path: str | os.PathLike[str], solution: Any) -> Complex:
    """The structure without the loop (protein and bound DNA, names standardised) with the rod's end loads.

    This is the system that feels the rod's forces in place of the loop (:mod:`dnarod.md.loads`): chains and
    residue numbers are those of the input; ``pairs`` and ``clamps`` as in :func:`join_loop`.
    """
    full = join_loop(structure_path, solution, sequence=None)
    nts = pdbio.read_nucleotides(structure_path)
    dup = pdbio.find_duplexes(nts)
    dna: list[Record] = []
    first: dict[str, int] = {}
    for n in nts:
        first.setdefault(n.chain, n.resnum)
        # a 5'-terminal phosphate has no template in the force field: strands start at O5'
        dna.extend(_nt_records(n.chain, n.resnum, n.base, n.atoms, drop_p=first[n.chain] == n.resnum))
    pairs = []
    for d in dup:
        for p in d.pairs:
            part = next(q["part"] for q in full.pairs if q["label"] == p.label)
            pairs.append({"strand1": (p.n1.chain, p.n1.resnum), "strand2": (p.n2.chain, p.n2.resnum),
                          "base": p.n1.base, "target_A": p.origin.copy(), "part": part, "label": p.label})
    labels = [p["label"] for p in pairs]
    clamps = [{**c, "pair": labels.index(full.pairs[c["pair"]]["label"])} for c in full.clamps]
    protein = [r for r in full.records if r[0] not in {n.chain for n in nts} and r[1] not in ("DA", "DC", "DG", "DT")]
    cx = Complex(protein + dna, pairs, clamps, sorted({n.chain for n in nts}))
    cx.report = {"dropped": full.report["dropped"], "truncated": full.report["truncated"],
                 "o3p": o3p_report(cx.records, cx.pairs)}
    return cx


def duplex_complex(bp: Any, sequence: str | None = None, chains: tuple[str, str] = ("A", "B")) -> Complex:
    """A free duplex built on rod base pairs (:class:`dnarod.structure.rebuild.RodBasePairs`) as a Complex:
    every pair is a ``loop`` pair with its rod origin as target; no clamps (add them to apply loads)."""
    seq = validate_sequence(sequence or bp.sequence)
    recs, _ = atomic_records(bp.R, bp.origin_A, seq, chains=chains)
    n = len(seq)
    pairs = [{"strand1": (chains[0], k + 1), "strand2": (chains[1], n - k), "base": seq[k],
              "target_A": np.asarray(bp.origin_A[k], float).copy(), "part": "loop", "label": f"{chains[0]}{k + 1}"}
             for k in range(n)]
    cx = Complex(recs, pairs, [], list(chains))
    cx.report = {"sequence": seq, "n_loop_bp": n, "o3p": o3p_report(recs, pairs)}
    return cx
