"""The split MC's default tolerance windows (issue 13): unbiased against harmonic x E[W] where J(eps) is
strongly convex (200 bp), convergent as the windows shrink, and the curvature check on windows that are too wide.

Statistical tests use fixed seeds and 4 sigma of the combined standard errors.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from dnarod.jfactor.anharmonic import anharmonic_j
from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.mc import MAX_CURVATURE, default_windows, mc_j, window_intercepts


def test_default_windows_scale_with_the_bending_moment():
    """eps_t,max = 1.85 / (2 pi l_p / L) up to 0.6 rad; eps_r,max = 0.08 L; five windows from 0.375 of the largest."""
    for n, et_max in ((150, 0.30), (200, 0.40), (300, 0.6), (600, 0.6)):
        ch = dna_chain(n)
        er, et = default_windows(ch)
        assert et.max() == pytest.approx(et_max, abs=0.006), n
        assert er.max() == pytest.approx(0.08 * ch.length_nm) and er.size == et.size == 5
        assert et.min() / et.max() == pytest.approx(0.375) and er.min() / er.max() == pytest.approx(0.375)
    with pytest.raises(ValueError, match="fit"):
        mc_j(dna_chain(20), "tangent", samples=10, fit="cubic")
    r = mc_j(dna_chain(40), "position", samples=500, batches=2, seed=1, sampler="numpy")
    assert window_intercepts(r) == pytest.approx(r.batch_j)
    with pytest.raises(ValueError, match="select"):
        window_intercepts(r, [0, 7])


def _mc(ch, cons, samples, batches, seed, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # the default windows must pass the curvature check
        return mc_j(ch, cons, samples=samples, batches=batches, seed=seed, **kw)


def test_default_split_mc_matches_corrected_harmonic_tangent_200bp():
    """Tangent closure at 200 bp, where J(eps) rises by ~1.8x from 0 to 0.6 rad: the default windows (0.15-0.40
    rad) agree with harmonic x E[W] within 4 combined sigma (8 x 1e5 half chains: 1.50(12)e-9 vs 1.447(37)e-9 M; with
    16 x 4e5 half chains 1.474(64)e-9 vs 1.475(18)e-9 M, docs/jfactor.md section 4)."""
    ch = dna_chain(200)
    a = anharmonic_j(ch, "tangent", samples=300, seed=1)
    r = _mc(ch, "tangent", 100_000, 6, 1)
    assert r.curvature < MAX_CURVATURE
    sig = math.hypot(a.stderr_per_nm3, r.stderr_per_nm3)
    assert abs(r.j_per_nm3 - a.j_per_nm3) < 4 * sig, (r.j_per_nm3, r.stderr_per_nm3, a.j_per_nm3, a.stderr_per_nm3)
    assert r.stderr_per_nm3 < 0.12 * r.j_per_nm3


@pytest.mark.slow
def test_default_split_mc_matches_corrected_harmonic_frame_200bp():
    """Frame closure (Fourier twist) at 200 bp, Lk 19: default windows against harmonic x E[W], 4 combined sigma
    (measured 3.42(65)e-9 with 8 x 1e5 half chains, 3.62(23)e-9 with 16 x 4e5, vs 3.55(6)e-9 M)."""
    ch = dna_chain(200)
    a = anharmonic_j(ch, "frame", samples=300, seed=1)
    r = _mc(ch, "frame", 200_000, 8, 2)
    sig = math.hypot(a.stderr_per_nm3, r.stderr_per_nm3)
    assert abs(r.j_per_nm3 - a.j_per_nm3) < 4 * sig, (r.j_per_nm3, r.stderr_per_nm3, a.j_per_nm3, a.stderr_per_nm3)
    assert r.stderr_per_nm3 < 0.15 * r.j_per_nm3


def test_mc_j_converges_as_the_windows_shrink():
    """Tangent closure at 300 bp: one run over the default windows, the same halved and doubled. The intercept
    of the halved set agrees with the default set's (paired batch by batch: the same pairs) within 4 sigma of
    the paired difference; the doubled set (up to 1.2 rad, 16 nm) is flagged by the curvature check."""
    ch = dna_chain(300)
    er, et = default_windows(ch)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = mc_j(ch, "tangent", samples=60_000, batches=6, seed=4, eps_r_nm=np.concatenate([er / 2, er]),
                 eps_t_rad=np.concatenate([et / 2, et]))
    assert not caught, [str(w.message) for w in caught]
    half, full = window_intercepts(r, range(5)), window_intercepts(r, range(5, 10))
    d = full - half
    assert abs(d.mean()) < 4 * d.std(ddof=1) / math.sqrt(d.size), (full.mean(), half.mean(), d.std(ddof=1))
    assert half.std(ddof=1) / math.sqrt(half.size) < 0.2 * half.mean()  # the halved set still resolves J
    q = window_intercepts(r, range(5, 10), fit="quartic") - full  # the eps^4 term is not needed on the default set
    assert abs(q.mean()) < 4 * q.std(ddof=1) / math.sqrt(q.size), (q.mean(), full.mean())
    # measured: default 1.929(49)e-8, halved 1.927(270)e-8 M; doubled 2.01(7)e-8 M (harmonic x E[W] 1.995(34)e-8:
    # the check is conservative) with curvature 0.47(1)
    with pytest.warns(RuntimeWarning, match="too wide"):
        wide = mc_j(ch, "tangent", samples=20_000, batches=6, seed=4, eps_r_nm=2 * er, eps_t_rad=2 * et)
    assert wide.curvature > MAX_CURVATURE
