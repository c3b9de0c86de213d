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

__all__ = ["KINK_STEPS", "cap_energy_split_kT", "CAP_STEPS", "CAP_DYAD_AFTER_LOOP_BP", "cap_profiles", "with_cap", "cap_segment_nm"]

CAP_STEPS = range(4, 26)
"""1CGP steps (1-based) spanned by the stiffened CAP segment (loop steps 2..23)."""
KINK_STEPS = (9, 10, 11, 19, 20, 21)
"""1CGP steps whose tilt, roll and twist are imposed (the two TG/CA kinks, 10 and 20, and their neighbours);
the other steps of the segment keep ideal B-DNA geometry and are only stiffened. Imposing every step's
crystal geometry roughens the intrinsic strains step by step and needs meshes of 2000-3000 nodes (measured)."""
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


class _Bumps:
    """Smooth profile ``base + sum_i v_i g(s - s_i)``, g a Gaussian of width sigma normalised to one step.

    Each step's angle (value x rise) is kept: int g ds = rise. A smooth (not piecewise-linear) profile keeps
    the collocation at full order, so the adaptive mesh stays small (piecewise-linear tables needed ~2000
    nodes, measured).
    """

    def __init__(self, s_i: np.ndarray, v_i: np.ndarray, base: float, sigma_nm: float) -> None:
        self.s_i, self.v_i, self.base, self.sigma = np.asarray(s_i), np.asarray(v_i), float(base), float(sigma_nm)
        self.name = "cap_bumps"

    def __call__(self, s: Any) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        z = (s[..., None] - self.s_i) / self.sigma
        g = np.exp(-0.5 * z * z) * (DNA_RISE_NM / (self.sigma * math.sqrt(2 * math.pi)))
        return self.base + g @ self.v_i


class _Window:
    """Smooth indicator of [a, b] (logistic edges of width ``w_nm``), times ``scale`` plus ``base``."""

    def __init__(self, a: float, b: float, w_nm: float, base: float = 0.0, scale: float = 1.0) -> None:
        self.a, self.b, self.w, self.base, self.scale = a, b, w_nm, base, scale
        self.name = "cap_window"

    def __call__(self, s: Any) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        win = 1.0 / (1.0 + np.exp(-(s - self.a) / self.w)) - 1.0 / (1.0 + np.exp(-(s - self.b) / self.w))
        return self.base + self.scale * win


def cap_profiles(steps: list[dict[str, Any]] | None = None, kinks_only: bool = True, *, side: str = "start",
                 length_bp: int = 76) -> dict[str, Any]:
    """Per-step CAP deviations from B-DNA (rad per step) at the loop-step midpoints (nm).

    Returns ``s_mid``, ``tilt``, ``roll``, ``dtwist`` (twist minus the B-DNA step twist), all radians per
    step, and the segment ``(a, b)`` in nm. ``kinks_only``: only :data:`KINK_STEPS` deviate from B-DNA
    (default) or every step of the segment carries its crystal geometry.
    """
    if steps is None:
        from dnarod.structure.analysis import cap_step_parameters

        steps = cap_step_parameters()
    tw_B = intrinsic_twist_rad_per_nm() * DNA_RISE_NM
    V.choice("side", side, ["start", "end"])
    s_mid, tilt, roll, dtw = [], [], [], []
    for i in CAP_STEPS:
        if kinks_only and i not in KINK_STEPS:
            continue
        st = steps[i - 1]
        j = _loop_step(i)
        if side == "end":
            j = length_bp + 1 - j
        s_mid.append((j - 0.5) * DNA_RISE_NM)
        tilt.append(math.radians(st["tilt"]) * (-1.0 if side == "end" else 1.0))
        roll.append(math.radians(st["roll"]))
        dtw.append(math.radians(st["twist"]) - tw_B)
    seg = cap_segment_nm()
    if side == "end":
        seg = (length_bp * DNA_RISE_NM - seg[1], length_bp * DNA_RISE_NM - seg[0])
    return {"s_mid": np.asarray(s_mid), "tilt": np.asarray(tilt), "roll": np.asarray(roll), "dtwist": np.asarray(dtw),
            "segment_nm": seg, "side": side}


def with_cap(problem: RodProblem, strength: float, *, base: dict[str, float] | None = None,
             stiffening: float = DEFAULT_STIFFENING, profiles: dict | None = None,
             sigma_steps: float = 0.5) -> RodProblem:
    """The loop problem with the CAP segment at ``strength`` in [0, 1].

    Intrinsic strains: kappa1_0 (tilt), kappa2_0 (roll) and omega_0 - omega_B (twist deficit) are sums of
    Gaussian bumps of width ``sigma_steps`` steps carrying each step's angle; rigidities are multiplied by
    ``1 + strength (stiffening - 1)`` inside the segment (smooth edges of a quarter step). ``base`` holds the
    uniform A1, A2, C (pN nm^2) of the plain loop (default: those of ``problem``, which must be constant).
    """
    lam = V.in_range("strength", strength, 0.0, 1.0)
    F = V.positive("stiffening", stiffening)
    pr = profiles or cap_profiles()
    m = problem.model
    if base is None:
        base = {k: float(getattr(m, k)) for k in ("A1", "A2", "C")}
    a, b = pr["segment_nm"]
    sig = V.positive("sigma_steps", sigma_steps) * DNA_RISE_NM
    om_B = intrinsic_twist_rad_per_nm()
    rise = DNA_RISE_NM
    rig = {k: _Window(a, b, 0.25 * rise, base=base[k], scale=base[k] * lam * (F - 1.0)) for k in ("A1", "A2", "C")}
    return problem.with_model(
        **rig,
        kappa1_0=_Bumps(pr["s_mid"], lam * pr["tilt"] / rise, 0.0, sig),
        kappa2_0=_Bumps(pr["s_mid"], lam * pr["roll"] / rise, 0.0, sig),
        omega_0=_Bumps(pr["s_mid"], lam * pr["dtwist"] / rise, om_B, sig))


def cap_energy_split_kT(solution: Any, segment_nm: tuple[float, float] | None = None) -> dict[str, float]:
    """Elastic energy (kT) inside and outside the CAP segment (trapezoid rule on the solution's nodes).

    The frozen segment's own energy is set by the artificial stiffening; the loop's cost of accommodating
    CAP is the part outside it.
    """
    s = np.asarray(solution.s_nm)
    e = np.asarray(solution.energy_density_kT_per_nm())
    a, b = segment_nm if segment_nm is not None else solution.problem.meta.get("cap_segment_nm", cap_segment_nm())
    w = ((s >= a) & (s <= b)).astype(float)
    inside = float(np.trapezoid(e * w, s)) if hasattr(np, "trapezoid") else float(np.trapz(e * w, s))
    total = float(np.trapezoid(e, s)) if hasattr(np, "trapezoid") else float(np.trapz(e, s))
    return {"inside_cap_kT": inside, "outside_cap_kT": total - inside}
