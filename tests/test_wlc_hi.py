"""Hydrodynamic interactions (RPY) in the bead-rod Brownian dynamics against independent references.

Statistical tolerances are 4 standard errors (batch means over trajectories). The chain of the equilibrium
tests (4 bonds of 10 nm, l_p = 50 nm, RPY beads of 4.5 nm radius) has strong hydrodynamic coupling between
neighbours, so a metric correction that ignored the configuration dependence of M would show: without any
metric drift <cos theta> comes out 0.8136 +- 0.0019 against exp(-0.2) = 0.8187 (docs/wlc_bd.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dnarod import _core
from dnarod.wlc import DiscreteWLC, r2_exact, sample_direct
from dnarod.wlc.bd import BeadRodModel, simulate
from dnarod.wlc.hydro import kirkwood_diffusion, matched_bead_radius, rpy_matrix, straight_chain_kirkwood

Z = 4.0
STIFF4 = DiscreteWLC(40.0, 10.0, 50.0)


def _model(**kw):
    return BeadRodModel(STIFF4, hydrodynamics="rpy", hydro_radius_nm=4.5, dt_ns=0.5, **kw)


def test_compiled_rpy_mobility_matches_numpy_and_is_positive_definite():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(9, 3)) * 3.0  # many pairs closer than 2a = 4 nm: both branches
    m = np.asarray(_core.bead_mobility(x, 2.0, 1.0)).reshape(27, 27)
    assert np.allclose(m, rpy_matrix(x, 2.0, 1.0), rtol=1e-13, atol=1e-16)
    assert np.allclose(m, m.T) and np.linalg.eigvalsh(m).min() > 0
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    assert np.any((d < 4.0) & (d > 0)) and np.any(d > 4.0)


def test_straight_chain_kirkwood_against_the_analytic_sum():
    # rigid straight chain: the Kirkwood D from the compiled mobility matrix against the analytic RPY value
    n, b, a, eta, kT = 16, 10.0, 2.1, 1.0, 4.114
    x = np.zeros((n, 3))
    x[:, 2] = b * np.arange(n)
    m = np.asarray(_core.bead_mobility(x, a, eta)).reshape(3 * n, 3 * n)
    d_matrix = kT * np.trace(m.reshape(n, 3, n, 3).sum(axis=(0, 2))) / 3 / n**2
    assert d_matrix == pytest.approx(straight_chain_kirkwood(n, b, a, eta, kT), rel=1e-12)
    assert kirkwood_diffusion(x, a, eta, kT) == pytest.approx(d_matrix, rel=1e-12)
    # the default bead radius gives the straight chain the cylinder's D (the freely draining chain's)
    m_fd = BeadRodModel(DiscreteWLC(150.0))
    m_hi = BeadRodModel(DiscreteWLC(150.0), hydrodynamics="rpy")
    assert m_hi.bead_radius_nm == pytest.approx(matched_bead_radius(15, 10.0, m_fd.bead_radius_nm))
    assert straight_chain_kirkwood(16, 10.0, m_hi.bead_radius_nm, m_hi.eta, m_hi.kT) == pytest.approx(
        m_fd.com_diffusion_expected_nm2_per_ns, rel=1e-12)


def test_equilibrium_with_hydrodynamic_interactions_is_boltzmann():
    m = _model()
    res = simulate(m, 25.0, n_trajectories=16, seed=4, bins=20)
    for est, exact in ((res.mean_cos_bend, math.exp(-0.2)), (res.r2_nm2, r2_exact(4, 10.0, STIFF4.mean_cos_bend))):
        assert abs(est.value - exact) < Z * est.stderr, (est, exact)
    assert res.mean_cos_bend.stderr < 0.004
    ex = sample_direct(STIFF4, 200_000, seed=5, bins=20)
    keep = (res.density_stderr > 0) & (ex.density_stderr > 0)
    chi2 = np.sum((res.density[keep] - ex.density[keep]) ** 2
                  / (res.density_stderr[keep] ** 2 + ex.density_stderr[keep] ** 2))
    assert chi2 < stats.chi2.ppf(0.999, keep.sum()), chi2
    assert res.max_bond_rel_error < 1e-10


def test_centre_of_mass_diffusion_is_the_constrained_kirkwood_value():
    # short windows (4 steps): the configuration-by-configuration short-time D averaged over the exact sampler
    m = _model()
    res = simulate(m, 10.0, n_trajectories=16, seed=6, record_ns=0.5, com_window_ns=2.0)
    exp = m.com_diffusion_constrained
    assert abs(res.com_diffusion_nm2_per_ns.value - exp.value) < Z * math.hypot(res.com_diffusion_nm2_per_ns.stderr,
                                                                                 exp.stderr)
    assert res.com_diffusion_nm2_per_ns.stderr < 0.01 * exp.value
    # the plain Kirkwood value of the same configurations is 0.8 % higher (constraint forces move the COM)
    kw = m.com_diffusion_kirkwood
    assert 0.004 < kw.value / exp.value - 1 < 0.015
    s = res.summary()
    assert s["hydrodynamics"] == "rpy" and s["bead_radius_nm"] == 4.5 and s["com_diffusion_kirkwood_nm2_per_ns"] == kw.value
    assert {"viscosity_mPa_s", "temperature_K"} <= set(s)


@pytest.mark.parametrize("noise", ["cholesky", "lanczos"])
def test_same_seed_same_result_on_one_or_two_threads(noise):
    m = _model(noise_method=noise)
    a = simulate(m, 0.5, n_trajectories=3, seed=7, threads=1)
    b = simulate(m, 0.5, n_trajectories=3, seed=7, threads=2)
    assert np.array_equal(a.r_nm, b.r_nm) and np.array_equal(a.com_nm, b.com_nm)


def test_hydrodynamic_options_are_checked():
    with pytest.raises(ValueError, match="scheme must be 'ermak-mccammon'"):
        BeadRodModel(STIFF4, hydrodynamics="rpy", scheme="midpoint")
    with pytest.raises(ValueError, match="hydro_radius_nm must be <= b/2"):
        BeadRodModel(STIFF4, hydrodynamics="rpy", hydro_radius_nm=6.0)
    with pytest.raises(ValueError, match="hydrodynamics must be one of"):
        BeadRodModel(STIFF4, hydrodynamics="oseen")
    assert BeadRodModel(STIFF4).scheme == "leimkuhler-matthews"
    assert BeadRodModel(STIFF4, hydrodynamics="rpy").scheme == "ermak-mccammon"


def test_looping_with_hydrodynamics_is_reproducible_across_threads_and_pickling():
    # what a Dask worker gets: the pickled model (kernel rebuilt there) must give the same first passages
    import pickle

    from dnarod.wlc.looping import first_passage

    m = BeadRodModel(DiscreteWLC(50.0), hydrodynamics="rpy", dt_ns=0.5)
    a = first_passage(m, 44.0, 4, seed=3, threads=1, max_time_ms=0.05)
    b = first_passage(pickle.loads(pickle.dumps(m)), 44.0, 4, seed=3, threads=2, max_time_ms=0.05)
    assert np.array_equal(a.times_ns, b.times_ns) and a.events >= 1
    assert a.summary()["hydrodynamics"] == "rpy"
