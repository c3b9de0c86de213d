"""Boundary-value solver for rods: collocation with damped Newton and adaptive mesh, continuation, stability."""

from dnarod.bvp.collocation import ConvergenceError, SolverOptions, solve

__all__ = ["ConvergenceError", "SolverOptions", "solve"]
