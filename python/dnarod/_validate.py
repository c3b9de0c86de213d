"""Input checks that name the parameter, the value and the valid range.

Every public entry point validates its arguments with these helpers so that bad input fails early with a
``ValueError`` (or ``TypeError``) a user can act on, instead of a traceback from deep inside the numerics.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np


def _num(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(x):
        raise ValueError(f"{name} must be a number, got NaN")
    return x


def finite(name: str, value: Any) -> float:
    x = _num(name, value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


def positive(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as float; raise if it is not a finite number > 0."""
    x = finite(name, value)
    if x <= 0:
        u = f" {unit}" if unit else ""
        raise ValueError(f"{name} must be > 0{u}, got {value!r}{u}")
    return x


def nonnegative(name: str, value: Any, unit: str = "") -> float:
    x = finite(name, value)
    if x < 0:
        u = f" {unit}" if unit else ""
        raise ValueError(f"{name} must be >= 0{u}, got {value!r}{u}")
    return x


def in_range(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> float:
    x = finite(name, value)
    bad = (x <= lo if lo_open else x < lo) or (x >= hi if hi_open else x > hi)
    if bad:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must lie in {lb}{lo:g}, {hi:g}{rb}, got {value!r}")
    return x


def integer(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise TypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {v}")
    return v


def choice(name: str, value: Any, options: Sequence[str]) -> str:
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return str(value)


def positive_list(name: str, values: float | Iterable[float], unit: str = "") -> list[float]:
    """A non-empty list of positive numbers (a scalar is accepted as a list of one)."""
    if np.isscalar(values):
        values = [values]  # type: ignore[list-item]
    out = [positive(f"{name}[{i}]", v, unit) for i, v in enumerate(values)]  # type: ignore[arg-type]
    if not out:
        raise ValueError(f"{name} must hold at least one value")
    return out


def seed(name: str, value: Any) -> int:
    return integer(name, value, 0, 2**64 - 1)


def threads(name: str, value: Any) -> int:
    """Thread count: 0 means all cores."""
    return integer(name, value, 0, 4096)
