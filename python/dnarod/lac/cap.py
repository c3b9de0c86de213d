"""CAP bound inside the lac loop (seed paper, section 3(vi), Figure 4): a locally curved, unwound, stiff segment.

The CAP site is mimicked by the intrinsic step geometry of the CAP-DNA crystal structure 1CGP (Schultz, Shields
& Steitz 1991; :func:`dnarod.structure.cap_step_parameters`): per step, kappa1_0 = tilt / rise,
kappa2_0 = roll / rise, omega_0 = twist / rise (rad/nm; roll and tilt are rotations about the base-pair long
axis d2 and short axis d1 of the Olson et al. 2001 frame). The segment is frozen by rigidities raised by
``stiffening`` (default 20x) inside it. Placement from the sequence (``lac_O3_CAP_O1_region.txt``): the CAP
dyad lies between loop bp 13 and 14 (J01636 1184/1185), so 1CGP step i (dyad between its bp 15 and 16) is loop
step i - 2 and the two primary kinks (1CGP steps 10 and 20) fall at loop steps 8 and 18. The 1CGP steps
:data:`CAP_STEPS` (1-based) are used: 22 steps holding both kinks and the protein-contacting flanks.

``strength`` lambda in [0, 1] interpolates from plain B-DNA (lambda = 0) to the full CAP segment (lambda = 1):
intrinsic strains ``u0 = u0_B + lambda (u0_CAP - u0_B)``, rigidities multiplied by ``1 + lambda (F - 1)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dnarod import _validate as V
from dnarod.data import structure_path
from dnarod.lac.ends import PAPER_LOOP_BP
from dnarod.lac.stages import lac_model
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem
from dnarod.structure.analysis import cap_step_parameters
from dnarod.structure.frames import FLIP, rotation_angle_deg
from dnarod.structure.pdbio import read_duplexes
from dnarod.units import ANGSTROM_NM, DNA_RISE_NM, intrinsic_twist_rad_per_nm

__all__ = ["KINK_STEPS", "cap_energy_split_kT", "CAP_STEPS", "CAP_DYAD_AFTER_LOOP_BP", "cap_profiles", "with_cap", "cap_segment_nm"]

CAP_STEPS = range(4, 26)
"""1CGP steps (1-based) spanned by the stiffened CAP segment (loop steps 2..23)."""
KINK_STEPS = (9, 10, 11, 15, 19, 20, 21)
"""1CGP steps whose tilt, roll and twist are imposed: the two TG/CA kinks (10 and 20) with their neighbours,
and the dyad step 15 (tilt -15 deg, roll -11 deg, the largest deformation outside the kinks). The other
steps of the segment keep ideal B-DNA geometry and are only stiffened. Imposing every step's crystal
geometry roughens the intrinsic strains step by step and needs meshes of 2000-3000 nodes (measured).
Without step 15 the mimic bends by 54 deg where the crystal's pairs 4 -> 26 bend by 72 deg; with it by 67
deg, in the same direction to 1 deg (:func:`cap_shape_check`, measured)."""
CAP_DYAD_AFTER_LOOP_BP = 13
"""The CAP dyad lies between loop base pairs 13 and 14 (loop bp 1 = J01636 1172)."""
_CGP_DYAD_AFTER_BP = 15
DEFAULT_STIFFENING = 20.0
_RAMP_STEPS = 1.0  # the profiles ramp over one step at each edge of the segment (smooth for the collocation)


def _loop_step(cgp_step: int) -> int:
    return cgp_step - _CGP_DYAD_AFTER_BP + CAP_DYAD_AFTER_LOOP_BP


def cap_segment_nm() -> tuple[float, float]:
    """Arclength interval (nm from the loop start) of the CAP segment."""
    j0, j1 = _loop_step(CAP_STEPS[0]), _loop_step(CAP_STEPS[-1])
    return (j0 - 1) * DNA_RISE_NM, j1 * DNA_RISE_NM


class _Bumps:
    """Smooth profile ``base + sum_i v_i g(s - s_i)``, g a Gaussian of width sigma normalised to one step.

    Each step's angle (value x rise) is kept: int g ds = rise. A smooth (not piecewise-linear) profile keeps
    the collocation at full order, so the adaptive mesh stays small (piecewise-linear tables needed ~2000
    nodes, measured).
    """

    def __init__(self, s_i: np.ndarray, v_i: np.ndarray, base: float, sigma_nm: float) -> None:
        self.s_i, self.v_i, self.base, self.sigma = np.asarray(s_i), np.asarray(v_i), float(base), float(sigma_nm)
        self.name = "cap_bumps"

    def __call__(self, s: Any) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        z = (s[..., None] - self.s_i) / self.sigma
        g = np.exp(-0.5 * z * z) * (DNA_RISE_NM / (self.sigma * math.sqrt(2 * math.pi)))
        return self.base + g @ self.v_i


class _Window:
    """Smooth indicator of [a, b] (logistic edges of width ``w_nm``), times ``scale`` plus ``base``."""

    def __init__(self, a: float, b: float, w_nm: float, base: float = 0.0, scale: float = 1.0) -> None:
        self.a, self.b, self.w, self.base, self.scale = a, b, w_nm, base, scale
        self.name = "cap_window"

    def __call__(self, s: Any) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        win = 1.0 / (1.0 + np.exp(-(s - self.a) / self.w)) - 1.0 / (1.0 + np.exp(-(s - self.b) / self.w))
        return self.base + self.scale * win


def cap_profiles(steps: list[dict[str, Any]] | None = None, kinks_only: bool = True, *, side: str = "start",
                 length_bp: int = PAPER_LOOP_BP) -> dict[str, Any]:
    """Per-step CAP deviations from B-DNA (rad per step) at the loop-step midpoints (nm).

    Returns ``s_mid``, ``tilt``, ``roll``, ``dtwist`` (twist minus the B-DNA step twist), all radians per
    step, and the segment ``(a, b)`` in nm. ``kinks_only``: only :data:`KINK_STEPS` deviate from B-DNA
    (default) or every step of the segment carries its crystal geometry.
    """
    if steps is None:
        steps = cap_step_parameters()
    tw_B = intrinsic_twist_rad_per_nm() * DNA_RISE_NM
    V.choice("side", side, ["start", "end"])
    s_mid, tilt, roll, dtw = [], [], [], []
    for i in CAP_STEPS:
        if kinks_only and i not in KINK_STEPS:
            continue
        st = steps[i - 1]
        j = _loop_step(i)
        if side == "end":
            j = length_bp + 1 - j
        s_mid.append((j - 0.5) * DNA_RISE_NM)
        tilt.append(math.radians(st["tilt"]) * (-1.0 if side == "end" else 1.0))
        roll.append(math.radians(st["roll"]))
        dtw.append(math.radians(st["twist"]) - tw_B)
    seg = cap_segment_nm()
    if side == "end":
        seg = (length_bp * DNA_RISE_NM - seg[1], length_bp * DNA_RISE_NM - seg[0])
    return {"s_mid": np.asarray(s_mid), "tilt": np.asarray(tilt), "roll": np.asarray(roll), "dtwist": np.asarray(dtw),
            "segment_nm": seg, "side": side}


def with_cap(problem: RodProblem, strength: float, *, base: dict[str, float] | None = None,
             stiffening: float = DEFAULT_STIFFENING, profiles: dict | None = None,
             sigma_steps: float = 0.5) -> RodProblem:
    """The loop problem with the CAP segment at ``strength`` in [0, 1].

    Intrinsic strains: kappa1_0 (tilt), kappa2_0 (roll) and omega_0 - omega_B (twist deficit) are sums of
    Gaussian bumps of width ``sigma_steps`` steps carrying each step's angle; rigidities are multiplied by
    ``1 + strength (stiffening - 1)`` inside the segment (smooth edges of a quarter step). ``base`` holds the
    uniform A1, A2, C (pN nm^2) of the plain loop (default: those of ``problem``, which must be constant).
    """
    lam = V.in_range("strength", strength, 0.0, 1.0)
    F = V.positive("stiffening", stiffening)
    pr = profiles or cap_profiles()
    m = problem.model
    if base is None:
        base = {k: float(getattr(m, k)) for k in ("A1", "A2", "C")}
    a, b = pr["segment_nm"]
    sig = V.positive("sigma_steps", sigma_steps) * DNA_RISE_NM
    om_B = intrinsic_twist_rad_per_nm()
    rise = DNA_RISE_NM
    rig = {k: _Window(a, b, 0.25 * rise, base=base[k], scale=base[k] * lam * (F - 1.0)) for k in ("A1", "A2", "C")}
    return problem.with_model(
        **rig,
        kappa1_0=_Bumps(pr["s_mid"], lam * pr["tilt"] / rise, 0.0, sig),
        kappa2_0=_Bumps(pr["s_mid"], lam * pr["roll"] / rise, 0.0, sig),
        omega_0=_Bumps(pr["s_mid"], lam * pr["dtwist"] / rise, om_B, sig))


def cap_energy_split_kT(solution: Any, segment_nm: tuple[float, float] | None = None) -> dict[str, float]:
    """Elastic energy (kT) inside and outside the CAP segment (trapezoid rule on the solution's nodes).

    The frozen segment's own energy is set by the artificial stiffening; the loop's cost of accommodating
    CAP is the part outside it.
    """
    s = np.asarray(solution.s_nm)
    e = np.asarray(solution.energy_density_kT_per_nm())
    a, b = segment_nm if segment_nm is not None else solution.problem.meta.get("cap_segment_nm", cap_segment_nm())
    w = ((s >= a) & (s <= b)).astype(float)
    inside = float(np.trapezoid(e * w, s)) if hasattr(np, "trapezoid") else float(np.trapz(e * w, s))
    total = float(np.trapezoid(e, s)) if hasattr(np, "trapezoid") else float(np.trapz(e, s))
    return {"inside_cap_kT": inside, "outside_cap_kT": total - inside}


# --- sign check: the mimic's intrinsic shape against the 1CGP base-pair frames -------------------------
_CGP_BP_OF_LOOP_BP = 2
"""1CGP base pair k is loop base pair k - 2 (start side): 1CGP step i is loop step i - 2 (see above)."""


def _hat(u: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])


def _expm_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: exp(hat(w)) for a rotation vector w (rad)."""
    a = float(np.linalg.norm(w))
    K = _hat(w)
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(a) / a * K + (1.0 - math.cos(a)) / (a * a) * (K @ K)


def intrinsic_frames(model: Any, s_nm: Any, substeps: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Stress-free shape of a rod model: frames and centreline obtained by integrating its intrinsic strains.

    Solves R' = R hat(u0(s)), r' = R e3 (the rod's kinematics d_i' = u x d_i with u = u0, body components
    (kappa1_0, kappa2_0, omega_0) along (d1, d2, d3)) from R = I, r = 0 at ``s_nm[0]``, with ``substeps``
    midpoint exponential steps between consecutive requested points (second order; 64 steps per 0.34 nm
    step resolve the half-step-wide CAP bumps to < 0.01 deg, measured against 256).

    Parameters
    ----------
    model : RodModel
        Supplies ``intrinsic_strains(s)`` (rad/nm).
    s_nm : (N,) array
        Increasing arclengths (nm) inside [0, L].
    substeps : int
        Integration steps per interval.

    Returns
    -------
    R : (N, 3, 3) frames (columns d1, d2, d3), relative to the first
    r : (N, 3) centreline (nm), in the first frame's coordinates
    """
    s = np.asarray(s_nm, float).ravel()
    if len(s) < 2 or np.any(np.diff(s) <= 0):
        raise ValueError("s_nm must hold >= 2 strictly increasing arclengths (nm)")
    n_sub = int(V.integer("substeps", substeps, 1, 100000))
    R = np.zeros((len(s), 3, 3))
    r = np.zeros((len(s), 3))
    R[0] = np.eye(3)
    Rc, rc = np.eye(3), np.zeros(3)
    for k in range(len(s) - 1):
        edges = np.linspace(s[k], s[k + 1], n_sub + 1)
        h = edges[1] - edges[0]
        u = np.asarray(model.intrinsic_strains(0.5 * (edges[:-1] + edges[1:])))  # (3, n_sub) at midpoints
        for j in range(n_sub):
            Rh = Rc @ _expm_so3(0.5 * h * u[:, j])
            rc = rc + h * Rh[:, 2]  # tangent at the midpoint: second order like the rotation
            Rc = Rh @ _expm_so3(0.5 * h * u[:, j])
        R[k + 1], r[k + 1] = Rc, rc
    return R, r


def _bend_in_frame(Ra: np.ndarray, Rb: np.ndarray, Rmid: np.ndarray) -> tuple[float, float]:
    """Bend angle (deg) between the normals of frames a and b, and the direction (deg) of the bend in the
    x-y plane of ``Rmid``: atan2 of the (y, x) components of z_b - z_a (0 = towards +x, the major groove
    at that pair)."""
    za, zb = Ra[:, 2], Rb[:, 2]
    ang = math.degrees(math.acos(float(np.clip(za @ zb, -1.0, 1.0))))
    v = Rmid.T @ (zb - za)
    return ang, math.degrees(math.atan2(v[1], v[0]))


def cap_shape_check(problem: RodProblem | None = None, *, kinks_only: bool = True, side: str = "start",
                    length_bp: int = PAPER_LOOP_BP, cgp_path: Any = None, steps: list[dict[str, Any]] | None = None
                    ) -> dict[str, Any]:
    """Compare the CAP mimic's stress-free shape with the base-pair frames of the 1CGP DNA (sign check).

    The CAP profiles at full strength are put on a rod (``problem``'s model, default the 76-bp lac rod), its
    intrinsic strains are integrated (:func:`intrinsic_frames`) to the frames of the loop base pairs that
    correspond to 1CGP base pairs (1CGP bp k = loop bp k - 2, or loop bp ``length_bp + 4 - k`` read from the
    other strand for ``side="end"``, whose frames are turned by 180 deg about d1), and the result is compared
    with the frames fitted to the 1CGP atoms (:func:`dnarod.structure.pdbio.read_duplexes`), an independent
    source: the profiles only see the step parameters. ``steps`` replaces the step parameters the profiles are
    made from (default :func:`dnarod.structure.cap_step_parameters`), e.g. sign-flipped ones as a control.

    Returns
    -------
    dict
        ``cgp_bp`` (the 1CGP pairs compared, 1-based), ``bend_rod_deg`` / ``bend_crystal_deg`` (angle between
        the normals of the first and last of them), ``bend_crystal_all_deg`` (1CGP bp 1 -> 30),
        ``direction_rod_deg`` / ``direction_crystal_deg`` (direction of the bend in the frame of the 1CGP
        pair just before the dyad, bp 15: 0 = towards its major groove, 180 = its minor groove),
        ``direction_difference_deg``, ``max_frame_angle_deg`` (largest rotation between rod and crystal frames
        of the same pair, the first pair superposed), ``kink_bends_rod_deg`` / ``kink_bends_crystal_deg``
        (bend across each kink, 1CGP bp 8 -> 13 and 18 -> 23) and ``rms_position_A`` (centreline against the
        pair origins after superposing the first pair; shift and slide are not modelled).
    """
    V.choice("side", side, ["start", "end"])
    if problem is None:
        m = lac_model(length_bp)
        problem = RodProblem(m, _dummy_bc(m.length_nm))
    prof = cap_profiles(steps, kinks_only=kinks_only, side=side, length_bp=length_bp)
    model = with_cap(problem, 1.0, profiles=prof).model
    dup = read_duplexes(structure_path("1cgp_dna") if cgp_path is None else cgp_path)[0]
    Rc, oc = dup.R, dup.origins
    # the 1CGP pairs of the stiffened segment (steps CAP_STEPS) whose loop positions lie on the rod
    ks = np.arange(CAP_STEPS[0], CAP_STEPS[-1] + 2)
    if side == "start":
        loop_bp = ks - _CGP_BP_OF_LOOP_BP
    else:
        loop_bp = length_bp + 2 + _CGP_BP_OF_LOOP_BP - ks
    s = (loop_bp - 1) * DNA_RISE_NM
    order = np.argsort(s)
    Rr_sorted, rr_sorted = intrinsic_frames(model, s[order])
    Rr, rr = np.empty_like(Rr_sorted), np.empty_like(rr_sorted)
    Rr[order], rr[order] = Rr_sorted, rr_sorted
    if side == "end":
        Rr = Rr @ FLIP  # the other strand read 5'->3': the same pair frame turned by 180 deg about d1
    C = Rc[ks - 1]
    O = oc[ks - 1]
    # superpose the first pair: rod frames expressed relative to the first pair, mapped onto the crystal's
    G = C[0] @ Rr[0].T
    Rr_c = np.einsum("ij,njk->nik", G, Rr)
    rr_c = (rr - rr[0]) @ G.T / ANGSTROM_NM + O[0]
    k15 = int(np.where(ks == _CGP_DYAD_AFTER_BP)[0][0])
    b_rod, dir_rod = _bend_in_frame(Rr_c[0], Rr_c[-1], Rr_c[k15])
    b_cgp, dir_cgp = _bend_in_frame(C[0], C[-1], C[k15])
    kinks = []
    for a, b in ((8, 13), (18, 23)):
        ia, ib = int(np.where(ks == a)[0][0]), int(np.where(ks == b)[0][0])
        kinks.append((_bend_in_frame(Rr_c[ia], Rr_c[ib], Rr_c[k15])[0], _bend_in_frame(C[ia], C[ib], C[k15])[0]))
    diff = (dir_rod - dir_cgp + 180.0) % 360.0 - 180.0
    return {
        "side": side, "kinks_only": kinks_only, "cgp_bp": ks.tolist(), "loop_bp": loop_bp.tolist(),
        "bend_rod_deg": b_rod, "bend_crystal_deg": b_cgp,
        "bend_crystal_all_deg": _bend_in_frame(Rc[0], Rc[-1], Rc[k15])[0],
        "direction_rod_deg": dir_rod, "direction_crystal_deg": dir_cgp, "direction_difference_deg": diff,
        "max_frame_angle_deg": max(rotation_angle_deg(a, b) for a, b in zip(Rr_c, C)),
        "kink_bends_rod_deg": [k[0] for k in kinks], "kink_bends_crystal_deg": [k[1] for k in kinks],
        "rms_position_A": float(np.sqrt(np.mean(np.sum((rr_c - O) ** 2, axis=1)))),
    }


def _dummy_bc(L: float) -> Any:
    # the sign check only needs the model: a rod clamped at one end and free at the other is a valid problem
    return BoundaryConditions(ClampedEnd(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])), None)
