"""CAP inside the lac loop (issue 7, Figure 4): profiles, continuation to full strength, steric report."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.lac import add_cap, solve_loop
from dnarod.lac.cap import KINK_STEPS, cap_energy_split_kT, cap_profiles, cap_segment_nm, with_cap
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
    assert math.degrees(expect) > 60  # the two primary kinks with their neighbours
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


def test_cap_bad_input():
    sol, _ = solve_loop("U", anisotropy=1.0)
    with pytest.raises(ValueError, match="strength"):
        with_cap(sol.problem, 1.5)
    with pytest.raises(ValueError, match="side"):
        cap_profiles(side="middle")
    with pytest.raises(ValueError, match="stiffening"):
        add_cap(sol, stiffening=-1.0)
