"""Estimators with honest error bars: integrated autocorrelation times and batch means.

Time averages of Brownian dynamics use batch means over independent trajectories
(:func:`batch_means_estimate`), which see slow autocorrelation tails that the automatic window cuts off.

Markov-chain samples are correlated; their standard error is sigma * sqrt(2 tau_int / n), with tau_int the
integrated autocorrelation time (in units of the sampling interval). tau_int is estimated with Sokal's
automatic windowing (Madras & Sokal 1988): the sum of the normalised autocorrelation function is cut at the
smallest window W with W >= c * tau_int(W), c = 5 by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """Normalised autocorrelation function of a 1D series (FFT, O(n log n)); rho[0] = 1."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n < 2:
        return np.ones(1)
    y = x - x.mean()
    var = float(np.dot(y, y)) / n
    if var == 0.0:
        out = np.zeros(n)
        out[0] = 1.0
        return out
    m = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(y, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n] / (n * var)
    return acf


def integrated_autocorrelation_time(x: np.ndarray, c: float = 5.0) -> float:
    """Integrated autocorrelation time tau_int = 1/2 + sum_{t>=1} rho(t), in sampling intervals.

    With this convention independent samples give tau_int = 1/2 and the variance of the mean is
    2 tau_int var / n. Series averaged over independent chains may be passed as a 2D array
    (chains, time); their autocorrelation functions are averaged.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        rho = autocorrelation(x)
    else:
        rho = np.mean([autocorrelation(row) for row in x], axis=0)
    taus = 0.5 + np.cumsum(rho[1:]) if len(rho) > 1 else np.array([0.5])
    for w, tau in enumerate(taus, start=1):
        if w >= c * tau:
            return float(max(tau, 0.5))
    return float(max(taus[-1], 0.5))


@dataclass(frozen=True)
class Estimate:
    """A value with its standard error (1 sigma)."""

    value: float
    stderr: float

    def as_dict(self) -> dict[str, float]:
        return {"value": float(self.value), "stderr": float(self.stderr)}


def mean_with_tau(series: np.ndarray) -> tuple[Estimate, float]:
    """Mean of correlated series (chains, time) with the autocorrelation-corrected standard error.

    Returns the estimate and tau_int (in sampling intervals).
    """
    s = np.atleast_2d(np.asarray(series, dtype=float))
    tau = integrated_autocorrelation_time(s)
    n = s.size
    var = float(s.var(ddof=1)) if n > 1 else 0.0
    return Estimate(float(s.mean()), float(np.sqrt(2.0 * tau * var / n))), tau


def batch_mean(values: np.ndarray) -> Estimate:
    """Mean of independent batch estimates and its standard error."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return Estimate(float(v.mean()), float("nan"))
    return Estimate(float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v))))


MIN_BATCHES = 8
"""Fewest batches from which a batch-means standard error is formed (its relative uncertainty is then
1 / sqrt(2 (batches - 1)), about 27 %)."""


def batch_counts(n_chains: int, n_time: int, min_batches: int = MIN_BATCHES) -> int:
    """Batches per chain of :func:`trajectory_batch_means`: 1 when there are at least ``min_batches``
    independent chains, else enough contiguous blocks per chain to reach ``min_batches`` batches."""
    per = 1 if n_chains >= min_batches else -(-min_batches // max(n_chains, 1))
    return max(1, min(per, n_time))


def trajectory_batch_means(series: np.ndarray, min_batches: int = MIN_BATCHES) -> np.ndarray:
    """Batch means of series (chains, time[, ...]): one batch per independent chain (its whole time
    average), or, with fewer than ``min_batches`` chains, each chain cut into equal contiguous blocks.

    The mean of independent trajectories that start in equilibrium is an exact independent estimate, whatever
    the shape of the autocorrelation function, so its scatter sees slow tails that an automatic window cuts
    off (Sokal's window stops where the sum is c tau_int, which for the bead-rod chain misses a tail still at
    ~0.06 after 10 us). Blocks within one chain are independent only when they are much longer than the
    slowest relaxation time; the whole-trajectory batches are the default for that reason.

    Returns
    -------
    ndarray
        (batches, ...) the batch averages.
    """
    s = np.asarray(series, dtype=float)
    if s.ndim < 2:
        s = s[None]
    nc, nt = s.shape[:2]
    per = batch_counts(nc, nt, min_batches)
    L = nt // per
    s = s[:, :per * L]
    return s.reshape(nc, per, L, *s.shape[2:]).mean(axis=2).reshape(nc * per, *s.shape[2:])


def batch_means_estimate(series: np.ndarray, min_batches: int = MIN_BATCHES) -> Estimate:
    """Mean of series (chains, time) with the standard error from :func:`trajectory_batch_means`:
    std(batch means) / sqrt(batches). The value is the plain mean over everything."""
    s = np.asarray(series, dtype=float)
    bm = trajectory_batch_means(s, min_batches)
    if len(bm) < 2:
        return Estimate(float(s.mean()), float("nan"))
    return Estimate(float(s.mean()), float(bm.std(ddof=1) / np.sqrt(len(bm))))
