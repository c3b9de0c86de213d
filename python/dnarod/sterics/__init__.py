"""Steric exclusion in rod equilibria: self-contact and fixed obstacles as a nonlocal penalty load (issue 15).

:mod:`dnarod.sterics.contact` is the load (:class:`StericForce`, built by :func:`steric_force`) with its
Jacobian and low-rank factors; :mod:`dnarod.sterics.problems` puts it on a rod problem beside other loads,
continues the stiffness towards the hard limit and reports contacts. The model and its convergence:
docs/sterics.md.
"""

from dnarod.sterics.attached import AttachedCloud
from dnarod.sterics.contact import DEFAULT_CONTACT_SPACING_NM, DEFAULT_STIFFNESS, Obstacle, StericForce, steric_force
from dnarod.sterics.problems import (CONTACT_TOLERANCE_NM, DEFAULT_STIFFNESS_SEQUENCE, CombinedLoad, contact_report, load_energies_kT, solve_with_sterics,
                                     sterics_of, with_sterics)

__all__ = ["AttachedCloud", "CONTACT_TOLERANCE_NM", "DEFAULT_CONTACT_SPACING_NM", "DEFAULT_STIFFNESS", "DEFAULT_STIFFNESS_SEQUENCE", "Obstacle", "StericForce",
           "steric_force", "CombinedLoad", "contact_report", "load_energies_kT", "solve_with_sterics", "sterics_of", "with_sterics"]
