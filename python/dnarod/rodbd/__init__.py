"""Brownian dynamics of the discrete Kirchhoff rod with a material frame (seed paper section 2(b), issue 12).

``model`` holds the rod (parameters, strains, energy, analytic gradient: the NumPy reference of the Rust
kernel; Debye-Hueckel via ``RodModel(electrostatics=...)``), ``theory`` the exact equilibrium expectations the
tests compare with, ``dynamics`` the runs, ``loops`` clamped loops and rings, ``lacloop`` the thermal lac loop,
``rebuild`` the all-atom rebuild of a recorded frame, ``relax`` the noise-off relaxation of free and clamped rods.
See docs/rod_bd.md.
"""

from dnarod.rodbd.model import Clamp, RodModel, energy, energy_parts, gradient, intrinsic_configuration, positions_from_frames, strains
from dnarod.rodbd.theory import leading_mean_square, strain_mean_square, twist_variance_turns2

__all__ = [
    "Clamp", "RodModel", "energy", "energy_parts", "gradient", "intrinsic_configuration", "leading_mean_square",
    "positions_from_frames", "relax_rod", "strain_mean_square", "strains", "twist_variance_turns2",
]


def __getattr__(name: str):
    # relax_rod needs the compiled kernel (dnarod.rodbd.dynamics): imported on first use, so that importing the
    # package stays light
    if name == "relax_rod":
        from dnarod.rodbd.relax import relax_rod

        return relax_rod
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
