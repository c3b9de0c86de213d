"""Kirchhoff rods: model, the 13-state quaternion equations, energy, solutions, solver, continuation
(seed paper, section 2). The collocation machinery is :mod:`dnarod.bvp`; this room supplies the rod's
discretisation (:mod:`dnarod.rod.discretisation`, kernels in :mod:`dnarod.rod.kernels`) and builds
:class:`RodSolution` on the solver's result."""

from dnarod.bvp.options import ConvergenceError, SolverOptions
from dnarod.rod.exact import helix_state, ring_energy_pN_nm, ring_state, straight_state
from dnarod.rod.model import DistributedForce, ExternalForce, RodModel, dna_model, split_bending_rigidity
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem, ring_problem
from dnarod.rod.solution import RodSolution
from dnarod.rod.solver import solve

__all__ = [
    "RodModel", "dna_model", "split_bending_rigidity", "ExternalForce", "DistributedForce", "ClampedEnd",
    "BoundaryConditions", "RodProblem", "ring_problem", "RodSolution", "ring_state", "ring_energy_pN_nm",
    "helix_state", "straight_state", "solve", "SolverOptions", "ConvergenceError",
]
