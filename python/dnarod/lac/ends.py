"""The clamped ends of the lac loop: the LacA end frames turned into rod boundary conditions.

Conventions (docs/lac.md)
-------------------------
* Ends: one of the four LacA end-frame cases (:data:`dnarod.lac.frames.END_FRAME_CASES`); the default
  :data:`DEFAULT_CASE` is chosen so that the U and O loops point away from the repressor (Lewis et al. 1996).
* Loop length: ``"extend"`` (default) keeps the paper's bookkeeping, loop = operator centre spacing minus 16
  = 76 steps: the two bound segments are extended into the loop by ideal B-DNA steps (rise 0.34 nm, twist
  360/10.5 deg) so that 79 - 76 = 3 steps are taken off the model's ~79 steps between terminal base pairs,
  1.5 at each end. ``"ends"`` clamps the rod directly at the model's terminal base pairs, the rod length being
  ``length_bp`` steps. Either way the rod length is ``length_bp * 0.34 nm``; the scan in loop length keeps the
  clamps fixed (the "relocated hand" of the paper).

The frames' orthonormality, handedness and agreement with the reference data are tested in
tests/test_lac_frames.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.geometry import quat_from_matrix, quat_normalize, quat_to_matrix
from dnarod.lac.frames import END_FRAME_CASES, OPERATOR_SEGMENT_BP
from dnarod.rod.problem import BoundaryConditions, ClampedEnd
from dnarod.units import ANGSTROM_NM, DNA_BP_PER_TURN, DNA_RISE_NM

__all__ = ["PAPER_LOOP_BP", "OPERATOR_CENTRE_SPACING_BP", "MODEL_END_STEPS", "DEFAULT_CASE", "MIN_LOOP_BP",
           "MAX_LOOP_BP", "STEP_TWIST_RAD", "LacEnds", "lac_ends"]

PAPER_LOOP_BP = 76
"""The paper's loop length: O3-O1 operator centre spacing 92 bp minus 16."""
OPERATOR_CENTRE_SPACING_BP = 92
MODEL_END_STEPS = OPERATOR_CENTRE_SPACING_BP - (OPERATOR_SEGMENT_BP - 1)
"""Steps between the terminal base pairs of the model's 14-bp segments at the wild-type spacing (79)."""
DEFAULT_CASE = 2
"""Index into END_FRAME_CASES used by default (see docs/lac.md: its U and O loops point away)."""
MIN_LOOP_BP, MAX_LOOP_BP = 40, 200
"""Loop lengths (base-pair steps) accepted by the pipeline."""
STEP_TWIST_RAD = 2 * math.pi / DNA_BP_PER_TURN
"""Twist of one ideal B-DNA step (rad)."""


def _q_of(R: NDArray) -> NDArray:
    return quat_normalize(quat_from_matrix(R))


@dataclass(frozen=True)
class LacEnds:
    """Clamps of the loop (nm, lab = LacA model frame) and the bookkeeping that produced them."""

    start: ClampedEnd
    end: ClampedEnd
    case: int
    convention: str
    extension_steps: float
    start_bp: str
    end_bp: str

    def bc(self) -> BoundaryConditions:
        return BoundaryConditions(self.start, self.end)

    def describe(self) -> dict[str, Any]:
        return {"case": self.case, "start_bp": self.start_bp, "end_bp": self.end_bp,
                "length_convention": self.convention, "extension_steps_each_end": self.extension_steps}


def _end_from_case(r_A: Any, d1: Any, d2: Any, d3: Any) -> ClampedEnd:
    # re-orthonormalise the 4-digit frame (the quaternion and the vectors agree to 1e-4)
    R = np.column_stack([d1, d2, d3]).astype(float)
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    return ClampedEnd(np.asarray(r_A, float) * ANGSTROM_NM, _q_of(R))


def lac_ends(case: int = DEFAULT_CASE, convention: str = "extend", reference_bp: int = PAPER_LOOP_BP) -> LacEnds:
    """The loop's clamped ends.

    Parameters
    ----------
    case : int
        Index into :data:`END_FRAME_CASES` (0..3).
    convention : {"extend", "ends"}
        ``"extend"``: extend each bound segment by ``(79 - reference_bp) / 2`` ideal B-DNA steps into the loop
        (the paper's "centre spacing minus 16" for ``reference_bp = 76``); ``"ends"``: clamp at the model's
        terminal base pairs.
    reference_bp : int
        Loop length (steps) the extension is made for.
    """
    case = V.integer("case", case, 0, len(END_FRAME_CASES) - 1)
    V.choice("convention", convention, ["extend", "ends"])
    c = END_FRAME_CASES[case]
    s = _end_from_case(c["r0"], c["d1_0"], c["d2_0"], c["d3_0"])
    e = _end_from_case(c["rL"], c["d1_L"], c["d2_L"], c["d3_L"])
    ext = 0.0
    if convention == "extend":
        ext = 0.5 * (MODEL_END_STEPS - V.integer("reference_bp", reference_bp, 1, MODEL_END_STEPS))
        # ideal B-DNA continuation of the straight bound segment: move along d3 and turn about it
        s = ClampedEnd(s.r_nm + ext * DNA_RISE_NM * quat_to_matrix(s.q)[:, 2], s.q).rotated_about_tangent(ext * STEP_TWIST_RAD)
        e = ClampedEnd(e.r_nm - ext * DNA_RISE_NM * quat_to_matrix(e.q)[:, 2], e.q).rotated_about_tangent(-ext * STEP_TWIST_RAD)
    return LacEnds(s, e, case, convention, ext, c["start_bp"], c["end_bp"])
