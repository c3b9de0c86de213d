"""Which end loads the protein feels: the zero-temperature ones of the BVP or the thermal means of the
Brownian rod (``dnarod.rodbd``, ``dnarod lac bd``), with their standard errors (docs/md.md, section 3).

The Brownian rod reports ``hand_force_mean_pN`` / ``hand_torque_mean_pN_nm`` [start, end] in the convention of
:meth:`dnarod.rod.solution.RodSolution.end_forces_pN` / ``end_torques_pN_nm``: the load each rod end exerts
on its support, lab frame, the torque about the clamp point. The clamp points and frames are those of the BVP
solution the Brownian rod was mapped from, so the thermal loads replace the BVP's on the same atoms about the
same points (:func:`with_loads`) and :func:`dnarod.md.loads.distribute_load` distributes them unchanged.

A ``lac bd`` JSON is accepted for a solution only when it describes the same rod: the same loop name (when
one is given) and BVP end loads (``hand_force_bvp_pN``, ``hand_torque_bvp_pN_nm``) and energy equal to the
solution's (relative 1e-3: another loop, anisotropy, end case or the CAP mimic changes them by far more).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V

__all__ = ["LOADS_SOURCES", "EndLoads", "bvp_loads", "thermal_loads", "thermal_loads_from_json", "read_lac_bd_summary", "with_loads",
           "CASE_RTOL"]

LOADS_SOURCES = ("bvp", "thermal")
CASE_RTOL = 1e-3
"""Relative agreement of a ``lac bd`` JSON's BVP loads and energy with the solution's (same rod)."""


@dataclass(frozen=True)
class EndLoads:
    """The loads of the two rod ends [start, end] applied to the protein-bound DNA.

    Attributes
    ----------
    source : {"bvp", "thermal"}
    force_pN, torque_pN_nm : (2, 3) arrays
        Force each end exerts on its support (pN) and torque about its clamp point (pN nm), lab frame.
    force_stderr_pN, torque_stderr_pN_nm : (2, 3) arrays or None
        Standard errors of thermal means (None for the BVP's).
    bvp_force_pN, bvp_torque_pN_nm : (2, 3) arrays
        The zero-temperature loads of the BVP solution (equal to ``force_pN`` for ``source="bvp"``).
    thermal : dict
        For thermal loads: the Brownian rod's run (segment, duration, trajectories, seed, temperature), its
        discrete zero-temperature loads and the thermal shift of the means from them, where they came from.
    """

    source: str
    force_pN: NDArray
    torque_pN_nm: NDArray
    bvp_force_pN: NDArray
    bvp_torque_pN_nm: NDArray
    force_stderr_pN: NDArray | None = None
    torque_stderr_pN_nm: NDArray | None = None
    thermal: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """JSON keys of ``lac build``: ``loads_source``, the stderrs and the zero-temperature loads."""
        se = (lambda a: None if a is None else np.asarray(a).tolist())
        out = {"loads_source": self.source, "applied_force_stderr_pN": se(self.force_stderr_pN),
               "applied_torque_stderr_pN_nm": se(self.torque_stderr_pN_nm),
               "zero_temperature_force_pN": self.bvp_force_pN.tolist(),
               "zero_temperature_torque_pN_nm": self.bvp_torque_pN_nm.tolist()}
        if self.thermal:
            out["thermal"] = self.thermal
        return out

    def summary_line(self) -> str:
        """One line for the run script and the console."""
        if self.source == "bvp":
            return "zero-temperature end loads of the BVP solution (dnarod.rod)"
        t = {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in self.thermal.items()}
        return (f"thermal means of the Brownian rod (dnarod.rodbd: {t.get('trajectories')} x {t.get('duration_us')} "
                f"us, {t.get('segment_bp')}-bp segments, {t.get('temperature_K')} K; {t.get('origin')})")


def _solution_loads(solution: Any) -> tuple[NDArray, NDArray]:
    return np.asarray(solution.end_forces_pN(), float), np.asarray(solution.end_torques_pN_nm(), float)


def bvp_loads(solution: Any) -> EndLoads:
    """The zero-temperature end loads of a rod solution (``end_forces_pN``, ``end_torques_pN_nm``)."""
    F, T = _solution_loads(solution)
    return EndLoads("bvp", F, T, F, T)


def _arr23(d: Mapping[str, Any], key: str, what: str) -> NDArray:
    if key not in d:
        raise ValueError(f"{what}: key {key!r} is missing")
    try:
        a = np.asarray(d[key], float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: {key} is not a list of numbers") from None
    if a.shape != (2, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: {key} must hold two finite 3-vectors [start, end], got shape {a.shape}")
    return a


def _close(a: NDArray, b: NDArray, rtol: float) -> bool:
    """Per end: |a - b| <= rtol max(|a|, |b|) + 1e-9."""
    return all(np.linalg.norm(x - y) <= rtol * max(np.linalg.norm(x), np.linalg.norm(y)) + 1e-9 for x, y in zip(a, b))


def read_lac_bd_summary(source: str | os.PathLike[str] | Mapping[str, Any], loop: str | None = None
                        ) -> dict[str, Any]:
    """A thermal ``dnarod lac bd`` summary (file or dict) with its keys checked, and its loop when ``loop`` is
    given (no solution needed: a quick refusal before a rod is solved). Raises ``ValueError`` as
    :func:`thermal_loads_from_json`."""
    what = f"loads JSON {str(source)!r}" if not isinstance(source, Mapping) else "loads JSON"
    if isinstance(source, Mapping):
        d = dict(source)
    else:
        p = Path(source)
        if not p.is_file():
            raise ValueError(f"{what} does not exist")
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{what} is not JSON: {exc}") from None
        if not isinstance(d, dict):
            raise ValueError(f"{what} is not a lac bd summary (not a JSON object)")
    if "equipartition" in d or "bc" in d:
        raise ValueError(f"{what} is a `dnarod rod bd` summary; the thermal loads come from `dnarod lac bd`")
    if "hand_force_bvp_pN" not in d:
        raise ValueError(f"{what} is not a `dnarod lac bd` summary (no hand_force_bvp_pN)")
    if "hand_force_mean_pN" not in d:
        raise ValueError(f"{what} holds no thermal means: a zero-temperature run (temperature_K = "
                         f"{d.get('temperature_K')}); run `dnarod lac bd` with noise")
    if loop is not None and d.get("loop") != loop:
        raise ValueError(f"{what} is for the {d.get('loop')!r} loop, this build is for the {loop!r} loop")
    return d


def thermal_loads_from_json(source: str | os.PathLike[str] | Mapping[str, Any], solution: Any, *,
                            loop: str | None = None, rtol: float = CASE_RTOL) -> EndLoads:
    """The thermal means of a ``dnarod lac bd`` summary (file or dict), checked against ``solution``.

    Parameters
    ----------
    source : path or dict
        The ``lac bd`` JSON (``--json``, default ``OUT/lac_bd_summary.json``) or its contents.
    solution : RodSolution
        The rod the complex is built on: the JSON's BVP loads and energy must equal its own.
    loop : str, optional
        The loop this build is for (``"U"``, ``"O"``); the JSON's ``loop`` must be the same.
    rtol : float
        Relative agreement of the BVP loads and energy (:data:`CASE_RTOL`).

    Raises
    ------
    ValueError
        A file that is not a thermal ``lac bd`` summary (a ``rod bd`` one, a zero-temperature run, missing or
        malformed keys), or one for another loop or another rod (its BVP loads differ).
    """
    what = f"loads JSON {str(source)!r}" if not isinstance(source, Mapping) else "loads JSON"
    d = read_lac_bd_summary(source, loop)
    F, T = _solution_loads(solution)
    Fb, Tb = _arr23(d, "hand_force_bvp_pN", what), _arr23(d, "hand_torque_bvp_pN_nm", what)
    e_json, e_sol = d.get("energy_bvp_kT"), float(solution.energy_kT)
    same_e = isinstance(e_json, (int, float)) and abs(e_json - e_sol) <= rtol * max(abs(e_sol), 1.0)
    if not (_close(Fb, F, rtol) and _close(Tb, T, rtol) and same_e):
        raise ValueError(
            f"{what} is for another rod: its BVP end loads / energy differ from this solution's (start force "
            f"{np.round(Fb[0], 3).tolist()} vs {np.round(F[0], 3).tolist()} pN, energy {e_json} vs {e_sol:.4f} kT;"
            f" loop {d.get('loop')!r}, anisotropy {d.get('anisotropy')}); run `dnarod lac bd` for the same loop, "
            f"anisotropy and end case (the Brownian rod has no CAP mimic, electrostatics or sterics)")
    stats = {k: _arr23(d, k, what) for k in ("hand_force_mean_pN", "hand_force_stderr_pN", "hand_torque_mean_pN_nm",
                                            "hand_torque_stderr_pN_nm", "hand_force_zero_temperature_pN",
                                            "hand_torque_zero_temperature_pN_nm")}
    for k in ("hand_force_stderr_pN", "hand_torque_stderr_pN_nm"):
        if np.any(stats[k] < 0):
            raise ValueError(f"{what}: {k} holds negative standard errors")
    origin = f"read from {source}" if not isinstance(source, Mapping) else "read from a lac bd summary"
    return _from_summary(d, stats, F, T, origin)


def _from_summary(d: Mapping[str, Any], s: dict[str, NDArray], F: NDArray, T: NDArray, origin: str) -> EndLoads:
    fm, fe, tm, te = (s[k] for k in ("hand_force_mean_pN", "hand_force_stderr_pN", "hand_torque_mean_pN_nm",
                                     "hand_torque_stderr_pN_nm"))
    f0, t0 = s["hand_force_zero_temperature_pN"], s["hand_torque_zero_temperature_pN_nm"]
    info = {"origin": origin, "loop": d.get("loop"),
            **{k: d.get(k) for k in ("segment_bp", "n_segments", "anisotropy", "temperature_K", "duration_us",
                                     "burn_in_ns", "trajectories", "dt_ns", "relax_ns", "energy_above_minimum_kT",
                                     "energy_above_minimum_stderr_kT", "energy_above_minimum_harmonic_kT")},
            "seed": d.get("seed"),
            "discrete_zero_temperature_force_pN": f0.tolist(), "discrete_zero_temperature_torque_pN_nm": t0.tolist(),
            # the thermal effect at the same discretisation: mean minus the relaxed discrete rod (error: the mean's)
            "thermal_shift_force_pN": (fm - f0).tolist(), "thermal_shift_torque_pN_nm": (tm - t0).tolist(),
            # the two hands balance exactly at 0 K; the thermal means up to noise and the Fixman pseudo-force
            "net_force_pN": (fm[0] + fm[1]).tolist(),
            "net_force_stderr_pN": np.sqrt(fe[0] ** 2 + fe[1] ** 2).tolist()}
    return EndLoads("thermal", fm, tm, F, T, fe, te, info)


def thermal_loads(solution: Any, *, segment_bp: int = 2, duration_us: float = 0.1, burn_in_ns: float = 20.0,
                  relax_ns: float = 100.0, trajectories: int = 4, seed: int = 0, threads: int = 0,
                  temperature_K: float | None = None, loop: str | None = None, anisotropy: float | None = None,
                  progress: Callable[[str], None] | None = None) -> EndLoads:
    """Thermal mean end loads of ``solution`` from a Brownian-rod run (:func:`dnarod.rodbd.lacloop.thermal_loop`).

    Parameters
    ----------
    solution : RodSolution
        Clamped at both ends, uniform stiffnesses and intrinsic strains, no external load (the Brownian rod
        has no electrostatics, sterics or CAP mimic), a whole number of ``segment_bp`` segments long.
    segment_bp : int
        Base pairs per segment of the discrete rod (1, 2 or 4 for the lac loop; docs/rod_bd.md).
    duration_us, burn_in_ns, relax_ns : float
        Thermal time per trajectory (us), the start of it dropped (ns), the noise-off relaxation before (ns).
    trajectories, seed, threads : int
        Independent trajectories (the standard errors are their scatter from 4 on), seed, threads (0: all).
    temperature_K : float, optional
        Noise temperature (default the rod model's).
    loop, anisotropy : optional
        Recorded in the report (``loop`` names the run in its messages).

    Raises
    ------
    ValueError
        For a solution the Brownian rod cannot take or bad run parameters (from ``thermal_loop``).
    """
    from dnarod.rodbd.lacloop import thermal_loop

    problem = getattr(solution, "problem", None)
    if problem is None:
        raise ValueError("thermal loads need the solution's rod problem (a file whose model could not be rebuilt)")
    m = problem.model
    if m.external_force is not None or getattr(solution, "load_parameters", None) or \
            abs(float(solution.energies_pN_nm.get("external", 0.0))) > 0:
        raise ValueError("thermal loads: the solution carries an external load (electrostatics or sterics), "
                         "which the Brownian rod does not have; use --loads bvp")
    V.positive("duration_us", duration_us, "us")
    if anisotropy is None:  # recorded only; a non-uniform model is refused by the mapping below
        anisotropy = float(m.A1) / float(m.A2) if isinstance(m.A1, (int, float)) and isinstance(m.A2, (int, float)) \
            else float("nan")
    d, _ = thermal_loop(loop or "rod", anisotropy=float(anisotropy), segment_bp=segment_bp, duration_ns=duration_us * 1e3,
                        burn_in_ns=burn_in_ns, relax_ns=relax_ns, trajectories=trajectories,
                        temperature_K=temperature_K, seed=seed, threads=threads, progress=progress,
                        solution=solution)
    d["seed"] = seed
    d["loop"] = loop
    F, T = _solution_loads(solution)
    s = {k: np.asarray(d[k], float) for k in ("hand_force_mean_pN", "hand_force_stderr_pN", "hand_torque_mean_pN_nm",
                                              "hand_torque_stderr_pN_nm", "hand_force_zero_temperature_pN",
                                              "hand_torque_zero_temperature_pN_nm")}
    return _from_summary(d, s, F, T, "computed in this run")


def with_loads(cx: Any, loads: EndLoads) -> Any:
    """A copy of a :class:`dnarod.md.join.Complex` whose two clamps carry ``loads`` (same atoms, same points)."""
    if len(cx.clamps) != 2:
        raise ValueError(f"with_loads needs a complex with two clamps, got {len(cx.clamps)}")
    clamps = [{**c, "force_pN": np.asarray(loads.force_pN[k], float), "torque_pN_nm":
               np.asarray(loads.torque_pN_nm[k], float)} for k, c in enumerate(cx.clamps)]
    return dataclasses.replace(cx, clamps=clamps)
