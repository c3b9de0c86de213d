"""Estimators with honest error bars: integrated autocorrelation times and batch means.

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
