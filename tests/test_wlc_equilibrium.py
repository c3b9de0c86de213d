"""Worm-like chain equilibrium: every estimate against an independent exact reference.

Tolerances are 4 sigma of the estimator's standard error unless stated otherwise (a fixed seed makes each
test deterministic; 4 sigma keeps the chance of a false alarm below 1e-4 per comparison).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from dnarod.units import PER_NM3_TO_NANOMOLAR
from dnarod.wlc import (
    DiscreteWLC,
    closure_probability,
    equilibrium,
    j_factor_nM,
    mean_cos_bend,
    r2_exact,
    rg2_exact,
    sample_direct,
    sample_pivot,
    stiffness_for_persistence,
    three_segment_cdf,
)

Z = 4.0


def within(est, exact, z=Z):
    # the rounding term only matters for zero-variance cases (a single rigid segment)
    return abs(est.value - exact) <= z * est.stderr + 1e-12 * abs(exact)


# --- the model --------------------------------------------------------------------------------------

def test_discretisation_correction_matches_the_issue_value():
    # b = 10 nm, l_p = 50 nm: g = 4.82, not l_p / b = 5
    g = stiffness_for_persistence(10.0, 50.0, "quadratic")
    assert g == pytest.approx(4.8226, abs=5e-4)
    assert mean_cos_bend(g) == pytest.approx(math.exp(-0.2), rel=1e-12)


def test_mean_cos_against_scipy_quad_and_langevin():
    for g in (0.3, 4.82, 30.0):
        w = lambda t: math.sin(t) * math.exp(-0.5 * g * t * t)  # noqa: E731
        ref = integrate.quad(lambda t: w(t) * math.cos(t), 0, math.pi)[0] / integrate.quad(w, 0, math.pi)[0]
        assert mean_cos_bend(g, "quadratic") == pytest.approx(ref, rel=1e-9)
        assert mean_cos_bend(g, "kratky-porod") == pytest.approx(1 / math.tanh(g) - 1 / g, rel=1e-12)
    g = stiffness_for_persistence(10.0, 50.0, "kratky-porod")
    assert 1 / math.tanh(g) - 1 / g == pytest.approx(math.exp(-0.2), rel=1e-12)


def test_energy_of_configuration():
    ch = DiscreteWLC(30.0, 10.0, 50.0)
    x = np.array([[0, 0, 0], [0, 0, 10], [0, 10, 10], [0, 10, 20]], float)
    # two right-angle joints
    assert ch.energy(x) == pytest.approx(2 * 0.5 * ch.g * (math.pi / 2) ** 2)


# --- direct sampler vs exact formulas -------------------------------------------------------------

@pytest.mark.parametrize("law", ["quadratic", "kratky-porod"])
@pytest.mark.parametrize("n", [1, 2, 5, 15, 30])
def test_direct_r2_and_cos_match_exact(law, n):
    ch = DiscreteWLC(n * 10.0, 10.0, 50.0, law)
    res = sample_direct(ch, 400_000, seed=n)
    assert within(res.r2_nm2, r2_exact(n, 10.0, ch.mean_cos_bend))
    assert within(res.rg2_nm2, rg2_exact(n, 10.0, ch.mean_cos_bend))
    if n > 1:
        assert within(res.mean_cos_bend, math.exp(-0.2))
        # tangent correlation <t0.tk> = a^k; the per-lag sigma is at most sqrt(1/n_samples)
        k = np.arange(len(res.tangent_correlation))
        assert np.all(np.abs(res.tangent_correlation - ch.mean_cos_bend**k) < Z / math.sqrt(res.samples))


def test_direct_given_stiffness_and_other_persistence_length():
    ch = DiscreteWLC(200.0, 5.0, 30.0, stiffness=3.0)
    res = sample_direct(ch, 300_000, seed=3)
    a = mean_cos_bend(3.0)
    assert within(res.mean_cos_bend, a)
    assert within(res.r2_nm2, r2_exact(40, 5.0, a))
    assert ch.effective_lp_nm == pytest.approx(-5.0 / math.log(a))


def test_three_segment_distribution_against_numerical_integration():
    ch = DiscreteWLC(30.0, 10.0, 50.0)
    res = sample_direct(ch, 400_000, seed=7, bins=300)
    edges = res.bin_edges * ch.length_nm
    cdf_mc = np.concatenate([[0.0], np.cumsum(res.density * np.diff(res.bin_edges))])
    cdf_exact = three_segment_cdf(ch, edges)
    assert cdf_exact[-1] == pytest.approx(1.0, abs=1e-9)
    # Kolmogorov-Smirnov on the binned CDF (conservative): 1 % critical value 1.63 / sqrt(n)
    assert np.max(np.abs(cdf_mc - cdf_exact)) < 1.63 / math.sqrt(res.samples)
    # the test has power: a 10 % stiffer chain is rejected
    other = three_segment_cdf(DiscreteWLC(30.0, 10.0, 50.0, stiffness=ch.g * 1.1), edges)
    assert np.max(np.abs(cdf_mc - other)) > 1.63 / math.sqrt(res.samples)


def test_density_is_normalised_and_j_factor_units():
    ch = DiscreteWLC(100.0)
    res = sample_direct(ch, 100_000, seed=1)
    assert np.sum(res.density * np.diff(res.bin_edges)) == pytest.approx(1.0, abs=1e-12)
    # J factor: one molecule in a ball of radius a, converted to nM by hand
    a = 10.0
    vol_litre = 4 / 3 * math.pi * (a * 1e-9) ** 3 * 1e3
    assert j_factor_nM(1.0, a) == pytest.approx(1 / (vol_litre * 6.02214076e23) * 1e9, rel=1e-12)
    assert PER_NM3_TO_NANOMOLAR == pytest.approx(1.66054e9, rel=1e-5)
    j = res.j_factor_nM()[a]
    assert j.value == pytest.approx(res.p_within[a].value * j_factor_nM(1.0, a))
    j3 = res.j_factor_per_nm3()[a]
    assert j3.value * PER_NM3_TO_NANOMOLAR == pytest.approx(j.value, rel=1e-12)
    assert j3.stderr == pytest.approx(res.p_within[a].stderr / (4 / 3 * math.pi * a**3), rel=1e-12)


# --- pivot Monte Carlo ----------------------------------------------------------------------------

def _chi2(p, q):
    m = (p.density_stderr > 0) & (q.density_stderr > 0)
    var = p.density_stderr[m] ** 2 + q.density_stderr[m] ** 2
    chi2 = float(np.sum((p.density[m] - q.density[m]) ** 2 / var))
    return chi2, int(m.sum())


def test_pivot_matches_direct_sampling():
    ch = DiscreteWLC(150.0)
    d = sample_direct(ch, 400_000, seed=11, bins=40)
    p = sample_pivot(ch, 200_000, seed=12, bins=40)
    chi2, dof = _chi2(d, p)
    assert chi2 < stats.chi2.ppf(0.999, dof), (chi2, dof)
    exact = r2_exact(15, 10.0, ch.mean_cos_bend)
    assert within(p.r2_nm2, exact)
    assert within(p.mean_cos_bend, math.exp(-0.2))
    assert p.autocorrelation_time >= 0.5


def test_pivot_acceptance_adapts_to_target():
    # b = 5 nm: 30 % is reachable (for b = 10 nm even d = pi accepts 35 %, and d saturates at pi)
    ch = DiscreteWLC(150.0, 5.0, 50.0)
    p = sample_pivot(ch, 40_000, seed=5, n_chains=4)
    assert abs(p.acceptance - 0.30) < 0.02
    assert 0 < p.step_size_rad < math.pi
    coarse = sample_pivot(DiscreteWLC(150.0), 4_000, seed=5, n_chains=2)
    assert coarse.step_size_rad == pytest.approx(math.pi)


def test_excluded_volume_never_accepts_an_overlap_and_swells_the_chain():
    from dnarod import _core

    # a flexible chain (l_p = 10 nm = b) of 40 segments with a 6 nm hard core
    ch = DiscreteWLC(400.0, 10.0, 10.0)
    ev = sample_pivot(ch, 40_000, seed=3, n_chains=4, excluded_volume_nm=6.0)
    ph = sample_pivot(ch, 40_000, seed=3, n_chains=4)
    assert ev.extra["overlaps_rejected"] > 0
    # swelling: <R^2> grows by many sigma; the phantom chain still matches the exact formula
    diff = ev.r2_nm2.value - ph.r2_nm2.value
    assert diff > 6 * math.hypot(ev.r2_nm2.stderr, ph.r2_nm2.stderr)
    assert within(ph.r2_nm2, r2_exact(40, 10.0, ch.mean_cos_bend))
    # final configurations checked against all pairs (independent of the move's cell list)
    fin = _core.pivot_run(40, 10.0, 0, ch.g, 4, 20000, 10, 40, 0.5, 0.3, 6.0, 9, 0, 0)["final_positions"]
    for x in fin:
        assert not _core.polyline_overlaps(np.ascontiguousarray(x).ravel(), 6.0)
        assert np.allclose(np.linalg.norm(np.diff(x, axis=0), axis=1), 10.0, rtol=1e-9)


# --- the rare-event estimator -----------------------------------------------------------------------

@pytest.mark.parametrize("length_lp,a", [(2, 10.0), (3, 10.0), (1, 15.0)])
def test_split_estimator_matches_plain_sampling(length_lp, a):
    ch = DiscreteWLC(length_lp * 50.0)
    plain = sample_direct(ch, 2_000_000, seed=21, radii_nm=[a], gyration=False).p_within[a]
    split = closure_probability(ch, [a], halves=1 << 15, batches=16, seed=22)[a]
    assert plain.value * plain.stderr > 0
    assert abs(plain.value - split.value) < Z * math.hypot(plain.stderr, split.stderr)
    # the split estimator is much more precise for the same work
    assert split.stderr < plain.stderr / 3


def test_split_estimator_on_three_segments_against_integration():
    ch = DiscreteWLC(30.0, 10.0, 50.0)
    exact = float(three_segment_cdf(ch, [12.0])[0])
    for head in (1, 2, 3):
        est = closure_probability(ch, [12.0], halves=1 << 15, batches=16, seed=head, head=head)[12.0]
        assert within(est, exact)


def test_rare_closure_at_one_persistence_length():
    # P(R < 5 nm) at l = l_p is about 1e-6: the split estimator gets it to a few per cent quickly
    est = closure_probability(DiscreteWLC(50.0), [5.0], halves=1 << 16, batches=16, seed=1)[5.0]
    assert 5e-7 < est.value < 2e-6
    assert est.stderr / est.value < 0.05


def test_split_method_streams_in_batches_of_bounded_size(monkeypatch):
    """Beyond 16 x SPLIT_HALVES_CAP samples the split method takes more batches of at most the cap (memory flat in
    the sample count) and still agrees with the exact three-segment CDF (4 sigma)."""
    from dnarod.wlc import mc

    ch = DiscreteWLC(30.0, 10.0, 50.0)
    exact = float(three_segment_cdf(ch, [12.0])[0])
    monkeypatch.setattr(mc, "SPLIT_HALVES_CAP", 2048)
    res = equilibrium(ch, "split", 80_000, radii_nm=[12.0], seed=5)
    assert res.extra["split_batches"] == 40 and res.extra["split_halves_per_batch"] == 2000
    assert within(res.p_within[12.0], exact)


# --- reproducibility ------------------------------------------------------------------------------

def test_same_seed_same_result_with_one_or_two_threads():
    ch = DiscreteWLC(100.0)
    a = sample_direct(ch, 50_000, seed=4, threads=1)
    b = sample_direct(ch, 50_000, seed=4, threads=2)
    assert a.r2_nm2 == b.r2_nm2 and np.array_equal(a.density, b.density)
    pa = sample_pivot(ch, 4_000, seed=4, threads=1, n_chains=3)
    pb = sample_pivot(ch, 4_000, seed=4, threads=2, n_chains=3)
    assert np.array_equal(pa.extra["r_series_nm"], pb.extra["r_series_nm"])
    sa = closure_probability(ch, [10.0], halves=5000, batches=2, seed=4, threads=1)
    sb = closure_probability(ch, [10.0], halves=5000, batches=2, seed=4, threads=2)
    assert sa == sb
    # chunking does not change a direct run either
    c = sample_direct(ch, 50_000, seed=4, chunk=8192)
    assert c.r2_nm2 == a.r2_nm2
    # and another seed does
    assert sample_direct(ch, 50_000, seed=5).r2_nm2 != a.r2_nm2


# --- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,match", [
    ({"length_nm": -50.0}, "length_nm must be > 0"),
    ({"length_nm": 0.0}, "length_nm must be > 0"),
    ({"length_nm": 100.0, "segment_nm": 0.0}, "segment_nm must be > 0"),
    ({"length_nm": 105.0, "segment_nm": 10.0}, "segment_nm must divide length_nm"),
    ({"length_nm": 5.0, "segment_nm": 10.0}, "segment_nm must be <= length_nm"),
    ({"length_nm": 100.0, "lp_nm": -1.0}, "lp_nm must be > 0"),
    ({"length_nm": 100.0, "law": "cubic"}, "law must be one of"),
    ({"length_nm": 100.0, "stiffness": -1.0}, "stiffness must be >= 0"),
])
def test_bad_chain_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiscreteWLC(**kwargs)


def test_bad_sampling_parameters():
    ch = DiscreteWLC(100.0)
    with pytest.raises(ValueError, match=r"a_reac_nm\[0\] must be > 0"):
        sample_direct(ch, 10, radii_nm=[0.0])
    with pytest.raises(ValueError, match=r"a_reac_nm\[1\] must be > 0"):
        closure_probability(ch, [5.0, -1.0])
    with pytest.raises(ValueError, match="samples must be >= 1"):
        sample_direct(ch, 0)
    with pytest.raises(ValueError, match="method must be one of"):
        equilibrium(ch, "gibbs", 10)
    with pytest.raises(ValueError, match="needs method='pivot'"):
        equilibrium(ch, "direct", 10, excluded_volume_nm=2.0)
    with pytest.raises(ValueError, match="excluded_volume_nm must be < segment_nm"):
        sample_pivot(ch, 10, excluded_volume_nm=12.0)
    with pytest.raises(TypeError, match="samples must be an integer"):
        sample_direct(ch, "many")
