"""Base-pair frames and 3DNA step parameters: round trips, known rotations, 1CGP and the lac operator end frames."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from dnarod.structure import analysis, pdbio, rebuild
from dnarod import io, steps
from dnarod.structure import frames as fr


def _random_params(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.normal(0, 0.5, n), rng.normal(0, 0.8, n), 3.3 + rng.normal(0, 0.2, n),
                            rng.normal(0, 5, n), rng.normal(0, 8, n), 34 + rng.normal(0, 5, n)])


def _rx(a: float) -> np.ndarray:
    return fr.rotation_matrix(np.array([1.0, 0, 0]), math.radians(a))


def _ry(a: float) -> np.ndarray:
    return fr.rotation_matrix(np.array([0, 1.0, 0]), math.radians(a))


def _rz(a: float) -> np.ndarray:
    return fr.rotation_matrix(np.array([0, 0, 1.0]), math.radians(a))


def test_array_round_trip_is_exact():
    P = _random_params(40)
    R, o = steps.frames_from_step_parameters(P, R0=_rx(20) @ _rz(70), o0=np.array([1.0, -2.0, 3.0]))
    back, Rm, om = fr.step_parameters(R, o)
    assert np.abs(back - P).max() < 1e-9
    # mid-step frames are proper rotations and their origins halfway between the pairs
    assert np.allclose(np.einsum("nij,nik->njk", Rm, Rm), np.eye(3), atol=1e-12)
    assert np.allclose(om, 0.5 * (o[1:] + o[:-1]))


@pytest.mark.parametrize("params, expected", [
    ([0, 0, 0, 0, 12.0, 0], _ry(12.0)),      # roll = rotation about y
    ([0, 0, 0, 9.0, 0, 0], _rx(9.0)),        # tilt = rotation about x
    ([0, 0, 0, 0, 0, 36.0], _rz(36.0)),      # twist = rotation about z
    ([0, 0, 0, 0, 10.0, 30.0], _rz(15.0) @ _ry(10.0) @ _rz(15.0)),  # CEHS: roll in the mid-step frame
])
def test_step_rotation_matches_definitions(params, expected):
    T, _, _ = steps.step_transform(np.array(params, float))
    assert np.allclose(T, expected, atol=1e-12)


def test_translations_are_in_the_mid_step_frame():
    # pure twist: the mid-step frame is turned by twist/2, so (shift, slide) rotate by that angle in frame i
    T, Tm, d = steps.step_transform(np.array([1.0, 0, 3.4, 0, 0, 40.0]))
    assert np.allclose(d, [math.cos(math.radians(20)), math.sin(math.radians(20)), 3.4])


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = fr.quaternion_to_rotation(q)
        q2 = fr.rotation_to_quaternion(R)
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-10
        # axis-angle of the quaternion agrees with the rotation vector
        v = steps.rotation_vector(R)
        assert np.allclose(fr.rotation_matrix(v, np.linalg.norm(v)), R, atol=1e-9)


def test_ideal_bdna_pdb_round_trip(tmp_path):
    """Build all-atom DNA from known step parameters, write PDB, re-read, fit frames: parameters recovered."""
    seq = "GATTACACGTGCAATCGGCT"
    P = _random_params(len(seq) - 1, seed=7) * np.array([1, 1, 1, 0.5, 0.5, 1])
    R, o = steps.frames_from_step_parameters(P)
    records, _ = rebuild.atomic_records(R, o, seq)
    path = io.write_pdb(tmp_path / "ideal.pdb", io.pdb_atom_lines(records))
    dup = pdbio.read_duplexes(path)
    assert len(dup) == 1 and dup[0].sequence == seq
    back, _, _ = fr.step_parameters(dup[0].R, dup[0].origins)
    dev = np.abs(back - P).max(axis=0)
    # limited only by the 0.001 A precision of PDB coordinates
    assert dev[:3].max() < 0.005 and dev[3:].max() < 0.02, dev


@pytest.mark.shared
def test_1cgp_reproduces_reference_steps(reference_dir):
    ref = []
    for line in (reference_dir / "cap_1cgp_steps.txt").read_text().splitlines():
        parts = line.split()
        if "/" in line and len(parts) == 8:
            ref.append([float(x) for x in parts[-6:]])
    ref = np.array(ref)
    dup = pdbio.read_duplexes(reference_dir / "structures" / "1cgp.pdb")
    assert len(dup) == 1 and len(dup[0]) == 30
    rows = analysis.duplex_steps(dup[0])
    got = np.array([[s[k] for k in fr.STEP_PARAMETER_NAMES] for s in rows])
    dev = np.abs(got - ref).max(axis=0)
    assert dev[:3].max() <= 0.01 and dev[3:].max() <= 0.1, dev
    # the two CAP kinks: roll 39.3 and 29.1 deg at steps 10 and 20
    assert abs(rows[9]["roll"] - 39.27) < 0.01 and abs(rows[19]["roll"] - 29.10) < 0.01
    assert abs(analysis.bend_angle_deg(dup[0]) - 93.1) < 0.05
    assert abs(analysis.bend_angle_deg(dup[0], 0, 15) - 65.3) < 0.05
    assert abs(analysis.bend_angle_deg(dup[0], 15, -1) - 36.2) < 0.05


@pytest.mark.shared
def test_packaged_1cgp_extract_matches_the_full_entry(reference_dir):
    full = analysis.duplex_steps(pdbio.read_duplexes(reference_dir / "structures" / "1cgp.pdb")[0])
    packaged = analysis.cap_step_parameters()
    assert [s["step"] for s in full] == [s["step"] for s in packaged]
    for a, b in zip(full, packaged):
        assert all(abs(a[k] - b[k]) < 1e-9 for k in fr.STEP_PARAMETER_NAMES)


def _frame(d: dict, suffix: str) -> np.ndarray:
    return np.column_stack([d[f"d1{suffix}"], d[f"d2{suffix}"], d[f"d3{suffix}"]])


@pytest.mark.shared
def test_lac_loop_end_frames(reference_dir):
    ref = json.loads((reference_dir / "lac_loop_end_frames.json").read_text())
    rep = analysis.ends_report(reference_dir / "structures" / "lacR_tetramer_model_LacA.pdb")
    assert len(rep["duplexes"]) == 2 and all(d["n_bp"] == 14 for d in rep["duplexes"])
    assert len(rep["cases"]) == len(ref["cases"]) == 4
    for got, exp in zip(rep["cases"], ref["cases"]):
        assert (got["start_bp"], got["end_bp"]) == (exp["start_bp"], exp["end_bp"])
        for r, sfx in (("r0", "_0"), ("rL", "_L")):
            assert np.linalg.norm(np.subtract(got[r], exp[r])) < 0.05
            assert fr.rotation_angle_deg(_frame(got, sfx), _frame(exp, sfx)) < 0.1
        for q in ("q0", "qL"):  # q and -q are the same rotation
            assert min(np.abs(np.subtract(got[q], exp[q])).max(), np.abs(np.add(got[q], exp[q])).max()) < 1e-3
        assert abs(got["end_to_end_distance"] - exp["end_to_end_distance"]) < 0.01
        assert abs(got["angle_d3_0_d3_L_deg"] - exp["angle_d3_0_d3_L_deg"]) < 0.1
        assert abs(got["relative_rotation_angle_deg"] - exp["relative_rotation_angle_deg"]) < 0.1


def test_missing_file_and_no_duplex(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        pdbio.read_duplexes(tmp_path / "nothere.pdb")
    # a single strand: nucleotides but no Watson-Crick pair
    R, o = rebuild.ideal_bdna_frames(8)
    records, _ = rebuild.atomic_records(R, o, "ACGTACGT")
    single = [r for r in records if r[0] == "A"]
    path = io.write_pdb(tmp_path / "single.pdb", io.pdb_atom_lines(single))
    with pytest.raises(ValueError, match="no DNA duplex"):
        pdbio.read_duplexes(path)
    bad = tmp_path / "garbage.pdb"
    bad.write_text("this is not a structure\n")
    with pytest.raises(ValueError):
        pdbio.read_duplexes(bad)


def test_two_duplexes_are_separated(tmp_path):
    """Two ideal duplexes far apart are two duplexes; strand I is the chain that comes first in the file."""
    R, o = rebuild.ideal_bdna_frames(6)
    r1, _ = rebuild.atomic_records(R, o, "ACGGTA", chains=("A", "B"))
    r2, _ = rebuild.atomic_records(R, o + np.array([40.0, 0, 0]), "TTGCAA", chains=("C", "D"))
    path = io.write_pdb(tmp_path / "two.pdb", io.pdb_atom_lines(r1 + r2))
    dup = pdbio.read_duplexes(path)
    assert [d.sequence for d in dup] == ["ACGGTA", "TTGCAA"]
    assert dup[0].pairs[0].label == "A1A:B6T"
    ends = analysis.end_frames(dup[0])
    # d3 points out of the duplex at both ends
    assert np.dot(ends["first"]["d3"], np.subtract(dup[0].origins[1], ends["first"]["r"])) < 0
    assert np.dot(ends["last"]["d3"], np.subtract(ends["last"]["r"], dup[0].origins[-2])) > 0


def test_cli_frames_and_ends(tmp_path):
    from dnarod.cli import app

    R, o = rebuild.ideal_bdna_frames(10, twist_deg=34.0, rise_A=3.3)
    r1, _ = rebuild.atomic_records(R, o, "ACGTTGCAAC")
    path = io.write_pdb(tmp_path / "dna.pdb", io.pdb_atom_lines(r1))
    runner = CliRunner()
    res = runner.invoke(app, ["structure", "frames", str(path), "--json", str(tmp_path / "f.json"),
                              "--out", str(tmp_path / "tables")])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "f.json").read_text())
    assert len(data["steps"]) == 9
    s0 = data["steps"][0]
    assert set(fr.STEP_PARAMETER_NAMES) <= set(s0) and "step" in s0 and "mid_frame" in s0
    assert abs(s0["twist"] - 34.0) < 0.02 and abs(s0["rise"] - 3.3) < 0.005
    assert (tmp_path / "tables" / "steps_0.csv").is_file() and (tmp_path / "tables" / "frames_0.csv").is_file()
    res = runner.invoke(app, ["structure", "ends", str(path), "--json", str(tmp_path / "e.json")])
    assert res.exit_code == 0, res.output
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["duplexes"][0]["ends"]["first"]["bp"] == "A1A:B10T"
    res = runner.invoke(app, ["structure", "frames", str(tmp_path / "missing.pdb")])
    assert res.exit_code == 2 and "does not" in res.output and "exist" in res.output


def test_mmcif_gives_the_same_frames(tmp_path):
    import gemmi

    seq = "CGCGAATTCGCG"
    R, o = steps.frames_from_step_parameters(_random_params(len(seq) - 1, seed=11) * np.array([1, 1, 1, 0.5, 0.5, 1]))
    records, _ = rebuild.atomic_records(R, o, seq)
    pdb = io.write_pdb(tmp_path / "x.pdb", io.pdb_atom_lines(records))
    st = gemmi.read_structure(str(pdb))
    st.setup_entities()
    st.make_mmcif_document().write_file(str(tmp_path / "x.cif"))
    a = pdbio.read_duplexes(pdb)[0]
    b = pdbio.read_duplexes(tmp_path / "x.cif")[0]
    assert a.sequence == b.sequence == seq
    assert np.allclose(a.R, b.R) and np.allclose(a.origins, b.origins)
