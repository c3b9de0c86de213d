"""Boundary conditions and the rod boundary-value problem (model + boundary conditions).

Clamped ends prescribe the position (nm) and the frame (a unit quaternion, body -> lab) of an end. A free
end (no support: zero force and moment) is allowed at ``s = L``. A closed ring is a rod clamped at both ends
with the same position and frame (up to a rotation about the tangent by the imposed twist): the clamp at
``s = 0`` then only fixes the rigid-body gauge, because for a closed curve the force and moment come back
to their values at ``s = 0`` and the "clamp" carries no load.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dnarod.geometry import quat_from_axis_angle, quat_mul, quat_normalize, slerp
from dnarod.rod.model import RodModel

__all__ = ["ClampedEnd", "BoundaryConditions", "RodProblem", "ring_problem", "RING_FRAME"]

RING_FRAME = np.array([0.0, 1.0, 0.0, 1.0]) / np.sqrt(2.0)
"""Frame at s = 0 of the reference ring: d1 = +z (out of plane), d2 = -y, d3 = +x (tangent)."""


def _vec3(name: str, v: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3-vector (nm), got {v!r}")
    return a


def _quat(name: str, q: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(q, dtype=float).reshape(-1)
    if a.shape != (4,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-12:
        raise ValueError(f"{name} must be a non-zero quaternion (w, x, y, z), got {q!r}")
    return quat_normalize(a)


@dataclass
class ClampedEnd:
    """A clamped end: centreline position ``r_nm`` (3,) and frame quaternion ``q`` (4, w first)."""

    r_nm: NDArray[np.float64]
    q: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.r_nm = _vec3("r_nm", self.r_nm)
        self.q = _quat("q", self.q)

    def rotated_about_tangent(self, angle_rad: float) -> "ClampedEnd":
        """The same end with its frame turned by ``angle_rad`` about its own d3 (twisting the end)."""
        return ClampedEnd(self.r_nm, quat_mul(self.q, quat_from_axis_angle([0, 0, 1], angle_rad)))

    def rotated_body(self, axis_body: ArrayLike, angle_rad: float) -> "ClampedEnd":
        """Frame turned by ``angle_rad`` about ``axis_body`` given in the end's own frame."""
        return ClampedEnd(self.r_nm, quat_mul(self.q, quat_from_axis_angle(axis_body, angle_rad)))

    def to_dict(self) -> dict[str, Any]:
        return {"r_nm": self.r_nm.tolist(), "q": self.q.tolist()}


@dataclass
class BoundaryConditions:
    """Boundary conditions: ``start`` clamped at s = 0; ``end`` clamped at s = L, or None for a free end."""

    start: ClampedEnd
    end: ClampedEnd | None

    def homotopy(self, target: "BoundaryConditions", t: float) -> "BoundaryConditions":
        """Move towards ``target``: positions linearly, frames by slerp (t = 0 self, t = 1 target).

        Slerp takes the shorter arc, so a rotation by whole turns is *not* a homotopy target: use
        :meth:`ClampedEnd.rotated_about_tangent` (or a continuation family) to change the linking number.
        """
        def mix(a: ClampedEnd, b: ClampedEnd) -> ClampedEnd:
            return ClampedEnd((1 - t) * a.r_nm + t * b.r_nm, slerp(a.q, b.q, t))

        if (self.end is None) != (target.end is None):
            raise ValueError("cannot interpolate between a free and a clamped end")
        return BoundaryConditions(mix(self.start, target.start),
                                  None if self.end is None else mix(self.end, target.end))

    def to_dict(self) -> dict[str, Any]:
        return {"start": self.start.to_dict(), "end": None if self.end is None else self.end.to_dict()}


@dataclass
class RodProblem:
    """A rod boundary-value problem: a :class:`RodModel` and its :class:`BoundaryConditions`.

    ``closed`` marks a ring (the two ends coincide); it changes only the topology (no chord closure for the
    writhe) and the reported end loads.
    """

    model: RodModel
    bc: BoundaryConditions
    closed: bool = False
    meta: dict[str, Any] = field(default_factory=dict)

    def replace(self, **changes: Any) -> "RodProblem":
        return dataclasses.replace(self, **changes)

    def with_model(self, **changes: Any) -> "RodProblem":
        """A copy whose model has some fields changed (e.g. ``C=...``, ``external_force=...``)."""
        return dataclasses.replace(self, model=self.model.replace(**changes))

    def parameters(self) -> dict[str, Any]:
        return {"model": self.model.parameters(), "bc": self.bc.to_dict(), "closed": self.closed, **self.meta}


def ring_problem(model: RodModel, twist_turns: float = 0.0, *, origin_nm: ArrayLike = (0.0, 0.0, 0.0)) -> RodProblem:
    """The closed ring: both ends at ``origin``, with the end frame turned by the imposed twist.

    The ring lies in the x-y plane, starting along +x with d1 = +z (out of plane), radius L / (2 pi) and
    centre ``origin + (0, R, 0)``. The end frame is the start frame turned about d3 by
    ``2 pi (twist_turns + L omega_0 / 2 pi)``: the excess twist ``twist_turns`` (turns) is stored in the rod
    as a twist rate omega = 2 pi twist_turns / L on the planar circle; for an isotropic rod that is
    equivalent to a closed ring whose intrinsic twist makes the material frame close.
    """
    o = _vec3("origin_nm", origin_nm)
    q0 = RING_FRAME
    omega0 = float(np.mean(model.intrinsic_strains(np.linspace(0, model.length_nm, 65))[2])) * model.length_nm
    end = ClampedEnd(o, q0).rotated_about_tangent(2 * np.pi * float(twist_turns) + omega0)
    return RodProblem(model, BoundaryConditions(ClampedEnd(o, q0), end), closed=True,
                      meta={"ring_twist_turns": float(twist_turns)})
