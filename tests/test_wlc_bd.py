"""Brownian dynamics of the bead-rod chain against exact equilibrium results and conservation laws.

Statistical tolerances are 4 sigma of the estimator's standard error (autocorrelation-corrected).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dnarod.units import kT_pN_nm
from dnarod.wlc import DiscreteWLC, r2_exact, sample_direct
from dnarod.wlc.bd import BeadRodModel, IntegrationError, initial_configurations, simulate
from dnarod.wlc.hydro import cylinder_friction
from dnarod.wlc.looping import first_passage, sss_theory
from dnarod.wlc.theory import sss_mfpt

Z = 4.0
CH10 = DiscreteWLC(100.0)


def within(est, exact, z=Z):
    return abs(est.value - exact) <= z * est.stderr


def test_bead_friction_reproduces_the_cylinder_drag():
    m = BeadRodModel(DiscreteWLC(150.0))
    p = 150.0 / 2.4
    nu = 0.312 + 0.565 / p - 0.1 / p**2
    zeta = 3 * math.pi * 1.0 * 150.0 / (math.log(p) + nu)
    assert cylinder_friction(150.0, 2.4, 1.0) == pytest.approx(zeta, rel=1e-12)
    assert 16 * m.friction == pytest.approx(zeta, rel=1e-12)
    assert m.friction == pytest.approx(6 * math.pi * m.bead_radius_nm, rel=1e-12)
    assert m.kT == pytest.approx(kT_pN_nm(298.15))
    assert m.com_diffusion_expected_nm2_per_ns == pytest.approx(m.kT / zeta, rel=1e-12)


def test_equilibrium_cos_and_r2_match_exact_values():
    m = BeadRodModel(CH10)  # default scheme and dt
    res = simulate(m, 100.0, n_trajectories=16, seed=1)
    assert within(res.mean_cos_bend, math.exp(-0.2)), res.mean_cos_bend
    assert within(res.r2_nm2, r2_exact(10, 10.0, CH10.mean_cos_bend))
    assert res.max_bond_rel_error < 1e-10


def test_midpoint_scheme_at_small_step_matches_too():
    m = BeadRodModel(CH10, dt_ns=0.25, scheme="midpoint")
    res = simulate(m, 40.0, n_trajectories=16, seed=2)
    assert within(res.mean_cos_bend, math.exp(-0.2)), res.mean_cos_bend


def test_without_metric_force_bd_samples_the_rigid_ensemble():
    # the Fixman correction is what makes BD agree with MC: without it <cos> drops (OpenMM: 0.811)
    m = BeadRodModel(CH10, metric=False)
    res = simulate(m, 100.0, n_trajectories=16, seed=1)
    assert math.exp(-0.2) - res.mean_cos_bend.value > 8 * res.mean_cos_bend.stderr
    assert 0.80 < res.mean_cos_bend.value < 0.815


def test_bd_distribution_collapses_on_direct_sampling():
    m = BeadRodModel(DiscreteWLC(150.0))
    bd = simulate(m, 200.0, n_trajectories=16, seed=3, bins=25)
    ex = sample_direct(m.chain, 400_000, seed=4, bins=25)
    keep = (bd.density_stderr > 0) & (ex.density_stderr > 0)
    chi2 = np.sum((bd.density[keep] - ex.density[keep]) ** 2 / (bd.density_stderr[keep] ** 2 + ex.density_stderr[keep] ** 2))
    assert chi2 < stats.chi2.ppf(0.999, keep.sum()), chi2


@pytest.mark.parametrize("scheme", ["leimkuhler-matthews", "midpoint"])
def test_centre_of_mass_diffusion_is_exact(scheme):
    m = BeadRodModel(DiscreteWLC(60.0), scheme=scheme)
    res = simulate(m, 100.0, n_trajectories=8, seed=5)
    assert within(res.com_diffusion_nm2_per_ns, m.com_diffusion_expected_nm2_per_ns)
    assert res.com_diffusion_nm2_per_ns.stderr < 0.05 * m.com_diffusion_expected_nm2_per_ns


def test_bd_stderr_matches_the_scatter_of_independent_repeats():
    # the reported stderr (batch means over trajectories) against the scatter of 16 independent repeats:
    # sd / rms(stderr) must be 1 within 4 x its uncertainty 1 / sqrt(2 * 15) = 0.18 (the windowed
    # autocorrelation estimator used before gave 1.57 for <cos> at this length in benchmarks/bd_errorbar_study.py)
    m = BeadRodModel(CH10)
    runs = [simulate(m, 10.0, n_trajectories=8, seed=100 + k) for k in range(16)]
    for get in (lambda r: r.mean_cos_bend, lambda r: r.r2_nm2, lambda r: r.com_diffusion_nm2_per_ns):
        vals = np.array([get(r).value for r in runs])
        se = math.sqrt(np.mean([get(r).stderr ** 2 for r in runs]))
        assert abs(vals.std(ddof=1) / se - 1) < Z / math.sqrt(30), (vals.std(ddof=1), se)


def test_same_seed_same_trajectories_with_one_or_two_threads():
    m = BeadRodModel(DiscreteWLC(80.0))
    a = simulate(m, 5.0, n_trajectories=3, seed=7, threads=1)
    b = simulate(m, 5.0, n_trajectories=3, seed=7, threads=2)
    assert np.array_equal(a.r_nm, b.r_nm) and np.array_equal(a.com_nm, b.com_nm)
    c = simulate(m, 5.0, n_trajectories=3, seed=8, threads=2)
    assert not np.array_equal(a.r_nm, c.r_nm)


def test_initial_configurations_are_exact_and_respect_the_radius():
    x = initial_configurations(CH10, np.arange(2000), seed=1, min_r_nm=30.0)
    bonds = np.linalg.norm(np.diff(x, axis=1), axis=2)
    assert np.allclose(bonds, 10.0, rtol=1e-12)
    assert np.all(np.linalg.norm(x[:, -1] - x[:, 0], axis=1) > 30.0)
    again = initial_configurations(CH10, np.array([5, 7]), seed=1, min_r_nm=30.0)
    assert np.array_equal(again, x[[5, 7]])


def test_bad_time_steps_give_clear_errors():
    with pytest.raises(ValueError, match="exceeds the stability limit"):
        BeadRodModel(CH10, dt_ns=100.0)
    with pytest.raises(ValueError, match="dt_ns must be > 0"):
        BeadRodModel(CH10, dt_ns=0.0)
    with pytest.raises(ValueError, match="scheme must be one of"):
        BeadRodModel(CH10, scheme="euler")
    m = BeadRodModel(CH10, dt_ns=10.0)
    with pytest.raises(IntegrationError, match=r"dt_ns=10 ns is too large.*stability limit about"):
        simulate(m, 200.0, n_trajectories=2, seed=1)


# --- loop closure ---------------------------------------------------------------------------------

def test_sss_formula_against_one_dimensional_diffusion():
    # flat density on [a, R]: MFPT from a uniform start to an absorbing a with reflecting R is (R-a)^2/(3D)
    a, R, D = 2.0, 12.0, 0.5
    r = np.linspace(a, R, 201)
    cdf = (r - a) / (R - a) * 0.7 + 0.3  # an arbitrary mass below a does not matter
    assert sss_mfpt(r, cdf, a, D) == pytest.approx((R - a) ** 2 / (3 * D), rel=1e-12)


def test_looping_resume_and_dask_give_the_same_times(tmp_path):
    m = BeadRodModel(DiscreteWLC(100.0))
    ref = first_passage(m, 15.0, 6, seed=3, threads=2)
    f = tmp_path / "fp.csv"
    first_passage(m, 15.0, 6, seed=3, threads=1, output=f)
    lines = f.read_text().splitlines()
    # simulate an interruption: three finished trajectories and a half-written line
    f.write_text("\n".join(lines[:4]) + "\n" + lines[4][:5])
    res = first_passage(m, 15.0, 6, seed=3, threads=1, output=f, resume=True)
    assert res.extra["resumed"] == 3
    assert np.array_equal(res.times_ns, ref.times_ns)
    assert len(f.read_text().splitlines()) >= 7
    with pytest.raises(ValueError, match="cannot resume"):
        first_passage(m, 10.0, 6, seed=3, output=f, resume=True)
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        dres = first_passage(m, 15.0, 6, seed=3, client=client, batch=2)
    assert np.array_equal(dres.times_ns, ref.times_ns)


def test_censored_trajectories_are_kept():
    m = BeadRodModel(DiscreteWLC(100.0))
    res = first_passage(m, 5.0, 4, max_time_ms=0.001, seed=1)
    assert res.censored.all() and res.events == 0
    s = res.summary()
    assert s["censored"] == 4 and s["events"] == 0
    assert np.all(res.times_ns == pytest.approx(1000.0))


def test_looping_summary_statistics():
    m = BeadRodModel(DiscreteWLC(100.0))
    res = first_passage(m, 15.0, 20, seed=11)
    t = res.times_ns * 1e-6
    mean, se = res.tau_mean_ms()
    assert mean == pytest.approx(t.mean()) and se == pytest.approx(t.std(ddof=1) / math.sqrt(20))
    assert res.tau_median_ms() == pytest.approx(np.sort(t)[9])
    assert set(res.summary()) == {"length_lp", "a_reac_nm", "events", "censored", "tau_mean_ms", "tau_stderr_ms",
                                  "tau_std_ms", "tau_median_ms", "dt_ns", "theory_sss_ms", "elapsed_s"}


@pytest.mark.slow
def test_two_integrators_give_the_same_closure_time():
    # a second algorithm for the kinetics: Hinch's midpoint at a small step against the default scheme
    chain = DiscreteWLC(100.0)
    lm = first_passage(BeadRodModel(chain), 25.0, 200, seed=21)
    mp = first_passage(BeadRodModel(chain, dt_ns=0.5, scheme="midpoint"), 25.0, 200, seed=22)
    (a, sa), (b, sb) = lm.tau_mean_ms(), mp.tau_mean_ms()
    assert abs(a - b) < Z * math.hypot(sa, sb), (a, sa, b, sb)
    # and a third: forward flux sampling of the same dynamics
    from dnarod.wlc.ffs import ffs_closure_time

    ffs = ffs_closure_time(BeadRodModel(chain), 25.0, trials=1000, seed=23)
    assert abs(ffs.tau_ms - a) < Z * math.hypot(ffs.tau_stderr_ms, sa), (ffs.tau_ms, ffs.tau_stderr_ms, a, sa)
    # and the SSS theory is of the same order (it is an estimate, not a bound)
    th = sss_theory(BeadRodModel(chain), 25.0, seed=1)
    assert 0.2 < th / a < 5.0


def test_bridge_crossing_removes_the_time_step_bias_of_closure_detection():
    # A flexible chain (l_p = 10 nm, 4 bonds) closing to a = 8 nm: with R tested only at the steps, tau grows
    # as sqrt(dt) (missed excursions below a); with the Brownian-bridge test a step of 4 ns agrees with a
    # 0.5 ns reference. 2000 events each: standard errors ~2.3 %, 4 sigma of the difference.
    chain = DiscreteWLC(40.0, lp_nm=10.0)

    def tau(dt, bridge):
        return first_passage(BeadRodModel(chain, dt_ns=dt), 8.0, 2000, seed=3, max_time_ms=100.0,
                             bridge=bridge).tau_mean_ms()

    (ref, sr), (big, sb), (plain, sp) = tau(0.5, True), tau(4.0, True), tau(4.0, False)
    assert abs(big - ref) < Z * math.hypot(sr, sb), (ref, sr, big, sb)
    # power: without the bridge the same step is biased high by many standard errors
    assert plain - ref > Z * math.hypot(sr, sp), (ref, sr, plain, sp)


def test_bridge_does_not_change_the_dynamics():
    # the bridge draws from its own stream: trajectories are identical until a closure is declared, so
    # bridged first-passage times are never later than the plain ones of the same trajectory
    m = BeadRodModel(DiscreteWLC(100.0))
    a = first_passage(m, 15.0, 12, seed=5, bridge=True).times_ns
    b = first_passage(m, 15.0, 12, seed=5, bridge=False).times_ns
    assert np.all(a <= b), (a, b)


def test_fallback_rate_is_judged_on_enough_fallbacks():
    # one unlucky short trajectory (4 fallbacks in 37152 steps at dt = 2 ns, l = 5 l_p) is not a too-large step;
    # a sustained rate above 1e-4 is
    m = BeadRodModel(DiscreteWLC(250.0), dt_ns=2.0)
    m.check_fallbacks(4, 37152)
    m.check_fallbacks(25, 1_000_000)
    with pytest.raises(IntegrationError, match="dt_ns=2 ns is too large"):
        m.check_fallbacks(30, 100_000)
