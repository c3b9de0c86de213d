"""Geometry checks of all-atom DNA for MD: backbone torsions against crystal-structure conformer families.

Reference ranges (docs/md.md)
-----------------------------
Schneider, Neidle & Berman 1997 (Biopolymers 42:113; as tabulated in International Tables for Crystallography
Vol. F (2006), Table 23.3.2.1): mean (SD) of the backbone torsions of right-handed duplex DNA in crystal
structures, degrees in [0, 360):

=======  ========  ========  ========  ========  ========  ========  ========
family   alpha     beta      gamma     delta     epsilon   zeta      chi
=======  ========  ========  ========  ========  ========  ========  ========
A        293 (17)  174 (14)  56 (14)   81 (7)    203 (12)  289 (12)  199 (8)
B (BI)   298 (15)  176 (9)   48 (11)   128 (13)  184 (11)  265 (10)  249 (16)
BII      (BI)      146 (8)   (BI)      144 (7)   246 (15)  174 (14)  271 (8)
=======  ========  ========  ========  ========  ========  ========  ========

(BII leaves alpha and gamma at their BI values.) A torsion is an **outlier** when it is more than
:data:`OUTLIER_SD` standard deviations (circular distance) from the mean of every family. Z-DNA is left out:
a rod-built loop is right-handed. Definitions (IUPAC): alpha O3'(i-1)-P-O5'-C5', beta P-O5'-C5'-C4', gamma
O5'-C5'-C4'-C3', delta C5'-C4'-C3'-O3', epsilon C4'-C3'-O3'-P(i+1), zeta C3'-O3'-P(i+1)-O5'(i+1), chi
O4'-C1'-N9-C4 (purines) or O4'-C1'-N1-C2 (pyrimidines); consecutive residue numbers of one chain are linked.

No OpenMM here: plain geometry on the ``(chain, resname, resnum, atom, xyz, element)`` records of
:mod:`dnarod.md.join`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["TORSION_FAMILIES", "OUTLIER_SD", "TORSIONS", "backbone_torsions", "torsion_outliers", "dihedrals_deg",
           "sd_from_families"]

TORSIONS = ("alpha", "beta", "gamma", "delta", "epsilon", "zeta", "chi")
TORSION_FAMILIES: dict[str, dict[str, tuple[float, float]]] = {
    "A": {"alpha": (293, 17), "beta": (174, 14), "gamma": (56, 14), "delta": (81, 7), "epsilon": (203, 12),
          "zeta": (289, 12), "chi": (199, 8)},
    "BI": {"alpha": (298, 15), "beta": (176, 9), "gamma": (48, 11), "delta": (128, 13), "epsilon": (184, 11),
           "zeta": (265, 10), "chi": (249, 16)},
    "BII": {"alpha": (298, 15), "beta": (146, 8), "gamma": (48, 11), "delta": (144, 7), "epsilon": (246, 15),
            "zeta": (174, 14), "chi": (271, 8)},
}
"""Mean and SD (degrees) per conformer family: Schneider, Neidle & Berman 1997 (see the module notes)."""
OUTLIER_SD = 3.0
"""A torsion more than this many SD from every family mean is an outlier."""

_DNA = {"DA", "DC", "DG", "DT"}
_PURINE = {"DA", "DG"}


def dihedrals_deg(p: np.ndarray) -> np.ndarray:
    """Dihedral angles (degrees, [0, 360)) of ``(n, 4, 3)`` point quadruples (IUPAC sign convention)."""
    b0, b1, b2 = p[:, 0] - p[:, 1], p[:, 2] - p[:, 1], p[:, 3] - p[:, 2]
    b1n = b1 / np.linalg.norm(b1, axis=1)[:, None]
    v = b0 - np.sum(b0 * b1n, axis=1)[:, None] * b1n
    w = b2 - np.sum(b2 * b1n, axis=1)[:, None] * b1n
    x = np.sum(v * w, axis=1)
    y = np.sum(np.cross(b1n, v) * w, axis=1)
    return np.degrees(np.arctan2(y, x)) % 360.0


def backbone_torsions(records: list[tuple]) -> dict[str, dict[str, Any]]:
    """Backbone and glycosidic torsions of every DNA nucleotide.

    Returns
    -------
    dict
        Per torsion name: ``values_deg`` (array) and ``residues`` (list of "chain:resnum" labels).
    """
    res: dict[tuple[str, int], dict[str, np.ndarray]] = {}
    names: dict[tuple[str, int], str] = {}
    for ch, rn, num, atom, xyz, _ in records:
        if rn in _DNA:
            res.setdefault((ch, num), {})[atom] = np.asarray(xyz, float)
            names[(ch, num)] = rn
    quads: dict[str, list[np.ndarray]] = {t: [] for t in TORSIONS}
    labels: dict[str, list[str]] = {t: [] for t in TORSIONS}

    def add(t: str, key: tuple[str, int], pts: list[np.ndarray | None]) -> None:
        if all(x is not None for x in pts):
            quads[t].append(np.array(pts))
            labels[t].append(f"{key[0]}:{key[1]}")

    for key, a in res.items():
        prev, nxt = res.get((key[0], key[1] - 1), {}), res.get((key[0], key[1] + 1), {})
        g = a.get
        add("alpha", key, [prev.get("O3'"), g("P"), g("O5'"), g("C5'")])
        add("beta", key, [g("P"), g("O5'"), g("C5'"), g("C4'")])
        add("gamma", key, [g("O5'"), g("C5'"), g("C4'"), g("C3'")])
        add("delta", key, [g("C5'"), g("C4'"), g("C3'"), g("O3'")])
        add("epsilon", key, [g("C4'"), g("C3'"), g("O3'"), nxt.get("P")])
        add("zeta", key, [g("C3'"), g("O3'"), nxt.get("P"), nxt.get("O5'")])
        if names[key] in _PURINE:
            add("chi", key, [g("O4'"), g("C1'"), g("N9"), g("C4")])
        else:
            add("chi", key, [g("O4'"), g("C1'"), g("N1"), g("C2")])
    return {t: {"values_deg": dihedrals_deg(np.array(quads[t])) if quads[t] else np.zeros(0),
                "residues": labels[t]} for t in TORSIONS}


def sd_from_families(torsion: str, values_deg: Any) -> np.ndarray:
    """Circular distance (in SD) of each value of ``torsion`` from the nearest family mean."""
    v = np.asarray(values_deg, float)
    z = np.full(v.shape, np.inf)
    for fam in TORSION_FAMILIES.values():
        mean, sd = fam[torsion]
        z = np.minimum(z, np.abs((v - mean + 180.0) % 360.0 - 180.0) / sd)
    return z


def torsion_outliers(records: list[tuple], n_sd: float = OUTLIER_SD,
                     parts: dict[tuple[str, int], str] | None = None) -> dict[str, Any]:
    """Count backbone torsions outside every conformer family (``n_sd`` SD about the family means).

    ``parts`` maps (chain, resnum) to a class name (e.g. ``loop`` / ``bound``); the counts are then also
    given ``by_part`` (a torsion belongs to the residue it is listed under, see the module notes).

    Returns
    -------
    dict
        ``n`` (torsions checked), ``outliers`` (total), ``per_torsion`` (counts), ``worst`` (up to 10
        ``{"residue", "torsion", "value_deg", "sd_from_nearest"}``), ``n_sd``, ``reference``.
    """
    tors = backbone_torsions(records)
    per: dict[str, int] = {}
    by_part: dict[str, int] = {}
    worst: list[dict[str, Any]] = []
    n = 0
    for t, d in tors.items():
        v = d["values_deg"]
        n += len(v)
        z = sd_from_families(t, v)
        bad = np.nonzero(z > n_sd)[0]
        per[t] = int(len(bad))
        for i in bad:
            ch, num = d["residues"][i].split(":")
            k = (parts or {}).get((ch, int(num)), "other")
            by_part[k] = by_part.get(k, 0) + 1
        worst.extend({"residue": d["residues"][i], "torsion": t, "value_deg": float(v[i]),
                      "sd_from_nearest": float(z[i])} for i in bad)
    worst.sort(key=lambda w: -w["sd_from_nearest"])
    return {"n": n, "outliers": int(sum(per.values())), "per_torsion": per, "by_part": by_part,
            "worst": worst[:10], "n_sd": n_sd,
            "reference": "Schneider, Neidle & Berman 1997 (A, BI, BII families)"}
