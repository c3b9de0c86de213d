"""Screened (Debye-Hueckel) electrostatics of DNA (seed paper section 2(b)(ii); Balaeff et al. 2003).

Modules, from the physics to the rod:

* :mod:`~dnarod.electrostatics.screening` -- Bjerrum and Debye lengths, the charge models (Manning, Stigter,
  bare, user)
* :mod:`~dnarod.electrostatics.debye_huckel` -- :class:`DebyeHuckel`: point-charge sums (energy, forces,
  Jacobian) with the Rust kernels, line charges
* :mod:`~dnarod.electrostatics.chain` -- the segment-segment interaction of the discrete worm-like chain
* :mod:`~dnarod.electrostatics.quadrature` -- node weights, the charge grid, hat overlaps, exclusion corrections
* :mod:`~dnarod.electrostatics.load` -- :class:`ElectrostaticForce`, the nonlocal load of the equilibrium rod
* :mod:`~dnarod.electrostatics.problems` -- the load on rod problems, salt continuation, saved records,
  :func:`read_solution`
* :mod:`~dnarod.electrostatics.phosphates` -- phosphates of a PDB/mmCIF file as fixed charges
* :mod:`~dnarod.electrostatics.examples` -- the 26-nm reference loop of the tests and benchmarks

Energies are in kT and forces in kT/nm in the point-charge layer, pN and pN nm in the rod load. The model
and its numbers are in docs/electrostatics.md. This package imports :mod:`dnarod.rod` and :mod:`dnarod.bvp`;
neither imports it.
"""

from __future__ import annotations

from dnarod.electrostatics.chain import chain_kernel_args
from dnarod.electrostatics.debye_huckel import DebyeHuckel, line_charges
from dnarod.electrostatics.load import ElectrostaticForce, rod_electrostatic_force
from dnarod.electrostatics.phosphates import phosphate_charges
from dnarod.electrostatics.problems import (IONIC_STRENGTH_PARAMETERS, electrostatic_energy_kT,
                                            ionic_strength_family, load_from_parameters, read_solution,
                                            with_electrostatics)
from dnarod.electrostatics.quadrature import (DEFAULT_CHARGE_SPACING_NM, charge_grid, exclusion_corrections,
                                              grid_weights, hat_overlaps, node_weights, unsmoothing_matrix)
from dnarod.electrostatics.screening import (CHARGE_MODELS, DNA_DIAMETER_NM, STIGTER_RADIUS_NM,
                                             bjerrum_length_nm, debye_length_nm, dna_charge_e_per_nm,
                                             pb_far_field_amplitude, stigter_charge_e_per_nm,
                                             water_relative_permittivity)

__all__ = [
    # screening and charge
    "CHARGE_MODELS", "DNA_DIAMETER_NM", "STIGTER_RADIUS_NM", "water_relative_permittivity", "bjerrum_length_nm",
    "debye_length_nm", "pb_far_field_amplitude", "stigter_charge_e_per_nm", "dna_charge_e_per_nm",
    # point charges and the chain
    "DebyeHuckel", "line_charges", "chain_kernel_args",
    # quadrature of the rod's line charge
    "DEFAULT_CHARGE_SPACING_NM", "node_weights", "exclusion_corrections", "charge_grid", "hat_overlaps",
    "unsmoothing_matrix", "grid_weights",
    # the rod load
    "ElectrostaticForce", "rod_electrostatic_force", "with_electrostatics", "load_from_parameters",
    "read_solution", "electrostatic_energy_kT", "ionic_strength_family", "IONIC_STRENGTH_PARAMETERS",
    "phosphate_charges",
]
