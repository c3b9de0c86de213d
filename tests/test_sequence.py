"""Sequence -> rod parameters: step tables, intrinsic curvature and twist, rigidities, A-tract curvature."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from dnarod import sequence as sq
from dnarod import steps
from dnarod.units import DNA_RISE_NM


def _skew(k: np.ndarray) -> np.ndarray:
    return np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])


def test_validate_sequence():
    assert sq.validate_sequence(" acg t\n") == "ACGT"
    with pytest.raises(ValueError, match=r"A, C, G, T.*'U' at 3"):
        sq.validate_sequence("ACUGX")
    with pytest.raises(ValueError, match="empty"):
        sq.validate_sequence("  ")
    with pytest.raises(TypeError):
        sq.validate_sequence(42)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="table"):
        sq.step_table("nonsense")


def test_olson_table_is_complete_and_strand_symmetric():
    """Read on the other strand a step keeps slide, rise, roll, twist and flips shift and tilt (Olson 1998)."""
    tab = sq.step_table("olson1998")
    assert len(tab.params) == 16 and len(tab.force_constants) == 16 and "Olson" in tab.citation
    sign = np.array([-1, 1, 1, -1, 1, 1.0])
    for step, p in tab.params.items():
        assert np.allclose(tab.params[sq.complement_step(step)], sign * p)
        F = tab.force_constants[step]
        assert np.allclose(F, F.T)
        assert np.all(np.linalg.eigvalsh(F) > 0)
    # table means agree with the PNAS Table 1 averages where both are given
    avg = sq.step_table("olson1998_averages")
    for step in ("AA", "CG", "TA", "GC", "AT", "CA"):
        assert np.allclose(avg.params[step], tab.params[step], atol=0.011)


def test_wedge_tables_complete():
    for name in sq.WEDGE_MODELS:
        t = sq.step_table(name)
        assert len(t.params) == 16
        assert t.params["TT"][3] == -t.params["AA"][3] and t.params["TT"][4] == t.params["AA"][4]


def test_straight_twist_only_sequence():
    """Only twist: kappa = 0 and omega = twist / h, both methods."""
    tab = sq.StepTable("twist_only", {a + b: np.array([0, 0, 3.4, 0, 0, 34.2857]) for a in "ACGT" for b in "ACGT"})
    for method in ("exact", "linear"):
        sh = sq.intrinsic_shape("ACGTTGCA", tab, method=method)
        assert np.allclose(sh.kappa1, 0) and np.allclose(sh.kappa2, 0)
        assert np.allclose(sh.omega, math.radians(34.2857) / DNA_RISE_NM)
    # 10.5 bp per turn <-> 1.76 rad/nm (units.intrinsic_twist_rad_per_nm)
    from dnarod.units import intrinsic_twist_rad_per_nm

    assert abs(sh.omega[0] - intrinsic_twist_rad_per_nm()) < 1e-4


def test_exact_strain_reproduces_the_step_rotation():
    """Constant body strain k over h integrates (d_i' = k x d_i) to exactly the CEHS step rotation."""
    seq = "GATTACAGGCCTTAAGCGCA"
    sh = sq.intrinsic_shape(seq)
    p = sq.step_parameters(seq)
    h = sh.step_nm
    for i in range(len(p)):
        k = np.array([sh.kappa1[i], sh.kappa2[i], sh.omega[i]])
        T, _, _ = steps.step_transform(np.r_[0, 0, 0, p[i, 3:]])
        assert np.allclose(expm(h * _skew(k)), T, atol=1e-10)
    lin = sq.intrinsic_shape(seq, method="linear")
    # first order: the two agree to a few per cent of the bend
    assert np.abs(lin.kappa2 - sh.kappa2).max() < 0.05 * np.abs(lin.kappa2).max() + 0.02
    assert np.abs(lin.omega - sh.omega).max() < 0.01 * lin.omega.max()


def test_roll_bends_about_d2_and_tilt_about_d1():
    base = {a + b: np.zeros(6) for a in "ACGT" for b in "ACGT"}
    roll = sq.StepTable("roll", {k: np.array([0, 0, 3.4, 0, 6.0, 0]) for k in base})
    tilt = sq.StepTable("tilt", {k: np.array([0, 0, 3.4, 6.0, 0, 0]) for k in base})
    r = sq.intrinsic_shape("AAAA", roll)
    t = sq.intrinsic_shape("AAAA", tilt)
    assert np.allclose(r.kappa2, math.radians(6) / DNA_RISE_NM) and np.allclose(r.kappa1, 0)
    assert np.allclose(t.kappa1, math.radians(6) / DNA_RISE_NM) and np.allclose(t.kappa2, 0)


def test_smoothing():
    sh = sq.intrinsic_shape("AAAAAACGCG" * 3, smoothing_bp=5)
    raw = sq.intrinsic_shape("AAAAAACGCG" * 3)
    assert np.isclose(sh.kappa2[10:-10].mean(), raw.kappa2[10:-10].mean(), rtol=0.2)
    assert sh.kappa2.std() < raw.kappa2.std()
    with pytest.raises(ValueError, match="odd"):
        sq.intrinsic_shape("ACGT", smoothing_bp=4)


def test_stiffness_from_force_constants():
    st = sq.stiffness_profile("AAC")
    # AA: f_tilt = 0.100, f_roll = 0.049, f_twist = 0.092 kT/deg^2 -> A = f (180/pi)^2 h
    conv = (180 / math.pi) ** 2 * DNA_RISE_NM
    assert np.allclose([st.A1[0], st.A2[0], st.C[0]], np.array([0.100, 0.049, 0.092]) * conv)
    # persistence-length scale: tens of nm, roll softer than tilt
    assert 20 < st.A2[0] < 100 and st.A1[0] > st.A2[0]
    # marginal = inverse of the angular block of the covariance F^-1 (independent formula)
    mg = sq.stiffness_profile("AAC", method="marginal")
    F = sq.step_table().force_constants["AA"]
    marg = np.linalg.inv(np.linalg.inv(F)[3:, 3:])
    assert np.allclose([mg.A1[0], mg.A2[0], mg.C[0]], np.diag(marg) * conv)
    with pytest.raises(ValueError, match="force constants"):
        sq.stiffness_profile("ACGT", table="bolshoy_trifonov_1991")


def test_single_kink_per_turn_gives_known_curvature():
    """A roll kink of 5 deg every 10 bp at 36 deg twist: every period bends the axis by exactly 5 deg."""
    params = {a + b: np.array([0, 0, 3.4, 0, 0, 36.0]) for a in "ACGT" for b in "ACGT"}
    params["CA"] = np.array([0, 0, 3.4, 0, 5.0, 36.0])
    tab = sq.StepTable("kink", params)
    c = sq.curvature_per_turn("AAAAAAAAAC", n_repeats=12, table=tab)
    assert abs(c["bend_per_period_deg"] - 5.0) < 0.01
    assert abs(c["wedge_bend_per_period_deg"] - 5.0) < 1e-9
    assert abs(c["bp_per_turn"] - 10.0) < 1e-9
    assert abs(c["radius_of_curvature_nm"] - 10 * DNA_RISE_NM / math.radians(5.0)) < 0.05


@pytest.mark.parametrize("table", ["bolshoy_trifonov_1991", "aa_wedge_ulanovsky", "olson1998"])
def test_phased_a_tracts_are_curved(table):
    """(A6N4)n: macroscopic curvature from the 3D frames agrees with the wedge-model sum."""
    c = sq.curvature_per_turn("AAAAAACGCG", n_repeats=20, table=table)
    assert c["bend_per_period_deg"] > 5.0
    assert abs(c["bend_per_period_deg"] - c["wedge_bend_per_period_deg"]) < 0.1 * c["wedge_bend_per_period_deg"]
    # a homopolymer is a straight helix whatever its wedges
    straight = sq.curvature_per_turn("AAAAAAAAAA", n_repeats=20, table=table)
    assert straight["bend_per_period_deg"] < 0.1
    if table == "bolshoy_trifonov_1991":
        # the wedge model's A-tract bend: about 20-30 deg per helical turn
        assert 20 < c["bend_per_turn_deg"] < 30


def test_profile_evaluation_on_a_rod_grid():
    sh = sq.intrinsic_shape("ACGTTA")
    v = sh.at(np.array([0.0, 0.5 * DNA_RISE_NM, 1.5 * DNA_RISE_NM, 4.99 * DNA_RISE_NM, 10.0]))
    assert v.shape == (5, 3)
    assert np.allclose(v[1], [sh.kappa1[0], sh.kappa2[0], sh.omega[0]])
    assert np.allclose(v[2], [sh.kappa1[1], sh.kappa2[1], sh.omega[1]])
    assert np.allclose(v[3], v[4]) and np.allclose(v[4], [sh.kappa1[-1], sh.kappa2[-1], sh.omega[-1]])


def test_wedge_sum_tilt_sign_agrees_with_3d_frames():
    """A roll kink (step CA) and a tilt kink (GG) 72 deg of twist apart: wedge sum and 3D chain agree on 9.9 deg
    (the opposite tilt sign would give 1.6 deg)."""
    params = {a + b: np.array([0, 0, 3.4, 0, 0, 36.0]) for a in "ACGT" for b in "ACGT"}
    params["CA"] = np.array([0, 0, 3.4, 0, 5.0, 36.0])
    params["GG"] = np.array([0, 0, 3.4, 5.0, 0, 36.0])
    tab = sq.StepTable("two_kinks", params)
    c = sq.curvature_per_turn("AGGAAAAAAC", n_repeats=12, table=tab)  # steps: AG GG GA AA ... AC CA
    assert abs(c["wedge_bend_per_period_deg"] - 9.88) < 0.02
    assert abs(c["bend_per_period_deg"] - c["wedge_bend_per_period_deg"]) < 0.1
