"""Public API of the ring J factors: ``ring_j(length_bp, constraint=..., method=...)`` returns table rows.

Rows (dicts) carry ``length_bp``, ``constraint``, ``method``, ``j_M`` (mol/L), ``j_stderr_M`` (0 for the
harmonic method), ``energy_min_kT`` (elastic energy of the lowest closed minimum; None for MC), and
``lk_classes`` (harmonic: per class ``lk``, ``energy_kT``, ``weight``), plus ``seconds``.
"""

from __future__ import annotations

import time
from dataclasses import replace
from collections.abc import Iterable
from typing import Any

from dnarod import _validate as V
from dnarod.jfactor.anharmonic import anharmonic_j
from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.harmonic import harmonic_j
from dnarod.jfactor.mc import CONSTRAINTS, mc_j
from dnarod.units import DNA_BP_PER_TURN, DNA_PERSISTENCE_LENGTH_NM, DNA_TWIST_PERSISTENCE_LENGTH_NM, PER_NM3_TO_MOLAR

__all__ = ["METHODS", "ring_j", "parse_int_range", "ring_intrinsic_strains"]

METHODS = ("harmonic", "mc", "anharmonic")


def parse_int_range(name: str, text: str) -> list[int]:
    """``start:stop[:step]`` (stop included) or a comma list of integers -> list of int."""
    t = str(text).strip()
    try:
        if ":" in t:
            parts = [int(p) for p in t.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            start, stop = parts[0], parts[1]
            step = parts[2] if len(parts) == 3 else 1
            if step <= 0 or stop < start:
                raise ValueError
            return list(range(start, stop + 1, step))
        return [int(p) for p in t.split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"{name} must be start:stop[:step] (stop >= start, step > 0) or a comma list of "
                         f"integers, got {text!r}") from None


def ring_intrinsic_strains(sequence: str, n: int) -> Any:
    """Intrinsic strains (n, 3) rad (tilt, roll, twist) of the ring made of the first n bases of ``sequence``."""
    import numpy as np

    from dnarod.sequence import step_parameters, validate_sequence
    seq = validate_sequence(sequence)
    if len(seq) < n:
        raise ValueError(f"sequence must have at least length_bp = {n} bases, got {len(seq)}")
    ring = seq[:n] + seq[0]
    return np.radians(step_parameters(ring)[:, 3:6])


def ring_j(length_bp: int | Iterable[int], constraint: str = "frame", method: str = "harmonic", *,
           anisotropy: float = 1.0, lp_nm: float = DNA_PERSISTENCE_LENGTH_NM,
           ltw_nm: float = DNA_TWIST_PERSISTENCE_LENGTH_NM, bp_per_turn: float = DNA_BP_PER_TURN,
           samples: int = 50_000, batches: int = 8, seed: int = 0,
           sequence: str | None = None, is_samples: int = 1000) -> list[dict[str, Any]]:
    """J factors of ring closure (mol/L) for each length (bp; one step of 0.34 nm per bp).

    Parameters
    ----------
    length_bp : int or iterable of int
        Ring lengths in bp (>= 10).
    constraint : {"position", "tangent", "frame"}
    method : {"harmonic", "mc", "anharmonic"}
        Laplace estimate about the closed minima (summed over Lk classes for ``frame``), the split-chain
        Monte Carlo with windows extrapolated to zero width (``samples`` half chains per batch), or the
        harmonic J times each class's anharmonic factor from ``is_samples`` Gaussian draws on the closed set
        (:func:`dnarod.jfactor.anharmonic.anharmonic_j`; isotropic chains).
    anisotropy, lp_nm, ltw_nm, bp_per_turn
        The chain (:func:`dnarod.jfactor.chain.dna_chain`).
    sequence : str, optional
        Ring sequence (ACGT, >= the longest length): a ring of n bp takes its first n bases, closed on
        itself (step n - 1 joins base n - 1 to base 0); each step's intrinsic tilt, roll and twist are the
        Olson 1998 values (:func:`dnarod.sequence.step_parameters`), replacing ``bp_per_turn``.
    """
    V.choice("constraint", constraint, list(CONSTRAINTS))
    V.choice("method", method, list(METHODS))
    lengths = [length_bp] if isinstance(length_bp, int) else list(length_bp)
    rows = []
    for n in lengths:
        n = V.integer("length_bp", n, 10)
        chain = dna_chain(n, anisotropy=anisotropy, lp_nm=lp_nm, ltw_nm=ltw_nm, bp_per_turn=bp_per_turn)
        if sequence is not None:
            chain = replace(chain, theta0=ring_intrinsic_strains(sequence, n))
        t0 = time.perf_counter()
        if method == "harmonic":
            # every length starts from the planar ring: exact for the isotropic chain, and for mu = 2 it needs
            # 3 Newton iterations where the previous length's minima, resampled, need 4 (measured)
            res = harmonic_j(chain, constraint)
            row = {"j_M": res.j_per_nm3 * PER_NM3_TO_MOLAR, "j_stderr_M": 0.0,
                   "energy_min_kT": res.energy_min_kT, "lk_classes": res.class_rows(), "skipped": res.skipped}
        elif method == "anharmonic":
            res = harmonic_j(chain, constraint)
            a = anharmonic_j(chain, constraint, samples=is_samples, seed=seed, harmonic=res)
            row = {"j_M": a.j_per_nm3 * PER_NM3_TO_MOLAR, "j_stderr_M": a.stderr_per_nm3 * PER_NM3_TO_MOLAR,
                   "energy_min_kT": res.energy_min_kT, "lk_classes": res.class_rows(), "skipped": res.skipped,
                   "harmonic_j_M": a.harmonic_j_per_nm3 * PER_NM3_TO_MOLAR, "anharmonic": a.classes,
                   "uncorrected_weight": a.uncorrected_weight}
        else:
            r = mc_j(chain, constraint, samples=samples, batches=batches, seed=seed)
            row = {"j_M": r.j_per_nm3 * PER_NM3_TO_MOLAR, "j_stderr_M": r.stderr_per_nm3 * PER_NM3_TO_MOLAR,
                   "energy_min_kT": None, "lk_classes": [], "mc": r.summary()}
        rows.append({"length_bp": n, "constraint": constraint, "method": method, **row,
                     "seconds": time.perf_counter() - t0})
    return rows
