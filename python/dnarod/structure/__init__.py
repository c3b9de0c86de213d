"""Atomic structures and the rod: base-pair frames, step parameters, and all-atom rebuilding on rod solutions.

* :mod:`dnarod.structure.pdbio` -- reading PDB/mmCIF (gemmi), Watson-Crick pairs, duplexes; PDB writing
* :mod:`dnarod.structure.frames` -- base and base-pair frames, 3DNA step parameters and their inverse
* :mod:`dnarod.structure.rebuild` -- base-pair frames along a rod solution, coarse and all-atom PDB models
* :mod:`dnarod.structure.analysis` -- high-level results (step tables, duplex end frames) as plain dicts

Frame conventions are documented in ``docs/structure_and_sequence.md``.
"""
