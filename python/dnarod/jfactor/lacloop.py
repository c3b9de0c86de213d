"""J factor of the lac repressor loop vs operator spacing (harmonic, summed over end cases and U/O classes).

The clamps are the LacA end frames of :mod:`dnarod.lac` (``convention="ends"``: the model's terminal base
pairs of the two 14-bp operator segments), fixed while the spacing changes (the protein does not change):
a centre-to-centre spacing of S bp leaves n = S - 13 steps between the terminal base pairs (79 at the
wild-type O3-O1 spacing of 92 bp). For each end case (two antiparallel, two parallel) the closed minima are
found once by homotopy (:func:`dnarod.jfactor.loops.loop_minima`) and followed in n by continuation; J is
summed over the cases and classes. CAP (``cap=True``) puts the intrinsic kinks and the 20x stiffening of the
1CGP segment of :mod:`dnarod.lac.cap` at the same steps from the start clamp as in the lac pipeline.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from dnarod import _validate as V
from dnarod.geometry import quat_to_matrix
from dnarod.jfactor.anharmonic import anharmonic_factor
from dnarod.jfactor.harmonic import Target
from dnarod.jfactor.loops import clamp_target, continue_length, loop_chain, loop_j
from dnarod.jfactor.tilted import tilted_mc_j
from dnarod.lac.cap import DEFAULT_STIFFENING, cap_profiles
from dnarod.lac.ends import lac_ends
from dnarod.lac.frames import END_FRAME_CASES, OPERATOR_SEGMENT_BP
from dnarod.sequence import step_parameters, validate_sequence
from dnarod.units import DNA_BP_PER_TURN, DNA_RISE_NM, PER_NM3_TO_MOLAR

__all__ = ["SPACING_OFFSET_BP", "lac_target", "lac_loop_chain", "lac_j"]

SPACING_OFFSET_BP = OPERATOR_SEGMENT_BP - 1
"""Loop steps n = spacing - 13: from an operator centre to its segment's terminal base pair is 6.5 bp."""


def lac_target(case: int, frames: tuple[Any, Any, Any, Any] | None = None) -> Target:
    """The closure target of LacA end case ``case`` (0..3), or of ``frames`` = (Q_start, r_start_nm,
    Q_end, r_end_nm) from any other source (e.g. the terminal base pairs of a PDB, ``dnarod structure ends``)."""
    if frames is not None:
        return clamp_target(*frames)
    e = lac_ends(V.integer("case", case, 0, len(END_FRAME_CASES) - 1), convention="ends")
    return clamp_target(quat_to_matrix(e.start.q), e.start.r_nm, quat_to_matrix(e.end.q), e.end.r_nm)


def lac_loop_chain(n_steps: int, *, anisotropy: float = 1.0, cap: bool = False, sequence: str | None = None,
                   bp_per_turn: float = DNA_BP_PER_TURN):
    """The loop's chain of ``n_steps``: B-DNA (or the ``sequence``'s Olson 1998 steps: tilt, roll, twist),
    with the CAP segment when ``cap``."""
    intrinsic = None
    if sequence is not None:
        seq = validate_sequence(sequence)
        if len(seq) < n_steps + 1:
            raise ValueError(f"sequence must have at least n_steps + 1 = {n_steps + 1} bp for this spacing, "
                             f"got {len(seq)}")
        intrinsic = np.radians(step_parameters(seq[:n_steps + 1])[:, 3:6])
    stiff = None
    if cap:
        if n_steps < 30:
            raise ValueError(f"cap needs a loop of >= 30 steps (spacing >= 43 bp), got {n_steps} steps")
        if intrinsic is None:
            intrinsic = np.zeros((n_steps, 3))
            intrinsic[:, 2] = 2 * math.pi / bp_per_turn
        pr = cap_profiles(side="start", length_bp=n_steps)
        j = np.rint(pr["s_mid"] / DNA_RISE_NM - 0.5).astype(int)
        intrinsic[j, 0] += pr["tilt"]
        intrinsic[j, 1] += pr["roll"]
        intrinsic[j, 2] += pr["dtwist"]
        a, b = pr["segment_nm"]
        mid = (np.arange(n_steps) + 0.5) * DNA_RISE_NM
        stiff = np.where((mid >= a) & (mid <= b), DEFAULT_STIFFENING, 1.0)
    return loop_chain(n_steps, anisotropy=anisotropy, bp_per_turn=bp_per_turn, intrinsic=intrinsic,
                      stiffening=stiff)


