"""Solve a rod boundary-value problem: the collocation solver of :mod:`dnarod.bvp` on a RodProblem.

:class:`RodBVP` presents a :class:`~dnarod.rod.problem.RodProblem` to the generic solver
(:func:`dnarod.bvp.solve`), :func:`initial_state` turns a guess into a dimensionless mesh and state, and
:func:`solve` returns a :class:`~dnarod.rod.solution.RodSolution` built on the solver's result.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod._blas import single_threaded_blas
from dnarod.bvp.options import SolverOptions
from dnarod.bvp.solver import solve as bvp_solve
from dnarod.rod.discretisation import RodDiscretisation, unit_quaternions
from dnarod.rod.equations import NSTATE, Scales
from dnarod.rod.exact import straight_state
from dnarod.rod.problem import RodProblem
from dnarod.rod.solution import RodSolution

__all__ = ["RodBVP", "initial_state", "solve"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RodBVP:
    """A RodProblem as a :class:`dnarod.bvp.solver.BVProblem`: its discretisation on a mesh."""

    problem: RodProblem

    def discretise(self, s: Array, template: RodDiscretisation | None = None) -> RodDiscretisation:
        return RodDiscretisation(self.problem, s, template)


def initial_state(problem: RodProblem, guess: Any, options: SolverOptions) -> tuple[Array, Array]:
    """Dimensionless mesh and states from a guess (RodSolution, callable s_nm -> (13, M) physical, None)."""
    model = problem.model
    if isinstance(guess, RodSolution) and guess.problem is not None and guess.problem.model is model \
            and guess.scales is not None:
        scales = guess.scales   # a continuation step in the boundary conditions: no profile evaluations
    else:
        scales = Scales(model.length_nm, model.bending_scale())
    if isinstance(guess, RodSolution):
        if guess.scaled_mesh is not None and abs(guess.problem.model.length_nm - model.length_nm) < 1e-12 * model.length_nm \
                and abs(guess.scales.rigidity_pN_nm2 - scales.rigidity_pN_nm2) < 1e-12 * scales.rigidity_pN_nm2:
            return guess.scaled_mesh.copy(), guess.scaled_state.copy()
        # a solution of another model (or from a file): same physical state on the stretched mesh; the
        # positions stay in nm so that the clamped ends still match when only the length changed
        return guess.s_nm / guess.s_nm[-1], scales.to_scaled(guess.state)
    s = np.linspace(0.0, 1.0, options.nodes)
    if guess is None:
        return s, scales.to_scaled(straight_state(problem, s * model.length_nm))
    if callable(guess):
        Y = np.asarray(guess(s * model.length_nm), dtype=float)
        if Y.shape != (NSTATE, len(s)):
            raise ValueError(f"guess(s_nm) must return a (13, M) array, got {Y.shape}")
        return s, scales.to_scaled(Y)
    raise TypeError(f"guess must be a RodSolution, a callable s_nm -> (13, M) or None, got {type(guess).__name__}")


def solve(problem: RodProblem, guess: Any = None, options: SolverOptions | None = None, **kw: Any) -> RodSolution:
    """Solve the rod boundary-value problem by collocation with damped Newton and mesh adaptation.

    Parameters
    ----------
    problem : RodProblem
        Model and boundary conditions.
    guess : RodSolution, callable or None
        Initial guess: a previous solution (its mesh is reused, and the factorisation of its last Newton
        matrix tried first), a function ``s_nm -> (13, M)`` physical state (r nm, q, N pN, M pN nm), or None
        for a straight rod along the start tangent.
    options : SolverOptions, optional
        Tolerances and mesh bounds; keyword arguments override its fields.

    Returns
    -------
    RodSolution
        With ``diagnostics`` holding Newton iterations, residual history, mesh sizes and error estimate, and
        ``result`` the solver's :class:`dnarod.bvp.BVPResult`.

    Raises
    ------
    ConvergenceError
        If Newton fails on the finest admissible mesh; carries the residual history, mesh size and last step.
    """
    opts = options or SolverOptions()
    if kw:
        opts = opts.updated(**kw)
    # the energies of the result (an electrostatic load's too) under the solver's BLAS setting as well
    with single_threaded_blas():
        s, Y = initial_state(problem, guess, opts)
        warm = guess.result.warm_start if isinstance(guess, RodSolution) and guess.result is not None else None
        result = bvp_solve(RodBVP(problem), s, unit_quaternions(Y), opts, warm)
        return RodSolution.from_bvp(problem, result)
