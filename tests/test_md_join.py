"""Joining the all-atom lac loop to the LacA operators as continuous strands (dnarod.md.join). No OpenMM.

Reads the GPL LacA model from ../shared/reference (skipped when absent; never shipped)."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.io import pdb_atom_lines, write_pdb
from dnarod.md.join import LAC_JOINED_SEQUENCE, clamped_complex, join_loop, pair_origins
from dnarod.md.loads import distribute_load, resultants
from dnarod.sequence import COMPLEMENT
from dnarod.structure import pdbio

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def laca():
    from tests.conftest import REFERENCE

    path = REFERENCE / "structures" / "lacR_tetramer_model_LacA.pdb"
    if not path.is_file():
        pytest.skip("../shared/reference/structures/lacR_tetramer_model_LacA.pdb is absent (GPL model, not shipped)")
    return path


@pytest.fixture(scope="module")
def u_loop():
    from dnarod.lac import solve_loop

    return solve_loop("U")[0]


@pytest.fixture(scope="module")
def joined(laca, u_loop):
    return join_loop(laca, u_loop)


def test_loop_joins_both_operators_as_two_continuous_strands(joined, tmp_path):
    cx = joined
    rep = cx.report
    assert rep["extension_steps"] == pytest.approx([1.5, 1.5], abs=1e-3)  # the 'extend' convention
    assert rep["n_steps_between_terminal_pairs"] == 79 and rep["n_loop_bp"] == 78
    assert rep["sequence"] == LAC_JOINED_SEQUENCE
    for m in rep["end_mismatch"]:  # the rod's ends continue the model's terminal pairs
        assert m["distance_A"] < 0.01 and m["angle_deg"] < 0.01
    assert cx.dna_chains == ["E", "H"]
    assert rep["truncated"] and all("->" in t for t in rep["truncated"])
    seqs = {}
    for ch in cx.dna_chains:
        res = sorted({(r[2], r[1]) for r in cx.records if r[0] == ch})
        assert [k for k, _ in res] == list(range(1, 107))  # 14 + 78 + 14, renumbered 1..106
        seqs[ch] = "".join(n[1] for _, n in res)
        names = {r[2]: set() for r in cx.records if r[0] == ch}
        for r in cx.records:
            if r[0] == ch:
                names[r[2]].add(r[3])
        assert all("P" in names[k] for k in range(2, 107)) and "P" not in names[1]
        assert all("O3'" in names[k] and "H" not in "".join(names[k])[:1] for k in names)
    # strand I carries the loop sequence between the operator strands; strand II is its complement
    assert seqs["E"][14:92] == LAC_JOINED_SEQUENCE
    assert seqs["H"] == "".join(COMPLEMENT[b] for b in reversed(seqs["E"]))
    o3p = rep["o3p"]
    assert o3p["loop"]["n"] == 2 * 77 and o3p["junction"]["n"] == 4 and o3p["bound"]["n"] == 4 * 13
    assert 1.2 < o3p["loop"]["min"] < 1.35 and 2.0 < o3p["loop"]["max"] < 2.15  # rigid templates (issue: 1.27-2.10)
    assert max(o3p["junction_distances"]) < 2.2  # phosphates placed at bond length where the gap allows
    assert 1.59 < o3p["bound"]["min"] and o3p["bound"]["max"] < 1.62
    # independent check of continuity: dnarod's duplex finder (backbone links O3'-P < 2.5 A) sees one
    # 106-bp duplex in the DNA written out, and its fitted pair origins sit on the rod
    path = tmp_path / "dna.pdb"
    write_pdb(path, pdb_atom_lines([r for r in cx.records if r[0] in cx.dna_chains]))
    dup = pdbio.read_duplexes(path)
    assert len(dup) == 1 and len(dup[0]) == 106
    loop = [p for p in cx.pairs if p["part"] == "loop"]
    dev = np.linalg.norm(pair_origins(cx.records, loop) - np.array([p["target_A"] for p in loop]), axis=1)
    assert dev.max() < 0.01


def test_clamped_complex_carries_the_rod_loads(laca, u_loop):
    cx = clamped_complex(laca, u_loop)
    assert {p["part"] for p in cx.pairs} == {"bound_start", "bound_end"} and len(cx.pairs) == 28
    F, T = u_loop.end_forces_pN(), u_loop.end_torques_pN_nm()
    assert np.linalg.norm(F[0]) > 1.0  # a loaded loop (pN)
    for k, c in enumerate(cx.clamps):
        p = cx.pairs[c["pair"]]
        x = np.array([r[4] for r in cx.records if (r[0], r[2]) in (p["strand1"], p["strand2"])]) * 0.1
        load = distribute_load(x, c["force_pN"], c["torque_pN_nm"], c["point_nm"])
        Fs, Ts = resultants(x, load.forces_pN, c["point_nm"])
        assert np.linalg.norm(Fs - F[k]) <= 1e-6 * np.linalg.norm(F[k])
        assert np.linalg.norm(Ts - T[k]) <= 1e-6 * np.linalg.norm(T[k])
        # the clamp point lies 1.5 rises beyond the terminal pair, on its axis
        assert np.linalg.norm(c["point_nm"] - p["target_A"] * 0.1) == pytest.approx(1.5 * 0.34, abs=1e-3)


def test_rod_not_on_a_duplex_axis_is_refused(laca, u_loop):
    class Shifted:
        s_nm, frames = u_loop.s_nm, u_loop.frames
        r_nm = u_loop.r_nm + np.array([0.5, 0.0, 0.0])

    with pytest.raises(ValueError, match="not on the axis of a bound duplex"):
        join_loop(laca, Shifted())
