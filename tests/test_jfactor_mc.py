"""J factors against independent references: Shimada-Yamakawa, Daniels, the Laplace limit, the helical repeat.

Statistical tests use fixed seeds and 4 sigma of the batch-means standard error.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.jfactor.api import parse_int_range, ring_j
from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.harmonic import harmonic_j
from dnarod.jfactor.mc import mc_j
from dnarod.jfactor.theory import daniels_j, discrete_persistence_length, shimada_yamakawa_j


def test_positional_j_matches_shimada_yamakawa():
    """Continuum-limit chain (ds = 1 nm = l_p / 50), L = 1.5 l_p (k = 0.67 > 1/8): MC within 4 sigma of SY."""
    ch = dna_chain(75, bp_per_turn=None, ds_nm=1.0)
    res = mc_j(ch, "position", samples=40_000, batches=8, seed=2)
    ref = shimada_yamakawa_j(ch.length_nm, discrete_persistence_length(ch))
    assert abs(res.j_per_nm3 - ref) < 4 * res.stderr_per_nm3, (res.j_per_nm3, res.stderr_per_nm3, ref)
    assert res.stderr_per_nm3 < 0.06 * ref


@pytest.mark.slow
def test_positional_j_matches_shimada_yamakawa_and_daniels_precisely():
    """SY at L = 1.5 and 2 l_p (~2 % errors); Daniels at L = 30 l_p (ds = 5 nm).

    At 30 l_p the tolerance adds the O(ds / l_p) = 10 % uncertainty of Daniels' first correction
    5 b / (8 L) for a discrete chain (the continuum coefficient does not hold to better than that).
    """
    for L_lp in (1.5, 2.0):
        ch = dna_chain(int(L_lp * 50), bp_per_turn=None, ds_nm=1.0)
        res = mc_j(ch, "position", samples=100_000, batches=8, seed=2)
        ref = shimada_yamakawa_j(ch.length_nm, discrete_persistence_length(ch))
        assert abs(res.j_per_nm3 - ref) < 4 * res.stderr_per_nm3, (L_lp, res.j_per_nm3, res.stderr_per_nm3, ref)
    ch = dna_chain(300, bp_per_turn=None, ds_nm=5.0)
    res = mc_j(ch, "position", samples=20_000, batches=8, seed=2)
    lp = discrete_persistence_length(ch)
    ref = daniels_j(ch.length_nm, lp)
    model = 0.1 * (5 * 2 * lp / (8 * ch.length_nm)) * ref
    assert abs(res.j_per_nm3 - ref) < 4 * res.stderr_per_nm3 + model, (res.j_per_nm3, res.stderr_per_nm3, ref)


def test_harmonic_position_is_the_laplace_term_of_shimada_yamakawa():
    """SY = (teardrop Laplace term) x exp(0.246 L / l_p) (x (1 + O(L^2))): the harmonic J times the
    anharmonic factor reproduces SY to 1 % from 60 to 150 bp; the teardrop energy is 14.05 l_p / L."""
    for n in (60, 150):
        ch = dna_chain(n, bp_per_turn=None)
        lp = discrete_persistence_length(ch)
        h = harmonic_j(ch, "position")
        assert h.energy_min_kT * ch.length_nm / lp == pytest.approx(14.05, rel=3e-3)
        ratio = h.j_per_nm3 * math.exp(0.246 * ch.length_nm / lp) / shimada_yamakawa_j(ch.length_nm, lp)
        assert ratio == pytest.approx(1.0, abs=0.01), (n, ratio)


def test_mc_stderr_matches_the_scatter_of_repeats():
    """Six independent runs: their scatter agrees with the quoted standard error (chi^2 / dof in [0.2, 2.5])."""
    ch = dna_chain(40, bp_per_turn=None, ds_nm=2.0)
    runs = [mc_j(ch, "position", samples=4000, batches=6, seed=s) for s in range(6)]
    j = np.array([r.j_per_nm3 for r in runs])
    se = np.array([r.stderr_per_nm3 for r in runs])
    chi2 = np.sum((j - j.mean()) ** 2) / (len(j) - 1) / np.mean(se**2)
    assert 0.2 < chi2 < 2.5, chi2


@pytest.mark.slow
def test_frame_j_oscillates_with_the_helical_repeat():
    """Harmonic frame J at 1-bp steps: the maxima are one helical repeat apart (an 11-bp model, 3 maxima)."""
    lengths = list(range(196, 224))
    j = np.array([harmonic_j(dna_chain(n, bp_per_turn=11.0), "frame").j_per_nm3 for n in lengths])
    lj = np.log(j)
    peaks = [i for i in range(1, len(j) - 1) if lj[i] > lj[i - 1] and lj[i] > lj[i + 1]]
    assert len(peaks) == 3
    # sub-bp peak positions from a parabola through each maximum and its neighbours
    pos = np.array([lengths[i] + 0.5 * (lj[i - 1] - lj[i + 1]) / (lj[i - 1] - 2 * lj[i] + lj[i + 1]) for i in peaks])
    assert np.diff(pos) == pytest.approx([11.0, 11.0], abs=0.3)
    # the J peaks lie where the intrinsic twist closes (n / 11 integer: 198, 209, 220), shifted < 1 bp
    assert np.all(np.abs(pos - np.array([198, 209, 220])) < 1.0)


def test_frame_j_period_follows_the_model_repeat_quick():
    """A 6-bp helical repeat (quick): harmonic frame J maxima 6 bp apart near n = 96, 102, 108."""
    lengths = list(range(94, 111))
    lj = np.log([harmonic_j(dna_chain(n, bp_per_turn=6.0), "frame").j_per_nm3 for n in lengths])
    peaks = [i for i in range(1, len(lj) - 1) if lj[i] > lj[i - 1] and lj[i] > lj[i + 1]]
    pos = np.array([lengths[i] + 0.5 * (lj[i - 1] - lj[i + 1]) / (lj[i - 1] - 2 * lj[i] + lj[i + 1]) for i in peaks])
    assert len(pos) == 3 and np.diff(pos) == pytest.approx([6.0, 6.0], abs=0.3)


def test_ring_j_rows_and_input_errors():
    rows = ring_j([150, 160], "frame", "harmonic")
    assert [r["length_bp"] for r in rows] == [150, 160]
    for r in rows:
        assert set(r) >= {"length_bp", "constraint", "method", "j_M", "j_stderr_M", "energy_min_kT", "lk_classes"}
        assert r["j_stderr_M"] == 0.0 and r["j_M"] > 0
        assert sum(c["weight"] for c in r["lk_classes"]) == pytest.approx(1.0)
    assert parse_int_range("--length-bp", "150:170:10") == [150, 160, 170]
    assert parse_int_range("--length-bp", "150,200") == [150, 200]
    with pytest.raises(ValueError, match="length-bp"):
        parse_int_range("--length-bp", "200:150")
    with pytest.raises(ValueError, match="constraint"):
        ring_j(150, "twist")
    with pytest.raises(ValueError, match="length_bp"):
        ring_j(3)


def test_cli_ring_writes_rows(tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app
    from dnarod.io import read_json
    res = CliRunner().invoke(app, ["jfactor", "ring", "--length-bp", "150,160", "--constraint", "tangent",
                                   "--out", str(tmp_path), "--no-plot"])
    assert res.exit_code == 0, res.output
    rows = read_json(tmp_path / "ring_j.json")
    assert [r["length_bp"] for r in rows] == [150, 160] and all(r["constraint"] == "tangent" for r in rows)
    bad = CliRunner().invoke(app, ["jfactor", "ring", "--length-bp", "600:150", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "length-bp" in bad.output


@pytest.mark.slow
def test_frame_j_modulation_shrinks_with_length():
    """Over one helical repeat, max J / min J falls with length as the twist variance L / l_tw grows."""
    def modulation(lo: int) -> float:
        j = [harmonic_j(dna_chain(n), "frame").j_per_nm3 for n in range(lo, lo + 11)]
        return max(j) / min(j)
    m200, m300 = modulation(200), modulation(300)
    assert m200 > 20 and m300 < m200 / 3, (m200, m300)


@pytest.mark.slow
def test_frame_mc_exceeds_the_laplace_term_by_the_anharmonic_factor_at_300_bp():
    """300 bp, frame: the Fourier-twist split MC and the rotation-window split MC agree (4 sigma); both lie
    above the harmonic (Laplace) J, by a factor within [1.2, 2.2] (the position analogue exp(0.246 L/l_p) is
    1.65): the harmonic method is not valid here (docs/jfactor.md)."""
    ch = dna_chain(300)
    er, et = np.linspace(3, 9, 4), np.linspace(0.2, 0.6, 4)
    f = mc_j(ch, "frame", samples=60_000, batches=8, eps_r_nm=er, eps_t_rad=et, seed=7)
    w = mc_j(ch, "frame", samples=60_000, batches=8, eps_r_nm=er + 1, eps_t_rad=et + 0.1, twist="window", seed=8)
    assert abs(f.j_per_nm3 - w.j_per_nm3) < 4 * math.hypot(f.stderr_per_nm3, w.stderr_per_nm3)
    h = harmonic_j(ch, "frame").j_per_nm3
    assert 1.2 < f.j_per_nm3 / h < 2.2, (f.j_per_nm3, h)


@pytest.mark.parametrize("length_lp", [2.0, pytest.param(1.0, marks=pytest.mark.slow),
                                       pytest.param(4.0, marks=pytest.mark.slow), pytest.param(6.0, marks=pytest.mark.slow)])
def test_untwisted_chain_matches_the_wlc_split_estimator(length_lp):
    """b = 10 nm: P(R < a) of this code's split MC and of dnarod.wlc's Rust split estimator (same joint law
    exp(-g theta^2 / 2) on the sphere) agree within 4 sigma for a = 5 and 10 nm."""
    pytest.importorskip("dnarod._core")
    from dnarod.jfactor.chain import TwistedChain
    from dnarod.jfactor.mc import window_volume
    from dnarod.wlc import DiscreteWLC, closure_probability
    w = DiscreteWLC(length_lp * 50, 10.0, 50.0)
    ref = closure_probability(w, [5.0, 10.0], halves=1 << 15, batches=16, seed=1)
    ch = TwistedChain(w.n_segments, 10.0, np.array([w.g, w.g, 10.0]), np.zeros(3))
    a = np.array([5.0, 10.0])
    r = mc_j(ch, "position", samples=30_000, batches=8, eps_r_nm=a, eps_t_rad=[0.1, 0.1], seed=1)
    vol = window_volume("position", a, a)
    for i, ai in enumerate(a):
        p, sp = r.j_window[i] * vol[i], r.j_window_stderr[i] * vol[i]
        assert abs(p - ref[ai].value) < 4 * math.hypot(sp, ref[ai].stderr), (ai, p, sp, ref[ai])
