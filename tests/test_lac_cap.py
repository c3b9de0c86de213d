"""CAP inside the lac loop (issue 7, Figure 4): profiles, continuation to full strength, steric report."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.lac import add_cap, solve_loop
from dnarod.lac.cap import (KINK_STEPS, cap_energy_split_kT, cap_profiles, cap_segment_nm, cap_shape_check,
                            intrinsic_frames, with_cap)
from dnarod.lac.figures import cap_site_clearance_nm
from dnarod.structure.analysis import cap_step_parameters


def test_cap_profile_carries_the_crystal_kink_angles():
    """The smooth bumps integrate to the 1CGP roll, tilt and twist deficit of the kink steps (independent sum)."""
    steps = cap_step_parameters()
    sol, _ = solve_loop("O", anisotropy=1.0)
    pr = with_cap(sol.problem, 1.0).model
    s = np.linspace(0.0, sol.problem.model.length_nm, 20001)
    u0 = pr.intrinsic_strains(s)
    roll = np.trapezoid(u0[1], s) if hasattr(np, "trapezoid") else np.trapz(u0[1], s)
    expect = sum(math.radians(steps[i - 1]["roll"]) for i in KINK_STEPS)
    assert roll == pytest.approx(expect, rel=1e-6)
    assert math.degrees(expect) > 55  # the two primary kinks with their neighbours (minus the dyad step's -11)
    # the segment sits at loop steps 2..23 and holds the dyad (between loop bp 13 and 14)
    a, b = cap_segment_nm()
    assert a < 13 * 0.34 < b
    # the kinks are at loop steps 8 and 18: the roll bumps peak there
    sm = cap_profiles()["s_mid"]
    peaks = sm[np.argsort(cap_profiles()["roll"])[-2:]]
    assert sorted(np.round(peaks / 0.34 + 0.5).astype(int).tolist()) == [8, 18]


@pytest.mark.parametrize("loop", ["U", "O"])
def test_cap_continuation_reaches_full_strength(loop):
    sol, rep = solve_loop(loop, cap=True)
    assert sol.problem.meta["cap_strength"] == 1.0
    assert rep["cap"] is True
    # clamps unchanged by the CAP
    plain, _ = solve_loop(loop)
    assert np.max(np.abs(sol.r_nm[-1] - plain.r_nm[-1])) < 1e-8
    split = cap_energy_split_kT(sol)
    assert split["inside_cap_kT"] + split["outside_cap_kT"] == pytest.approx(rep["energy_elastic_kT"], rel=1e-3)
    gaps = cap_site_clearance_nm(sol)
    assert set(gaps) >= {"gap_to_hand_EF_nm", "gap_to_hand_GH_nm", "gap_cap_to_loop_nm"}
    # measured (docs/lac.md): the U + CAP loop passes through itself (d_min 0.96 nm < the 2-nm duplex), O + CAP
    # does not (4.39 nm); the flag must follow the distance
    d = rep["min_self_distance_nm"]
    assert rep["details"]["self_overlap"] is (d < 2.0)
    assert rep["details"]["self_overlap"] is (loop == "U")


def test_cap_bad_input():
    sol, _ = solve_loop("U", anisotropy=1.0)
    with pytest.raises(ValueError, match="strength"):
        with_cap(sol.problem, 1.5)
    with pytest.raises(ValueError, match="side"):
        cap_profiles(side="middle")
    with pytest.raises(ValueError, match="stiffening"):
        add_cap(sol, stiffening=-1.0)


@pytest.mark.parametrize("side", ["start", "end"])
def test_cap_mimic_bends_like_the_1cgp_dna(side):
    """Sign check in the rod's frame: the stress-free shape integrated from the mimic's intrinsic strains bends
    like the base-pair frames fitted to the 1CGP atoms (independent of the step-parameter analysis the profiles
    come from), towards the minor groove at the dyad, by nearly the crystal's angle."""
    r = cap_shape_check(side=side)
    assert r["bend_crystal_all_deg"] == pytest.approx(93.1, abs=0.1)  # cap_1cgp_steps.txt: 93.1 deg, bp 1 -> 30
    assert abs(r["direction_difference_deg"]) < 5.0
    assert abs(abs(r["direction_crystal_deg"]) - 180.0) < 20.0  # minor groove at the dyad faces the bend centre
    assert r["bend_rod_deg"] == pytest.approx(r["bend_crystal_deg"], rel=0.1)
    for a, b in zip(r["kink_bends_rod_deg"], r["kink_bends_crystal_deg"]):
        assert a == pytest.approx(b, abs=8.0)
    # every step's crystal geometry: closer still (shift and slide are not modelled by the rod)
    full = cap_shape_check(side=side, kinks_only=False)
    assert full["bend_rod_deg"] == pytest.approx(full["bend_crystal_deg"], rel=0.05)
    assert full["max_frame_angle_deg"] < 10.0 and abs(full["direction_difference_deg"]) < 3.0


def test_cap_shape_check_detects_a_wrong_sign():
    """Control: with roll and tilt negated (the wrong sign convention) the bend points the opposite way."""
    steps = [{**s, "roll": -s["roll"], "tilt": -s["tilt"]} for s in cap_step_parameters()]
    r = cap_shape_check(steps=steps)
    assert abs(r["direction_difference_deg"]) > 150.0


def test_intrinsic_frames_of_a_uniform_helix():
    """Constant strains: the exact solution is a rotation about the fixed body axis u (exp of s hat(u))."""
    from dnarod.lac import lac_model
    from dnarod.structure.frames import rotation_matrix

    m = lac_model(76).replace(kappa1_0=0.3, kappa2_0=-0.2)
    u = np.array([0.3, -0.2, float(m.omega_0)])
    s = np.array([0.0, 1.0, 2.5])
    R, _ = intrinsic_frames(m, s, substeps=32)
    for k in (1, 2):
        exact = rotation_matrix(u / np.linalg.norm(u), np.linalg.norm(u) * s[k])
        np.testing.assert_allclose(R[k], exact, atol=1e-9)
    with pytest.raises(ValueError, match="s_nm"):
        intrinsic_frames(m, [1.0, 0.5])
