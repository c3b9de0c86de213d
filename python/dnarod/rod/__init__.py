"""Kirchhoff rods: model, the 13-state quaternion equations, energy, solutions (seed paper, section 2)."""

from dnarod.rod.exact import helix_state, ring_energy_pN_nm, ring_state, straight_state
from dnarod.rod.model import DistributedForce, ExternalForce, RodModel, dna_model
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem, ring_problem
from dnarod.rod.solution import RodSolution

__all__ = [
    "RodModel", "dna_model", "ExternalForce", "DistributedForce", "ClampedEnd", "BoundaryConditions",
    "RodProblem", "ring_problem", "RodSolution", "ring_state", "ring_energy_pN_nm", "helix_state",
    "straight_state",
]
