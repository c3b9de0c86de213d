"""Debye-Hueckel electrostatics against exact line-charge results and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import exp1, k0

from dnarod.electrostatics import (
    DebyeHuckel,
    bjerrum_length_nm,
    debye_length_nm,
    dna_charge_e_per_nm,
    line_charges,
    water_relative_permittivity,
)


def test_screening_constants():
    assert water_relative_permittivity(298.15) == pytest.approx(78.30, abs=0.02)
    # e^2 / (4 pi eps0 k_B) = 1.67101e-5 m K
    assert bjerrum_length_nm(298.15) == pytest.approx(1.67101e-5 / (78.303 * 298.15) * 1e9, rel=1e-4)
    # the familiar 0.304 / sqrt(I [M]) nm at 25 C
    for I in (10.0, 25.0, 100.0):
        assert debye_length_nm(I) == pytest.approx(0.304 / math.sqrt(I / 1000.0), rel=0.01)
    assert debye_length_nm(0.0) == math.inf
    # Manning: effective charge e / l_B
    assert dna_charge_e_per_nm("manning") == pytest.approx(1.0 / bjerrum_length_nm(), rel=1e-12)
    assert dna_charge_e_per_nm("bare") == pytest.approx(2 / 0.34)


@pytest.mark.parametrize("h", [0.2, 0.1, 0.05])
def test_parallel_lines_converge_to_k0(h):
    # energy per length of two parallel line charges: 2 l_B nu1 nu2 K0(d / lambda) kT
    dh = DebyeHuckel(25.0, cutoff_debye=40.0)
    lam, d = dh.debye_length_nm, 2.5
    L = 80 * lam
    s = np.arange(0.0, L + h / 2, h)
    x1 = np.c_[np.zeros_like(s), np.zeros_like(s), s]
    x2 = x1 + [d, 0, 0]
    q = line_charges(s, 1.0)
    mid = np.abs(s - L / 2) < 10 * lam
    e, _ = dh.external_energy_forces(x1[mid], q[mid], x2, q)
    exact = 2 * dh.bjerrum_length_nm * k0(d / lam)
    # trapezoidal quadrature of a smooth kernel: error far below 1e-3 once h < d / 10
    assert e / q[mid].sum() == pytest.approx(exact, rel=2e-3 if h > 0.1 else 2e-4)


def test_straight_rod_self_energy_matches_the_line_charge_result():
    # E_self / L = nu^2 l_B E1(delta / lambda) for a long rod with the |s - s'| < delta pairs excluded;
    # delta halfway between nodes makes the node sum the midpoint rule of that integral (second order)
    h = 0.04
    dh = DebyeHuckel(10.0, cutoff_debye=12.0, exclude_nm=50.5 * h)
    lam = dh.debye_length_nm
    s = np.arange(0.0, 120 * lam, h)
    x = np.c_[np.zeros_like(s), np.zeros_like(s), s]
    q = line_charges(s, dh.line_charge)
    e, f = dh.self_energy_forces(x, q, s)
    # subtract the end effects with two lengths: the difference is bulk only
    s2 = s[: len(s) // 2]
    e2, _ = dh.self_energy_forces(x[: len(s2)], q[: len(s2)], s2)
    per_length = (e - e2) / (s[-1] - s2[-1])
    assert per_length == pytest.approx(dh.line_charge**2 * dh.bjerrum_length_nm * exp1(50.5 * h / lam), rel=2e-3)
    # the middle of a straight rod feels no net force
    assert np.abs(f[len(s) // 2]).max() < 1e-9


def test_forces_are_minus_the_energy_gradient_and_jacobian():
    rng = np.random.default_rng(3)
    x = rng.random((60, 3)) * 8.0
    q = rng.random(60) - 0.4
    dh = DebyeHuckel(50.0, exclude_nm=0.0)
    e, f = dh.self_energy_forces(x, q)
    jac = dh.self_force_jacobian(x, q)
    h = 1e-6
    for i in (0, 31):
        for a in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, a] += h
            xm[i, a] -= h
            ep, fp = dh.self_energy_forces(xp, q)
            em, fm = dh.self_energy_forces(xm, q)
            assert -(ep - em) / (2 * h) == pytest.approx(f[i, a], rel=1e-6, abs=1e-9)
            np.testing.assert_allclose((fp - fm).ravel() / (2 * h), jac[:, 3 * i + a], rtol=1e-5, atol=1e-8)
    y = rng.random((10, 3)) * 8.0 + 10
    qy = rng.random(10)
    e, f = dh.external_energy_forces(x, q, y, qy)
    xp = x.copy()
    xp[5, 1] += h
    xm = x.copy()
    xm[5, 1] -= h
    fd = -(dh.external_energy_forces(xp, q, y, qy)[0] - dh.external_energy_forces(xm, q, y, qy)[0]) / (2 * h)
    assert fd == pytest.approx(f[5, 1], rel=1e-6)


def test_screening_limits():
    rng = np.random.default_rng(1)
    x = rng.random((50, 3)) * 10
    q = np.ones(50)
    # infinite ionic strength: no interaction at all
    e, f = DebyeHuckel(1e12).self_energy_forces(x, q)
    assert abs(e) < 1e-300 and not f.any()
    # lower salt, longer range, more repulsion
    energies = [DebyeHuckel(I).self_energy_forces(x, q)[0] for I in (100.0, 25.0, 10.0)]
    assert energies[0] < energies[1] < energies[2]


def test_bad_input():
    with pytest.raises(ValueError, match="ionic_strength_mM must be >= 0"):
        DebyeHuckel(-5.0)
    with pytest.raises(ValueError, match="temperature_K must be > 0"):
        DebyeHuckel(10.0, temperature_K=0.0)
    with pytest.raises(ValueError, match="charges need positions"):
        DebyeHuckel(10.0).self_energy_forces(None, np.ones(3))
    with pytest.raises(ValueError, match="charges_e must have shape"):
        DebyeHuckel(10.0).self_energy_forces(np.zeros((3, 3)), np.ones(4))
    with pytest.raises(ValueError, match="charge_model must be one of"):
        DebyeHuckel(10.0, charge_model="stigter-1977")
    with pytest.raises(ValueError, match="needs charge_e_per_nm"):
        DebyeHuckel(10.0, charge_model="user")


# --- the discrete chain (pivot MC and BD) ---------------------------------------------------------------

def _reweighted_r2(chain, dh, n, seed):
    """<R^2> with electrostatics by reweighting exact phantom samples with exp(-E_elec): a second algorithm."""
    from dnarod import _core
    from dnarod.wlc.bd import initial_configurations

    x = initial_configurations(chain, np.arange(n), seed=seed)
    e = np.asarray(_core.chain_elec_energy(x, dh.chain_kernel_args(chain.segment_nm), 0))
    w = np.exp(-(e - e.min()))
    r2 = np.sum((x[:, -1] - x[:, 0]) ** 2, axis=1)
    m = float(np.sum(w * r2) / w.sum())
    # delta-method standard error of the ratio estimator
    se = float(np.sqrt(np.sum(w**2 * (r2 - m) ** 2)) / w.sum())
    return m, se


def test_chain_electrostatics_pivot_and_bd_agree_with_reweighting():
    from dnarod.wlc import DiscreteWLC, r2_exact, sample_pivot
    from dnarod.wlc.bd import BeadRodModel, simulate

    chain = DiscreteWLC(100.0)
    dh = DebyeHuckel(2.0)  # lambda_D = 6.8 nm: a visible swelling
    ref, se = _reweighted_r2(chain, dh, 200_000, seed=5)
    phantom = r2_exact(10, 10.0, chain.mean_cos_bend)
    assert ref - phantom > 10 * se  # the interaction matters here
    mc = sample_pivot(chain, 100_000, seed=6, electrostatics=dh)
    assert abs(mc.r2_nm2.value - ref) < 4 * math.hypot(mc.r2_nm2.stderr, se), (mc.r2_nm2, ref, se)
    bd = simulate(BeadRodModel(chain, electrostatics=dh), 100.0, n_trajectories=16, seed=7)
    assert abs(bd.r2_nm2.value - ref) < 4 * math.hypot(bd.r2_nm2.stderr, se), (bd.r2_nm2, ref, se)


def test_chain_electrostatics_screening_limit():
    from dnarod import _core
    from dnarod.wlc import DiscreteWLC
    from dnarod.wlc.bd import initial_configurations

    x = initial_configurations(DiscreteWLC(100.0), np.arange(50), seed=1)
    e_high = np.asarray(_core.chain_elec_energy(x, DebyeHuckel(1e9).chain_kernel_args(10.0), 0))
    e_low = np.asarray(_core.chain_elec_energy(x, DebyeHuckel(10.0).chain_kernel_args(10.0), 0))
    assert np.all(np.abs(e_high) < 1e-12) and np.all(e_low >= 0) and e_low.max() > 0
    nq, qp, kappa, cutoff, lb, ex = DebyeHuckel(10.0).chain_kernel_args(10.0)
    assert nq * qp == pytest.approx(DebyeHuckel(10.0).line_charge * 10.0)
    assert ex == 1 and nq >= 2 * 10.0 / DebyeHuckel(10.0).debye_length_nm
