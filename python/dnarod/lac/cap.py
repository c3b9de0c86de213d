"""CAP bound inside the lac loop (seed paper, section 3(vi), Figure 4): a locally curved, unwound, stiff segment.

The CAP site is mimicked by the intrinsic step geometry of the CAP-DNA crystal structure 1CGP (Schultz, Shields
& Steitz 1991; :func:`dnarod.structure.cap_step_parameters`): per step, kappa1_0 = tilt / rise,
kappa2_0 = roll / rise, omega_0 = twist / rise (rad/nm; roll and tilt are rotations about the base-pair long
axis d2 and short axis d1 of the Olson et al. 2001 frame). The segment is frozen by rigidities raised by
``stiffening`` (default 20x) inside it. Placement from the sequence (``lac_O3_CAP_O1_region.txt``): the CAP
dyad lies between loop bp 13 and 14 (J01636 1184/1185), so 1CGP step i (dyad between its bp 15 and 16) is loop
step i - 2 and the two primary kinks (1CGP steps 10 and 20) fall at loop steps 8 and 18. The 1CGP steps
:data:`CAP_STEPS` (1-based) are used: 22 steps holding both kinks and the protein-contacting flanks.

``strength`` lambda in [0, 1] interpolates from plain B-DNA (lambda = 0) to the full CAP segment (lambda = 1):
intrinsic strains ``u0 = u0_B + lambda (u0_CAP - u0_B)``, rigidities multiplied by ``1 + lambda (F - 1)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dnarod import _validate as V
from dnarod.rod.problem import RodProblem
from dnarod.units import ANGSTROM_NM, DNA_RISE_NM, intrinsic_twist_rad_per_nm

__all__ = ["CAP_STEPS", "CAP_DYAD_AFTER_LOOP_BP", "cap_profiles", "with_cap", "cap_segment_nm"]

CAP_STEPS = range(4, 26)
"""1CGP steps (1-based) used for the CAP segment (loop steps 2..23)."""
CAP_DYAD_AFTER_LOOP_BP = 13
"""The CAP dyad lies between loop base pairs 13 and 14 (loop bp 1 = J01636 1172)."""
_CGP_DYAD_AFTER_BP = 15
DEFAULT_STIFFENING = 20.0
_RAMP_STEPS = 1.0  # the profiles ramp over one step at each edge of the segment (smooth for the collocation)


def _loop_step(cgp_step: int) -> int:
    return cgp_step - _CGP_DYAD_AFTER_BP + CAP_DYAD_AFTER_LOOP_BP


def cap_segment_nm() -> tuple[float, float]:
    """Arclength interval (nm from the loop start) of the CAP segment."""
    j0, j1 = _loop_step(CAP_STEPS[0]), _loop_step(CAP_STEPS[-1])
    return (j0 - 1) * DNA_RISE_NM, j1 * DNA_RISE_NM


def cap_profiles(steps: list[dict[str, Any]] | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Tables ``(s_nm, values)`` of the CAP intrinsic strains (rad/nm) at step midpoints, and the mask.

    Returns ``kappa1``, ``kappa2``, ``omega`` (the CAP values inside, B-DNA outside) and ``inside`` (1 inside,
    0 outside, linear ramps), all on one s grid extending to 1 um so any loop length is covered.
    """
    if steps is None:
        from dnarod.structure.analysis import cap_step_parameters

        steps = cap_step_parameters()
    om_B = intrinsic_twist_rad_per_nm()
    s_mid, k1, k2, om = [], [], [], []
    for i in CAP_STEPS:
        st = steps[i - 1]
        j = _loop_step(i)
        # per unit arclength of the rod's 0.34 nm steps: the rod is inextensible at the B-DNA rise
        s_mid.append((j - 0.5) * DNA_RISE_NM)
        k1.append(math.radians(st["tilt"]) / DNA_RISE_NM)
        k2.append(math.radians(st["roll"]) / DNA_RISE_NM)
        om.append(math.radians(st["twist"]) / DNA_RISE_NM)
    s_mid = np.asarray(s_mid)
    lo = s_mid[0] - _RAMP_STEPS * DNA_RISE_NM
    hi = s_mid[-1] + _RAMP_STEPS * DNA_RISE_NM
    s = np.concatenate([[0.0, lo], s_mid, [hi, 1000.0]])
    pad = lambda v, out: np.concatenate([[out, out], v, [out, out]])  # noqa: E731
    return {"kappa1": (s, pad(np.asarray(k1), 0.0)), "kappa2": (s, pad(np.asarray(k2), 0.0)),
            "omega": (s, pad(np.asarray(om), om_B)), "inside": (s, pad(np.ones(len(s_mid)), 0.0))}


def with_cap(problem: RodProblem, strength: float, *, base: dict[str, float] | None = None,
             stiffening: float = DEFAULT_STIFFENING, profiles: dict | None = None) -> RodProblem:
    """The loop problem with the CAP segment at ``strength`` in [0, 1].

    ``base`` holds the uniform A1, A2, C (pN nm^2) of the plain loop (default: those of ``problem``, which
    must then be constant).
    """
    lam = V.in_range("strength", strength, 0.0, 1.0)
    F = V.positive("stiffening", stiffening)
    pr = profiles or cap_profiles()
    m = problem.model
    if base is None:
        base = {k: float(getattr(m, k)) for k in ("A1", "A2", "C")}
    s, inside = pr["inside"]
    fac = 1.0 + lam * (F - 1.0) * inside
    om_B = intrinsic_twist_rad_per_nm()
    s_om, om = pr["omega"]
    return problem.with_model(
        A1=(s, base["A1"] * fac), A2=(s, base["A2"] * fac), C=(s, base["C"] * fac),
        kappa1_0=(s, lam * pr["kappa1"][1]), kappa2_0=(s, lam * pr["kappa2"][1]),
        omega_0=(s_om, om_B + lam * (om - om_B)))
