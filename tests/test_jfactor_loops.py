"""J factors of protein-mediated loops: end-exchange and rigid-motion symmetry, the lac J vs spacing, the CLI;
and the harmonic vs MC comparison on a stiff off-axis closure."""
from __future__ import annotations

import math

import numpy as np
import pytest
from shapes import stiff_arc_closure
from scipy.spatial.transform import Rotation

from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.harmonic import Target, harmonic_j
from dnarod.jfactor.lacloop import lac_j, lac_target
from dnarod.jfactor.loops import (clamp_target, continue_length, loop_chain, loop_j, reverse_chain, reverse_target,
                                  rigid_motion)
from dnarod.jfactor.mc import mc_j
from dnarod.lac.ends import lac_ends
from dnarod.geometry import quat_to_matrix
from dnarod.units import PER_NM3_TO_MOLAR


def _lac_frames(case: int = 2):
    e = lac_ends(case, convention="ends")
    return quat_to_matrix(e.start.q), e.start.r_nm, quat_to_matrix(e.end.q), e.end.r_nm


def test_loop_j_is_the_same_whichever_end_is_the_start():
    """An anisotropic 64-step chain with a random intrinsic bend, closed on the LacA clamps: read from the other end
    (frames flipped, steps reversed, bend about d1 negated, target F G^-1 F) every class has the same energy
    and J. The two homotopies differ (different start arcs and paths); only the minima must agree."""
    rng = np.random.default_rng(5)
    n = 64
    t0 = dna_chain(n).theta0.copy()
    t0[:, :2] = rng.normal(0.0, 0.03, (n, 2))
    ch = loop_chain(n, anisotropy=2.0, intrinsic=t0)
    fw, _ = loop_j(ch, clamp_target(*_lac_frames()))
    bw, _ = loop_j(reverse_chain(ch), reverse_target(*_lac_frames()))
    ef = sorted(c.energy_kT for c in fw.classes)
    eb = sorted(c.energy_kT for c in bw.classes)
    assert len(ef) >= 1 and np.allclose(ef[:1], eb[:1], rtol=1e-8)
    assert fw.j_per_nm3 == pytest.approx(bw.j_per_nm3, rel=1e-6)


@pytest.fixture(scope="module")
def lac60():
    """The closed minima of a 60-step loop on the LacA case-2 clamps (one homotopy for the tests below)."""
    Qs, rs, Qe, re = _lac_frames()
    ch = loop_chain(60)
    res, sols = loop_j(ch, clamp_target(Qs, rs, Qe, re))
    return ch, res, sols


def test_loop_j_is_invariant_under_a_rigid_motion_of_the_clamps(lac60):
    """Both clamp frames moved by one rigid motion: the same J (the target is relative)."""
    ch, res, sols = lac60
    Qs, rs, Qe, re = _lac_frames()
    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    t = np.array([3.0, -7.0, 12.0])
    moved = clamp_target(*rigid_motion(Qs, rs, R, t), *rigid_motion(Qe, re, R, t))
    res2, _ = loop_j(ch, moved, start=sols)
    assert res2.j_per_nm3 == pytest.approx(res.j_per_nm3, rel=1e-7)


@pytest.mark.slow
def test_loop_continuation_in_length_reaches_the_homotopy_minimum(lac60):
    """Continuation from 60 to 61 steps reaches the minimum the full homotopy finds at 61."""
    _, _, sols = lac60
    tg = clamp_target(*_lac_frames())
    ch61 = loop_chain(61)
    cont, _ = loop_j(ch61, tg, start={k: continue_length(th, 61) for k, th in sols.items()})
    fresh, _ = loop_j(ch61, tg)
    assert min(c.energy_kT for c in cont.classes) == pytest.approx(min(c.energy_kT for c in fresh.classes), rel=1e-7)
    assert cont.j_per_nm3 == pytest.approx(fresh.j_per_nm3, rel=1e-5)


def test_identity_target_is_the_ring_and_axial_targets_are_detected():
    """Target.identity() goes through the ring's zero-mode path and gives harmonic_j's J; an off-axis target
    has no zero mode (the plain Laplace path)."""
    from dnarod.jfactor.harmonic import harmonic_class
    ch = dna_chain(200)
    ring = harmonic_j(ch, "tangent")
    hc = harmonic_class(ch, "tangent", None, theta_start=ring.classes[0].theta, target=Target.identity())
    assert 4 * math.pi * math.exp(hc.log_p) == pytest.approx(ring.j_per_nm3, rel=1e-9) and hc.zero_mode
    assert not Target(np.eye(3), np.array([1e-3, 0.0, 0.0])).axial("tangent") and Target.identity().axial("frame")
    with pytest.raises(ValueError, match="rotation"):
        Target(2 * np.eye(3), np.zeros(3))


