"""The reference rod of the electrostatics tests and benchmarks: a bent, clamped 26-nm loop.

tests/test_rod_electrostatics.py and benchmarks/bench_elec.py switch the Debye-Hueckel load on from this
elastic loop; one definition keeps the two on the same configuration.
"""

from __future__ import annotations

from dnarod.rod.continuation import continuation, move_end
from dnarod.geometry import quat_from_axis_angle, quat_mul
from dnarod.rod import BoundaryConditions, ClampedEnd, RodSolution, dna_model, ring_problem, ring_state

__all__ = ["LOOP_LENGTH_NM", "LOOP_END_NM", "clamped_loop"]

LOOP_LENGTH_NM = 26.0
"""Contour length of the reference loop (nm)."""
LOOP_END_NM = (4.0, -1.5, 1.0)
"""Position of its second clamp (nm): 4.4 nm from the first, at the origin."""


def clamped_loop() -> RodSolution:
    """The elastic (uncharged) 26-nm loop with clamped ends 4.4 nm apart.

    Built from the closed ring of :func:`dnarod.rod.ring_problem` (DNA defaults, no intrinsic twist) by moving
    the second clamp to :data:`LOOP_END_NM`, its frame turned by 1 rad about (0.3, -0.5, 0.8), in natural
    continuation steps of 0.2 (no stability analysis).

    Returns
    -------
    RodSolution
        The converged loop (adapted mesh; energy about 36 kT at 298.15 K).

    Raises
    ------
    RuntimeError
        If the continuation does not complete.
    """
    m = dna_model(LOOP_LENGTH_NM)
    ring = ring_problem(m, 0.0)
    q_end = quat_mul(ring.bc.start.q, quat_from_axis_angle([0.3, -0.5, 0.8], 1.0))
    target = BoundaryConditions(ring.bc.start, ClampedEnd(list(LOOP_END_NM), q_end))
    br = continuation(move_end(ring, target), 0.0, 1.0, lambda s: ring_state(m, 0.0, s), step=0.2,
                      stability=False)
    if not br.completed:
        raise RuntimeError(f"the 26-nm reference loop did not converge: {br.message}")
    return br.last
