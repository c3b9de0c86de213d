"""Error-controlled noise-off relaxation with the implicit step (kernel ``src/rodbd/implicit_adapt.rs``).

A noise-off (kT = 0) run of the implicit midpoint step whose step size follows a local error estimate by
step doubling (each trial step taken whole and as two halves; the halves kept, the error |whole - halves|
(the constrained step is of first order) against ``atol_nm + rtol x`` the step's own change, per node in nm and
per frame as 2 ds |dq| ~ the rotation angle x ds; h_new = h clamp(0.9 err^(-1/2), 0.2, 4), rejected steps
redone). The midpoint rule does not damp
the stiff modes (its factor per step -> -1 far above the explicit limit); the estimate sees that reflection
(the whole step and the halves differ by ~2 x the mode's amplitude), so the step stays small while the
fast modes relax and grows once they have (docs/rod_bd.md, "Adaptive noise-off relaxation (session 8)").
Records land on the requested times (a step is shortened to end there; no interpolation).

Used by :func:`dnarod.rodbd.dynamics.simulate` with ``adaptive=True`` (``noise=False``,
``integrator="implicit"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dnarod import _validate as v

__all__ = ["DEFAULT_ATOL_NM", "DEFAULT_RTOL", "MAX_TRIALS", "record_times", "run"]

DEFAULT_ATOL_NM = 0.01
"""Default absolute local error per step (nm; nodes, and frames as rotation angle x ds): on the bench's rod
(30 x 3.4 nm) the whole 1-us relaxation path then agrees with the explicit one to ~0.4 % of the energy drop
and 0.016 nm, in 29 steps (docs/rod_bd.md)."""

DEFAULT_RTOL = 0.0
"""Default local error relative to each node's (frame's) change over the step."""

MAX_TRIALS = 1_000_000
"""Most trial steps (accepted + rejected) of one relaxation before it stops with an error."""


def tolerances(atol_nm: float | None, rtol: float | None) -> tuple[float, float]:
    """(atol_nm, rtol) with the defaults, validated: both >= 0 and finite, not both 0."""
    a = DEFAULT_ATOL_NM if atol_nm is None else v.nonnegative("atol_nm", atol_nm, "nm")
    r = DEFAULT_RTOL if rtol is None else v.nonnegative("rtol", rtol)
    if a == 0.0 and r == 0.0:
        raise ValueError("atol_nm and rtol are both 0: the error control needs one of them > 0 (e.g. atol_nm = 0.01 nm)")
    return a, r


def record_times(times_ns: Any, duration_ns: float) -> np.ndarray:
    """The record times (ns from the start) as an increasing float array in (0, duration_ns] (ValueError)."""
    t = np.asarray(times_ns, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"record_times_ns must be 1-D, got shape {t.shape}")
    if t.size == 0 or not np.all(np.isfinite(t)) or t[0] <= 0.0 or np.any(np.diff(t) <= 0.0):
        raise ValueError(f"record_times_ns must be finite, > 0 and strictly increasing, got {np.asarray(times_ns)!r}")
    if t[-1] > duration_ns * (1 + 1e-12):
        raise ValueError(f"record_times_ns ends at {t[-1]:g} ns, after duration_ns = {duration_ns:g}")
    return t


def run(kernel: Any, times_ns: np.ndarray, x0: np.ndarray, q0: np.ndarray, first_step_ns: float,
        atol_nm: float, rtol: float, threads: int, max_step_ns: float = np.inf) -> dict:
    """The kernel's adaptive relaxation of the starts (x0 (m, N + 1, 3), q0 (m, N, 4)) recorded at ``times_ns``;
    the first trial step ``first_step_ns`` (ns), the smallest allowed step 1e-9 of it. Returns the kernel's
    dict (records as ``RodBdModel.run``'s, plus ``accepted``, ``rejected``, ``failed`` (rejections by a failed
    solve), ``h_min``, ``h_max`` (accepted steps, ns) per start)."""
    h0 = v.positive("first_step_ns", first_step_ns, "ns")
    hmax = float(max_step_ns)
    if not hmax >= h0:
        raise ValueError(f"max_step_ns = {hmax:g} must be >= the first step {h0:g} ns")
    return kernel.relax(np.ascontiguousarray(times_ns, dtype=float), x0, q0, float(atol_nm), float(rtol), h0, hmax,
                        1e-9 * h0, MAX_TRIALS, threads)
