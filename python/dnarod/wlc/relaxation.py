"""End-to-end vector relaxation of a chain from independent equilibrium trajectories.

C(t) = <R(t) . R(0)> / <R^2> is estimated from each trajectory's time average over all pairs of records
t apart (no mean subtracted: <R> = 0 by symmetry, so each lag is unbiased) and averaged over the
trajectories. Its longest relaxation time tau_1 comes from a straight-line fit of ln C(t) over the lags where
C lies between ``c_hi`` (0.4) and ``c_lo`` (0.1), weighted by (C / sd C)^2: past the fast modes and before
the noise dominates. The integrated time is int_0^t_c C dt (trapezoids up to the first lag with C < c_lo)
plus the exponential tail C(t_c) tau_1. Both errors are jackknife errors over the independent trajectories
(leave one out, the fit window fixed by the full average), i.e. from the scatter of the trajectories, which
sees slow tails that a windowed autocorrelation sum cuts off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dnarod import _validate as v
from dnarod.stats import Estimate

C_HI = 0.4
"""Upper end of the fit window of ln C(t): above it the faster modes still contribute."""
C_LO = 0.1
"""Lower end of the fit window: below it the noise of C dominates (with 16 trajectories of 40 tau a window
to 0.05 biased tau_1 by +5.6 +- 2 % on an exact Ornstein-Uhlenbeck series, to 0.1 by +0.9 +- 1.1 %)."""
MIN_TRAJECTORIES = 4
"""Fewest independent trajectories from which a jackknife error is formed."""


@dataclass(frozen=True)
class Relaxation:
    """End-to-end vector relaxation.

    Attributes
    ----------
    tau1_ns : Estimate
        Longest relaxation time from the fit of ln C(t) in the window, with its jackknife error (ns).
    tau_int_ns : Estimate
        Integrated time int_0^inf C(t) dt (trapezoids to the window's end, exponential tail beyond), ns.
    lag_ns : ndarray
        Lags of C (ns).
    c : ndarray
        C(t) averaged over the trajectories.
    c_stderr : ndarray
        Its standard error from the scatter of the trajectories.
    window_ns : tuple of float
        First and last lag of the fit (ns).
    n_trajectories : int
    duration_over_tau1 : float
        Length of each trajectory in units of tau_1 (the fit is reliable from ~30 on).
    """

    tau1_ns: Estimate
    tau_int_ns: Estimate
    lag_ns: np.ndarray
    c: np.ndarray
    c_stderr: np.ndarray
    window_ns: tuple[float, float]
    n_trajectories: int
    duration_over_tau1: float

    def summary(self) -> dict[str, float]:
        """JSON-ready numbers."""
        return {"tau1_ns": self.tau1_ns.value, "tau1_stderr_ns": self.tau1_ns.stderr,
                "tau_int_ns": self.tau_int_ns.value, "tau_int_stderr_ns": self.tau_int_ns.stderr,
                "window_start_ns": self.window_ns[0], "window_end_ns": self.window_ns[1],
                "n_trajectories": self.n_trajectories, "duration_over_tau1": self.duration_over_tau1}


def _lag_products(r: np.ndarray, max_lag: int) -> np.ndarray:
    """(trajectories, max_lag) time averages of R(s + t) . R(s) over s, by FFT."""
    nt = r.shape[1]
    m = 1 << (2 * nt - 1).bit_length()
    f = np.fft.rfft(r, m, axis=1)
    acf = np.fft.irfft(np.sum(f * np.conj(f), axis=2), m, axis=1)[:, :max_lag]
    return acf / (nt - np.arange(max_lag))[None, :]


def _window(c: np.ndarray, c_hi: float, c_lo: float) -> tuple[int, int]:
    below_hi = np.flatnonzero(c < c_hi)
    below_lo = np.flatnonzero(c < c_lo)
    if len(below_hi) == 0 or len(below_lo) == 0:
        raise ValueError(f"C(t) does not fall from {c_hi:g} to below {c_lo:g} within the trajectories (its last value "
                         f"is {c[-1]:.3g}): run longer trajectories (>= 30 relaxation times)")
    i0, i1 = int(below_hi[0]), int(below_lo[0])
    if i1 - i0 < 3:
        raise ValueError(f"only {i1 - i0} lag(s) between C = {c_hi:g} and C = {c_lo:g}: record more often")
    return i0, i1


def _times(c: np.ndarray, lag: np.ndarray, i0: int, i1: int, w: np.ndarray) -> tuple[float, float]:
    """(tau_1, tau_int) of one average C over the window [i0, i1), ln C fitted with weights w."""
    seg = c[i0:i1]
    if np.any(seg <= 0.0):
        return float("nan"), float("nan")
    slope = np.polyfit(lag[i0:i1], np.log(seg), 1, w=w)[0]
    tau1 = -1.0 / slope if slope < 0 else float("inf")
    tau_int = float(np.trapezoid(c[:i1 + 1], lag[:i1 + 1]) + c[i1] * tau1)
    return float(tau1), tau_int


def end_to_end_relaxation(r_nm: np.ndarray, record_ns: float, *, c_hi: float = C_HI, c_lo: float = C_LO,
                          max_lag_fraction: float = 0.5, weighted: bool = True) -> Relaxation:
    """tau_1 and the integrated time of the end-to-end vector autocorrelation.

    Parameters
    ----------
    r_nm : ndarray
        (trajectories, records, 3) end-to-end vectors R = x_N - x_0 (nm) of independent equilibrium
        trajectories, records ``record_ns`` apart.
    record_ns : float
        Time between records (ns).
    c_hi, c_lo : float
        The fit window of ln C(t): from the first lag with C < c_hi to the first with C < c_lo.
    max_lag_fraction : float
        Longest lag used, as a fraction of the trajectory length.
    weighted : bool
        Weight the fit of ln C by (C / sd C)^2 (default; sd C from the scatter of the trajectories), else
        unweighted (on the OU series of the module tests the weights halve the scatter of tau_1 at c_lo = 0.05).

    Returns
    -------
    Relaxation

    Raises
    ------
    ValueError
        On bad shapes or parameters, or when C(t) does not reach ``c_lo`` (trajectories too short).
    """
    r = np.asarray(r_nm, dtype=float)
    if r.ndim != 3 or r.shape[2] != 3:
        raise ValueError(f"r_nm must have shape (trajectories, records, 3), got {r.shape}")
    ntr, nt = r.shape[:2]
    if ntr < MIN_TRAJECTORIES:
        raise ValueError(f"r_nm must hold at least {MIN_TRAJECTORIES} independent trajectories (jackknife error), "
                         f"got {ntr}")
    if not np.all(np.isfinite(r)):
        raise ValueError("r_nm holds non-finite values")
    dt = v.positive("record_ns", record_ns, "ns")
    v.in_range("c_hi", c_hi, 0.0, 1.0, lo_open=True, hi_open=True)
    v.in_range("c_lo", c_lo, 0.0, c_hi, lo_open=True, hi_open=True)
    v.in_range("max_lag_fraction", max_lag_fraction, 0.0, 1.0, lo_open=True)
    max_lag = max(2, int(nt * max_lag_fraction))
    prod = _lag_products(r, max_lag)                 # (trajectories, lags)
    r2 = np.mean(np.sum(r * r, axis=2), axis=1)      # <R^2> of each trajectory
    lag = np.arange(max_lag) * dt
    c = prod.mean(axis=0) / r2.mean()
    i0, i1 = _window(c, c_hi, c_lo)
    i1 = min(i1, max_lag - 1)
    # the error of C itself from the scatter of the trajectories' normalised lag products
    c_se = (prod / r2.mean()).std(axis=0, ddof=1) / np.sqrt(ntr)
    # weights 1 / sd(ln C) = C / sd(C), fixed by the full average (the same for every jackknife replica)
    w = c[i0:i1] / np.maximum(c_se[i0:i1], 1e-300) if weighted else np.ones(i1 - i0)
    tau1, tau_int = _times(c, lag, i0, i1, w)
    # jackknife over trajectories: each leave-one-out average is fitted in the same window
    tot_p, tot_r2 = prod.sum(axis=0), r2.sum()
    jk = np.array([_times((tot_p - prod[k]) / (tot_r2 - r2[k]), lag, i0, i1, w) for k in range(ntr)])
    if not np.all(np.isfinite(jk)):
        raise ValueError("C(t) of a leave-one-out average is not positive in the fit window: run more or longer "
                         "trajectories")
    jk_se = np.sqrt((ntr - 1) / ntr * np.sum((jk - jk.mean(axis=0)) ** 2, axis=0))
    return Relaxation(tau1_ns=Estimate(tau1, float(jk_se[0])), tau_int_ns=Estimate(tau_int, float(jk_se[1])),
                      lag_ns=lag, c=c, c_stderr=c_se, window_ns=(float(lag[i0]), float(lag[i1])),
                      n_trajectories=ntr, duration_over_tau1=float(nt * dt / tau1))
