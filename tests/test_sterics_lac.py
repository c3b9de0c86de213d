"""The lac loops with steric self-contact (issue 15 s. 1, 3, 6): U + CAP at 76 bp, CLI keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dnarod.lac.report import min_self_distance_nm
from dnarod.rod.solution import RodSolution
from dnarod.sterics import CONTACT_TOLERANCE_NM, sterics_of
from dnarod.units import DNA_STERIC_DIAMETER_NM

D = DNA_STERIC_DIAMETER_NM


@pytest.fixture(scope="module")
def u_cap(tmp_path_factory):
    from typer.testing import CliRunner

    from dnarod.cli import app

    tmp = tmp_path_factory.mktemp("ucap")
    js = tmp / "u.json"
    res = CliRunner().invoke(app, ["lac", "solve", "--loop", "U", "--cap", "--sterics", "--json", str(js),
                                   "--out", str(tmp / "out")])
    assert res.exit_code == 0, res.output
    return json.loads(js.read_text()), tmp / "out" / "lac_U_76bp_cap.h5"


def test_u_cap_76_with_sterics_keeps_the_duplexes_apart(u_cap):
    data, h5 = u_cap
    # without sterics this loop passes through itself (d_min 0.96 nm, issue 15); with them it touches
    assert data["d_min_nm"] >= D - CONTACT_TOLERANCE_NM
    assert data["details"]["within_tolerance"] is True
    assert data["min_self_distance_nm"] >= D - CONTACT_TOLERANCE_NM          # independent resampling (lac.report)
    assert data["details"]["self_overlap"] is False
    (c,) = data["contacts"]
    assert {"s1_nm", "s2_nm", "force_pN"} <= set(c)
    assert c["force_pN"] > 1.0 and c["s2_nm"] - c["s1_nm"] > 6.0
    assert data["protein_clearance_nm"] is None                              # no protein volume given
    # same topology class as without contact: the branch did not pass through itself
    assert data["link_turns"] == pytest.approx(7.0, abs=1e-4)
    assert data["details"]["closure_twist_turns"] == pytest.approx(0.3628, abs=1e-3)
    sol = RodSolution.load_hdf5(h5)
    assert min_self_distance_nm(sol, exclude_nm=6.0) >= D - CONTACT_TOLERANCE_NM
    assert sol.writhe_turns() == pytest.approx(data["writhe_turns"], abs=1e-6)


def test_add_sterics_without_contact_and_idempotent():
    from dnarod.lac.pipeline import add_sterics
    from dnarod.lac import solve_loop

    sol, _ = solve_loop("U")
    st = add_sterics(sol, stiffnesses=(1e3,))
    assert sterics_of(st.problem) is not None
    assert add_sterics(st) is st
    # the U loop without CAP does not touch itself: the steric solution is the plain one (to the Newton
    # tolerance: the solver takes one more step from the converged state)
    assert np.abs(st.r_nm - sol.r_nm).max() < 1e-7


def test_length_step_through_a_contact_event_by_the_soft_contact(monkeypatch):
    """The fallback of a length step that stalls at the stiff contact (down the stiffness sequence, the step
    with a soft contact, back up) lands on the same loop as the direct step (U + CAP, 76 -> 77 bp, 15-pN contact)."""
    from dnarod.lac import pipeline, solve_loop
    from dnarod.rod import ConvergenceError
    from dnarod.sterics import contact_report

    sol, _ = solve_loop("U", cap=True, sterics=True)
    direct = pipeline.grow_length(sol, 77, True)
    real = pipeline.follow_family
    calls = []

    def stalls_once(*a, **kw):
        calls.append(a[4])
        if len(calls) == 1:
            raise ConvergenceError("stalled (test)")
        return real(*a, **kw)

    monkeypatch.setattr(pipeline, "follow_family", stalls_once)
    soft = pipeline.grow_length(sol, 77, True)
    assert soft.diagnostics["soft_contact_step"] and "soft contact" in calls[1]
    assert sterics_of(soft.problem).stiffness == sterics_of(direct.problem).stiffness == 1e6
    s = np.linspace(0.0, soft.s_nm[-1], 200)
    # the two paths end on different adapted meshes: the same loop to the collocation's error (tol 1e-6 of a
    # 26-nm rod ~ 3e-5 nm; measured 3.7e-5 nm), far below the 0.011-nm penetration
    assert np.abs(soft.at(s)[0] - direct.at(s)[0]).max() < 1e-4
    (c,) = contact_report(soft)["contacts"]
    assert c["force_pN"] == pytest.approx(contact_report(direct)["contacts"][0]["force_pN"], rel=1e-3)
