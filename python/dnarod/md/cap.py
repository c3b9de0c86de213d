"""CAP (1CGP) placed on its site in a joined lac loop that carries the CAP mimic (docs/md.md).

Placement
---------
The CAP dimer of wwPDB 1CGP (Schultz, Shields & Steitz 1991; the user's file, e.g. ``../shared``) is moved
rigidly so that its DNA's base pairs lie on the loop's base pairs at the CAP site: 1CGP pair ``k`` (1-based,
dyad between its pairs 15 and 16) on loop bp ``k - 2`` (dyad between loop bp 13 and 14, the numbering of
:data:`dnarod.lac.pipeline.LOOP_SEQUENCE_76`; :data:`dnarod.lac.cap.CAP_DYAD_AFTER_LOOP_BP`), the convention
of the rod's CAP mimic (:mod:`dnarod.lac.cap`). The pairs of the mimic's segment
(:data:`dnarod.lac.cap.CAP_STEPS`) are superposed: for each, its origin and the points 5 A along d1 and d2
(Olson 2001 frames; the loop's as built on the rod), least squares (Kabsch). With the CAP site counted from the
end clamp (``cap_side = "end"``) the loop is read backwards and its frames flipped (strand II as strand I).
Only the protein is placed (its DNA is replaced by the loop); cAMP and other hetero groups are dropped (no
force-field template) and listed. Clashes as placed: the number of heavy atoms of the loop DNA (and of the rest
of the complex) closer than :data:`CAP_CLASH_A` (2.2 A) to a heavy atom of CAP; the relaxation of the whole
complex (:func:`dnarod.md.system.relax`) then removes them.

No OpenMM here.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np

from dnarod.geometry import superpose
from dnarod.lac.cap import CAP_DYAD_AFTER_LOOP_BP, CAP_STEPS
from dnarod.md.join import Complex, protein_records
from dnarod.structure import frames as fr
from dnarod.structure import pdbio

__all__ = ["place_cap", "CAP_CLASH_A"]

CAP_CLASH_A = 2.2
"""Heavy atoms of CAP and of the rest closer than this (Angstrom) clash (as :data:`dnarod.md.system.CLASH_A`)."""
_CGP_DYAD_AFTER_BP = 15
_ARM_A = 5.0


def _points(o: np.ndarray, R: np.ndarray) -> np.ndarray:
    return np.concatenate([o, o + _ARM_A * R[:, :, 0], o + _ARM_A * R[:, :, 1]])


def _free_chains(used: set[str], n: int) -> list[str]:
    out = [c for c in "IJKLMNOPQRSTUVWXYZ" + "abcdefghijklmnopqrstuvwxyz" if c not in used]
    return out[:n]


def place_cap(cx: Complex, cap_pdb: str | os.PathLike[str], *, side: str = "start",
              loop_offset: int = 1) -> tuple[Complex, dict[str, Any]]:
    """Add the CAP protein of ``cap_pdb`` (1CGP) to a joined complex, on the loop's CAP site.

    Parameters
    ----------
    cx : Complex
        From :func:`dnarod.md.join.join_loop` on a loop with the CAP mimic (``loop`` pairs carry their rod
        frames).
    cap_pdb : path
        The 1CGP entry (protein and DNA).
    side : {"start", "end"}
        Which clamp the CAP site is counted from (``problem.meta["cap_side"]`` of the solution).
    loop_offset : int
        Joined loop pair of loop bp 1 minus one: 1 for the lac ``extend`` join (one more pair on the O3 side,
        :data:`dnarod.md.join.LAC_JOINED_SEQUENCE`).

    Returns
    -------
    (Complex, dict)
        The complex with the CAP chains added after the other protein chains, and the report: ``chains``
        (new names), ``pairs_fitted``, ``fit_rmsd_A`` (pair origins), ``fit_max_A``, ``clashes_with_loop``,
        ``clashes_with_rest``, ``min_distance_to_loop_A``, ``min_distance_to_rest_A``, ``atoms``,
        ``dropped``, ``truncated``.

    Raises
    ------
    ValueError
        For a bad ``side``, a file without a 30-bp duplex, or a complex without the loop pairs the site needs.
    """
    from scipy.spatial import cKDTree

    from dnarod import _validate as V

    V.choice("side", side, ["start", "end"])
    dup = [d for d in pdbio.read_duplexes(cap_pdb) if len(d) >= 26]
    if not dup:
        raise ValueError(f"cap_pdb {str(cap_pdb)!r} holds no CAP-DNA duplex of >= 26 bp (1CGP has 30)")
    cgp = dup[0]
    loop = [p for p in cx.pairs if p["part"] == "loop"]
    n_loop = len(loop)
    src_o, src_R, dst_o, dst_R = [], [], [], []
    for k in CAP_STEPS:  # 1CGP steps k -> pairs k and k + 1; fit every pair of the segment once
        for kk in (k, k + 1):
            if kk in [x for x, _ in src_o]:
                continue
            bp = kk - _CGP_DYAD_AFTER_BP + CAP_DYAD_AFTER_LOOP_BP  # loop bp (1-based)
            j = bp + loop_offset - 1 if side == "start" else n_loop - (bp + loop_offset - 1) - 1
            if not 0 <= j < n_loop:
                raise ValueError(f"the complex has {n_loop} loop pairs; the CAP site needs loop pair {j + 1}")
            src_o.append((kk, cgp.pairs[kk - 1].origin))
            src_R.append(cgp.pairs[kk - 1].R)
            R = loop[j]["target_R"]
            dst_o.append(loop[j]["target_A"])
            dst_R.append(R if side == "start" else R @ fr.FLIP)
    so, sR = np.array([o for _, o in src_o]), np.array(src_R)
    do, dR = np.array(dst_o), np.array(dst_R)
    Rot, t = superpose(_points(so, sR), _points(do, dR))
    dev = np.linalg.norm(so @ Rot.T + t - do, axis=1)
    recs, dropped, truncated = protein_records(cap_pdb)
    chains_in = sorted({r[0] for r in recs})
    used = {r[0] for r in cx.records}
    new = dict(zip(chains_in, _free_chains(used, len(chains_in))))
    cap = [(new[r[0]], r[1], r[2], r[3], Rot @ r[4] + t, r[5]) for r in recs]
    # clashes with the loop DNA and with everything else
    loop_ids = {key for p in loop for key in (p["strand1"], p["strand2"])}
    heavy = [r for r in cx.records if r[5] not in ("H", "D")]
    in_loop = np.array([(r[0], r[2]) in loop_ids for r in heavy])
    xyz = np.array([r[4] for r in heavy])
    cxyz = np.array([r[4] for r in cap if r[5] not in ("H", "D")])
    tree = cKDTree(cxyz)
    out: dict[str, Any] = {"chains": new, "pairs_fitted": len(so), "fit_rmsd_A": float(np.sqrt(np.mean(dev ** 2))),
                           "fit_max_A": float(dev.max()), "atoms": len(cap), "dropped": dropped,
                           "truncated": truncated, "side": side}
    for name, mask in (("loop", in_loop), ("rest", ~in_loop)):
        d, _ = tree.query(xyz[mask], k=1)
        out[f"clashes_with_{name}"] = int(np.sum(d < CAP_CLASH_A))
        out[f"min_distance_to_{name}_A"] = float(d.min())
    first_dna = next(i for i, r in enumerate(cx.records) if r[1] in ("DA", "DC", "DG", "DT"))
    records = cx.records[:first_dna] + cap + cx.records[first_dna:]
    return replace(cx, records=records, report={**cx.report, "cap": out}), out
