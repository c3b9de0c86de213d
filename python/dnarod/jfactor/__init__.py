"""J factors of DNA rings (and, later, protein-mediated loops) with orientation and twist (issue 13).

Rooms below: :mod:`dnarod.jfactor.chain` (the discrete twisted chain and its exact free sampling),
:mod:`dnarod.jfactor.mc` (tolerance-window Monte Carlo, split-chain joining),
:mod:`dnarod.jfactor.theory` (closed-form positional J of the worm-like chain).
"""

from dnarod.jfactor.chain import TwistedChain, dna_chain, sample_end_frames
from dnarod.jfactor.mc import CONSTRAINTS, MCResult, mc_j

__all__ = ["TwistedChain", "dna_chain", "sample_end_frames", "CONSTRAINTS", "MCResult", "mc_j"]
