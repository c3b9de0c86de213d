"""Boundary-value solver: Lobatto IIIA collocation with damped Newton and adaptive mesh, continuation,
stability of the second variation. It knows a problem only through
:class:`~dnarod.bvp.discretisation.Discretisation` (the kernel interface) and returns a :class:`BVPResult`."""

from dnarod.bvp.discretisation import Discretisation
from dnarod.bvp.options import ConvergenceError, SolverOptions
from dnarod.bvp.solver import BVPResult, BVProblem, WarmStart, solve

__all__ = ["ConvergenceError", "SolverOptions", "solve", "BVPResult", "BVProblem", "WarmStart", "Discretisation"]
