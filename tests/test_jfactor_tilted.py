"""The tilted split-chain MC (half chains drawn towards a closed minimum, exact likelihood ratios) against the
plain split estimator, the harmonic J where it is accurate, the corrected harmonic J on the lac clamps, and the
scatter of repeats. Statistical tests: fixed seeds, 4 sigma of the combined standard errors."""
from __future__ import annotations

import math

import numpy as np
import pytest
from shapes import stiff_arc_closure

from dnarod.jfactor.chain import TwistedChain, dna_chain, sample_end_frames
from dnarod.jfactor.tilted import log_likelihood_constant, tilted_mc_j


def _stiff_arc():
    return stiff_arc_closure()


def test_likelihood_ratio_of_the_tilted_law_has_mean_one():
    """E_q[p/q] = 1: the tilt, its constant and the steps' normalisers on the chart (with the Haar factor) are
    exact. A soft 6-step chain (ds = 10 nm: the Haar factor matters) tilted by 0.3-0.5 sigma per component;
    without the normalisers' ratio the mean is off (checked)."""
    ch = dna_chain(6, anisotropy=2.0, ds_nm=10.0)
    star = ch.theta0 + np.array([0.5, -0.3, 0.3]) / np.sqrt(ch.stiffness)
    q = TwistedChain(6, ch.ds_nm, ch.stiffness, star)
    lam = (ch.stiffness * (ch.theta0 - star))[:, None, :]
    _, _, s = sample_end_frames(q, 200_000, np.random.default_rng(3), lam)
    const = log_likelihood_constant(ch, star)
    w = np.exp(s[:, 0] + const)
    se = w.std() / math.sqrt(w.size)
    assert abs(w.mean() - 1) < 4 * se, (w.mean(), se)
    naive = np.exp(s[:, 0] + 0.5 * np.sum(ch.stiffness * (star**2 - ch.theta0**2)))
    assert abs(naive.mean() - 1) > 5 * se  # measured 1.050 (+7 sigma)


def test_tilted_and_plain_split_agree_where_both_close_often():
    """Stiff arc: the tilted estimator, the plain split estimator (same windows and class partition) and the
    harmonic J agree within 4 combined sigma; the tilted one sees ~100x more closing pairs."""
    ch, tg, h = _stiff_arc()
    mins = {c.label: c.theta for c in h.classes}
    t = tilted_mc_j(ch, "frame", mins, target=tg, samples=10_000, batches=6, seed=1)
    p = tilted_mc_j(ch, "frame", mins, target=tg, samples=10_000, batches=6, seed=2, tilt=False)
    assert abs(t.j_per_nm3 - p.j_per_nm3) < 4 * math.hypot(t.stderr_per_nm3, p.stderr_per_nm3)
    assert abs(t.j_per_nm3 - h.j_per_nm3) < 4 * t.stderr_per_nm3 + 0.014 * h.j_per_nm3
    assert t.classes[0]["pairs"] > 30 * p.classes[0]["pairs"]
    assert t.stderr_per_nm3 < 0.1 * t.j_per_nm3
    # a mixture of tilts about the start tangent (the ring's orbit option) is exact for any number of them
    m = tilted_mc_j(ch, "frame", mins, target=tg, samples=10_000, batches=6, seed=3, orbit_points=3)
    assert abs(m.j_per_nm3 - t.j_per_nm3) < 4 * math.hypot(t.stderr_per_nm3, m.stderr_per_nm3)


def test_tilted_stderr_matches_the_scatter_of_repeats():
    ch, tg, h = _stiff_arc()
    mins = {c.label: c.theta for c in h.classes}
    runs = [tilted_mc_j(ch, "frame", mins, target=tg, samples=2500, batches=4, seed=s) for s in range(6)]
    j = np.array([r.j_per_nm3 for r in runs])
    se = np.array([r.stderr_per_nm3 for r in runs])
    chi2 = np.sum((j - j.mean()) ** 2) / (len(j) - 1) / np.mean(se**2)
    assert 0.2 < chi2 < 2.5, chi2


def test_tilted_input_errors():
    ch = dna_chain(20)
    with pytest.raises(ValueError, match="minima"):
        tilted_mc_j(ch, "frame", {})
    with pytest.raises(ValueError, match="minima"):
        tilted_mc_j(ch, "frame", {"U": np.zeros((5, 3))})
    with pytest.raises(ValueError, match="eps_r_nm"):
        tilted_mc_j(ch, "frame", {"U": ch.theta0}, eps_r_nm=[1.0, 2.0], eps_t_rad=[0.1])


def test_isotropic_step_normaliser_equals_the_two_dimensional_quadrature():
    """The Bessel-function form of ln Z_j (A1 = A2) against the beta x psi grid (k2 changed by 1e-12)."""
    from dnarod.jfactor.chain import step_log_normaliser
    for ds in (0.34, 10.0):
        ch = dna_chain(2, ds_nm=ds)
        for b in ((0.0, 0.0), (0.05, -0.08), (0.5, 0.3)):
            c = TwistedChain(2, ds, ch.stiffness, ch.theta0 + np.array([b[0], b[1], 0.0]))
            c2 = TwistedChain(2, ds, ch.stiffness * np.array([1.0, 1 + 1e-12, 1.0]), c.theta0)
            assert step_log_normaliser(c, 0) == pytest.approx(step_log_normaliser(c2, 0), abs=1e-9)


def test_tilted_mc_on_the_lac_clamps_matches_the_corrected_harmonic():
    """LacA case 2 at 86 bp (73 steps, U loop, E* = 18.2 kT: the plain split estimator sees no closure): the
    tilted split MC (no harmonic assumption) and harmonic x E[W] agree within 4 combined sigma (measured
    2.74(27)e-9 M with 2e4 half chains x 6 batches vs 2.59(2)e-9 M; the bare harmonic 2.30e-9 M)."""
    from dnarod.jfactor.lacloop import lac_j
    mc = lac_j(86, case=2, method="mc", samples=10_000, batches=6, seed=1)[0]
    an = lac_j(86, case=2, method="anharmonic", samples=300, seed=1)[0]
    assert [c["class"] for c in mc["classes"]] == [c["class"] for c in an["classes"]]
    assert abs(mc["j_M"] - an["j_M"]) < 4 * math.hypot(mc["j_stderr_M"], an["j_stderr_M"])
    assert mc["j_stderr_M"] < 0.25 * mc["j_M"] and an["j_M"] > an["harmonic_j_M"] + 4 * an["j_stderr_M"]
    assert mc["classes"][0]["mc_pairs"] > 1000
