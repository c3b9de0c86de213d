"""The rod's collocation kernels: compiled (``dnarod._core``, ``src/rod/``) and the NumPy reference.

Both implement the same operations on a :class:`~dnarod.rod.discretisation.RodDiscretisation` (stages,
residual, energy densities, Jacobians, the interval blocks, the LU of the local part, the error defect) and
give the same numbers to rounding; the tests compare them. :func:`rod_kernel` makes the choice once per
discretisation, from :data:`RUST_KERNELS`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dnarod.bvp.mesh import defect_estimate, hermite_points
from dnarod.rod.energy import energy_densities
from dnarod.rod.equations import NSTATE, jacobian_local, rhs_local

try:
    from dnarod import _core as _rust
except ImportError:   # pragma: no cover - an extension built without it (source checkout)
    _rust = None
if _rust is not None and not hasattr(_rust, "rod_residual"):   # pragma: no cover - an older extension
    _rust = None

__all__ = ["RUST_KERNELS", "NumpyRodKernel", "RustRodKernel", "rod_kernel"]

Array = NDArray[np.float64]
RodDiscretisation = Any
"""A :class:`dnarod.rod.discretisation.RodDiscretisation` (not imported: that module imports this one)."""

RUST_KERNELS = _rust is not None
"""Use the compiled kernels of ``src/rod/`` for the residual, the Newton matrix, its LU and the error
estimate. False runs the NumPy reference (``rhs_local``, ``jacobian_local``, LAPACK band LU), which the tests
compare against; both give the same numbers to rounding. Read when a discretisation is built."""


class NumpyRodKernel:
    """The NumPy reference kernels (vectorised over nodes)."""

    name = "numpy"

    def stages(self, d: RodDiscretisation, Y: Array) -> tuple[Array, Array, Array, Array | None]:
        g = d.load_scaled(Y)
        F = rhs_local(Y, d.B_n, d.u0_n)
        if g is not None:
            F[7:10] -= g
        Ym = 0.5 * (Y[:, :-1] + Y[:, 1:]) + (d.h / 8.0) * (F[:, :-1] - F[:, 1:])
        Fm = rhs_local(Ym, d.B_m, d.u0_m)
        if g is not None:
            Fm[7:10] -= 0.5 * (g[:, :-1] + g[:, 1:])
        return F, Ym, Fm, g

    def residual(self, d: RodDiscretisation, Y: Array) -> Array:
        return d.collocation_residual(Y)

    def energy_densities(self, d: RodDiscretisation, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        return (*energy_densities(Y, d.B_n, d.u0_n), *energy_densities(Ym, d.B_m, d.u0_m))

    def local_jacobians(self, d: RodDiscretisation, Y: Array, Ym: Array) -> tuple[Array, Array]:
        return jacobian_local(Y, d.B_n, d.u0_n), jacobian_local(Ym, d.B_m, d.u0_m)

    def interval_blocks(self, d: RodDiscretisation, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        J = jacobian_local(Y, d.B_n, d.u0_n)
        Jm = jacobian_local(Ym, d.B_m, d.u0_m)
        h = d.h[:, None, None]
        I = np.eye(NSTATE)
        Ji, Jn = J[:-1], J[1:]
        A = -I - (h / 6) * Ji - (h / 3) * Jm - (h**2 / 12) * (Jm @ Ji)
        B = I - (h / 6) * Jn - (h / 3) * Jm + (h**2 / 12) * (Jm @ Jn)
        return A, B, J, Jm

    def local_factor(self, d: RodDiscretisation, Y: Array) -> tuple[Any, Array | None]:
        return d.banded_factor(Y)

    def defect(self, d: RodDiscretisation, Y: Array, F: Array, g: Array | None) -> Array:
        Bt, ut = d.error_point_profiles()
        h = d.h
        S, dS = hermite_points(Y, F, h)
        fS = rhs_local(np.concatenate(S, axis=1), Bt, ut)
        if g is not None:
            fS[7:10] -= np.concatenate([(1 - tau) * g[:, :-1] + tau * g[:, 1:] for tau in d.error_points], axis=1)
        return defect_estimate(dS, fS, h)


class RustRodKernel:
    """The compiled kernels of ``src/rod/`` (same operations, fused where it saves passes)."""

    name = "rust"

    def stages(self, d: RodDiscretisation, Y: Array) -> tuple[Array, Array, Array, Array | None]:
        g = d.load_scaled(Y)
        F, Ym, Fm = _rust.rod_stages(Y, d.B_n, d.u0_n, d.B_m, d.u0_m, d.h, g)
        return F, Ym, Fm, g

    def residual(self, d: RodDiscretisation, Y: Array) -> Array:
        # one call for the residual and the stages, which the Jacobian and the error estimate reuse
        g = d.load_scaled(Y)
        end = (None, None) if d.free_end else (d.r1, d.Vq1)
        R, (F, Ym, Fm) = _rust.rod_residual(Y, d.B_n, d.u0_n, d.B_m, d.u0_m, d.h, d.r0, d.q0, *end, g)
        d.remember_stages(Y, (F, Ym, Fm, g))
        return R

    def energy_densities(self, d: RodDiscretisation, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        bn, tn = _rust.rod_energy_densities(Y, d.B_n, d.u0_n)
        bm, tm = _rust.rod_energy_densities(Ym, d.B_m, d.u0_m)
        return bn, tn, bm, tm

    def local_jacobians(self, d: RodDiscretisation, Y: Array, Ym: Array) -> tuple[Array, Array]:
        return _rust.rod_jacobian(Y, d.B_n, d.u0_n), _rust.rod_jacobian(Ym, d.B_m, d.u0_m)

    def interval_blocks(self, d: RodDiscretisation, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        return _rust.rod_blocks(Y, Ym, d.B_n, d.u0_n, d.B_m, d.u0_m, d.h)

    def local_factor(self, d: RodDiscretisation, Y: Array) -> tuple[Any, Array | None]:
        # the blocks are built and eliminated in one call (the partial pivoting of gbtrf)
        _, Ym, _, _ = d.stages(Y)
        Ba, Bb = d.bc_blocks()
        return _rust.rod_factor(Y, Ym, d.B_n, d.u0_n, d.B_m, d.u0_m, d.h, Ba, Bb, want_jm=d.has_load)

    def defect(self, d: RodDiscretisation, Y: Array, F: Array, g: Array | None) -> Array:
        Bt, ut = d.error_point_profiles()
        return _rust.rod_defect(Y, F, d.h, Bt, ut, g)


def rod_kernel() -> NumpyRodKernel | RustRodKernel:
    """The kernels selected by :data:`RUST_KERNELS` (compiled when available)."""
    return RustRodKernel() if RUST_KERNELS and _rust is not None else NumpyRodKernel()
