"""Forward flux sampling (dnarod.wlc.ffs) against brute-force first passage and against itself.

A flexible 4-bond chain (l = 40 nm, l_p = 10 nm) closing to a = 8 nm closes within a few microseconds, so
both estimators of the mean closure time from equilibrium run in seconds. Tolerances are 4 standard errors
of the difference (each estimator's own stderr: the mean of the first-passage times; FFS from the flux
spread and the binomial errors of the crossing probabilities).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel
from dnarod.wlc.ffs import ffs_closure_time
from dnarod.wlc.looping import first_passage

Z = 4.0
FLEXIBLE = BeadRodModel(DiscreteWLC(40.0, lp_nm=10.0))
A_NM = 8.0


def _ffs(interfaces, seed):
    return ffs_closure_time(FLEXIBLE, A_NM, interfaces_nm=interfaces, trials=400, min_successes=200,
                            flux_trajectories=16, flux_time_us=10.0, seed=seed)


def test_ffs_closure_time_agrees_with_brute_force():
    bf, se = first_passage(FLEXIBLE, A_NM, 1000, seed=2, max_time_ms=100.0).tau_mean_ms()
    ffs = _ffs([18.0, 12.0, 8.0], seed=1)
    assert 0 < ffs.tau_stderr_ms < 0.2 * ffs.tau_ms
    assert abs(ffs.tau_ms - bf) < Z * math.hypot(ffs.tau_stderr_ms, se), (ffs.tau_ms, ffs.tau_stderr_ms, bf, se)


def test_ffs_rate_does_not_depend_on_the_interfaces():
    # the product flux x prod P_i is the same rate whatever the interfaces in between (internal consistency)
    a = _ffs([18.0, 12.0, 8.0], seed=3)
    b = _ffs([15.0, 8.0], seed=4)
    assert len(a.probabilities) == 2 and len(b.probabilities) == 1
    assert abs(a.tau_ms - b.tau_ms) < Z * math.hypot(a.tau_stderr_ms, b.tau_stderr_ms), (a.tau_ms, b.tau_ms)


def test_ffs_runs_and_checks_its_input():
    m = BeadRodModel(DiscreteWLC(50.0))
    r = ffs_closure_time(m, 5.0, trials=200, flux_trajectories=4, flux_time_us=20.0, seed=1)
    assert r.interfaces_nm[-1] == 5.0 and np.all(np.diff(r.interfaces_nm) < 0)
    assert np.all((r.probabilities > 0) & (r.probabilities <= 1))
    assert r.tau_ms == pytest.approx(1e-6 / (r.flux_per_ns * np.prod(r.probabilities)))
    assert 0 < r.tau_stderr_ms < r.tau_ms
    again = ffs_closure_time(m, 5.0, trials=200, flux_trajectories=4, flux_time_us=20.0, seed=1, threads=1)
    assert again.tau_ms == r.tau_ms
    with pytest.raises(ValueError, match="must decrease strictly and end at a_reac_nm"):
        ffs_closure_time(m, 5.0, interfaces_nm=[20.0, 30.0, 5.0])
    with pytest.raises(ValueError, match="a_reac_nm must be < the contour length"):
        ffs_closure_time(m, 60.0)


def test_ffs_replicas_take_the_error_bar_from_their_scatter():
    r = ffs_closure_time(FLEXIBLE, A_NM, interfaces_nm=[15.0, 8.0], trials=200, min_successes=100,
                         flux_trajectories=4, flux_time_us=5.0, replicas=4, seed=5)
    k = 1.0 / np.array(r.extra["replica_tau_ms"])
    assert r.extra["replicas"] == 4 and len(set(r.extra["replica_tau_ms"])) == 4  # independent streams
    assert r.tau_ms == pytest.approx(1.0 / k.mean())
    assert r.tau_stderr_ms == pytest.approx(r.tau_ms * k.std(ddof=1) / 2.0 / k.mean())
    with pytest.raises(ValueError, match="replicas must be"):
        ffs_closure_time(FLEXIBLE, A_NM, replicas=0)
