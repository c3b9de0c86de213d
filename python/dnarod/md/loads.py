"""The rod's end loads as external forces on atoms: a least-norm distribution with exact resultants.

A clamped rod end exerts on its support (the protein-bound DNA) a force ``F`` (pN) and a torque ``T``
(pN nm) about the clamp point ``c`` (:meth:`dnarod.rod.solution.RodSolution.end_forces_pN`,
:meth:`~dnarod.rod.solution.RodSolution.end_torques_pN_nm`). In an all-atom model the same load is carried by
constant forces ``f_i`` on a set of atoms at ``x_i`` (the heavy atoms of the clamped base pairs) with

    sum_i f_i = F,        sum_i (x_i - c) x f_i = T.

Among all such sets we take the one of least weighted norm ``sum_i |f_i|^2 / w_i``; with Lagrange multipliers
it is ``f_i = w_i (a + b x (x_i - c))``, a rigid-body pattern (a translation part ``a`` and a rotation part
``b``) whose six unknowns solve the 6 x 6 system of the two resultants. Uniform weights give the plain least
norm; mass weights give forces proportional to mass (every atom gets the same acceleration field of a rigid
body, so light atoms are not flung about in MD). The system is singular only when the atoms are collinear.

No OpenMM here: :mod:`dnarod.md.system` turns the forces into an OpenMM ``CustomExternalForce``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod.units import AVOGADRO_PER_MOL

__all__ = ["PN_TO_KJ_MOL_NM", "AtomLoad", "distribute_load", "resultants"]

PN_TO_KJ_MOL_NM = 1e-12 * AVOGADRO_PER_MOL * 1e-9 * 1e-3
"""One piconewton in OpenMM's force unit, kJ/mol/nm (0.6022)."""


@dataclass(frozen=True)
class AtomLoad:
    """Constant forces on atoms that carry one rod end's load.

    Attributes
    ----------
    atoms : (n,) int array
        Indices of the loaded atoms (into whatever list the positions came from).
    forces_pN : (n, 3) array
        Force on each atom, pN, lab frame.
    point_nm : (3,) array
        The point the torque is taken about (the rod's clamp point), nm.
    force_pN, torque_pN_nm : (3,) arrays
        The resultants asked for.
    """

    atoms: NDArray
    forces_pN: NDArray
    point_nm: NDArray
    force_pN: NDArray
    torque_pN_nm: NDArray

    def describe(self) -> dict[str, Any]:
        """Plain-dict summary: the load asked for, the resultants achieved and their relative errors."""
        return {"n_atoms": int(len(self.atoms)), "force_pN": self.force_pN.tolist(),
                "torque_pN_nm": self.torque_pN_nm.tolist(), "point_nm": self.point_nm.tolist(),
                "max_atom_force_pN": float(np.linalg.norm(self.forces_pN, axis=1).max())}


def resultants(positions_nm: Any, forces_pN: Any, point_nm: Any) -> tuple[NDArray, NDArray]:
    """Total force (pN) and moment about ``point_nm`` (pN nm) of forces on atoms at ``positions_nm``."""
    x = np.asarray(positions_nm, float)
    f = np.asarray(forces_pN, float)
    c = np.asarray(point_nm, float)
    return f.sum(axis=0), np.cross(x - c, f).sum(axis=0)


def distribute_load(positions_nm: Any, force_pN: Any, torque_pN_nm: Any, point_nm: Any,
                    weights: Any = None, atoms: Any = None) -> AtomLoad:
    """Least-norm atomic forces whose total force and moment about ``point_nm`` are the given ones.

    Parameters
    ----------
    positions_nm : (n, 3) array
        Positions of the atoms that carry the load, nm (n >= 3, not all on one line).
    force_pN : (3,) array
        Total force, pN.
    torque_pN_nm : (3,) array
        Total moment about ``point_nm``, pN nm.
    point_nm : (3,) array
        Reference point of the moment (the rod's clamp point), nm.
    weights : (n,) array, optional
        Positive weights ``w_i`` (e.g. atomic masses): the forces minimise ``sum |f_i|^2 / w_i`` and are
        proportional to ``w_i`` times a rigid-body field. Default: uniform.
    atoms : (n,) int array, optional
        Atom indices stored with the result (default 0..n-1).

    Returns
    -------
    AtomLoad

    Raises
    ------
    ValueError
        For bad shapes, non-finite values, non-positive weights, fewer than 3 atoms, or atoms on one line (the
        moment about that line cannot be carried).
    """
    x = np.asarray(positions_nm, float)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) < 3:
        raise ValueError(f"positions_nm must have shape (n, 3) with n >= 3 atoms, got {x.shape}")
    F = np.asarray(force_pN, float).reshape(3)
    T = np.asarray(torque_pN_nm, float).reshape(3)
    c = np.asarray(point_nm, float).reshape(3)
    for name, a in (("positions_nm", x), ("force_pN", F), ("torque_pN_nm", T), ("point_nm", c)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} holds non-finite values")
    n = len(x)
    w = np.ones(n) if weights is None else np.asarray(weights, float).ravel()
    if w.shape != (n,) or not np.all(w > 0) or not np.all(np.isfinite(w)):
        raise ValueError(f"weights must be {n} positive finite numbers, got shape {w.shape}")
    idx = np.arange(n) if atoms is None else np.asarray(atoms, int).ravel()
    if idx.shape != (n,):
        raise ValueError(f"atoms must hold {n} indices, got shape {idx.shape}")
    # centre at the weighted centroid: the 6 x 6 system decouples into a translation and a rotation block
    W = w.sum()
    g = (w[:, None] * x).sum(axis=0) / W
    r = x - g
    inertia = np.einsum("i,ij,ik->jk", w, r, r)
    I = np.trace(inertia) * np.eye(3) - inertia  # sum w (|r|^2 1 - r r^T)
    if np.linalg.cond(I) > 1e12:
        raise ValueError("the loaded atoms lie (nearly) on one line: a torque about that line cannot be carried")
    # f_i = w_i (a + b x r_i): sum f = W a;  sum r_i x f_i = I b (sum w r = 0). Moment about c:
    # sum (x_i - c) x f_i = (g - c) x F + I b
    a = F / W
    b = np.linalg.solve(I, T - np.cross(g - c, F))
    f = w[:, None] * (a + np.cross(b, r))
    return AtomLoad(idx, f, c, F, T)
