"""Atomic structures and the rod: base-pair frames, step parameters, and all-atom rebuilding on rod solutions.

* :mod:`dnarod.structure.pdbio` -- reading PDB/mmCIF (:func:`~dnarod.structure.pdbio.read_structure`, gemmi),
  Watson-Crick pairs, duplexes; built chains added to a structure
* :mod:`dnarod.structure.frames` -- base and base-pair frames, 3DNA step parameters of observed frames
* :mod:`dnarod.structure.rebuild` -- base-pair frames along a rod solution, coarse and all-atom PDB models
* :mod:`dnarod.structure.analysis` -- high-level results (step tables, duplex end frames) as plain dicts

PDB text is written by :func:`dnarod.io.write_pdb`; the step transform (frames from step parameters) is
:mod:`dnarod.steps`. This package imports :mod:`dnarod.sequence`, never the reverse. Frame conventions are
documented in ``docs/structure_and_sequence.md``.
"""