def test_lac_j_rows_and_input_errors():
    rows = lac_j([86, 87], case=2)
    assert [r["spacing_bp"] for r in rows] == [86, 87] and rows[0]["n_steps"] == 73
    for r in rows:
        assert r["j_M"] > 0 and r["free_energy_kT"] == pytest.approx(-math.log(r["j_M"]))
        assert sum(c["weight"] for c in r["classes"]) == pytest.approx(1.0)
        assert {c["class"] for c in r["classes"]} <= {"U", "O"}
        assert r["fluctuation_kT"] == pytest.approx(r["free_energy_kT"] - r["energy_min_kT"])
        assert sum(c["j_M"] for c in r["classes"]) == pytest.approx(r["j_M"], rel=1e-9)
    with pytest.raises(ValueError, match="spacing_bp"):
        lac_j([20])
    with pytest.raises(ValueError, match="case"):
        lac_j([86], case=7)
    with pytest.raises(ValueError, match="sequence"):
        lac_j([86], case=2, sequence="ACGT")
    assert isinstance(lac_target(1), Target)


def test_cli_lac_jfactor_writes_rows(tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app
    from dnarod.io import read_json
    res = CliRunner().invoke(app, ["lac", "jfactor", "--spacing", "88", "--case", "2", "--out", str(tmp_path),
                                   "--no-plot"])
    assert res.exit_code == 0, res.output
    rows = read_json(tmp_path / "lac_j.json")
    assert rows[0]["spacing_bp"] == 88 and rows[0]["classes"][0]["case"] == 2
    bad = CliRunner().invoke(app, ["lac", "jfactor", "--spacing", "90:80", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "spacing" in bad.output


@pytest.mark.slow
def test_lac_j_oscillates_with_the_helical_repeat():
    """LacA case 2, 80-103 bp at 1 bp: the looping free energy has minima ~10.5 bp apart (measured 86 and 96-97:
    the model's repeat), maxima > 7 kT above them, U below and O above each minimum's spacing."""
    rows = lac_j(range(80, 104), case=2)
    g = np.array([r["free_energy_kT"] for r in rows])
    s = np.array([r["spacing_bp"] for r in rows])
    mins = [s[i] for i in range(1, len(g) - 1) if g[i] < g[i - 1] and g[i] < g[i + 1]]
    assert len(mins) == 2 and 9.5 <= mins[1] - mins[0] <= 11.5
    assert g.max() - g.min() > 7.0


def test_harmonic_j_from_continued_starts_reaches_the_fresh_minima():
    """Anisotropic ring (mu = 2): harmonic_j(starts=...) from the 200-bp minima resampled to 201 steps gives the
    J solved from the planar ring."""
    r = harmonic_j(dna_chain(200, anisotropy=2.0), "frame")
    starts = {c.lk: continue_length(c.theta, 201) for c in r.classes}
    cont = harmonic_j(dna_chain(201, anisotropy=2.0), "frame", starts=starts).j_per_nm3
    assert cont == pytest.approx(harmonic_j(dna_chain(201, anisotropy=2.0), "frame").j_per_nm3, rel=1e-8)


def test_ring_sequence_of_identical_steps_is_the_uniform_chain(tmp_path):
    """A poly-A ring (every step AA): ring_j(sequence=...) equals the uniform chain with AA's tilt, roll and
    twist; the CLI reads --sequence from a file."""
    from dnarod.jfactor.api import ring_intrinsic_strains, ring_j
    from dnarod.sequence import step_parameters
    tilt, roll, tw = np.radians(step_parameters("AA")[0, 3:6])
    th = ring_intrinsic_strains("A" * 160, 150)
    assert th.shape == (150, 3) and np.allclose(th, [tilt, roll, tw])
    rows = ring_j([150], "tangent", sequence="A" * 160)
    ch = dna_chain(150, bp_per_turn=2 * math.pi / tw, intrinsic_bend=np.array([tilt, roll]))
    assert rows[0]["j_M"] == pytest.approx(harmonic_j(ch, "tangent").j_per_nm3 * PER_NM3_TO_MOLAR, rel=1e-9)
    with pytest.raises(ValueError, match="sequence"):
        ring_j([150], sequence="ACGT")


def test_harmonic_and_mc_agree_on_a_stiff_off_axis_closure():
    """Where both are valid: a stiff chain (l_p = 200 nm, l_tw = 300 nm, 150 steps: L / l_p = 0.25) closing on
    the end frame of its planar arc of total bend pi/2 (an off-axis target: no zero mode, the plain Laplace
    path; E = 4.8 kT, so the MC closes often). Split MC with small windows (0.3-1 nm, 0.05-0.15 rad; larger
    ones are biased by the narrow longitudinal fluctuations near full extension) agrees with the harmonic J
    within 4 sigma (measured 1.014(26); at l_p = 50 nm, L / l_p = 1: 1.08(5))."""
    ch, tg, h = stiff_arc_closure()
    r = mc_j(ch, "frame", samples=45_000, batches=6, eps_r_nm=np.linspace(0.3, 1.0, 4),
             eps_t_rad=np.linspace(0.05, 0.15, 4), seed=2, threads=2, target=tg)
    assert r.stderr_per_nm3 < 0.08 * r.j_per_nm3
    assert abs(r.j_per_nm3 - h.j_per_nm3) < 4 * r.stderr_per_nm3


@pytest.mark.parametrize("n, constraint, mu, lk", [(120, "frame", 1.0, 11),
                                                   pytest.param(120, "tangent", 3.0, None, marks=pytest.mark.slow),
                                                   (100, "position", 1.0, None), (90, "frame", 2.0, 9)])
def test_semiseparable_laplace_equals_the_dense_path(n, constraint, mu, lk):
    """The O(n) LDL^T + bordered-determinant estimate (default) equals the dense Householder/Cholesky one:
    rings with the zero mode (isotropic), the soft orbit (anisotropic, clipped relaxation) and position."""
    from dnarod.jfactor.harmonic import harmonic_class
    ch = dna_chain(n, anisotropy=mu)
    a = harmonic_class(ch, constraint, lk)
    b = harmonic_class(ch, constraint, lk, dense=True)
    assert a.log_p == pytest.approx(b.log_p, abs=1e-9)


def test_semiseparable_laplace_on_the_lac_clamps_and_its_pieces(lac60):
    """Off-axis target (the lac clamps, no zero mode): O(n) = dense; the LDL^T solve and matvec against dense
    linear algebra."""
    from dnarod.jfactor.fastlaplace import semiseparable_ldl, semiseparable_matvec
    from dnarod.jfactor.harmonic import (closure_jacobian, constraint_hessian, constraint_hessian_blocks,
                                         free_energy_terms, harmonic_class, kinematics)
    ch, res, sols = lac60
    th = sols[res.classes[0].lk_offset]
    a = harmonic_class(ch, "frame", None, theta_start=th, target=lac_target(2))
    b = harmonic_class(ch, "frame", None, theta_start=th, target=lac_target(2), dense=True)
    assert a.log_p == pytest.approx(b.log_p, abs=1e-9)
    from dnarod.jfactor.harmonic import closed_minimum
    th, lam, _ = closed_minimum(ch, "frame", th, target=lac_target(2))
    cl = kinematics(ch, th)
    _, _, hb = free_energy_terms(ch, th)
    diag, X, Y = constraint_hessian_blocks("frame", ch, th, cl, lam, lac_target(2))
    H = -constraint_hessian("frame", ch, th, cl, lam, lac_target(2))
    for i in range(ch.n_steps):
        H[3 * i:3 * i + 3, 3 * i:3 * i + 3] += hb[i]
    rhs = np.random.default_rng(1).normal(size=(3 * ch.n_steps, 3))
    fact = semiseparable_ldl(hb - diag, -X, Y)
    assert np.allclose(fact.solve(rhs), np.linalg.solve(H, rhs), rtol=1e-9, atol=1e-12)
    assert np.allclose(semiseparable_matvec(hb - diag, -X, Y, rhs[:, 0]), H @ rhs[:, 0], rtol=1e-10, atol=1e-10)
    assert fact.negative == int(np.sum(np.linalg.eigvalsh(H) < 0))
    assert closure_jacobian("frame", cl, lac_target(2)).shape == (6, 3 * ch.n_steps)


def test_kkt_newton_in_o_n_reaches_the_dense_newton_minimum(lac60):
    """closed_minimum(fast=True) (semiseparable LDL^T + Schur complement) takes the dense Newton's steps: the same
    iterations and minimum for an anisotropic ring (mu = 2, no zero mode), an isotropic one (gauge penalty) and
    the lac clamps; the harmonic J from either minimum agrees to 1e-8."""
    from dnarod.jfactor.harmonic import closed_minimum, harmonic_class, ring_guess
    for n, mu, lk in ((60, 2.0, 6), (30, 1.0, 3)):
        ch = dna_chain(n, anisotropy=mu)
        st = ring_guess(ch, lk)
        if mu == 1.0:
            st[:, 0] += 0.02 * np.sin(np.arange(n))   # off the planar ring: Newton has work to do
        a = closed_minimum(ch, "frame", st, fast=False)
        b = closed_minimum(ch, "frame", st, fast=True)
        assert a[2] == b[2] and a[2] > 2 and np.abs(a[0] - b[0]).max() < 1e-7
        ja = harmonic_class(ch, "frame", lk, theta_start=a[0]).log_p
        assert harmonic_class(ch, "frame", lk, theta_start=b[0]).log_p == pytest.approx(ja, abs=1e-8)
    ch, res, sols = lac60
    for th in sols.values():
        st = th + 0.01 * np.random.default_rng(0).normal(size=th.shape)
        a = closed_minimum(ch, "frame", st, target=lac_target(2), fast=False)
        b = closed_minimum(ch, "frame", st, target=lac_target(2), fast=True)
        assert a[2] == b[2] and np.abs(a[0] - b[0]).max() < 1e-9
