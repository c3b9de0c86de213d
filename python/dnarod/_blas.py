"""BLAS threading for the solvers' small dense linear algebra.

The rod solver's dense work is small (a 231 x 231 LU and a few hundred band solves for the electrostatic load
of a lac loop): a multithreaded OpenBLAS spends more time waking and synchronising its threads than computing.
Measured on the 2-core machine, idle: the 26 nm electrostatic loop continuation took 1.05 s with OpenBLAS's
default two threads and 0.20 s with one. The solvers therefore run with BLAS limited to one thread for their
duration (threadpoolctl; the caller's setting is restored afterwards). Parallelism lives in the Rust kernels.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

_controller = None


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit BLAS libraries to one thread inside the block (no-op without threadpoolctl; re-entrant)."""
    global _controller
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional at run time: only slower without it
        yield
        return
    if _controller is None:
        _controller = ThreadpoolController()
    with _controller.limit(limits=1, user_api="blas"):
        yield