def lac_j(spacing_bp: int | Iterable[int], *, case: int | None = None, anisotropy: float = 1.0, cap: bool = False,
          sequence: str | None = None, frames: tuple[Any, Any, Any, Any] | None = None,
          bp_per_turn: float = DNA_BP_PER_TURN, progress: Callable[[str], None] | None = None,
          method: str = "harmonic", samples: int | None = None, batches: int = 6, seed: int = 0
          ) -> list[dict[str, Any]]:
    """J (mol/L) of the lac loop for each operator spacing (bp, centre to centre).

    Parameters
    ----------
    spacing_bp : int or iterable of int
        Operator centre-to-centre spacings (bp), >= 43 (loops of >= 30 steps); followed in increasing order.
    case : int, optional
        One LacA end case (0..3); default: all four summed.
    anisotropy : float
        A1 / A2 (harmonic mean kT l_p).
    cap : bool
        CAP bound in the loop (:mod:`dnarod.lac.cap` geometry and stiffening).
    sequence : str, optional
        Loop sequence from the start clamp's terminal base pair (>= max spacing - 12 bp).
    frames : tuple, optional
        (Q_start, r_start_nm, Q_end, r_end_nm) clamp frames instead of the LacA cases (``case`` ignored).
    bp_per_turn : float
        Helical repeat of the model (bp): intrinsic twist 2 pi / bp_per_turn per step (without a sequence).
    method : {"harmonic", "anharmonic", "mc"}
        The Laplace estimate about each closed class; that times the class's importance-sampled anharmonic
        factor (:func:`dnarod.jfactor.anharmonic.anharmonic_factor`, ``samples`` Gaussian draws, default 500);
        or the tilted split-chain MC (:func:`dnarod.jfactor.tilted.tilted_mc_j`: ``samples`` half chains per
        batch, default 20000, ``batches``), no harmonic assumption. The classes come from the harmonic
        homotopy in every case.
    seed : int
        Seed of the sampling methods.

    Returns
    -------
    list of dict
        Per spacing: ``spacing_bp``, ``n_steps``, ``j_M``, ``free_energy_kT`` (-ln(J / 1 M)),
        ``energy_min_kT`` (lowest elastic energy), ``fluctuation_kT`` (free energy minus it: the entropy of
        the fluctuations and the orientational/concentration terms), ``classes`` (per class: ``case``,
        ``class`` U/O, ``lk_offset``, ``energy_kT``, ``excess_twist_turns``, ``free_energy_kT``, ``weight``),
        ``skipped`` (classes not summed, with the reason), ``seconds``; ``method``, ``j_stderr_M`` (0 for
        harmonic) and ``harmonic_j_M``; per class also ``harmonic_j_M`` and ``j_stderr_M``.
    """
    V.choice("method", method, ["harmonic", "anharmonic", "mc"])
    samples = V.integer("samples", samples if samples is not None else (500 if method == "anharmonic" else 20_000), 2)
    spacings = sorted({V.integer("spacing_bp", s, SPACING_OFFSET_BP + 30) for s in
                       ([spacing_bp] if isinstance(spacing_bp, (int, np.integer)) else spacing_bp)})
    if not spacings:
        raise ValueError("spacing_bp must name at least one spacing")
    V.positive("anisotropy", anisotropy)
    say = progress or (lambda _m: None)
    cases = [None] if frames is not None else ([V.integer("case", case, 0, 3)] if case is not None else [0, 1, 2, 3])
    targets = {c: lac_target(c if c is not None else 0, frames) for c in cases}
    state: dict[Any, tuple[int, dict[int, np.ndarray]] | None] = {c: None for c in cases}
    rows = []
    for s in spacings:
        t0 = time.perf_counter()
        n = s - SPACING_OFFSET_BP
        chain = lac_loop_chain(n, anisotropy=anisotropy, cap=cap, sequence=sequence, bp_per_turn=bp_per_turn)
        cls, skipped = [], []
        for c in cases:
            prev = state[c]
            start = None if prev is None else {k: continue_length(th, n) for k, th in prev[1].items()}
            res, sols = loop_j(chain, targets[c], start=start)
            state[c] = (n, sols)
            skipped += [{"case": c, **k} for k in res.skipped]
            found = []
            for lc in res.classes:
                jh = 8 * math.pi**2 * math.exp(lc.log_p) * PER_NM3_TO_MOLAR
                found.append({"case": c, "class": lc.label, "lk_offset": lc.lk_offset, "energy_kT": lc.energy_kT,
                              "excess_twist_turns": lc.excess_twist_turns, "harmonic_j_M": jh, "j_M": jh,
                              "j_stderr_M": 0.0})
                if method == "anharmonic":
                    a = anharmonic_factor(chain, "frame", lc.theta, target=targets[c], samples=samples,
                                          seed=seed + 7919 * len(cls) + s)
                    found[-1].update(j_M=jh * a.factor, j_stderr_M=jh * a.stderr, anharmonic=a.summary())
            if method == "mc":
                labels = [f"{lc.label}{lc.lk_offset:+d}" for lc in res.classes]
                t = tilted_mc_j(chain, "frame", {lb: lc.theta for lb, lc in zip(labels, res.classes)},
                                target=targets[c], samples=samples, batches=batches, seed=seed + s)
                for fc, tc in zip(found, t.classes):
                    fc.update(j_M=tc["j_per_nm3"] * PER_NM3_TO_MOLAR, j_stderr_M=tc["stderr_per_nm3"] * PER_NM3_TO_MOLAR,
                              mc_pairs=tc["pairs"])
            cls += found
        for ci in cls:
            ci["free_energy_kT"] = -math.log(ci["j_M"]) if ci["j_M"] > 0 else math.inf
        j_m = float(sum(ci["j_M"] for ci in cls))
        for ci in cls:
            ci["weight"] = ci["j_M"] / j_m if j_m > 0 else 0.0
        e_min = min(ci["energy_kT"] for ci in cls)
        g = -math.log(j_m) if j_m > 0 else math.inf
        rows.append({"spacing_bp": s, "n_steps": n, "method": method, "j_M": j_m,
                     "j_stderr_M": math.sqrt(sum(ci["j_stderr_M"] ** 2 for ci in cls)),
                     "harmonic_j_M": float(sum(ci["harmonic_j_M"] for ci in cls)), "free_energy_kT": g,
                     "energy_min_kT": e_min, "fluctuation_kT": g - e_min, "classes": cls,
                     "skipped": skipped, "cases": cases if frames is None else "frames", "anisotropy": anisotropy,
                     "cap": cap,
                     "seconds": time.perf_counter() - t0})
        say(f"spacing {s} bp: J = {j_m:.3g} +- {rows[-1]['j_stderr_M']:.2g} M ({method}, "
            f"{rows[-1]['seconds']:.1f} s)")
    return rows
