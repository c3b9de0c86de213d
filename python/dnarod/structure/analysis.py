"""Structure analysis results as plain dicts: step-parameter tables, base-pair frames and duplex end frames.

Lengths in these results are in Angstrom and angles in degrees (the 3DNA convention), unlike the rest of dnarod
(nm); quaternions are (w, x, y, z) of the rotation taking the lab axes to (d1, d2, d3) = (x, y, z) of the pair.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from dnarod.data import structure_path
from dnarod.structure import frames as fr
from dnarod.structure.pdbio import BasePair, Duplex, read_duplexes


def frame_dict(R: np.ndarray, origin: np.ndarray) -> dict[str, Any]:
    """``{'r': origin, 'd1', 'd2', 'd3': axes, 'q': (w, x, y, z)}`` of one frame (Angstrom)."""
    R = np.asarray(R, float)
    return {"r": np.asarray(origin, float).tolist(), "d1": R[:, 0].tolist(), "d2": R[:, 1].tolist(),
            "d3": R[:, 2].tolist(), "q": fr.rotation_to_quaternion(R).tolist()}


def step_label(a: BasePair, b: BasePair) -> str:
    """``<pair i>/<pair i+1>``, e.g. ``C17C:C15G/C18G:C14C``."""
    return f"{a.label}/{b.label}"


def duplex_steps(duplex: Duplex) -> list[dict[str, Any]]:
    """Step parameters of a duplex as a list of ``{step, shift, slide, rise, tilt, roll, twist, mid_frame}``.

    Parameters
    ----------
    duplex : Duplex

    Returns
    -------
    list of dict
        One per step; shift/slide/rise in Angstrom, tilt/roll/twist in degrees, ``mid_frame`` as
        :func:`frame_dict`.
    """
    params, Rm, om = fr.step_parameters(duplex.R, duplex.origins)
    out = []
    for i, row in enumerate(params):
        d: dict[str, Any] = {"step": step_label(duplex.pairs[i], duplex.pairs[i + 1])}
        d.update({k: float(v) for k, v in zip(fr.STEP_PARAMETER_NAMES, row)})
        d["mid_frame"] = frame_dict(Rm[i], om[i])
        out.append(d)
    return out


def bend_angle_deg(duplex: Duplex, first: int = 0, last: int = -1) -> float:
    """Angle (deg) between the z axes (normals) of pairs ``first`` and ``last`` of a duplex."""
    z1, z2 = duplex.pairs[first].R[:, 2], duplex.pairs[last].R[:, 2]
    return math.degrees(math.acos(float(np.clip(z1 @ z2, -1.0, 1.0))))


def end_frames(duplex: Duplex) -> dict[str, dict[str, Any]]:
    """Frames of the two terminal base pairs of a duplex with d3 pointing **out** of the duplex.

    At the strand-I 3' end the pair frame is returned as it is; at the strand-I 5' end it is turned by 180 deg
    about d1 (d2, d3 negated), which is the Olson frame of the same pair read with the other strand as strand I.

    Returns
    -------
    dict
        ``{'first': {...}, 'last': {...}}``, each with ``bp`` (label), ``r`` (Angstrom), ``d1``, ``d2``, ``d3``,
        ``q`` (w, x, y, z) and ``d3_points: 'out'``.
    """
    p0, p1 = duplex.pairs[0], duplex.pairs[-1]
    first = {"bp": p0.label, **frame_dict(p0.R @ fr.FLIP, p0.origin), "d3_points": "out"}
    last = {"bp": p1.label, **frame_dict(p1.R, p1.origin), "d3_points": "out"}
    return {"first": first, "last": last}


def _flip_end(e: dict[str, Any]) -> dict[str, Any]:
    R = np.column_stack([e["d1"], e["d2"], e["d3"]]) @ fr.FLIP
    return {"bp": e["bp"], **frame_dict(R, e["r"]), "d3_points": "in"}


def loop_cases(duplex_a: Duplex, duplex_b: Duplex) -> list[dict[str, Any]]:
    """The four ways a loop can join an end of ``duplex_a`` to an end of ``duplex_b``.

    At the loop start d3 points out of duplex a, at the loop end d3 points into duplex b, so the pair frames are the
    rod's boundary frames (the layout of ``lac_loop_end_frames.json``).

    Returns
    -------
    list of dict
        Keys ``start_bp``, ``end_bp``, ``r0``, ``d1_0``, ``d2_0``, ``d3_0``, ``q0``, ``rL``, ``d1_L``, ``d2_L``,
        ``d3_L``, ``qL`` (Angstrom), ``end_to_end_distance`` (Angstrom), ``angle_d3_0_d3_L_deg`` and
        ``relative_rotation_angle_deg``.
    """
    ea, eb = end_frames(duplex_a), end_frames(duplex_b)
    cases = []
    for ka in ("first", "last"):
        for kb in ("first", "last"):
            s, e = ea[ka], _flip_end(eb[kb])
            R0 = np.column_stack([s["d1"], s["d2"], s["d3"]])
            RL = np.column_stack([e["d1"], e["d2"], e["d3"]])
            c = {"start_bp": s["bp"], "end_bp": e["bp"], "r0": s["r"], "d1_0": s["d1"], "d2_0": s["d2"],
                 "d3_0": s["d3"], "q0": s["q"], "rL": e["r"], "d1_L": e["d1"], "d2_L": e["d2"], "d3_L": e["d3"],
                 "qL": e["q"],
                 "end_to_end_distance": float(np.linalg.norm(np.subtract(e["r"], s["r"]))),
                 "angle_d3_0_d3_L_deg": math.degrees(math.acos(float(np.clip(R0[:, 2] @ RL[:, 2], -1, 1)))),
                 "relative_rotation_angle_deg": fr.rotation_angle_deg(R0, RL)}
            cases.append(c)
    return cases


def frames_report(path: str | os.PathLike[str], model_index: int = 0) -> dict[str, Any]:
    """Base-pair frames and step parameters of every duplex of a structure file.

    Parameters
    ----------
    path : path
        PDB or mmCIF file.
    model_index : int
        Model to analyse.

    Returns
    -------
    dict
        ``{'source', 'units', 'duplexes': [{'n_bp', 'sequence', 'pairs': [{'bp', r, d1, d2, d3, q}],
        'steps': [...] (see :func:`duplex_steps`), 'bend_angle_deg'}], 'steps': steps of the first duplex}``.
    """
    dups = read_duplexes(path, model_index)
    out_d = []
    for d in dups:
        out_d.append({
            "n_bp": len(d), "sequence": d.sequence,
            "pairs": [{"bp": p.label, **frame_dict(p.R, p.origin)} for p in d.pairs],
            "steps": duplex_steps(d),
            "bend_angle_deg": bend_angle_deg(d),
        })
    return {"source": str(path), "units": {"length": "Angstrom", "angle": "degree"},
            "convention": "Olson et al. 2001 standard base-pair frames; 3DNA (CEHS) step parameters",
            "steps": out_d[0]["steps"], "duplexes": out_d}


def ends_report(path: str | os.PathLike[str], model_index: int = 0) -> dict[str, Any]:
    """Terminal base-pair frames of each duplex and, for two or more duplexes, the loop cases between the first two.

    Returns
    -------
    dict
        ``{'source', 'units', 'quaternion_order', 'duplexes': [{'n_bp', 'sequence', 'ends': end_frames}],
        'cases': loop_cases(duplex 0, duplex 1)}`` (``cases`` only with >= 2 duplexes).
    """
    dups = read_duplexes(path, model_index)
    out: dict[str, Any] = {
        "source": str(path), "units": "Angstrom",
        "quaternion_order": "w,x,y,z (rotation taking lab axes to d1,d2,d3)",
        "frame_note": "Olson et al. 2001 base-pair frames; at each duplex end d3 points out of the duplex; in "
                      "'cases' d3 points out of the first duplex at the loop start and into the second at the end",
        "duplexes": [{"n_bp": len(d), "sequence": d.sequence, "ends": end_frames(d)} for d in dups],
    }
    if len(dups) >= 2:
        out["cases"] = loop_cases(dups[0], dups[1])
    return out


def cap_step_parameters(path: str | os.PathLike[str] | None = None) -> list[dict[str, Any]]:
    """Step parameters of the CAP-bound DNA of 1CGP (30 bp; kinks at the TG/CA steps 10 and 20).

    Parameters
    ----------
    path : path, optional
        A 1CGP file; default the DNA extract shipped with dnarod (``dnarod/data/structures/1cgp_dna.pdb``).

    Returns
    -------
    list of dict
        As :func:`duplex_steps`: ``step``, shift, slide, rise (Angstrom), tilt, roll, twist (deg), ``mid_frame``.
    """
    src = structure_path("1cgp_dna") if path is None else path
    return duplex_steps(read_duplexes(src)[0])


def end_frames_from_file(path: str | os.PathLike[str], model_index: int = 0) -> list[dict[str, dict[str, Any]]]:
    """:func:`end_frames` of every duplex of a structure file (d3 pointing out of each duplex, Angstrom)."""
    return [end_frames(d) for d in read_duplexes(path, model_index)]
