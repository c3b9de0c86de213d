"""The rod's end loads as atomic forces (dnarod.md.loads): exact resultants, least norm, bad input. No OpenMM."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.md.loads import PN_TO_KJ_MOL_NM, distribute_load, resultants
from dnarod.units import AVOGADRO_PER_MOL


def _atoms(rng, n=40):
    # a base-pair-sized blob of atoms (nm), away from the origin so that the moment arm matters
    return np.array([3.0, -2.0, 1.5]) + 0.5 * rng.standard_normal((n, 3))


@pytest.mark.parametrize("weighted", [False, True])
def test_resultants_equal_the_rod_load(weighted):
    rng = np.random.default_rng(17)
    x = _atoms(rng)
    F = np.array([7.07, -5.60, 2.34])
    T = np.array([-2.74, 13.2, -36.3])
    c = x.mean(axis=0) + np.array([0.2, 0.4, -0.3])  # clamp point off the atoms' centroid
    w = rng.uniform(1, 16, len(x)) if weighted else None
    load = distribute_load(x, F, T, c, weights=w)
    f_sum, m_sum = resultants(x, load.forces_pN, c)
    assert np.linalg.norm(f_sum - F) <= 1e-9 * np.linalg.norm(F)
    assert np.linalg.norm(m_sum - T) <= 1e-9 * np.linalg.norm(T)


def test_least_norm_agrees_with_pseudoinverse():
    # independent algorithm: minimum-norm solution of the 6 x 3n constraint system by SVD (numpy lstsq)
    rng = np.random.default_rng(3)
    x = _atoms(rng, 25)
    F, T, c = rng.standard_normal(3), rng.standard_normal(3) * 10, rng.standard_normal(3)
    B = np.zeros((6, 3 * len(x)))
    for i, xi in enumerate(x):
        B[0:3, 3 * i:3 * i + 3] = np.eye(3)
        r = xi - c
        B[3:6, 3 * i:3 * i + 3] = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    ref = np.linalg.lstsq(B, np.concatenate([F, T]), rcond=None)[0].reshape(-1, 3)
    got = distribute_load(x, F, T, c).forces_pN
    assert np.abs(got - ref).max() <= 1e-10 * np.abs(ref).max()


def test_mass_weighting_gives_forces_proportional_to_mass():
    rng = np.random.default_rng(5)
    x = _atoms(rng, 12)
    w = rng.uniform(1, 30, len(x))
    # a pure force through the weighted centroid is a uniform acceleration field: f_i / w_i constant
    g = (w[:, None] * x).sum(0) / w.sum()
    load = distribute_load(x, [1.0, 2.0, 0], [0, 0, 0], g, weights=w)
    acc = load.forces_pN / w[:, None]
    assert np.allclose(acc, acc[0], rtol=0, atol=1e-12)


def test_unit_conversion():
    # 1 pN = 1e-12 N; x N_A per mol; x 1e-9 m/nm; / 1e3 J/kJ
    assert PN_TO_KJ_MOL_NM == pytest.approx(AVOGADRO_PER_MOL * 1e-24, rel=1e-12)
    assert PN_TO_KJ_MOL_NM == pytest.approx(0.602214, rel=1e-6)


def test_bad_input():
    rng = np.random.default_rng(0)
    x = _atoms(rng, 5)
    with pytest.raises(ValueError, match="positions_nm"):
        distribute_load(x[:2], [0, 0, 1], [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="one line"):
        line = np.outer(np.arange(5.0), [1.0, 1.0, 0.0])
        distribute_load(line, [0, 0, 1], [1, 1, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="weights"):
        distribute_load(x, [0, 0, 1], [0, 0, 0], [0, 0, 0], weights=-np.ones(5))
    with pytest.raises(ValueError, match="force_pN"):
        distribute_load(x, [0, np.nan, 1], [0, 0, 0], [0, 0, 0])


def test_clear_error_without_openmm(monkeypatch):
    import sys

    from dnarod.md import system

    monkeypatch.setitem(sys.modules, "openmm", None)  # import openmm now raises ImportError
    assert not system.openmm_available()
    with pytest.raises(ImportError, match=r"dnarod\[md\]"):
        system.require_openmm()
