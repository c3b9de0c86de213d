"""The compiled free-chain sampler of the J factors (src/jfactor): thread-count independence, the same
distribution as the NumPy reference, and the MC J it feeds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.jfactor.chain import dna_chain, sample_end_frames
from dnarod.jfactor.mc import end_frames, mc_j, rust_sampler_available
from dnarod.units import PER_NM3_TO_MOLAR

pytestmark = pytest.mark.skipif(not rust_sampler_available(), reason="dnarod._core without the J-factor sampler")


def test_seeded_frames_do_not_depend_on_the_thread_count():
    ch = dna_chain(40, anisotropy=2.0)
    a = end_frames(ch, 5000, 11, 3, threads=1)
    b = end_frames(ch, 5000, 11, 3, threads=2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = end_frames(ch, 5000, 11, 4, threads=2)
    assert not np.array_equal(a[1], c[1])
    Q = a[0]
    assert np.allclose(np.einsum("nji,njk->nik", Q, Q), np.eye(3), atol=1e-12)


def test_rust_and_numpy_samplers_give_the_same_end_frame_moments():
    """<R^2>, <t_n . e3>, <tr Q_n> and <Q_n[0, 1]> (twist-sensitive) of a 60-step twisted anisotropic chain with
    an intrinsic bend: the two exact samplers agree within 4 sigma (independent samples of 4e4 each)."""
    ch = dna_chain(60, anisotropy=3.0, intrinsic_bend=np.array([0.01, -0.02]))
    Qr, rr = end_frames(ch, 40_000, 2, 0, threads=2)
    Qn, rn = sample_end_frames(ch, 40_000, np.random.default_rng(2))
    for f in (lambda Q, r: (r * r).sum(1), lambda Q, r: Q[:, 2, 2], lambda Q, r: np.trace(Q, axis1=1, axis2=2),
              lambda Q, r: Q[:, 0, 1], lambda Q, r: r[:, 0]):
        x, y = f(Qr, rr), f(Qn, rn)
        se = np.hypot(x.std(), y.std()) / np.sqrt(x.size)
        assert abs(x.mean() - y.mean()) < 4 * se


def test_frame_mc_with_the_compiled_sampler_at_300bp():
    """Frame J at 300 bp, split estimator with the compiled sampler (4 x 1e5 half chains, ~5 % in ~10 s on 2
    idle cores): within 4 sigma of harmonic x E[W] = 4.46(6)e-9 M (the importance-sampled anharmonic factor,
    docs/jfactor.md section 3; computed in the slow test_corrected_harmonic_matches_mc_frame_300bp), and above
    the bare harmonic 2.72e-9 M."""
    ch = dna_chain(300)
    r = mc_j(ch, "frame", samples=100_000, batches=4, eps_r_nm=np.linspace(3, 9, 4),
             eps_t_rad=np.linspace(0.2, 0.6, 4), seed=1, sampler="rust", threads=2)
    j_m, se_m = r.j_per_nm3 * PER_NM3_TO_MOLAR, r.stderr_per_nm3 * PER_NM3_TO_MOLAR
    assert se_m < 0.1 * j_m
    assert abs(j_m - 4.46e-9) < 4 * math.hypot(se_m, 0.06e-9) and j_m - 2.72e-9 > 4 * se_m
