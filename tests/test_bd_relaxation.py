"""The end-to-end vector relaxation estimator (dnarod.wlc.relaxation) on processes with known times.

* An exact 3D Ornstein-Uhlenbeck series (C(t) = exp(-t/tau)): tau_1 and tau_int within 4 sigma of tau, and
  the jackknife errors against the scatter of independent repeats.
* The rigid dumbbell (one bond, two beads), whose end-to-end unit vector diffuses on the sphere:
  C(t) = exp(-2 D_r t), D_r = 2 kT (1/zeta - M_perp(b)) / b^2 with M_perp the transverse RPY coupling
  (1 + 2 a^2 / (3 b^2)) / (8 pi eta b) (zero freely draining), i.e. tau = zeta b^2 / (4 kT) freely draining.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.relaxation import end_to_end_relaxation

SIGMA = 4.0


def _ou(rng: np.random.Generator, ntr: int, nt: int, h: float, tau: float) -> np.ndarray:
    a = math.exp(-h / tau)
    x = np.empty((ntr, nt, 3))
    x[:, 0] = rng.standard_normal((ntr, 3))
    z = rng.standard_normal((ntr, nt, 3)) * math.sqrt(1.0 - a * a)
    for i in range(1, nt):
        x[:, i] = a * x[:, i - 1] + z[:, i]
    return x


def test_ornstein_uhlenbeck_time_and_error_bars():
    rng = np.random.default_rng(11)
    tau = 2.0
    res = [end_to_end_relaxation(_ou(rng, 16, 800, 0.1, tau), 0.1) for _ in range(40)]
    t1 = np.array([r.tau1_ns.value for r in res])
    se1 = np.array([r.tau1_ns.stderr for r in res])
    ti = np.array([r.tau_int_ns.value for r in res])
    sei = np.array([r.tau_int_ns.stderr for r in res])
    # one run against the exact time
    assert abs(t1[0] - tau) < SIGMA * se1[0]
    assert abs(ti[0] - tau) < SIGMA * sei[0]
    # the mean of 40 independent runs (stderr 1.6 % for tau_1) is unbiased
    assert abs(t1.mean() - tau) < SIGMA * t1.std(ddof=1) / math.sqrt(len(t1))
    assert abs(ti.mean() - tau) < SIGMA * ti.std(ddof=1) / math.sqrt(len(ti))
    # jackknife errors against the scatter of the repeats: ratio 1 within 4 / sqrt(2 (40 - 1)) = 0.45
    # (measured 0.81 for tau_1 and 0.83 for tau_int: the jackknife is slightly conservative)
    tol = SIGMA / math.sqrt(2 * (len(t1) - 1))
    assert abs(t1.std(ddof=1) / math.sqrt(np.mean(se1**2)) - 1.0) < tol
    assert abs(ti.std(ddof=1) / math.sqrt(np.mean(sei**2)) - 1.0) < tol
    r = res[0]
    assert r.c[0] == pytest.approx(1.0, rel=0.05)
    assert r.window_ns[0] == pytest.approx(tau * math.log(1 / 0.4), abs=3 * 0.1 + 0.3)
    assert 30 < r.duration_over_tau1 < 50


@pytest.mark.parametrize("hydro", ["none", "rpy"])
def test_dumbbell_rotational_relaxation_time(hydro):
    from dnarod.wlc.bd import BeadRodModel, simulate

    b = 10.0
    chain = DiscreteWLC(b, segment_nm=b, lp_nm=b / 2, stiffness=0.0)
    kw = {"hydro_radius_nm": 2.5} if hydro == "rpy" else {}
    m = BeadRodModel(chain, hydrodynamics=hydro, scheme="ermak-mccammon", dt_ns=1.0, **kw)
    m_perp = 0.0 if hydro == "none" else (1 + 2 * m.bead_radius_nm**2 / (3 * b * b)) / (8 * math.pi * m.eta * b)
    tau = 1.0 / (2.0 * 2.0 * m.kT * (1.0 / m.friction - m_perp) / b**2)   # 153 ns FD, 356 ns RPY (a = 2.5 nm)
    r = simulate(m, 40 * tau / 1000.0, n_trajectories=48, record_ns=round(tau / 40), keep_positions=True, seed=7)
    res = end_to_end_relaxation(r.positions_nm[:, :, 1] - r.positions_nm[:, :, 0], r.record_ns)
    assert res.tau1_ns.stderr < 0.08 * tau
    assert abs(res.tau1_ns.value - tau) < SIGMA * res.tau1_ns.stderr
    assert abs(res.tau_int_ns.value - tau) < SIGMA * res.tau_int_ns.stderr


def test_bad_input_is_named():
    rng = np.random.default_rng(0)
    x = _ou(rng, 8, 400, 0.1, 1.0)
    with pytest.raises(ValueError, match="r_nm must have shape"):
        end_to_end_relaxation(x[..., :2], 0.1)
    with pytest.raises(ValueError, match="at least 4 independent trajectories"):
        end_to_end_relaxation(x[:3], 0.1)
    with pytest.raises(ValueError, match="record_ns"):
        end_to_end_relaxation(x, -1.0)
    with pytest.raises(ValueError, match="c_lo"):
        end_to_end_relaxation(x, 0.1, c_lo=0.5)
    with pytest.raises(ValueError, match="run longer trajectories"):
        end_to_end_relaxation(_ou(rng, 8, 400, 0.1, 100.0), 0.1)
    bad = x.copy()
    bad[0, 5, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        end_to_end_relaxation(bad, 0.1)
