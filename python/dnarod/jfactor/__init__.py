"""J factors of DNA rings with orientation and twist (issue 13) and of protein-mediated loops.

Modules: :mod:`dnarod.jfactor.chain` (the discrete twisted chain, its Haar measure and exact free sampling),
:mod:`dnarod.jfactor.mc` (tolerance-window Monte Carlo, split-chain joining, Fourier twist estimator),
:mod:`dnarod.jfactor.harmonic` (Laplace estimate about the closed minima, Lk classes, the ring's zero mode),
:mod:`dnarod.jfactor.theory` (closed-form positional J of the worm-like chain), :mod:`dnarod.jfactor.api`
(``ring_j`` rows for the CLI), :mod:`dnarod.jfactor.loops` (general clamp frames, closed minima by
homotopy), :mod:`dnarod.jfactor.lacloop` (``lac_j``: the lac loop vs operator spacing),
:mod:`dnarod.jfactor.anharmonic` (the exact anharmonic factor of the harmonic J: Gaussian importance sampling
on the closed set), :mod:`dnarod.jfactor.tilted` (split-chain MC with half chains tilted to a closed minimum).
Derivations: docs/jfactor.md.
"""

from dnarod.jfactor.anharmonic import anharmonic_factor, anharmonic_j
from dnarod.jfactor.api import parse_int_range, ring_j
from dnarod.jfactor.chain import TwistedChain, dna_chain, sample_end_frames
from dnarod.jfactor.harmonic import HarmonicResult, harmonic_j
from dnarod.jfactor.lacloop import lac_j, lac_target
from dnarod.jfactor.loops import clamp_target, loop_j
from dnarod.jfactor.mc import CONSTRAINTS, MCResult, mc_j
from dnarod.jfactor.tilted import tilted_mc_j

__all__ = ["TwistedChain", "dna_chain", "sample_end_frames", "CONSTRAINTS", "MCResult", "mc_j", "HarmonicResult",
           "harmonic_j", "ring_j", "parse_int_range", "lac_j", "lac_target", "clamp_target", "loop_j", "anharmonic_j",
           "anharmonic_factor", "tilted_mc_j"]
