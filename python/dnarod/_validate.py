"""Input checks that name the parameter, the value and the valid range.

Every public entry point validates its arguments with these helpers so that bad input fails early with a
``ValueError`` (or ``TypeError``) a user can act on, instead of a traceback from deep inside the numerics.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np


def _num(name: str, value: Any) -> float:
    # bool is an int subclass: True would silently become 1.0; strings are not numbers either ("60" is a
    # typo in a config more often than a number)
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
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


# --- sizes: bounded by what the machine holds and by what can run ------------------------------------------
def available_memory_bytes() -> int:
    """Memory the process may still allocate (bytes): the available physical memory (Linux
    ``MemAvailable``; ``SC_AVPHYS_PAGES`` elsewhere), capped by an address-space limit (``ulimit -v``)."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 1 << 40
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
            avail = min(avail, soft)
    except (ImportError, OSError, ValueError):
        pass
    return int(avail)


def _bytes(n: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n:.0f} B"


def memory(what: str, n_bytes: float, hint: str = "") -> None:
    """Refuse an allocation of ``n_bytes`` (an estimate, made before allocating) that would not fit in
    half the available memory: a clear ``ValueError`` instead of a ``MemoryError`` or an allocator abort.

    Parameters
    ----------
    what : str
        What is allocated, naming the options that size it (e.g. ``"the histogram of bins=10^12"``).
    n_bytes : float
        Estimated size in bytes.
    hint : str
        How to make it smaller.
    """
    avail = available_memory_bytes()
    if not math.isfinite(n_bytes) or n_bytes > 0.5 * avail:
        h = f"; {hint}" if hint else ""
        raise ValueError(f"{what} needs about {_bytes(n_bytes)} of memory, more than half of the "
                         f"{_bytes(avail)} available{h}")


MAX_WORK_UNITS = 1e13
"""The largest run dnarod starts (in elementary steps: one segment grown, one bead moved one step): about a
day on one core at the kernels' ~1e8 per second; beyond it a run is a typo, not a plan."""


def work(what: str, units: float, hint: str = "") -> None:
    """Refuse a run of more than ``MAX_WORK_UNITS`` elementary steps (it would run for days)."""
    if not math.isfinite(units) or units > MAX_WORK_UNITS:
        h = f"; {hint}" if hint else ""
        raise ValueError(f"{what} is about {units:.3g} elementary steps, more than the {MAX_WORK_UNITS:.0e} "
                         f"(about a day on one core) that dnarod runs{h}")
