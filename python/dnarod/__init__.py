"""dnarod: DNA loops with continuum and statistical mechanics.

Modules, in the order of the seed paper (Balaeff, Koudella, Mahadevan & Schulten 2004):

* :mod:`dnarod.units` -- constants, units (nm, ns, pN nm, kT) and DNA defaults
* :mod:`dnarod.wlc` -- the discrete worm-like chain: exact sampling, pivot Monte Carlo, looping statistics
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dnarod")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
