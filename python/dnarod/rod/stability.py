"""Stability of a rod equilibrium: the second variation (:mod:`dnarod.bvp.stability`) of a RodSolution.

The metric is that of the cross-sections' rotations: adding ``-(lambda / 2) int |delta theta|^2 ds`` to the
energy (``delta theta``: lab-frame rotation of the cross-section) adds the distributed torque
``lambda delta theta`` to the linearised moment balance (:meth:`RodDiscretisation.metric_blocks`). The
quaternion's radial component is not a rotation (``delta theta = 2 vec(delta q conj(q)) / |q|^2`` ignores
it) and is pinned by ``|q(0)| = 1``. Eigenvalues are dimensionless, in units of A / L^2 (A: the model's
bending scale, L: length). A symmetric ring (closed, isotropic, no intrinsic curvature) has a zero mode
(:meth:`RodDiscretisation.symmetry_generator`); its eigenvalue is removed from the list.
"""

from __future__ import annotations

from typing import Any

from dnarod.bvp.stability import stability_of
from dnarod.rod.discretisation import RodDiscretisation

__all__ = ["stability"]


def stability(solution: Any, k: int = 6, sigma: float = -30.0, tol: float = 1e-6) -> dict[str, Any]:
    """Whether a rod equilibrium is a local energy minimum under its constraints.

    Parameters
    ----------
    solution : RodSolution
        Produced by the solver (it carries the mesh and dimensionless states).
    k : int
        Number of eigenvalues computed.
    sigma : float
        Shift (dimensionless, units A/L^2) below the lowest eigenvalue of interest.
    tol : float
        Eigenvalues with |lambda| < tol count as zero (marginal).

    Returns
    -------
    dict
        ``stable`` (bool: lowest eigenvalue > tol), ``lowest_eigenvalue`` (units A/L^2),
        ``eigenvalues`` (ascending), ``index`` (number of negative eigenvalues among those computed),
        ``symmetry_modes`` (eigenvalues dropped as symmetry zero modes), ``eigenvalue_unit_pN`` (A/L^2 in pN),
        ``lowest_mode`` (13, M): dimensionless nodal perturbation of the lowest eigenvalue (branch switching).
        The result is also stored in ``solution.stability``.
    """
    if solution.scaled_mesh is None:
        raise ValueError("stability needs a solution produced by the rod solver (with its mesh)")
    # a fresh discretisation on the solution's mesh: the verdict depends on the state only
    disc = RodDiscretisation(solution.problem, solution.scaled_mesh)
    st = stability_of(disc, solution.scaled_state, k=k, sigma=sigma, tol=tol)
    mode = st.pop("lowest_mode")
    out = {**st, "eigenvalue_unit_pN": disc.scales.force_pN, "lowest_mode": mode}
    solution.stability = out
    return out
