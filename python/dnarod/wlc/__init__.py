"""The discrete worm-like chain (seed paper, section 4): model, exact theory and samplers.

>>> from dnarod.wlc import DiscreteWLC, equilibrium
>>> res = equilibrium(DiscreteWLC(length_nm=150.0), "direct", 200_000, seed=2)
>>> sorted(res.p_within)
[5.0, 10.0]
"""

from dnarod.wlc.chain import LAWS, DiscreteWLC, mean_cos_bend, stiffness_for_persistence
from dnarod.wlc.mc import (
    METHODS,
    EquilibriumResult,
    closure_probability,
    equilibrium,
    sample_direct,
    sample_pivot,
)
from dnarod.wlc.theory import j_factor_nM, r2_continuous, r2_exact, rg2_exact, three_segment_cdf

__all__ = [
    "LAWS", "METHODS", "DiscreteWLC", "EquilibriumResult", "closure_probability", "equilibrium",
    "j_factor_nM", "mean_cos_bend", "r2_continuous", "r2_exact", "rg2_exact", "sample_direct",
    "sample_pivot", "stiffness_for_persistence", "three_segment_cdf",
]
