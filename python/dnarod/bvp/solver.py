"""The collocation solver: damped Newton on a mesh that adapts until the local error meets the tolerance.

The solver knows a problem only through :class:`BVProblem` (``discretise(s, template)`` returns the
:class:`~dnarod.bvp.discretisation.Discretisation` on a mesh) and returns a :class:`BVPResult`: the mesh, the
states and their derivatives, the diagnostics and a :class:`WarmStart` for the next solve of a nearby
problem (a continuation step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from dnarod._blas import single_threaded_blas
from dnarod.bvp.discretisation import Discretisation
from dnarod.bvp.linalg import is_reusable_factor
from dnarod.bvp.mesh import remesh, remesh_plan
from dnarod.bvp.newton import newton
from dnarod.bvp.options import ConvergenceError, SolverOptions

__all__ = ["BVProblem", "WarmStart", "BVPResult", "solve"]

Array = NDArray[np.float64]


class BVProblem(Protocol):
    """A boundary-value problem as the solver sees it."""

    def discretise(self, s: Array, template: Discretisation | None = None) -> Discretisation:
        """The problem collocated on the mesh ``s``; ``template``: a discretisation of a nearby problem whose
        mesh-dependent data may be reused when it belongs to the same model on the same mesh."""
        ...


@dataclass
class WarmStart:
    """What a solve leaves for the next solve of a nearby problem.

    Attributes
    ----------
    discretisation : Discretisation
        The final discretisation (its mesh-dependent data is reused on the same mesh).
    factor : object or None
        A factorisation (``solve(b)``) of the final Newton matrix, tried for the next first Newton step.
    nodes : int
        Nodes of the mesh ``factor`` belongs to.
    """

    discretisation: Discretisation
    factor: Any = None
    nodes: int = 0

    def factor_for(self, nodes: int) -> Any:
        """The factorisation if it belongs to a mesh of ``nodes`` nodes, else None."""
        return self.factor if self.factor is not None and self.nodes == nodes else None


@dataclass
class BVPResult:
    """A converged collocation solution (dimensionless).

    Attributes
    ----------
    discretisation : Discretisation
        The problem on the final mesh.
    state : ndarray (n, M)
        Nodal states.
    diagnostics : dict
        ``newton_iterations``, ``residual_history``, ``mesh_history``, ``mesh_nodes``, ``max_error_estimate``,
        ``elapsed_s`` (from :func:`solve`; whatever the caller put there otherwise).
    warm_start : WarmStart or None
        For the next solve of a nearby problem (None for a state that was not produced by :func:`solve`).
    """

    discretisation: Discretisation
    state: Array
    diagnostics: dict[str, Any] = field(default_factory=dict)
    warm_start: WarmStart | None = None

    @property
    def mesh(self) -> Array:
        """Nodes s in [0, 1] (M,)."""
        return self.discretisation.s

    @property
    def derivatives(self) -> Array:
        """dY/ds at the nodes (n, M)."""
        return self.discretisation.stages(self.state)[0]

    def interpolant(self) -> CubicHermiteSpline:
        """Cubic Hermite interpolant of the states (fourth order) on [0, 1]."""
        return self.discretisation.interpolant(self.state)

    def on_mesh(self, s: Array) -> Array:
        """The interpolated state on another mesh, projected back by :meth:`Discretisation.normalise`."""
        return self.discretisation.normalise(self.interpolant()(s))


def solve(problem: BVProblem, s: Array, Y: Array, options: SolverOptions | None = None,
          warm_start: WarmStart | None = None) -> BVPResult:
    """Solve by collocation with damped Newton and mesh adaptation.

    Parameters
    ----------
    problem : BVProblem
        Supplies the discretisation on each mesh.
    s, Y : ndarray
        Initial mesh (M,) in [0, 1] and dimensionless states (n, M) on it.
    options : SolverOptions, optional
    warm_start : WarmStart, optional
        From the solve of a nearby problem (its discretisation is the template of the first mesh, its
        factorisation the first Newton matrix when the mesh sizes agree).

    Returns
    -------
    BVPResult

    Raises
    ------
    ConvergenceError
        If Newton fails on the finest admissible mesh; carries the residual history, mesh size and last step.
    """
    with single_threaded_blas():
        return _solve(problem, s, Y, options or SolverOptions(), warm_start)


def _solve(problem: BVProblem, s: Array, Y: Array, opts: SolverOptions, warm: WarmStart | None) -> BVPResult:
    t0 = time.perf_counter()
    total_it = 0
    meshes: list[int] = []
    hist_all: list[float] = []
    failures = 0
    err = None
    for cycle in range(opts.max_remesh + 1):
        disc = problem.discretise(s, template=warm.discretisation if warm is not None and cycle == 0 else None)
        meshes.append(disc.M)
        try:
            reuse = warm.factor_for(disc.M) if warm is not None and cycle == 0 else None
            res = newton(disc, Y, opts, lu0=reuse)
        except ConvergenceError as exc:
            hist_all += exc.residual_history
            failures += 1
            if not opts.adapt or failures > 2 or 2 * disc.M - 1 > opts.max_nodes:
                raise ConvergenceError("BVP did not converge", residual_history=hist_all, mesh_nodes=disc.M,
                                       last_step=exc.last_step, damping=exc.damping) from exc
            # a finer mesh often rescues a rough guess
            s_new = np.linspace(0.0, 1.0, 2 * disc.M - 1) if failures == 1 else np.unique(
                np.concatenate([s, 0.5 * (s[:-1] + s[1:])]))
            Y = disc.normalise(disc.interpolant(Y)(s_new))
            s = s_new
            err = None
            continue
        total_it += res.iterations
        hist_all += res.residual_history
        Y = res.Y
        if not opts.adapt:
            break
        err = disc.estimate_error(Y)
        _, n_int = remesh_plan(s, err, opts.tol, opts.min_nodes, opts.max_nodes)
        fine_enough = err.max() <= opts.tol
        too_fine = n_int + 1 < opts.coarsen_factor * disc.M
        if fine_enough and not too_fine:
            break
        if not fine_enough and disc.M >= opts.max_nodes:
            break
        if cycle == opts.max_remesh:
            break
        s_new = remesh(s, err, opts.tol, opts.min_nodes, opts.max_nodes)
        Y = disc.normalise(disc.interpolant(Y)(s_new))
        s = s_new
        err = None
    if disc.M != Y.shape[1]:
        raise ConvergenceError("BVP did not converge within max_remesh cycles", residual_history=hist_all,
                               mesh_nodes=disc.M)
    if err is None:
        err = disc.estimate_error(Y)
    diag = {
        "newton_iterations": total_it,
        "residual_history": hist_all,
        "mesh_history": meshes,
        "mesh_nodes": disc.M,
        "max_error_estimate": float(err.max()),
        "elapsed_s": time.perf_counter() - t0,
    }
    # a factorisation for the next continuation step's first Newton step
    factor = res.lu if is_reusable_factor(res.lu) else None
    return BVPResult(disc, Y, diag, WarmStart(disc, factor, disc.M if factor is not None else 0))
