"""All-atom rebuild of a recorded frame of the Brownian rod (issue 12) with :mod:`dnarod.structure`.

The segment frames (d1, d2, d3) of the discrete rod are the base-pair frames of the model (the convention of
``dnarod.structure.rebuild``: d3 along strand I 5'->3', d1 towards the major groove), placed at the segment
midpoints (x_j + x_{j+1}) / 2, where they sit (the frames are second-order accurate there). At 1 bp per
segment these are the pairs themselves; for K bp per segment
:func:`dnarod.structure.rebuild.frames_on_rod` interpolates K - 1 pairs between neighbouring midpoints (swing
plus twist about d3, the twist unwrapped to the full B-DNA turns, since ``rod bd`` keeps the intrinsic twist
only modulo one turn per segment). Open rods give (N - 1) K + 1 pairs from the first to the last midpoint;
rings N K pairs closing on the first.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from dnarod import _validate as v
from dnarod.geometry import quat_to_matrix
from dnarod.units import DNA_RISE_NM, intrinsic_twist_rad_per_nm

__all__ = ["frame_base_pairs", "rebuild_frame"]


def frame_base_pairs(model: Any, positions: np.ndarray, frames: np.ndarray, sequence: str | None = None) -> Any:
    """Base-pair frames (:class:`dnarod.structure.rebuild.RodBasePairs`) of one rod configuration.

    Parameters
    ----------
    model : RodModel
        The rod (its ``ds_nm`` must be a whole number of B-DNA rises, 0.34 nm each).
    positions, frames : ndarray (N + 1, 3) nm and (N, 4) unit quaternions
        One recorded configuration.
    sequence : str, optional
        Strand-I sequence of the right length ((N - 1) K + 1 bp open, N K ring); default repeats "ACGT".
    """
    from dnarod.structure.rebuild import frames_on_rod

    n, ds = model.n_segments, model.ds_nm
    per = ds / DNA_RISE_NM
    k = int(round(per))
    if k < 1 or abs(per - k) > 1e-6:
        raise ValueError(f"ds_nm = {ds:g} is not a whole number of {DNA_RISE_NM:g}-nm base-pair steps")
    x = np.asarray(positions, float)
    q = np.asarray(frames, float)
    if x.shape != (n + 1, 3) or q.shape != (n, 4):
        raise ValueError(f"positions must be ({n + 1}, 3) and frames ({n}, 4), got {x.shape} and {q.shape}")
    R = quat_to_matrix(q)
    mid = 0.5 * (x[:-1] + x[1:])
    s = (np.arange(n) + 0.5) * ds
    closed = bool(model.ring)
    if closed:
        s, mid, R = np.append(s, s[-1] + ds), np.vstack([mid, mid[:1]]), np.concatenate([R, R[:1]])
    n_bp = n * k if closed else (n - 1) * k + 1
    seq = ("ACGT" * (n_bp // 4 + 1))[:n_bp] if sequence is None else sequence
    if len(seq) != n_bp:
        raise ValueError(f"sequence must have {n_bp} bp for this rod ({n} segments of {k} bp, "
                         f"{'ring' if closed else 'first to last segment midpoint'}), got {len(seq)}")
    om = np.full(len(s), intrinsic_twist_rad_per_nm())
    return frames_on_rod(s, mid, R[:, :, 0], R[:, :, 1], R[:, :, 2], seq, rise_nm=DNA_RISE_NM, omega_per_nm=om,
                         closed=closed)


def rebuild_frame(result: Any, record: int, path: str | os.PathLike[str], trajectory: int = 0,
                  sequence: str | None = None) -> dict[str, Any]:
    """Write an all-atom PDB (3DNA B-DNA templates, :func:`dnarod.structure.rebuild.write_atomic_pdb`) of
    record ``record`` (negative counts from the end) of trajectory ``trajectory`` of a
    :class:`~dnarod.rodbd.dynamics.BdResult`; returns the writer's report (atoms, O3'-P distances) with the
    record's time (ns)."""
    from dnarod.structure.rebuild import write_atomic_pdb

    m, nrec = result.frames.shape[:2]
    t = v.integer("trajectory", trajectory, minimum=0)
    if t >= m:
        raise ValueError(f"trajectory = {t} out of range: the result has {m} trajectories (0..{m - 1})")
    rec = v.integer("record", record)
    if not -nrec <= rec < nrec:
        raise ValueError(f"record = {rec} out of range: the result has {nrec} records ({-nrec}..{nrec - 1})")
    bp = frame_base_pairs(result.model, result.positions[t, rec], result.frames[t, rec], sequence)
    rep = write_atomic_pdb(path, bp)
    rep.update({"record": rec, "trajectory": t, "time_ns": float(result.times_ns[rec])})
    return rep
