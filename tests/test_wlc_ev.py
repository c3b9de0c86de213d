"""Excluded volume in the bead-rod Brownian dynamics against pivot Monte Carlo with hard segments.

A flexible chain (10 bonds of 10 nm, l_p = 10 nm) with a 6 nm hard-core diameter: excluded volume raises
<cos theta> from exp(-1) = 0.368 to 0.411 (segments i and i + 2 may not overlap at sharp bends) and <R^2> by
16 %. BD uses the steep WCA repulsion whose Barker-Henderson diameter is 6 nm; 4 sigma of the combined
standard errors.
"""

from __future__ import annotations

import math

import pytest

from dnarod import _core
from dnarod.wlc import DiscreteWLC, sample_pivot
from dnarod.wlc.bd import BeadRodModel, simulate, start_configurations

Z = 4.0
CHAIN = DiscreteWLC(100.0, 10.0, 10.0)


def test_excluded_volume_equilibrium_agrees_with_pivot_monte_carlo():
    bd = simulate(BeadRodModel(CHAIN, excluded_volume_nm=6.0), 25.0, n_trajectories=16, seed=1)  # dt 0.25 ns
    mc = sample_pivot(CHAIN, 100_000, excluded_volume_nm=6.0, seed=2)
    for a, b in ((bd.mean_cos_bend, mc.mean_cos_bend), (bd.r2_nm2, mc.r2_nm2)):
        assert abs(a.value - b.value) < Z * math.hypot(a.stderr, b.stderr), (a, b)
    # power: the phantom chain's <cos theta> is many standard errors away
    assert mc.mean_cos_bend.value - CHAIN.mean_cos_bend > 6 * math.hypot(bd.mean_cos_bend.stderr, mc.mean_cos_bend.stderr)


def test_excluded_volume_starts_have_no_overlap_and_inputs_are_checked():
    m = BeadRodModel(CHAIN, excluded_volume_nm=6.0)
    import numpy as np

    x = start_configurations(m, np.arange(20), seed=3)
    assert not any(_core.polyline_overlaps(np.ascontiguousarray(c).ravel(), 6.0) for c in x)
    assert m.dt == 0.25  # the steep repulsion's default step
    with pytest.raises(ValueError, match="excluded_volume_nm must be < segment_nm"):
        BeadRodModel(CHAIN, excluded_volume_nm=10.0)
