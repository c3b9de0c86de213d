"""The lac repressor DNA loop (seed paper, section 3; Figures 3 and 4). Conventions: docs/lac.md.

Rooms of this package (each imports only those above it, plus :mod:`dnarod.bvp`, :mod:`dnarod.rod`,
:mod:`dnarod.electrostatics`, :mod:`dnarod.structure` and the base modules):

* :mod:`~dnarod.lac.frames`: the LacA end frames and protein geometry (data, with their citation);
* :mod:`~dnarod.lac.ends`: those frames as the rod's clamped ends (:func:`lac_ends`, loop-length conventions);
* :mod:`~dnarod.lac.cap`: the CAP segment (intrinsic strains and stiffening from 1CGP);
* :mod:`~dnarod.lac.stages`: the continuation stages (a)-(e) of Figure 3 (:func:`elastic_loops`,
  :func:`add_electrostatics`);
* :mod:`~dnarod.lac.report`: what is reported and claimed for every loop (:func:`loop_report`);
* :mod:`~dnarod.lac.pipeline`: :func:`solve_loop`, :func:`scan_length`, :func:`add_cap`, the all-atom loop;
* :mod:`~dnarod.lac.sterics`, :mod:`~dnarod.lac.towards`, :mod:`~dnarod.lac.figures`: the all-atom contacts,
  the loops pushed towards the repressor, and the data of Figures 3 and 4 (imported on their own).

This module only re-exports.
"""

from __future__ import annotations

from dnarod.lac.cap import cap_energy_split_kT, cap_profiles, cap_segment_nm, with_cap
from dnarod.lac.ends import (DEFAULT_CASE, MAX_LOOP_BP, MIN_LOOP_BP, MODEL_END_STEPS, PAPER_LOOP_BP, LacEnds,
                             lac_ends)
from dnarod.lac.frames import CITATION, END_FRAME_CASES
from dnarod.lac.pipeline import (LOOP_SEQUENCE_76, LOOPS, add_cap, loop_base_pairs, scan_length, solve_loop,
                                 write_all_atom_pdb)
from dnarod.lac.report import (STABILITY_NODES_LOADED, loop_report, min_self_distance_nm, points_away, self_overlap,
                               stability_verdict)
from dnarod.lac.stages import (OPERATOR_CHAINS, Stage, add_electrostatics, elastic_loops, follow_family, lac_model,
                              operator_phosphates, ring_guess, set_anisotropy)
from dnarod.units import DNA_STERIC_DIAMETER_NM

__all__ = ["CITATION", "END_FRAME_CASES", "DEFAULT_CASE", "PAPER_LOOP_BP", "MODEL_END_STEPS", "MIN_LOOP_BP",
           "MAX_LOOP_BP", "LacEnds", "lac_ends",
           "lac_model", "set_anisotropy", "ring_guess", "Stage", "follow_family",
           "elastic_loops", "OPERATOR_CHAINS", "operator_phosphates", "add_electrostatics",
           "loop_report", "min_self_distance_nm", "self_overlap", "points_away", "stability_verdict",
           "STABILITY_NODES_LOADED", "DNA_STERIC_DIAMETER_NM",
           "cap_energy_split_kT", "cap_profiles", "cap_segment_nm", "with_cap",
           "LOOPS", "solve_loop", "add_cap", "scan_length", "LOOP_SEQUENCE_76", "loop_base_pairs",
           "write_all_atom_pdb"]
