"""The discrete Kirchhoff rod of the Brownian dynamics (seed paper section 2(b)): parameters, strains, energy
and its analytic gradient (the NumPy reference of the Rust kernel ``src/rodbd``).

Discretisation
--------------
* N segments of length ``ds``; nodes ``r_0 .. r_N`` (nm); one material frame per segment, a unit
  quaternion ``q_j`` (``dnarod.geometry`` convention: the columns of ``R(q_j)`` are d1, d2, d3 in the lab).
  The rod is inextensible and unshearable: ``d3(q_j) = (r_{j+1} - r_j) / ds`` exactly (kept by the
  integrator).
* Strains live on the N - 1 joints. The relative rotation of neighbouring frames is
  ``q_j^* q_{j+1} = exp(theta_j / 2)``; the strain vector is ``kappa_j = theta_j / ds`` (rotation vector of
  the relative rotation, components in the frame of segment j, which are also its components in frame
  j + 1). ``(kappa1, kappa2)`` are the bending strains, ``kappa3 = omega`` the twist. This measure makes a
  uniformly bent and twisted rod (``q_{j+1} = q_j exp(ds kappa / 2)``) have exactly ``kappa_j = kappa``, so
  its energy equals the continuum one, and it is exact to all orders in ``ds`` for a helix.
* Energy ``E = sum_j ds/2 sum_a K_a (kappa_ja - kappa0_ja)^2`` with ``K = (A1, A2, C)`` (pN nm^2).

Gradient
--------
A body rotation ``e`` of frame j (``q_j -> q_j exp(e / 2)``) changes the neighbouring relative rotations
by ``delta theta_{j-1} = Jr^-1(theta_{j-1}) e`` and ``delta theta_j = -Jl^-1(theta_j) e`` (the inverse
right/left Jacobians of SO(3)). With the joint moments ``m_j = K (kappa_j - kappa0_j)`` (pN nm, body
frame) ``dE/de_j = Jl^-1(theta_{j-1}) m_{j-1} - Jr^-1(theta_j) m_j`` (``Jr^-T = Jl^-1``), and the lab
torque on segment j is ``tau_j = -R(q_j) dE/de_j``. Moving a node with the frames carried along by the
minimal rotation of their d3 (horizontal transport) turns frame j by ``d3 x delta b_j / ds``
(``b_j = r_{j+1} - r_j``), so the node forces are ``F_{j+1} += tau_j x d3_j / ds``, ``F_j -= tau_j x
d3_j / ds``; the spin torque about d3 is ``tau_j . d3_j``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dnarod import _validate as v
from dnarod.geometry import quat_conj, quat_exp, quat_log, quat_mul, quat_to_matrix
from dnarod.units import (
    DEFAULT_TEMPERATURE_K,
    DEFAULT_VISCOSITY_MPA_S,
    DNA_HYDRODYNAMIC_DIAMETER_NM,
    DNA_PERSISTENCE_LENGTH_NM,
    DNA_RISE_NM,
    DNA_TWIST_PERSISTENCE_LENGTH_NM,
    MPA_S_TO_PN_NS_PER_NM2,
    intrinsic_twist_rad_per_nm,
    kT_pN_nm,
)

__all__ = ["Clamp", "RodModel", "strains", "energy", "gradient", "intrinsic_configuration", "inv_jacobians"]


@dataclass(frozen=True)
class Clamp:
    """A clamped end: the end node at ``r_nm`` (3,) held fixed and the clamp frame ``q`` (unit quaternion,
    w first; d3 along the rod, pointing into it at the start, out of it at the end). The clamp frame sits at the
    end node and is joined to the first (last) segment by a half joint of length ds/2, which makes the discrete
    boundary condition second order in ds (the segment frames live at the segment midpoints)."""

    r_nm: tuple
    q: tuple

    def __post_init__(self) -> None:
        r = np.asarray(self.r_nm, dtype=float)
        q = np.asarray(self.q, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(f"Clamp.r_nm must be a finite 3-vector, got {self.r_nm!r}")
        if q.shape != (4,) or not abs(np.linalg.norm(q) - 1.0) < 1e-9:
            raise ValueError(f"Clamp.q must be a unit quaternion (w, x, y, z), got {self.q!r}")
        object.__setattr__(self, "r_nm", tuple(map(float, r)))
        object.__setattr__(self, "q", tuple(map(float, q)))


@dataclass(frozen=True)
class RodModel:
    """A discrete Kirchhoff rod in a viscous solvent.

    Parameters
    ----------
    n_segments : int
        Number of segments N (>= 2).
    ds_nm : float
        Segment length in nm (default 1 bp = 0.34 nm).
    A1_pN_nm2, A2_pN_nm2, C_pN_nm2 : float, optional
        Bending stiffnesses about d1 and d2 and the twist stiffness; default the isotropic DNA values
        kT l_p and kT l_tw at the model temperature (l_p = 50 nm, l_tw = 75 nm).
    kappa0_per_nm : array_like, optional
        Intrinsic strains: a 3-vector (uniform) or an array (N - 1, 3); default ``(0, 0, omega_0)`` with
        the B-DNA twist ``dnarod.units.intrinsic_twist_rad_per_nm()``.
    temperature_K : float
        Temperature (kT = k_B T in pN nm).
    viscosity_mPa_s : float
        Solvent viscosity (1 mPa s = 1 pN ns / nm^2).
    hydrodynamic_diameter_nm : float
        Diameter d = 2 a of the cylinder whose drag the rod has (default 2.4 nm).
    drag : {"anisotropic", "isotropic"}
        Node friction ``ds (zeta_par t t + zeta_perp (1 - t t))`` about the node tangent t (default), or the
        orientation average ``zeta_iso ds`` in every direction.
    clamp_start, clamp_end : Clamp, optional
        Clamped ends (position and frame); None: free end.
    end_force_pN, end_torque_pN_nm : 3-vectors
        Constant external force on the last node and torque on the last frame (lab; magnetic tweezers), for a
        free end only; default zero.
    ring : bool
        Closed ring: node N is node 0 and a closing joint joins segment N - 1 to segment 0 (``kappa0`` then
        has N rows); the linking number is that of the start state and is kept by the dynamics (thermal
        rings use the cyclic Fixman metric of ``src/rodbd/constraints.rs``).
    electrostatics : dnarod.electrostatics.DebyeHuckel, optional
        Screened self-interaction of the rod: each segment a row of equal point charges carrying the line
        charge (``DebyeHuckel.chain_kernel_args``), pairs of points closer than ``exclude_nm`` in arclength
        (periodic on a ring) excluded, as in the BVP's kernel (``src/elec.rs``); the energy is part of the
        Boltzmann weight and its node forces enter the dynamics. Its temperature must be the model's. None
        (default): no electrostatics.
    external_charges : (positions (M, 3) nm, charges (M,) e), optional
        Fixed point charges interacting with the rod's point charges under the same screening (needs
        ``electrostatics``).
    self_interaction : bool
        With ``electrostatics``: include the rod's self-interaction (default True; False leaves only the
        external charges).
    hydrodynamics : {"none", "rpy"}
        "none" (default): the local drag above. "rpy": Rotne-Prager-Yamakawa interactions between the nodes,
        beads of radius ``bead_radius_nm`` (``dnarod.rodbd.hydro``); the spin drag stays local.
    bead_radius_nm : float, optional
        RPY bead radius (nm), 0 < a <= 5 ds; default the DNA hydrodynamic radius hydrodynamic_diameter_nm / 2.
    noise_method : {"auto", "cholesky", "lanczos"}
        Correlated noise with RPY: Cholesky factor, Lanczos square root (Cholesky fallback), or "auto"
        (Lanczos from ``dnarod.rodbd.hydro.LANCZOS_FROM_BEADS`` free nodes if bead_radius_nm <= ds_nm).

    Notes
    -----
    Drag coefficients per unit length (pN ns / nm^2) of a cylinder of length L = N ds, p = L / d
    (Tirado, Martinez & Garcia de la Torre, J Chem Phys 81:2047 (1984)):
    ``zeta_perp = 4 pi eta / (ln p + 0.839 + 0.185/p + 0.233/p^2)``,
    ``zeta_par = 2 pi eta / (ln p - 0.207 + 0.980/p - 0.133/p^2)``; the orientation-averaged value
    ``3 / zeta_iso = 1 / zeta_par + 2 / zeta_perp``. Rotational drag about d3 per length (pN ns): the
    paper's ``lambda_3 = 4 pi eta a^2`` (eq. 2.8, a cylinder spinning about its axis). The drag per length
    of the whole cylinder is given to each node (ds per node), so that a straight rod of N + 1 nodes
    translates with D_par = kT / ((N + 1) ds zeta_par) and D_perp = kT / ((N + 1) ds zeta_perp).
    """

    n_segments: int
    ds_nm: float = DNA_RISE_NM
    A1_pN_nm2: float | None = None
    A2_pN_nm2: float | None = None
    C_pN_nm2: float | None = None
    kappa0_per_nm: object = None
    temperature_K: float = DEFAULT_TEMPERATURE_K
    viscosity_mPa_s: float = DEFAULT_VISCOSITY_MPA_S
    hydrodynamic_diameter_nm: float = DNA_HYDRODYNAMIC_DIAMETER_NM
    drag: str = "anisotropic"
    clamp_start: Clamp | None = None
    clamp_end: Clamp | None = None
    ring: bool = False
    end_force_pN: tuple = (0.0, 0.0, 0.0)
    end_torque_pN_nm: tuple = (0.0, 0.0, 0.0)
    electrostatics: object = None
    external_charges: object = None
    self_interaction: bool = True
    hydrodynamics: str = "none"
    bead_radius_nm: float | None = None
    noise_method: str = "auto"
    kappa0: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = v.integer("n_segments", self.n_segments, minimum=2)
        object.__setattr__(self, "n_segments", n)
        v.positive("ds_nm", self.ds_nm, "nm")
        v.positive("temperature_K", self.temperature_K, "K")
        v.positive("viscosity_mPa_s", self.viscosity_mPa_s, "mPa s")
        v.positive("hydrodynamic_diameter_nm", self.hydrodynamic_diameter_nm, "nm")
        v.choice("drag", self.drag, ["anisotropic", "isotropic"])
        for name in ("clamp_start", "clamp_end"):
            c = getattr(self, name)
            if c is not None and not isinstance(c, Clamp):
                raise ValueError(f"{name} must be a dnarod.rodbd.model.Clamp or None, got {type(c).__name__}")
        kt = kT_pN_nm(self.temperature_K)
        for name, default in (("A1_pN_nm2", kt * DNA_PERSISTENCE_LENGTH_NM), ("A2_pN_nm2", kt * DNA_PERSISTENCE_LENGTH_NM),
                              ("C_pN_nm2", kt * DNA_TWIST_PERSISTENCE_LENGTH_NM)):
            val = getattr(self, name)
            object.__setattr__(self, name, default if val is None else v.positive(name, val, "pN nm^2"))
        k0 = self.kappa0_per_nm
        if k0 is None:
            k0 = (0.0, 0.0, intrinsic_twist_rad_per_nm())
        if self.ring and (self.clamp_start is not None or self.clamp_end is not None or n < 3):
            raise ValueError("a ring (ring=True) has no clamps and at least 3 segments")
        for name in ("end_force_pN", "end_torque_pN_nm"):
            val = np.asarray(getattr(self, name), dtype=float)
            if val.shape != (3,) or not np.all(np.isfinite(val)):
                raise ValueError(f"{name} must be a finite 3-vector, got {getattr(self, name)!r}")
            if np.any(val != 0) and (self.ring or self.clamp_end is not None):
                raise ValueError(f"{name} needs a free end (no clamp_end, ring=False)")
            object.__setattr__(self, name, tuple(map(float, val)))
        nj = n if self.ring else n - 1
        k0 = np.array(k0, dtype=float)
        if k0.shape == (3,):
            k0 = np.tile(k0, (nj, 1))
        if k0.shape != (nj, 3) or not np.all(np.isfinite(k0)):
            raise ValueError(f"kappa0_per_nm must be a finite 3-vector or an array ({nj}, 3), got shape {k0.shape}")
        if np.any(np.linalg.norm(k0, axis=1) * self.ds_nm >= math.pi):
            raise ValueError("kappa0_per_nm * ds_nm must stay below pi rad per joint (the strain measure's range)")
        k0.setflags(write=False)
        object.__setattr__(self, "kappa0", k0)
        self._check_electrostatics()
        self._check_hydrodynamics()

    def _check_hydrodynamics(self) -> None:
        from dnarod.rodbd.hydro import HYDRODYNAMICS, MAX_RADIUS_PER_SEGMENT, NOISE_METHODS

        v.choice("hydrodynamics", self.hydrodynamics, list(HYDRODYNAMICS))
        v.choice("noise_method", self.noise_method, list(NOISE_METHODS))
        a = 0.5 * self.hydrodynamic_diameter_nm if self.bead_radius_nm is None else v.positive("bead_radius_nm", self.bead_radius_nm, "nm")
        if self.hydrodynamics == "none":
            # no beads: the radius is kept only when given (and then unused)
            if self.bead_radius_nm is not None:
                object.__setattr__(self, "bead_radius_nm", float(a))
            return
        if a > MAX_RADIUS_PER_SEGMENT * self.ds_nm:
            raise ValueError(f"bead_radius_nm = {a:g} nm is more than {MAX_RADIUS_PER_SEGMENT:g} x ds_nm = "
                             f"{MAX_RADIUS_PER_SEGMENT * self.ds_nm:g} nm: the beads would overlap far beyond the RPY "
                             "overlap branch (valid range 0 < bead_radius_nm <= 5 ds_nm)")
        object.__setattr__(self, "bead_radius_nm", float(a))

    def _check_electrostatics(self) -> None:
        from dnarod.electrostatics import DebyeHuckel

        dh = self.electrostatics
        if dh is None:
            if self.external_charges is not None:
                raise ValueError("external_charges need electrostatics (a DebyeHuckel for the screening)")
            return
        if not isinstance(dh, DebyeHuckel):
            raise ValueError(f"electrostatics must be a dnarod.electrostatics.DebyeHuckel or None, got {type(dh).__name__}")
        if abs(dh.temperature_K - self.temperature_K) > 1e-9:
            raise ValueError(f"electrostatics.temperature_K = {dh.temperature_K:g} K must equal the rod's "
                             f"temperature_K = {self.temperature_K:g} K")
        if self.external_charges is not None:
            try:
                y, qy = (np.array(a, dtype=float) for a in self.external_charges)
            except (TypeError, ValueError) as exc:
                raise ValueError("external_charges must be (positions (M, 3) nm, charges (M,) e)") from exc
            if y.ndim != 2 or y.shape[1] != 3 or qy.shape != (len(y),) or not (np.all(np.isfinite(y)) and np.all(np.isfinite(qy))):
                raise ValueError(f"external_charges must be finite (positions (M, 3) nm, charges (M,) e), got shapes "
                                 f"{y.shape} and {qy.shape}")
            y.setflags(write=False)
            qy.setflags(write=False)
            object.__setattr__(self, "external_charges", (y, qy))

    def elec_kernel_args(self) -> tuple | None:
        """The chain kernel's parameters (``DebyeHuckel.chain_kernel_args``) for this rod, or None."""
        if self.electrostatics is None:
            return None
        return self.electrostatics.chain_kernel_args(self.ds_nm, 0)

    # --- derived quantities ------------------------------------------------------------------------------
    @property
    def kT(self) -> float:
        """k_B T in pN nm."""
        return kT_pN_nm(self.temperature_K)

    @property
    def stiffness(self) -> np.ndarray:
        """(A1, A2, C) in pN nm^2."""
        return np.array([self.A1_pN_nm2, self.A2_pN_nm2, self.C_pN_nm2])

    @property
    def length_nm(self) -> float:
        return self.n_segments * self.ds_nm

    def _p(self) -> float:
        p = self.length_nm / self.hydrodynamic_diameter_nm
        if p < 2.0:
            raise ValueError(f"the cylinder drag formulas need length/diameter >= 2, got {p:.3g} "
                             f"(length {self.length_nm:g} nm, hydrodynamic_diameter_nm={self.hydrodynamic_diameter_nm:g})")
        return p

    @property
    def eta(self) -> float:
        """Viscosity in pN ns / nm^2."""
        return self.viscosity_mPa_s * MPA_S_TO_PN_NS_PER_NM2

    @property
    def zeta_perp(self) -> float:
        """Perpendicular translational drag per length, pN ns / nm^2 (Tirado et al. 1984)."""
        p = self._p()
        return 4.0 * math.pi * self.eta / (math.log(p) + 0.839 + 0.185 / p + 0.233 / p**2)

    @property
    def zeta_par(self) -> float:
        """Parallel translational drag per length, pN ns / nm^2 (Tirado et al. 1984)."""
        p = self._p()
        return 2.0 * math.pi * self.eta / (math.log(p) - 0.207 + 0.980 / p - 0.133 / p**2)

    @property
    def zeta_iso(self) -> float:
        """Orientation-averaged translational drag per length: 3 / zeta_iso = 1 / zeta_par + 2 / zeta_perp."""
        return 3.0 / (1.0 / self.zeta_par + 2.0 / self.zeta_perp)

    @property
    def lambda3(self) -> float:
        """Rotational drag about d3 per length, 4 pi eta a^2 in pN ns (seed eq. 2.8)."""
        a = 0.5 * self.hydrodynamic_diameter_nm
        return 4.0 * math.pi * self.eta * a * a

    @property
    def bead_friction(self) -> float:
        """Orientation-averaged friction of one node, zeta_iso ds (pN ns / nm)."""
        return self.zeta_iso * self.ds_nm

    @property
    def bead_friction_par_perp(self) -> tuple[float, float]:
        """Friction of one node along and across its tangent (pN ns / nm): ds (zeta_par, zeta_perp), or
        zeta_iso ds twice for ``drag="isotropic"``; the end nodes carry the same."""
        if self.drag == "isotropic":
            return self.bead_friction, self.bead_friction
        return self.zeta_par * self.ds_nm, self.zeta_perp * self.ds_nm

    @property
    def spin_friction(self) -> float:
        """Rotational friction of one segment about d3, lambda3 ds (pN nm ns)."""
        return self.lambda3 * self.ds_nm

    def stability_limit_ns(self) -> float:
        """The explicit step's stability limit (ns): min of the bending limit xi ds^2 / (8 A / ds) (the
        bead-rod's highest bending mode, xi the node friction) and the twist limit lambda3 ds^2 / (2 C)
        (the highest spin mode, 4 C / ds per segment). With RPY the bending part is
        ``dnarod.rodbd.hydro.bending_limit_ns`` (the straight rod's transverse modes under the RPY mobility)."""
        a = max(self.A1_pN_nm2, self.A2_pN_nm2)
        bend = min(self.bead_friction_par_perp) * self.ds_nm**3 / (8.0 * a)
        if self.hydrodynamics == "rpy":
            from dnarod.rodbd.hydro import bending_limit_ns

            bend = bending_limit_ns(self.n_segments, self.ds_nm, self.bead_radius_nm, self.eta, a)
        twist = self.lambda3 * self.ds_nm**2 / (2.0 * self.C_pN_nm2)
        return min(bend, twist)


