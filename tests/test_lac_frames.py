"""The lac loop's ends (dnarod.lac.frames, dnarod.lac.ends): the embedded LacA end frames are rotations, their
derived numbers follow from them, the clamps are exact rotations close to them, the "extend" convention is an
ideal B-DNA continuation, and (with ../shared) the frames equal the reference JSON and are reproduced from the
model file by ``dnarod structure ends``; the coarse protein geometry is the model's."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dnarod.geometry import quat_to_matrix
from dnarod.lac import END_FRAME_CASES, MODEL_END_STEPS, PAPER_LOOP_BP, lac_ends
from dnarod.lac.ends import STEP_TWIST_RAD
from dnarod.lac.frames import (OPERATOR_CENTROIDS_A, PROTEIN_CHAIN_CENTROIDS_A, PROTEIN_CHAIN_RG_A,
                               TETRAMER_CENTROID_A)

ENDS = (("r0", "_0", "q0"), ("rL", "_L", "qL"))
# the embedded frames carry 4 decimals: each matrix entry is off by up to 5e-5
ROUNDING = 5e-5


def _frame(case: dict, sfx: str) -> np.ndarray:
    return np.column_stack([case[f"d1{sfx}"], case[f"d2{sfx}"], case[f"d3{sfx}"]]).astype(float)


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Rotation angle (deg) of M = Ra^T Rb: atan2 of its antisymmetric part's size and (trace - 1) / 2 (the
    arccosine of the trace alone loses small angles of slightly non-orthogonal, rounded frames)."""
    M = Ra.T @ Rb
    sin = 0.5 * math.sqrt((M[2, 1] - M[1, 2]) ** 2 + (M[0, 2] - M[2, 0]) ** 2 + (M[1, 0] - M[0, 1]) ** 2)
    return math.degrees(math.atan2(sin, 0.5 * (np.trace(M) - 1.0)))


def _rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _same_rotation(q: np.ndarray, p: np.ndarray) -> float:
    return float(min(np.max(np.abs(q - p)), np.max(np.abs(q + p))))


@pytest.mark.parametrize("k", range(len(END_FRAME_CASES)))
def test_embedded_frames_are_right_handed_rotations_matching_their_quaternions(k):
    c = END_FRAME_CASES[k]
    for _, sfx, qk in ENDS:
        R = _frame(c, sfx)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=6 * ROUNDING)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=6 * ROUNDING)  # right-handed: d1 x d2 = d3
        np.testing.assert_allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2], atol=6 * ROUNDING)
        q = np.asarray(c[qk], float)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=4 * ROUNDING)
        np.testing.assert_allclose(quat_to_matrix(q / np.linalg.norm(q)), R, atol=8 * ROUNDING)


@pytest.mark.parametrize("k", range(len(END_FRAME_CASES)))
def test_embedded_derived_numbers_follow_from_the_frames(k):
    """Distance (2 decimals) and angles (1 decimal) recomputed from the embedded positions and frames."""
    c = END_FRAME_CASES[k]
    R0, RL = _frame(c, "_0"), _frame(c, "_L")
    assert np.linalg.norm(np.subtract(c["rL"], c["r0"])) == pytest.approx(c["end_to_end_distance"], abs=0.006)
    ang = math.degrees(math.acos(float(np.dot(R0[:, 2], RL[:, 2]))))
    assert ang == pytest.approx(c["angle_d3_0_d3_L_deg"], abs=0.06)
    assert _angle_deg(R0, RL) == pytest.approx(c["relative_rotation_angle_deg"], abs=0.06)


def test_the_loop_joins_operator_1_to_operator_2():
    """Every case starts at a terminal pair of operator 1 (chains E/F) and ends at one of operator 2 (G/H); the
    four cases are the four combinations of terminal pairs."""
    pairs = {(c["start_bp"], c["end_bp"]) for c in END_FRAME_CASES}
    assert len(pairs) == 4
    for s, e in pairs:
        assert s.startswith("E") and ":F" in s and e.startswith("G") and ":H" in e


@pytest.mark.parametrize("k", range(len(END_FRAME_CASES)))
def test_clamps_are_exact_rotations_close_to_the_embedded_frames(k):
    c = END_FRAME_CASES[k]
    e = lac_ends(k, "ends")
    for end, (rk, sfx, qk) in zip((e.start, e.end), ENDS):
        assert np.linalg.norm(end.q) == pytest.approx(1.0, abs=1e-14)
        R = quat_to_matrix(end.q)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-13)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
        # the clamp is the nearest rotation to the rounded frame: within its rounding
        assert _angle_deg(R, _frame(c, sfx)) < 0.02
        assert _same_rotation(end.q, np.asarray(c[qk])) < 2e-4
        np.testing.assert_allclose(end.r_nm, np.asarray(c[rk]) / 10.0, rtol=0, atol=1e-15)  # Angstrom -> nm
    assert (e.start_bp, e.end_bp, e.case, e.convention, e.extension_steps) == (c["start_bp"], c["end_bp"], k, "ends", 0.0)


