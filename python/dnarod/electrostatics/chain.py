"""The segment-segment Debye-Hueckel interaction of the discrete worm-like chain (bead-rod BD, pivot MC).

Each bond of length b carries the line charge nu b, split into nq = clamp(ceil(2 b / lambda_D), 2, 32) equal
point charges at the midpoints of nq equal sub-segments (spacing at most half a Debye length). Pairs of
segments closer than ``exclude_neighbors + 1`` in index do not interact: the interaction of bonded
neighbours belongs to the bending stiffness. The sums run in Rust (``src/chain_elec.rs``); this module
turns a :class:`~dnarod.electrostatics.DebyeHuckel` model into the kernels' parameters.
"""

from __future__ import annotations

import math
from typing import Any

from dnarod import _validate as v

__all__ = ["chain_kernel_args"]


def chain_kernel_args(dh: Any, segment_nm: float, exclude_neighbors: int = 1) -> tuple | None:
    """Parameters of the Rust chain kernels for a chain with bonds of ``segment_nm`` under ``dh``.

    Parameters
    ----------
    dh : DebyeHuckel
        Screening, line charge and cutoff.
    segment_nm : float
        Bond length b (nm, > 0).
    exclude_neighbors : int
        Segments i, j with |i - j| <= exclude_neighbors do not interact (>= 0; default 1, bonded neighbours).

    Returns
    -------
    tuple or None
        ``(nq, q_e, kappa_per_nm, cutoff_nm, bjerrum_nm, exclude_neighbors)``: point charges per segment,
        the charge of each (e), 1/lambda_D, the cutoff (1e300 for none), l_B; None at infinite ionic
        strength (lambda_D = 0: no interaction).
    """
    b = v.positive("segment_nm", segment_nm, "nm")
    ex = v.integer("exclude_neighbors", exclude_neighbors, 0)
    if dh.kappa == math.inf:
        return None
    lam = dh.debye_length_nm
    nq = 32 if math.isinf(lam) else int(min(32, max(2, math.ceil(2.0 * b / lam))))
    cutoff = dh.cutoff_nm if math.isfinite(dh.cutoff_nm) else 1e300
    return (nq, dh.line_charge * b / nq, dh.kappa, cutoff, dh.bjerrum_length_nm, ex)