# --- strains, energy and gradient --------------------------------------------------------------------------
def _check_q(model: RodModel, q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-2:] != (model.n_segments, 4):
        raise ValueError(f"frames must have shape (..., {model.n_segments}, 4), got {q.shape}")
    return q


def strains(model: RodModel, q: np.ndarray) -> np.ndarray:
    """Strain vectors kappa_j (..., N - 1, 3) in nm^-1: rotation vector of ``q_j^* q_{j+1}`` over ds (N of
    them for a ring, the last one of ``q_{N-1}^* q_0``)."""
    q = _check_q(model, q)
    nxt = np.roll(q, -1, axis=-2) if model.ring else q[..., 1:, :]
    rel = quat_mul(quat_conj(q if model.ring else q[..., :-1, :]), nxt)
    return quat_log(rel) / model.ds_nm


def clamp_strains(model: RodModel, q: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Strain deviations (..., 3) of the half joints (length ds/2) between the clamp frames and the end
    segments, nm^-1 (None for a free end); the intrinsic strain is that of the first (last) joint."""
    q = _check_q(model, q)
    h = 0.5 * model.ds_nm
    out = []
    for c, seg, k0, first in ((model.clamp_start, 0, 0, True), (model.clamp_end, -1, -1, False)):
        if c is None:
            out.append(None)
            continue
        qc = np.broadcast_to(np.asarray(c.q), q[..., seg, :].shape)
        rel = quat_mul(quat_conj(qc), q[..., seg, :]) if first else quat_mul(quat_conj(q[..., seg, :]), qc)
        out.append(quat_log(rel) / h - model.kappa0[k0])
    return out[0], out[1]


def energy(model: RodModel, q: np.ndarray) -> np.ndarray:
    """Elastic energy (pN nm) of frames q (..., N, 4), the clamps' half joints included; also
    ``energy_parts`` for bend/twist."""
    b, t = energy_parts(model, q)
    return b + t


def energy_parts(model: RodModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bending, twist) energies in pN nm (clamps' half joints included)."""
    d = strains(model, q) - model.kappa0
    k = model.stiffness
    bend = 0.5 * model.ds_nm * (k[0] * d[..., 0] ** 2 + k[1] * d[..., 1] ** 2).sum(-1)
    tw = 0.5 * model.ds_nm * (k[2] * d[..., 2] ** 2).sum(-1)
    for dc in clamp_strains(model, q):
        if dc is not None:
            bend = bend + 0.25 * model.ds_nm * (k[0] * dc[..., 0] ** 2 + k[1] * dc[..., 1] ** 2)
            tw = tw + 0.25 * model.ds_nm * k[2] * dc[..., 2] ** 2
    return bend, tw


def _hat(v: np.ndarray) -> np.ndarray:
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def inv_jacobians(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse left and right Jacobians (..., 3, 3) of SO(3) at rotation vectors theta (..., 3):
    ``exp(e) exp(theta) = exp(theta + Jl^-1 e)``, ``exp(theta) exp(e) = exp(theta + Jr^-1 e)`` to first order."""
    t = np.linalg.norm(theta, axis=-1)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    # beta = 1/t^2 - (1 + cos t) / (2 t sin t) -> 1/12 + t^2/720
    beta = np.where(small, 1.0 / 12.0 + t**2 / 720.0, 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    h = _hat(theta)
    h2 = h @ h
    eye = np.eye(3)
    return eye - 0.5 * h + beta[..., None, None] * h2, eye + 0.5 * h + beta[..., None, None] * h2


def gradient(model: RodModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lab-frame torques on the segments (N, 3; pN nm) and forces on the nodes (N + 1, 3; pN).

    The torque is minus the derivative of the energy with respect to a rotation of the frame
    (``q_j -> exp(eps / 2) q_j``: ``dE = -tau_j . eps``); the forces are minus the derivative with
    respect to the node positions with frames carried by horizontal transport and bond lengths fixed
    (``dE = -sum F_k . dr_k`` for ``dr`` that keep every ``|b_j| = ds``).
    """
    q = _check_q(model, q)
    if q.ndim != 2:
        raise ValueError("gradient takes one configuration (N, 4)")
    if model.ring or model.clamp_start is not None or model.clamp_end is not None:
        raise ValueError("the NumPy gradient covers free ends only (rings and clamps: the Rust kernel)")
    ds = model.ds_nm
    th = strains(model, q) * ds
    m = model.stiffness * (th / ds - model.kappa0)
    jl, jr = inv_jacobians(th)
    dEde = np.zeros((model.n_segments, 3))
    dEde[1:] += np.einsum("jab,jb->ja", jl, m)
    dEde[:-1] -= np.einsum("jab,jb->ja", jr, m)
    R = quat_to_matrix(q)
    tau = -np.einsum("jab,jb->ja", R, dEde)
    d3 = R[:, :, 2]
    fb = np.cross(tau, d3) / ds
    f = np.zeros((model.n_segments + 1, 3))
    f[1:] += fb
    f[:-1] -= fb
    return tau, f


def intrinsic_configuration(model: RodModel, q0=(1.0, 0.0, 0.0, 0.0), r0=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The minimum-energy free rod (zero strain deviation): frames ``q_{j+1} = q_j exp(ds kappa0_j / 2)``
    from q0 and nodes ``r_{j+1} = r_j + ds d3_j`` from r0. Returns (positions (N + 1, 3), frames (N, 4))."""
    q = np.empty((model.n_segments, 4))
    q[0] = np.asarray(q0, float) / np.linalg.norm(q0)
    steps = quat_exp(model.kappa0 * model.ds_nm)
    for j in range(model.n_segments - 1):
        q[j + 1] = quat_mul(q[j], steps[j])
    return positions_from_frames(model, q, r0), q


def positions_from_frames(model: RodModel, q: np.ndarray, r0=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Nodes (..., N + 1, 3) of frames q (..., N, 4) with the first node at r0."""
    q = _check_q(model, q)
    d3 = quat_to_matrix(q)[..., :, 2]
    r = np.zeros(q.shape[:-2] + (model.n_segments + 1, 3))
    r[..., 1:, :] = np.cumsum(d3 * model.ds_nm, axis=-2)
    return r + np.asarray(r0, float)