@pytest.mark.parametrize("k", range(len(END_FRAME_CASES)))
def test_extend_convention_is_an_ideal_bdna_continuation(k):
    """``extend``: each clamp moves (79 - 76) / 2 = 1.5 rises into the loop along its d3 and turns by 1.5 ideal
    step twists about it (start: forwards, end: backwards), as straight B-DNA continuing the bound segment."""
    x, e = lac_ends(k, "extend"), lac_ends(k, "ends")
    n = 0.5 * (MODEL_END_STEPS - PAPER_LOOP_BP)
    assert x.extension_steps == n == 1.5
    assert STEP_TWIST_RAD == pytest.approx(2 * math.pi / 10.5, rel=1e-15)
    for a, b, sign in ((e.start, x.start, 1.0), (e.end, x.end, -1.0)):
        Ra, Rb = quat_to_matrix(a.q), quat_to_matrix(b.q)
        np.testing.assert_allclose(b.r_nm - a.r_nm, sign * n * 0.34 * Ra[:, 2], atol=1e-13)
        np.testing.assert_allclose(Ra.T @ Rb, _rz(sign * n * STEP_TWIST_RAD), atol=1e-12)
    # the extension for another reference length is (79 - reference) / 2 steps at each end
    assert lac_ends(k, "extend", reference_bp=79).extension_steps == 0.0
    assert lac_ends(k, "extend", reference_bp=71).extension_steps == 4.0


@pytest.mark.shared
def test_embedded_frames_equal_reference_json(reference_dir):
    ref = json.loads((reference_dir / "lac_loop_end_frames.json").read_text())["cases"]
    assert len(ref) == len(END_FRAME_CASES)
    for a, b in zip(ref, END_FRAME_CASES):
        assert a["start_bp"] == b["start_bp"] and a["end_bp"] == b["end_bp"]
        for k in ("r0", "d1_0", "d2_0", "d3_0", "q0", "rL", "d1_L", "d2_L", "d3_L", "qL", "end_to_end_distance",
                  "angle_d3_0_d3_L_deg", "relative_rotation_angle_deg"):
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


@pytest.mark.shared
def test_structure_ends_command_reproduces_the_embedded_frames(reference_dir, tmp_path):
    """``dnarod structure ends`` on the LacA model gives the embedded numbers to their rounding (positions 3
    decimals, frames and quaternions 4, the derived numbers 2 and 1)."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    js = tmp_path / "ends.json"
    pdb = reference_dir / "structures" / "lacR_tetramer_model_LacA.pdb"
    res = CliRunner().invoke(app, ["structure", "ends", str(pdb), "--json", str(js)])
    assert res.exit_code == 0, res.output
    cases = json.loads(js.read_text())["cases"]
    assert len(cases) == len(END_FRAME_CASES)
    for got, exp in zip(cases, END_FRAME_CASES):
        assert (got["start_bp"], got["end_bp"]) == (exp["start_bp"], exp["end_bp"])
        for rk, sfx, qk in ENDS:
            np.testing.assert_allclose(got[rk], exp[rk], rtol=0, atol=5e-4 + 1e-9)
            np.testing.assert_allclose(_frame(got, sfx), _frame(exp, sfx), rtol=0, atol=ROUNDING + 1e-9)
            assert _same_rotation(np.asarray(got[qk]), np.asarray(exp[qk])) <= ROUNDING + 1e-9
        assert got["end_to_end_distance"] == pytest.approx(exp["end_to_end_distance"], abs=0.005 + 1e-9)
        assert got["angle_d3_0_d3_L_deg"] == pytest.approx(exp["angle_d3_0_d3_L_deg"], abs=0.05 + 1e-9)
        assert got["relative_rotation_angle_deg"] == pytest.approx(exp["relative_rotation_angle_deg"], abs=0.05 + 1e-9)


@pytest.mark.shared
def test_coarse_protein_geometry_is_that_of_the_model(reference_dir):
    """Chain and tetramer centroids, radii of gyration and operator-duplex centroids (Angstrom, given to about
    0.1 A) recomputed from the model's heavy atoms (the model has no hydrogens)."""
    from dnarod.lac.sterics import structure_atoms

    pdb = reference_dir / "structures" / "lacR_tetramer_model_LacA.pdb"
    for ch, cen in PROTEIN_CHAIN_CENTROIDS_A.items():
        x = structure_atoms(pdb, [ch])
        np.testing.assert_allclose(x.mean(axis=0), cen, atol=0.06)
        rg = math.sqrt(float(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))
        assert rg == pytest.approx(PROTEIN_CHAIN_RG_A[ch], abs=0.06)
    np.testing.assert_allclose(structure_atoms(pdb, list("ABCD")).mean(axis=0), TETRAMER_CENTROID_A, atol=0.06)
    for op, cen in OPERATOR_CENTROIDS_A.items():
        np.testing.assert_allclose(structure_atoms(pdb, list(op)).mean(axis=0), cen, atol=0.06)
