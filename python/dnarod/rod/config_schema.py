"""The schema of the ``dnarod rod solve`` TOML config (docs/rod_cli.md), checked before anything is solved.

:func:`read_config` reads a file (UTF-8 text, TOML) with errors that name it; :func:`validate_config`
checks every table against the schema below and raises one ``ValueError`` that lists every problem with its
key path (``[model].length_nm``, ``[[continuation]][1].to``), the value found and what is valid. Numbers are
numbers (a string "60" or a bool is not), counts are whole numbers (``steps = 2.5`` is refused, not
truncated), and ranges are those of the physics (rigidities > 0, A/C > 0, ...).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from pathlib import Path
from typing import Any

from dnarod.bvp.options import SolverOptions

__all__ = ["read_config", "validate_config", "TOP_LEVEL", "STAGE_PARAMETERS"]

TOP_LEVEL = ("model", "initial", "bc", "continuation", "solver", "electrostatics", "sterics")
MEANS = ("harmonic", "arithmetic")
METHODS = ("natural", "arclength")
MODEL_FIELDS = ("A1", "A2", "C", "kappa1_0", "kappa2_0", "omega_0", "length_nm", "temperature_K")
STAGE_PARAMETERS = ("move_end", "twist_end", "electrostatics", "A_over_C", "anisotropy",
                    "intrinsic_curvature_scale", *MODEL_FIELDS)
POSITIVE_STAGE_TARGETS = {"A_over_C", "anisotropy", "A1", "A2", "C", "length_nm", "temperature_K"}
# [model] scalars: (must be > 0)
MODEL_SCALARS = {"length_nm": True, "temperature_K": True, "persistence_length_nm": True,
                 "twist_persistence_length_nm": True, "A_over_C": True, "anisotropy": True}
# [model] profiles: a number or {s_nm = [...], values = [...]}: (values must be > 0)
MODEL_PROFILES = {"A1_pN_nm2": True, "A2_pN_nm2": True, "C_pN_nm2": True, "kappa1_0_per_nm": False,
                  "kappa2_0_per_nm": False, "omega_0_per_nm": False}
BC_VECTORS = {"start_r_nm": 3, "end_r_nm": 3, "start_q": 4, "end_q": 4, "start_d1": 3, "start_d3": 3,
              "end_d1": 3, "end_d3": 3}
ELECTROSTATICS = {"ionic_strength_mM", "charge_model", "charge_e_per_nm", "cutoff_debye", "exclude_nm",
                  "charge_spacing_nm", "steps", "method"}
MAX_STAGE_STEPS = 100_000


def read_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a TOML config; ``ValueError`` naming the file when it is not a readable UTF-8 TOML file."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"config {p} is a directory, not a TOML file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read config {p}: {exc.strerror or exc}") from None
    nul = data.find(b"\x00")
    if nul >= 0:
        raise ValueError(f"config {p} is a binary file (NUL byte at {nul}), not TOML text")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"config {p} is not UTF-8 text (byte {exc.start}: 0x{data[exc.start]:02x}); save it as "
                         "UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {p} is not valid TOML: {exc}") from None


class _Problems(list):
    def add(self, path: str, message: str) -> None:
        self.append(f"{path} {message}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _number(probs: _Problems, path: str, x: Any, positive: bool = False, nonnegative: bool = False) -> bool:
    if not _is_number(x):
        probs.add(path, f"must be a number, got {x!r}")
        return False
    if not math.isfinite(x):
        probs.add(path, f"must be finite, got {x!r}")
        return False
    if positive and not x > 0:
        probs.add(path, f"must be > 0, got {x!r}")
        return False
    if nonnegative and x < 0:
        probs.add(path, f"must be >= 0, got {x!r}")
        return False
    return True


def _vector(probs: _Problems, path: str, x: Any, n: int, nonzero: bool = False) -> None:
    if not isinstance(x, list) or len(x) != n or not all(_is_number(c) and math.isfinite(c) for c in x):
        probs.add(path, f"must be a list of {n} finite numbers, got {x!r}")
    elif nonzero and not any(c != 0 for c in x):
        probs.add(path, f"must not be the zero vector, got {x!r}")


def _table(probs: _Problems, path: str, x: Any) -> bool:
    if not isinstance(x, dict):
        probs.add(path, f"must be a table, got {x!r}")
        return False
    return True


def _unknown(probs: _Problems, path: str, tab: dict[str, Any], known: Any) -> None:
    bad = sorted(set(tab) - set(known))
    if bad:
        probs.add(path, f"has unknown keys {bad}; valid: {sorted(known)}")


def _profile(probs: _Problems, path: str, x: Any, positive: bool) -> None:
    if isinstance(x, dict):
        _unknown(probs, path, x, ("s_nm", "values"))
        missing = [k for k in ("s_nm", "values") if k not in x]
        if missing:
            probs.add(path, f"is a profile table and needs s_nm = [...] and values = [...]; missing {missing}")
            return
        s, vals = x["s_nm"], x["values"]
        for key, arr in (("s_nm", s), ("values", vals)):
            if not isinstance(arr, list) or len(arr) < 2 or not all(_is_number(c) and math.isfinite(c) for c in arr):
                probs.add(f"{path}.{key}", f"must be a list of at least 2 finite numbers, got {arr!r}")
                return
        if len(s) != len(vals):
            probs.add(path, f"s_nm and values must have the same length, got {len(s)} and {len(vals)}")
        elif any(b <= a for a, b in zip(s, s[1:])):
            probs.add(f"{path}.s_nm", f"must increase, got {s!r}")
        if positive and any(c <= 0 for c in vals):
            probs.add(f"{path}.values", f"must all be > 0 (a rigidity), got {vals!r}")
    else:
        _number(probs, path, x, positive=positive)


def _model(probs: _Problems, tab: Any) -> None:
    if not _table(probs, "[model]", tab):
        return
    _unknown(probs, "[model]", tab, [*MODEL_SCALARS, *MODEL_PROFILES, "mean"])
    if "length_nm" not in tab:
        probs.add("[model].length_nm", "is missing (the contour length in nm, > 0)")
    for key, pos in MODEL_SCALARS.items():
        if key in tab:
            _number(probs, f"[model].{key}", tab[key], positive=pos)
    for key, pos in MODEL_PROFILES.items():
        if key in tab:
            _profile(probs, f"[model].{key}", tab[key], pos)
    if "mean" in tab and tab["mean"] not in MEANS:
        probs.add("[model].mean", f"must be one of {list(MEANS)}, got {tab['mean']!r}")


def _initial(probs: _Problems, tab: Any) -> None:
    if not _table(probs, "[initial]", tab):
        return
    _unknown(probs, "[initial]", tab, ("type", "twist_turns"))
    if tab.get("type", "ring") != "ring":
        probs.add("[initial].type", f"must be 'ring' (the exact circle, the only start), got {tab['type']!r}")
    if "twist_turns" in tab:
        _number(probs, "[initial].twist_turns", tab["twist_turns"])


def _bc(probs: _Problems, tab: Any) -> None:
    if not _table(probs, "[bc]", tab):
        return
    _unknown(probs, "[bc]", tab, BC_VECTORS)
    for key, n in BC_VECTORS.items():
        if key in tab:
            _vector(probs, f"[bc].{key}", tab[key], n, nonzero=not key.endswith("_r_nm"))
    for end in ("start", "end"):
        if f"{end}_d1" in tab and f"{end}_d3" not in tab or f"{end}_d3" in tab and f"{end}_d1" not in tab:
            probs.add(f"[bc].{end}_d1/{end}_d3", f"must be given together (or use {end}_q)")


def _stages(probs: _Problems, stages: Any, cfg: dict[str, Any]) -> None:
    if not isinstance(stages, list) or not all(isinstance(st, dict) for st in stages):
        probs.add("[[continuation]]", f"must be an array of tables ([[continuation]] blocks), got {stages!r}")
        return
    for k, st in enumerate(stages):
        path = f"[[continuation]][{k}]"
        _unknown(probs, path, st, ("parameter", "method", "steps", "from", "to", "turns"))
        par = st.get("parameter")
        if par is None:
            probs.add(f"{path}.parameter", f"is missing; one of {list(STAGE_PARAMETERS)}")
            continue
        if par not in STAGE_PARAMETERS:
            probs.add(f"{path}.parameter", f"must be one of {list(STAGE_PARAMETERS)}, got {par!r}")
            continue
        if "method" in st and st["method"] not in METHODS:
            probs.add(f"{path}.method", f"must be one of {list(METHODS)}, got {st['method']!r}")
        if "steps" in st:
            s = st["steps"]
            if isinstance(s, bool) or not isinstance(s, int):
                probs.add(f"{path}.steps", f"must be a whole number of steps (1..{MAX_STAGE_STEPS}), got {s!r}")
            elif not 1 <= s <= MAX_STAGE_STEPS:
                probs.add(f"{path}.steps", f"must lie in [1, {MAX_STAGE_STEPS}], got {s}")
        if par == "move_end":
            bc = cfg.get("bc")
            if not isinstance(bc, dict):
                probs.add(f"{path} (move_end)", "needs a [bc] table with the target clamps")
            else:
                if "end_r_nm" not in bc:
                    probs.add("[bc].end_r_nm", "is missing (the target end position of move_end, 3 numbers in nm)")
                if "end_q" not in bc and not ("end_d1" in bc and "end_d3" in bc):
                    probs.add("[bc].end_q", "is missing: the target end frame of move_end is end_q = [w, x, y, z] "
                                            "or end_d1 and end_d3")
        elif par == "twist_end":
            if "turns" in st:
                _number(probs, f"{path}.turns", st["turns"])
        elif par != "electrostatics":
            if "to" not in st:
                probs.add(f"{path}.to", f"is missing (the target value of {par})")
            else:
                _number(probs, f"{path}.to", st["to"], positive=par in POSITIVE_STAGE_TARGETS)
            if "from" in st:
                _number(probs, f"{path}.from", st["from"], positive=par in POSITIVE_STAGE_TARGETS)


def _solver(probs: _Problems, tab: Any) -> None:
    if not _table(probs, "[solver]", tab):
        return
    fields = {f.name: f for f in dataclasses.fields(SolverOptions)}
    _unknown(probs, "[solver]", tab, fields)
    for key, val in tab.items():
        if key not in fields:
            continue
        kind = type(fields[key].default)
        if kind is bool:
            if not isinstance(val, bool):
                probs.add(f"[solver].{key}", f"must be true or false, got {val!r}")
        elif kind is int:
            if isinstance(val, bool) or not isinstance(val, int):
                probs.add(f"[solver].{key}", f"must be a whole number, got {val!r}")
        else:
            _number(probs, f"[solver].{key}", val, positive=True)
    if not any(p.startswith("[solver]") for p in probs):
        try:
            SolverOptions(**tab)
        except (ValueError, TypeError) as exc:
            probs.add("[solver]", str(exc))


def _electrostatics(probs: _Problems, tab: Any) -> None:
    if not _table(probs, "[electrostatics]", tab):
        return
    _unknown(probs, "[electrostatics]", tab, ELECTROSTATICS)
    for key, kw in (("ionic_strength_mM", {"positive": True}), ("charge_e_per_nm", {}),
                    ("cutoff_debye", {"positive": True}), ("exclude_nm", {"nonnegative": True})):
        if key in tab:
            _number(probs, f"[electrostatics].{key}", tab[key], **kw)
    if "charge_spacing_nm" in tab and tab["charge_spacing_nm"] not in ("nodes", "default"):
        _number(probs, "[electrostatics].charge_spacing_nm", tab["charge_spacing_nm"], positive=True)
    if "steps" in tab and (isinstance(tab["steps"], bool) or not isinstance(tab["steps"], int) or tab["steps"] < 1):
        probs.add("[electrostatics].steps", f"must be a whole number >= 1, got {tab['steps']!r}")
    if "method" in tab and tab["method"] not in METHODS:
        probs.add("[electrostatics].method", f"must be one of {list(METHODS)}, got {tab['method']!r}")
    if "charge_model" in tab and not isinstance(tab["charge_model"], str):
        probs.add("[electrostatics].charge_model", f"must be a name, got {tab['charge_model']!r}")


def validate_config(cfg: Any, source: str = "config") -> dict[str, Any]:
    """Check a parsed config against the schema; return it, or raise one ``ValueError`` listing every
    problem with its key path (``source`` names the file in the message)."""
    probs = _Problems()
    if not isinstance(cfg, dict):
        raise ValueError(f"{source}: must be a TOML table of tables, got {cfg!r}")
    _unknown(probs, "(top level)", cfg, TOP_LEVEL)
    if "model" not in cfg:
        probs.add("[model]", "is missing (it needs at least length_nm)")
    else:
        _model(probs, cfg["model"])
    if "initial" in cfg:
        _initial(probs, cfg["initial"])
    if "bc" in cfg:
        _bc(probs, cfg["bc"])
    if "continuation" in cfg:
        _stages(probs, cfg["continuation"], cfg)
    if "solver" in cfg:
        _solver(probs, cfg["solver"])
    if cfg.get("electrostatics") is not None:
        _electrostatics(probs, cfg["electrostatics"])
    if probs:
        n = len(probs)
        raise ValueError(f"{source}: {n} problem{'s' if n > 1 else ''}: " + "; ".join(probs))
    return cfg
