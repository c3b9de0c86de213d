"""Backbone torsions and their outliers (dnarod.md.quality): no OpenMM needed."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.md.quality import TORSIONS, backbone_torsions, dihedrals_deg, sd_from_families, torsion_outliers
from dnarod.structure.rebuild import atomic_records, ideal_bdna_frames


def test_dihedrals_match_gemmi():
    gemmi = pytest.importorskip("gemmi")
    rng = np.random.default_rng(3)
    p = rng.normal(size=(50, 4, 3))
    ours = dihedrals_deg(p)
    ref = np.array([np.degrees(gemmi.calculate_dihedral(*[gemmi.Position(*x) for x in q])) % 360 for q in p])
    assert np.allclose((ours - ref + 180) % 360 - 180, 0, atol=1e-9)


def test_known_dihedral_and_family_distance():
    # trans: 180 deg; gauche+: 60 deg (IUPAC: clockwise looking down 2->3 is positive)
    q = np.array([[[1, 0, 0], [0, 0, 0], [0, 0, 1], [-1, 0, 1]],
                  [[1, 0, 0], [0, 0, 0], [0, 0, 1], [0.5, np.sqrt(3) / 2, 1]]], float)
    assert np.allclose(dihedrals_deg(q), [180.0, 60.0])
    # alpha 298 is the BI mean (0 SD); 100 deg is 162 deg (10.8 SD) from BI and 167 deg (9.8 SD) from A
    z = sd_from_families("alpha", [298.0, 100.0, -62.0])
    assert z[0] == 0 and z[2] == pytest.approx(0.0) and z[1] == pytest.approx(167 / 17)


def test_ideal_duplex_has_every_torsion_and_no_outliers():
    R, o = ideal_bdna_frames(10)
    recs, _ = atomic_records(R, o, "GATTACAGCA")
    t = backbone_torsions(recs)
    n = {k: len(v["values_deg"]) for k, v in t.items()}
    # 2 strands x 10 nt: alpha needs the previous O3', epsilon/zeta the next P, beta the nucleotide's own P
    # (the 5'-terminal nucleotides are written without one): 9 per strand each
    assert n == {"alpha": 18, "beta": 18, "gamma": 20, "delta": 20, "epsilon": 18, "zeta": 18, "chi": 20}
    rep = torsion_outliers(recs)
    assert rep["outliers"] == 0 and rep["n"] == sum(n.values())
    assert set(rep["per_torsion"]) == set(TORSIONS)
    # turn one gamma by rotating C3'... onwards is awkward; move O5' of one nucleotide instead: alpha, beta,
    # gamma of that nucleotide change, so at least one becomes an outlier
    bad = [list(r) for r in recs]
    k = next(i for i, r in enumerate(bad) if r[0] == "A" and r[2] == 5 and r[3] == "C5'")
    c4 = next(r[4] for r in bad if r[0] == "A" and r[2] == 5 and r[3] == "C4'")
    bad[k][4] = c4 + (bad[k][4] - c4) @ np.diag([-1.0, -1.0, 1.0])  # C5' swung about C4'
    rep2 = torsion_outliers([tuple(r) for r in bad], parts={("A", 5): "loop"})
    assert rep2["outliers"] >= 1 and all(w["residue"] == "A:5" for w in rep2["worst"])
    assert rep2["by_part"]["loop"] == rep2["outliers"]
