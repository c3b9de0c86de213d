"""Batch means over independent trajectories (dnarod.stats) against the exact variance of a mean with a slow tail.

The series is a fast AR(1) process plus a weak slow one (5 % of the variance, 200-step correlation time):
the slow part dominates the variance of the mean, while the automatic autocorrelation window stops long
before it has decayed. The exact variance of the mean of a stationary AR(1) series is known in closed form.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from dnarod.stats import batch_means_estimate, integrated_autocorrelation_time, trajectory_batch_means


def _ar1(rng, phi, var, shape):
    """Stationary AR(1) series (reps, chains, time) with marginal variance var."""
    eps = rng.normal(size=shape) * np.sqrt(var * (1 - phi * phi))
    eps[..., 0] = rng.normal(size=shape[:-1]) * np.sqrt(var)
    return lfilter([1.0], [1.0, -phi], eps, axis=-1)


def _var_of_mean(phi, var, n):
    return var / n**2 * (n * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi**n) / (1 - phi) ** 2)


def test_batch_means_see_the_slow_tail_that_the_window_cuts():
    rng = np.random.default_rng(5)
    reps, chains, n = 120, 16, 5000
    fast, slow = (0.5, 0.95), (0.995, 0.05)
    x = _ar1(rng, *fast, (reps, chains, n)) + _ar1(rng, *slow, (reps, chains, n))
    exact = (_var_of_mean(fast[0], fast[1], n) + _var_of_mean(slow[0], slow[1], n)) / chains
    se2 = np.array([batch_means_estimate(x[k]).stderr ** 2 for k in range(reps)])
    # mean of se^2 is unbiased for the variance of the mean; its relative error is sqrt(2 / (15 * 120)) = 3.3 %
    assert abs(se2.mean() / exact - 1) < 4 * np.sqrt(2 / ((chains - 1) * reps)), se2.mean() / exact
    # the scatter of the replicate means agrees too (relative error of a variance from 120 values: 13 %)
    means = x.mean(axis=(1, 2))
    assert abs(means.var(ddof=1) / exact - 1) < 4 * np.sqrt(2 / (reps - 1))
    # the windowed autocorrelation time misses most of it (the reason for batch means)
    win = np.mean([2 * integrated_autocorrelation_time(x[k]) * x[k].var() / x[k].size for k in range(10)])
    assert win < 0.5 * exact, win / exact


def test_few_trajectories_are_cut_into_blocks():
    x = np.arange(2 * 100, dtype=float).reshape(2, 100)
    b = trajectory_batch_means(x)
    assert b.shape == (8,)  # 2 chains x 4 blocks of 25
    assert b[0] == np.mean(np.arange(25)) and b[4] == np.mean(np.arange(100, 125))
    many = trajectory_batch_means(np.ones((9, 10, 3)))
    assert many.shape == (9, 3)
    assert np.isnan(batch_means_estimate(np.ones((1, 1))).stderr)
