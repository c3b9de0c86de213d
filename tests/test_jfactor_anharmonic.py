"""The anharmonic correction of the harmonic J (Gaussian importance sampling on the closed set) against
independent references: Shimada-Yamakawa's stiff-chain J, the split-chain MC, the scatter of repeats.

Statistical tests use fixed seeds and 4 sigma of the combined standard errors.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.jfactor.anharmonic import anharmonic_factor, anharmonic_j, batched_closure
from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.harmonic import Target, closure_jacobian, closure_residual, harmonic_j, kinematics
from dnarod.jfactor.mc import mc_j
from dnarod.jfactor.theory import discrete_persistence_length, shimada_yamakawa_j
from dnarod.units import PER_NM3_TO_MOLAR


def test_batched_closure_matches_the_single_chain_coordinates():
    rng = np.random.default_rng(4)
    ch = dna_chain(30, anisotropy=2.0)
    th = ch.theta0 + rng.normal(size=(3, 30, 3)) * 0.1
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    tg = Target(Q * np.sign(np.linalg.det(Q)), np.array([1.0, -2.0, 3.0]))
    for cons in ("position", "tangent", "frame"):
        for t in (None, tg):
            xi, B, cos = batched_closure(ch, th, cons, t)
            for s in range(3):
                cl = kinematics(ch, th[s])
                assert np.allclose(B[s], closure_jacobian(cons, cl, t), atol=1e-12)
                assert np.allclose(xi[s], closure_residual(cons, cl, t), atol=1e-12)
            assert np.all(np.abs(cos) <= 1 + 1e-12)


def test_anharmonic_factor_reproduces_shimada_yamakawa_at_60bp():
    """Position closure of the untwisted chain, 60 bp (L = 0.41 l_p, where SY's series is accurate): harmonic
    x E[W] against SY's J within 4 sigma of E[W] (measured 1.099(4) vs SY / harmonic 1.096)."""
    ch = dna_chain(60, bp_per_turn=None)
    h = harmonic_j(ch, "position")
    a = anharmonic_factor(ch, "position", h.classes[0].theta, samples=1000, seed=1)
    ref = shimada_yamakawa_j(ch.length_nm, discrete_persistence_length(ch)) / h.j_per_nm3
    assert a.failed == 0 and a.ess_fraction > 0.8
    assert abs(a.factor - ref) < 4 * a.stderr, (a.factor, a.stderr, ref)
    assert a.factor - 1 > 10 * a.stderr  # the correction is resolved: the harmonic J alone is low


def test_anharmonic_stderr_matches_the_scatter_of_repeats():
    """Six independent seeds: chi^2 / dof of the corrected J about their mean in [0.2, 2.5]."""
    ch = dna_chain(80, bp_per_turn=None)
    h = harmonic_j(ch, "position")
    runs = [anharmonic_j(ch, "position", samples=150, seed=s, harmonic=h) for s in range(6)]
    j = np.array([r.j_per_nm3 for r in runs])
    se = np.array([r.stderr_per_nm3 for r in runs])
    chi2 = np.sum((j - j.mean()) ** 2) / (len(j) - 1) / np.mean(se**2)
    assert 0.2 < chi2 < 2.5, chi2


def test_corrected_harmonic_matches_mc_position_200bp():
    """Position closure, 200 bp (1.36 l_p): harmonic x E[W] and the split MC agree within 4 combined sigma
    (measured 8.40(8)e-9 vs 8.76(26)e-9 nm^-3); the bare harmonic (6.22e-9) does not."""
    ch = dna_chain(200)
    r = anharmonic_j(ch, "position", samples=400, seed=2)
    mc = mc_j(ch, "position", samples=40_000, batches=6, seed=3)
    sig = math.hypot(r.stderr_per_nm3, mc.stderr_per_nm3)
    assert abs(r.j_per_nm3 - mc.j_per_nm3) < 4 * sig, (r.j_per_nm3, r.stderr_per_nm3, mc.j_per_nm3, mc.stderr_per_nm3)
    assert mc.j_per_nm3 - r.harmonic_j_per_nm3 > 4 * mc.stderr_per_nm3


@pytest.mark.slow
def test_corrected_harmonic_matches_mc_frame_300bp():
    """Frame closure (ligation), 300 bp, Lk classes 28 and 29: harmonic x E[W] (measured 4.42(5)e-9 M) and the
    Fourier-twist split MC agree within 4 combined sigma (and the MC at 400 bp, 7.40(17)e-8 M, with 7.45(14)e-8:
docs)."""
    ch = dna_chain(300)
    r = anharmonic_j(ch, "frame", samples=300, seed=1)
    mc = mc_j(ch, "frame", samples=100_000, batches=4, eps_r_nm=np.linspace(3, 9, 4),
              eps_t_rad=np.linspace(0.2, 0.6, 4), seed=1)
    sig = math.hypot(r.stderr_per_nm3, mc.stderr_per_nm3)
    assert abs(r.j_per_nm3 - mc.j_per_nm3) < 4 * sig, (r.j_per_nm3 * PER_NM3_TO_MOLAR, mc.j_per_nm3 * PER_NM3_TO_MOLAR)


def test_anharmonic_factor_input_errors():
    ch = dna_chain(40, anisotropy=2.0)
    with pytest.raises(ValueError, match="anisotropic"):
        anharmonic_factor(ch, "frame", np.zeros((40, 3)))
    with pytest.raises(ValueError, match="samples"):
        anharmonic_factor(dna_chain(40), "frame", np.zeros((40, 3)), samples=1)
