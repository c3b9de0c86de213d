"""CAP placement (dnarod.md.cap) on the 1CGP entry from ../shared: a loop that *is* the 1CGP DNA moved rigidly
must get CAP back exactly where that motion puts it, without clashes. No OpenMM needed."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.md.cap import place_cap
from dnarod.md.join import Complex
from dnarod.steps import rotation_matrix
from dnarod.structure import pdbio

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def cgp():
    from tests.conftest import REFERENCE

    path = REFERENCE / "structures" / "1cgp.pdb"
    if not path.is_file():
        pytest.skip("../shared/reference 1cgp.pdb is absent")
    return path


def _moved_1cgp_dna_as_loop(path, R0, t0):
    """A Complex whose loop is the 1CGP DNA moved by x -> R0 x + t0 (loop pair j = 1CGP pair j + 2, the
    lac extend join's offset), plus one far 'repressor' atom."""
    dup = pdbio.read_duplexes(path)[0]
    nts = pdbio.read_nucleotides(path)
    recs = [("Z", "ALA", 1, "CA", np.array([500.0, 0.0, 0.0]), "C")]
    for n in nts:
        recs += [(n.chain, f"D{n.base}", n.resnum, a, R0 @ x + t0, a[0]) for a, x in n.atoms.items()
                 if not a.startswith("H")]
    pairs = [{"strand1": (p.n1.chain, p.n1.resnum), "strand2": (p.n2.chain, p.n2.resnum), "base": p.n1.base,
              "target_A": R0 @ p.origin + t0, "target_R": R0 @ p.R, "part": "loop", "label": p.label}
             for p in dup.pairs[1:]]
    return Complex(recs, pairs, [], ["C", "D"])


def test_cap_recovered_under_a_rigid_motion(cgp):
    R0 = rotation_matrix(np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5]), 1.1)
    t0 = np.array([12.0, -40.0, 7.5])
    cx = _moved_1cgp_dna_as_loop(cgp, R0, t0)
    out, rep = place_cap(cx, cgp)
    assert rep["pairs_fitted"] == 23 and rep["fit_rmsd_A"] < 1e-6
    assert rep["chains"] == {"A": "I", "B": "J"} and any("CMP" in d for d in rep["dropped"])
    # every CAP atom where the motion puts it
    import gemmi

    st = pdbio.read_structure(cgp)
    tab = {r.name: gemmi.find_tabulated_residue(r.name) for ch in st[0] for r in ch}
    aa = {n for n, t in tab.items() if t is not None and t.is_amino_acid()}
    ref = {(ch.name, r.seqid.num, a.name): np.array(a.pos.tolist()) for ch in st[0] if ch.name in "AB"
           for r in ch if r.name in aa for a in r if a.altloc in ("\0", "A") and a.element.name != "H"}
    placed = [r for r in out.records if r[0] in ("I", "J")]
    assert len(placed) >= len(ref)  # + OXT
    back = {"I": "A", "J": "B"}
    err = [np.linalg.norm(r[4] - (R0 @ ref[(back[r[0]], r[2], r[3])] + t0)) for r in placed
           if (back[r[0]], r[2], r[3]) in ref]
    assert len(err) == len(ref) and max(err) < 1e-6
    # the crystal's own DNA does not clash with its protein (the rest: 1CGP pair 1, not a loop pair, and a far atom)
    assert rep["clashes_with_loop"] == 0 and rep["min_distance_to_loop_A"] > 2.2
    assert rep["clashes_with_rest"] == 0


def test_cap_bad_side_and_short_loop(cgp):
    cx = _moved_1cgp_dna_as_loop(cgp, np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="side"):
        place_cap(cx, cgp, side="middle")
    cx.pairs = cx.pairs[:10]
    with pytest.raises(ValueError, match="loop pair"):
        place_cap(cx, cgp)
