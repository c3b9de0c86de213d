"""The rod boundary-value problem on one mesh: the 13-state Kirchhoff equations collocated (dimensionless).

:class:`RodDiscretisation` implements the kernel interface of :class:`dnarod.bvp.discretisation.Discretisation`
for a :class:`~dnarod.rod.problem.RodProblem`: the material profiles on the mesh, the clamped or free ends,
the external (possibly nonlocal) load and its Jacobian, the axial symmetry of a ring, the metric of the
second variation (rotations of the cross-sections), and the quaternion normalisation of interpolated
states. The compiled or NumPy kernels (:mod:`dnarod.rod.kernels`) are chosen once, when it is built.
Everything is dimensionless (lengths / L, rigidities / A); see :class:`dnarod.rod.equations.Scales`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dnarod.bvp.discretisation import Discretisation, Stages
from dnarod.bvp.mesh import ERROR_POINTS
from dnarod.geometry import quat_rotate
from dnarod.rod.equations import NSTATE, Scales, directors, lab_rotation_matrix
from dnarod.rod.kernels import rod_kernel
from dnarod.rod.problem import RodProblem

__all__ = ["RodDiscretisation", "unit_quaternions"]

Array = NDArray[np.float64]


def unit_quaternions(Y: Array) -> Array:
    """A copy of the states (13, M) with unit quaternions (interpolated states leave the unit sphere)."""
    Y = Y.copy()
    Y[3:7] /= np.linalg.norm(Y[3:7], axis=0)
    return Y


def _tangent(q: Array) -> tuple[float, float, float]:
    """d3 = R(q) e3 of one quaternion (divided by |q|^2, as everywhere in the solver)."""
    w, x, y, z = (float(v) for v in q)
    n2 = w * w + x * x + y * y + z * z
    return 2 * (x * z + w * y) / n2, 2 * (y * z - w * x) / n2, (w * w - x * x - y * y + z * z) / n2


def _left_mult(p: Array) -> Array:
    """Matrix of q -> p q (Hamilton product) acting on (w, x, y, z)."""
    w, x, y, z = p
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


class RodDiscretisation(Discretisation):
    """Residual and Newton matrix of one rod problem on one mesh (dimensionless).

    Parameters
    ----------
    problem : RodProblem
    s : ndarray (M,)
        Mesh in [0, 1] (s / L), strictly increasing, s[0] = 0, s[-1] = 1.
    template : RodDiscretisation, optional
        A discretisation of the same model object on the same mesh (a boundary-condition homotopy): its
        profiles are reused instead of evaluated again.

    Attributes
    ----------
    scales : Scales
        Units of the dimensionless problem.
    B_n, u0_n, B_m, u0_m : ndarray (3, M) and (3, M-1)
        Dimensionless rigidities and intrinsic strains at the nodes and interval midpoints.
    r0, q0, r1, q1 : ndarray
        Clamped ends (dimensionless positions); ``free_end`` when there is no end at s = L.
    kernel : NumpyRodKernel or RustRodKernel
        The kernels used (:func:`dnarod.rod.kernels.rod_kernel` at construction).
    """

    nstate = NSTATE
    n_left = 7                  # r(0) and q(0)
    load_rows = slice(7, 10)    # the load per length enters N' = -f
    load_cols = slice(0, 3)     # and depends on the positions
    error_points = ERROR_POINTS

    def __init__(self, problem: RodProblem, s: Array, template: "RodDiscretisation | None" = None) -> None:
        self.problem = problem
        model = problem.model
        s = np.asarray(s, dtype=float)
        self._tau_profiles: tuple[Array, Array] | None = None
        if template is not None and template.problem.model is model and template.s.shape == s.shape \
                and np.array_equal(template.s, s):
            # same model object on the same mesh (a boundary-condition homotopy): reuse the profiles
            self.scales, self.s, self.h, self.M = template.scales, template.s, template.h, template.M
            self.B_n, self.u0_n, self.B_m, self.u0_m = template.B_n, template.u0_n, template.B_m, template.u0_m
            self._tau_profiles = template._tau_profiles
        else:
            self.scales = Scales(model.length_nm, model.bending_scale())
            if s.ndim != 1 or len(s) < 3 or np.any(np.diff(s) <= 0) or abs(s[0]) > 1e-14 or abs(s[-1] - 1) > 1e-12:
                raise ValueError("mesh must be strictly increasing from 0 to 1 with at least 3 nodes")
            self.s = s
            self.h = np.diff(s)
            self.M = len(s)
            L = model.length_nm
            A = self.scales.rigidity_pN_nm2
            sm = 0.5 * (s[:-1] + s[1:])
            self.B_n = model.rigidities(s * L) / A
            self.u0_n = model.intrinsic_strains(s * L) * L
            self.B_m = model.rigidities(sm * L) / A
            self.u0_m = model.intrinsic_strains(sm * L) * L
        L = model.length_nm
        bc = problem.bc
        self.r0 = bc.start.r_nm / L
        self.q0 = bc.start.q
        self.free_end = bc.end is None
        if not self.free_end:
            self.r1 = bc.end.r_nm / L
            self.q1 = bc.end.q
            self.Vq1 = _left_mult(self.q1 * np.array([1, -1, -1, -1]))[1:]
        self.load = model.external_force
        self.has_load = self.load is not None
        self.kernel = rod_kernel()
        self._bc_cache: tuple[Array, Array] | None = None
        self._symmetric: bool | None = None
        self.init_collocation()

    # --- load -------------------------------------------------------------------------------------
    def load_scaled(self, Y: Array) -> Array | None:
        """The external load at the nodes (3, M) in units of A / L^3, or None without one."""
        if self.load is None:
            return None
        L = self.scales.length_nm
        f = np.asarray(self.load(self.s * L, (Y[0:3] * L).T), dtype=float)
        if f.shape != (self.M, 3):
            raise ValueError(f"external_force must return an (M, 3) array, got {f.shape}")
        return f.T / self.scales.load_pN_per_nm

    def load_jacobian_scaled(self, Y: Array) -> Array:
        """d g_i / d r_j (M, 3, M, 3) in scaled units; analytic if the load provides it, else differences."""
        L = self.scales.length_nm
        jac = getattr(self.load, "jacobian", None)
        if jac is not None:
            G = np.asarray(jac(self.s * L, (Y[0:3] * L).T), dtype=float).reshape(self.M, 3, self.M, 3)
            return G * (L / self.scales.load_pN_per_nm)
        g0 = self.load_scaled(Y)
        G = np.empty((self.M, 3, self.M, 3))
        eps = 1e-7
        for j in range(self.M):
            for k in range(3):
                Yp = Y.copy()
                Yp[k, j] += eps
                G[:, :, j, k] = ((self.load_scaled(Yp) - g0) / eps).T
        return G

    def load_jacobian_factors(self, Y: Array) -> tuple[Array, Array] | None:
        """The load's ``jacobian_factors`` (low-rank Jacobian), scaled: Lf (M, 3, r), Rf (r, 3M); else None."""
        factors = getattr(self.load, "jacobian_factors", None)
        if factors is None:
            return None
        M, L = self.M, self.scales.length_nm
        Lf, Rf = factors(self.s * L, (Y[0:3] * L).T)
        return np.asarray(Lf, dtype=float).reshape(M, 3, -1) * (L / self.scales.load_pN_per_nm), Rf

    # --- kernels ----------------------------------------------------------------------------------
    def compute_stages(self, Y: Array) -> Stages:
        return self.kernel.stages(self, Y)

    def residual(self, Y: Array) -> Array:
        return self.kernel.residual(self, Y)

    def energy_densities(self, Y: Array) -> tuple[Array, Array, Array, Array]:
        """Bend and twist energy densities at the nodes and at the midpoint stages (units A / L^2)."""
        _, Ym, _, _ = self.stages(Y)
        return self.kernel.energy_densities(self, Y, Ym)

    def local_jacobians(self, Y: Array) -> tuple[Array, Array]:
        _, Ym, _, _ = self.stages(Y)
        return self.kernel.local_jacobians(self, Y, Ym)

    def interval_blocks(self, Y: Array, Ym: Array) -> tuple[Array, Array, Array, Array]:
        return self.kernel.interval_blocks(self, Y, Ym)

    def local_factor(self, Y: Array):
        """LU of the local part of the Newton matrix (no load block), with ``solve(b)`` for b (n,) or (n, k),
        and the midpoint Jacobians Jm (None from the compiled path without a load).

        Compiled: ``_core.RodLU`` (blocks built and eliminated in one call); NumPy: LAPACK band LU
        (:class:`dnarod.bvp.linalg.BandedLU`). Raises RuntimeError for an exactly zero pivot.
        """
        return self.kernel.local_factor(self, Y)

    def error_point_profiles(self) -> tuple[Array, Array]:
        """Rigidities and intrinsic strains (dimensionless) at the error points of every interval (cached)."""
        if self._tau_profiles is None:
            L = self.scales.length_nm
            st = np.concatenate([self.s[:-1] + tau * self.h for tau in self.error_points])
            self._tau_profiles = (self.problem.model.rigidities(st * L) / self.scales.rigidity_pN_nm2,
                                  self.problem.model.intrinsic_strains(st * L) * L)
        return self._tau_profiles

    def defect(self, Y: Array, F: Array, g: Array | None) -> Array:
        return self.kernel.defect(self, Y, F, g)

    # --- boundary conditions ----------------------------------------------------------------------
    def bc_residual(self, Y: Array) -> tuple[Array, Array]:
        y0, y1 = Y[:, 0], Y[:, -1]
        ra = np.concatenate([y0[0:3] - self.r0, y0[3:7] - self.q0])
        if self.free_end:
            rb = y1[7:13].copy()
        else:
            rb = np.concatenate([y1[0:3] - self.r1, self.Vq1 @ y1[3:7]])
        return ra, rb

    def bc_blocks(self) -> tuple[Array, Array]:
        if self._bc_cache is None:
            Ba = np.zeros((7, NSTATE))
            Ba[0:3, 0:3] = np.eye(3)
            Ba[3:7, 3:7] = np.eye(4)
            Bb = np.zeros((6, NSTATE))
            if self.free_end:
                Bb[:, 7:13] = np.eye(6)
            else:
                Bb[0:3, 0:3] = np.eye(3)
                Bb[3:6, 3:7] = self.Vq1
            self._bc_cache = (Ba, Bb)
        return self._bc_cache

    # --- second variation ----------------------------------------------------------------------------
    def metric_blocks(self, Y: Array, Ym: Array) -> tuple[Array, Array]:
        """``-(lambda / 2) int |delta theta|^2 ds`` adds the torque ``lambda delta theta`` to M' (rows 10:13)."""
        Gn = np.zeros((self.M, NSTATE, NSTATE))
        Gn[:, 10:13, 3:7] = -lab_rotation_matrix(Y[3:7])
        Gm = np.zeros((self.M - 1, NSTATE, NSTATE))
        Gm[:, 10:13, 3:7] = -lab_rotation_matrix(Ym[3:7])
        return Gn, Gm

    # --- symmetry ------------------------------------------------------------------------------------
    def is_symmetric_ring(self) -> bool:
        """True if the problem has the axial symmetry described in :meth:`symmetry_generator`.

        That is the case for an isotropic rod without intrinsic curvature whose clamped ends have the same
        tangent t0 and lie on one line along t0 (a closed ring, or a straight or buckled strut between coaxial
        clamps), without load or with a load that flags ``rotation_invariant`` (a force density that turns
        with the rod under any rigid rotation, such as the steric self-contact: pair distances only).
        """
        if self._symmetric is not None:
            return self._symmetric
        self._symmetric = False
        if self.free_end or (self.load is not None and not getattr(self.load, "rotation_invariant", False)):
            return False
        # called once per Newton solve: scalar arithmetic, not array helpers
        t0, t1 = _tangent(self.q0), _tangent(self.q1)
        if max(abs(a - b) for a, b in zip(t0, t1)) > 1e-12:
            return False
        dr = [float(v) for v in self.r1 - self.r0]
        cross = (dr[1] * t0[2] - dr[2] * t0[1], dr[2] * t0[0] - dr[0] * t0[2], dr[0] * t0[1] - dr[1] * t0[0])
        if max(abs(c) for c in cross) > 1e-12:
            return False
        if np.max(np.abs(self.B_n[0] - self.B_n[1])) > 1e-12 * np.max(self.B_n[0]) or \
                np.max(np.abs(self.B_m[0] - self.B_m[1])) > 1e-12 * np.max(self.B_m[0]):
            return False
        if np.any(self.u0_n[:2] != 0) or np.any(self.u0_m[:2] != 0):
            return False
        self._symmetric = True
        return True

    def symmetry_generator(self, Y: Array) -> Array | None:
        """Generator (13, M) of the axial symmetry (turn about the clamp axis t0 and every section back).

        delta r = t0 x (r - r0), delta theta_lab = t0 - d3, delta N = t0 x N, delta M = t0 x M; None when
        the problem has no such symmetry.
        """
        if not self.is_symmetric_ring():
            return None
        t0 = quat_rotate(self.q0, [0, 0, 1.0])
        d3 = directors(Y[3:7])[2]
        v = np.zeros_like(Y)
        v[0:3] = np.cross(t0[:, None], Y[0:3] - self.r0[:, None], axis=0)
        dth = t0[:, None] - d3
        w, x, y, z = Y[3:7]
        # delta q = 1/2 (0, dth) q
        v[3] = 0.5 * (-dth[0] * x - dth[1] * y - dth[2] * z)
        v[4] = 0.5 * (dth[0] * w + dth[1] * z - dth[2] * y)
        v[5] = 0.5 * (-dth[0] * z + dth[1] * w + dth[2] * x)
        v[6] = 0.5 * (dth[0] * y - dth[1] * x + dth[2] * w)
        v[7:10] = np.cross(t0[:, None], Y[7:10], axis=0)
        v[10:13] = np.cross(t0[:, None], Y[10:13], axis=0)
        nv = np.linalg.norm(v)
        # a straight rod on the axis is mapped onto itself: no family, nothing to deflate
        return v / nv if nv > 1e-10 * np.sqrt(v.size) else None

    def normalise(self, Y: Array) -> Array:
        """A copy with unit quaternions, :func:`unit_quaternions`."""
        return unit_quaternions(Y)
