"""The 76-bp lac repressor loop as a Kirchhoff rod (seed paper, section 3, Figures 3 and 4).

Conventions (docs/lac.md)
-------------------------
* Ends: one of the four LacA end-frame cases (:data:`dnarod.lac.frames.END_FRAME_CASES`); the default
  :data:`DEFAULT_CASE` is chosen so that the U and O loops point away from the repressor (Lewis et al. 1996).
* Loop length: ``"extend"`` (default) keeps the paper's bookkeeping, loop = operator centre spacing minus 16
  = 76 steps: the two bound segments are extended into the loop by ideal B-DNA steps (rise 0.34 nm, twist
  360/10.5 deg) so that 79 - 76 = 3 steps are taken off the model's ~79 steps between terminal base pairs,
  1.5 at each end. ``"ends"`` clamps the rod directly at the model's terminal base pairs, the rod length being
  ``length_bp`` steps. Either way the rod length is ``length_bp * 0.34 nm``; the scan in loop length keeps the
  clamps fixed (the "relocated hand" of the paper).
* Rod: intrinsic twist of B-DNA (omega_0 = 2 pi / 3.57 nm); A = kT 50 nm; A/C = 2/3 after stage (d).
  Anisotropy mu = A1 / A2 with A1 the rigidity about d1 (the base-pair short axis, pointing to the major
  groove: tilt, stiff) and A2 about d2 (the long axis: roll, soft). The default keeps the *harmonic* mean
  2 / (1/A1 + 1/A2) = kT 50 nm, which is the bending persistence length of a rod whose stiff axis turns
  quickly with the helical twist, so l_p stays 50 nm (``mean="arithmetic"`` keeps (A1 + A2)/2 instead).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.rod import ConvergenceError, SolverOptions, solve
from dnarod.rod.continuation import continuation, family_from_setter, move_end, twist_end
from dnarod.geometry import quat_from_axis_angle, quat_from_matrix, quat_mul, quat_normalize, quat_to_matrix
from dnarod.lac.frames import END_FRAME_CASES, TETRAMER_CENTROID_A, OPERATOR_CENTROIDS_A, OPERATOR_SEGMENT_BP
from dnarod.rod.exact import ring_state
from dnarod.rod.model import RodModel, dna_model
from dnarod.rod.problem import RING_FRAME, BoundaryConditions, ClampedEnd, RodProblem
from dnarod.rod.solution import RodSolution
from dnarod.units import ANGSTROM_NM, DNA_BP_PER_TURN, DNA_RISE_NM, intrinsic_twist_rad_per_nm, kT_pN_nm

__all__ = ["DEFAULT_CASE", "PAPER_LOOP_BP", "MODEL_END_STEPS", "LacEnds", "lac_ends", "lac_model", "ring_guess", "harmonic_rigidities",
           "min_self_distance_nm", "self_overlap", "DNA_STERIC_DIAMETER_NM", "loop_report", "set_anisotropy", "points_away", "stability_verdict", "elastic_loops", "Stage", "add_electrostatics", "operator_phosphates"]

PAPER_LOOP_BP = 76
"""The paper's loop length: O3-O1 operator centre spacing 92 bp minus 16."""
OPERATOR_CENTRE_SPACING_BP = 92
MODEL_END_STEPS = OPERATOR_CENTRE_SPACING_BP - (OPERATOR_SEGMENT_BP - 1)
"""Steps between the terminal base pairs of the model's 14-bp segments at the wild-type spacing (79)."""
DEFAULT_CASE = 2
"""Index into END_FRAME_CASES used by default (see docs/lac.md: its U and O loops point away)."""
MIN_LOOP_BP, MAX_LOOP_BP = 40, 200
STEP_TWIST_RAD = 2 * math.pi / DNA_BP_PER_TURN


def _q_of(R: NDArray) -> NDArray:
    return quat_normalize(quat_from_matrix(R))


@dataclass(frozen=True)
class LacEnds:
    """Clamps of the loop (nm, lab = LacA model frame) and the bookkeeping that produced them."""

    start: ClampedEnd
    end: ClampedEnd
    case: int
    convention: str
    extension_steps: float
    start_bp: str
    end_bp: str

    def bc(self) -> BoundaryConditions:
        return BoundaryConditions(self.start, self.end)

    def describe(self) -> dict[str, Any]:
        return {"case": self.case, "start_bp": self.start_bp, "end_bp": self.end_bp,
                "length_convention": self.convention, "extension_steps_each_end": self.extension_steps}


def _end_from_case(r_A: Any, d1: Any, d2: Any, d3: Any) -> ClampedEnd:
    # re-orthonormalise the 4-digit frame (the quaternion and the vectors agree to 1e-4)
    R = np.column_stack([d1, d2, d3]).astype(float)
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    return ClampedEnd(np.asarray(r_A, float) * ANGSTROM_NM, _q_of(R))


def lac_ends(case: int = DEFAULT_CASE, convention: str = "extend", reference_bp: int = PAPER_LOOP_BP) -> LacEnds:
    """The loop's clamped ends.

    Parameters
    ----------
    case : int
        Index into :data:`END_FRAME_CASES` (0..3).
    convention : {"extend", "ends"}
        ``"extend"``: extend each bound segment by ``(79 - reference_bp) / 2`` ideal B-DNA steps into the loop
        (the paper's "centre spacing minus 16" for ``reference_bp = 76``); ``"ends"``: clamp at the model's
        terminal base pairs.
    reference_bp : int
        Loop length (steps) the extension is made for.
    """
    case = V.integer("case", case, 0, len(END_FRAME_CASES) - 1)
    V.choice("convention", convention, ["extend", "ends"])
    c = END_FRAME_CASES[case]
    s = _end_from_case(c["r0"], c["d1_0"], c["d2_0"], c["d3_0"])
    e = _end_from_case(c["rL"], c["d1_L"], c["d2_L"], c["d3_L"])
    ext = 0.0
    if convention == "extend":
        ext = 0.5 * (MODEL_END_STEPS - V.integer("reference_bp", reference_bp, 1, MODEL_END_STEPS))
        # ideal B-DNA continuation of the straight bound segment: move along d3 and turn about it
        s = ClampedEnd(s.r_nm + ext * DNA_RISE_NM * quat_to_matrix(s.q)[:, 2], s.q).rotated_about_tangent(ext * STEP_TWIST_RAD)
        e = ClampedEnd(e.r_nm - ext * DNA_RISE_NM * quat_to_matrix(e.q)[:, 2], e.q).rotated_about_tangent(-ext * STEP_TWIST_RAD)
    return LacEnds(s, e, case, convention, ext, c["start_bp"], c["end_bp"])


def harmonic_rigidities(A: float, mu: float, mean: str = "harmonic") -> tuple[float, float]:
    """(A1, A2) with A1 / A2 = mu and the chosen mean equal to A (pN nm^2)."""
    mu = V.positive("anisotropy", mu)
    V.choice("mean", mean, ["harmonic", "arithmetic"])
    if mean == "harmonic":
        A2 = A * (1 + mu) / (2 * mu)
    else:
        A2 = 2 * A / (1 + mu)
    return mu * A2, A2


def lac_model(length_bp: float, *, anisotropy: float = 1.0, a_over_c: float = 2.0 / 3.0, mean: str = "harmonic",
              temperature_K: float = 298.15) -> RodModel:
    """DNA rod of ``length_bp`` steps with B-DNA intrinsic twist, A = kT 50 nm, C = A / a_over_c."""
    L = V.in_range("length_bp", length_bp, MIN_LOOP_BP, MAX_LOOP_BP) * DNA_RISE_NM
    m = dna_model(L, a_over_c=a_over_c, temperature_K=temperature_K, omega_0=intrinsic_twist_rad_per_nm())
    A = float(m.A1)
    A1, A2 = harmonic_rigidities(A, anisotropy, mean)
    return m.replace(A1=A1, A2=A2)


def set_anisotropy(problem: RodProblem, mu: float, mean: str = "harmonic", A: float | None = None) -> RodProblem:
    """The problem with A1 / A2 = mu at fixed (harmonic or arithmetic) mean ``A`` (default kT 50 nm)."""
    A = kT_pN_nm(problem.model.temperature_K) * 50.0 if A is None else A
    A1, A2 = harmonic_rigidities(A, mu, mean)
    return problem.with_model(A1=A1, A2=A2)


def min_self_distance_nm(solution: RodSolution, exclude_nm: float = 10.0, points: int = 400) -> float:
    """Smallest distance between centreline points more than ``exclude_nm`` apart along the rod (nm).

    Neighbouring points are excluded because their distance is set by the arclength, not by a contact; 10 nm
    (about 30 bp) is longer than any bend of the loop needs to bring two points back together.
    """
    s = np.linspace(0.0, solution.s_nm[-1], points)
    r, _ = solution.at(s)
    d = np.linalg.norm(r[:, None, :] - r[None, :, :], axis=-1)
    ds = np.abs(s[:, None] - s[None, :])
    if solution.closed:
        ds = np.minimum(ds, s[-1] - ds)  # a ring's arclength is periodic
    far = ds > exclude_nm
    return float(d[far].min()) if np.any(far) else float("nan")


# the rod model has no self-contact, so equilibria closer than this are reported, not excluded
from dnarod.units import DNA_STERIC_DIAMETER_NM  # noqa: E402  (re-exported)


def self_overlap(min_self_distance: float, diameter_nm: float = DNA_STERIC_DIAMETER_NM) -> bool | None:
    """True if a loop with this minimal self-distance (nm, :func:`min_self_distance_nm`) passes through itself.

    The axes of two non-neighbouring parts closer than ``diameter_nm`` mean the duplexes interpenetrate: a
    sterically impossible loop, whatever its energy. None when the distance is undefined (NaN: no pair of
    points far enough apart along the rod).
    """
    d = V.positive("diameter_nm", diameter_nm, "nm")
    if isinstance(min_self_distance, (int, float)) and math.isnan(min_self_distance):
        return None
    return V.nonnegative("min_self_distance", min_self_distance, "nm") < d


def points_away(solution: RodSolution) -> bool:
    """True if the loop bulges away from the repressor: its centroid lies beyond the operators' midpoint
    on the side opposite the tetramer centroid."""
    mid = 0.5 * (np.asarray(OPERATOR_CENTROIDS_A["EF"]) + np.asarray(OPERATOR_CENTROIDS_A["GH"])) * ANGSTROM_NM
    prot = np.asarray(TETRAMER_CENTROID_A) * ANGSTROM_NM
    c = solution.r_nm.mean(axis=0)
    return bool(np.dot(c - mid, mid - prot) > 0)


STABILITY_NODES_LOADED = 65
"""Uniform mesh on which the stability of a loaded (electrostatic) loop is computed, see :func:`stability_verdict`."""


def stability_verdict(solution: RodSolution, nodes_loaded: int = STABILITY_NODES_LOADED) -> dict[str, Any]:
    """Stability of a loop (``dnarod.bvp.stability``), with the loaded case on a coarser mesh.

    Without an external load this is ``solution.check_stability()``. With one (electrostatics), the dense load
    block makes the eigenvalue problem on the solution's adapted mesh (~280 nodes) cost 8-20 s per loop on 2
    cores; the loop is therefore re-solved on ``nodes_loaded`` uniform nodes (one Newton solve from the
    interpolated state) and the second variation evaluated there. The lowest eigenvalue on 65 nodes agrees
    with the adapted mesh to 0.1 % at 100, 25 and 10 mM (U loop with the operators' phosphates: 3.5992 vs
    3.5974, 3.7203 vs 3.7171, 3.8966 vs 3.8926 A/L^2, measured), far inside the margin of the verdict.

    Returns
    -------
    dict
        The stability result, with ``mesh_nodes`` (the mesh it was computed on).
    """
    if solution.problem is None or solution.problem.model.external_force is None:
        st = solution.check_stability()
        return {**st, "mesh_nodes": solution.nodes} if st is not None else st
    from dnarod.rod.stability import stability

    n = V.integer("nodes_loaded", nodes_loaded, 17, 4000)
    if solution.nodes <= n:
        return {**solution.check_stability(), "mesh_nodes": solution.nodes}
    s_nm, Y = solution.s_nm, solution.state

    def guess(s: NDArray) -> NDArray:
        # linear interpolation of the adapted solution: Newton on the coarse mesh removes the O(h^2) error
        return np.array([np.interp(s, s_nm, Y[i]) for i in range(Y.shape[0])])

    coarse = solve(solution.problem, guess, SolverOptions(adapt=False, nodes=n))
    return {**stability(coarse), "mesh_nodes": n}


def loop_report(solution: RodSolution, electrostatic_kT: float = 0.0, *, writhe_points: int | None = 300,
                stability: bool = True) -> dict[str, Any]:
    """The quantities reported for every loop (energies kT, topology turns, distances nm, loads pN, pN nm).

    ``writhe_points``: resampling of the centreline for the writhe (300 and 600 points, Richardson-extrapolated:
    0.09 nm spacing on the 26 nm loop; the solver's default of twice the mesh costs ~1 s per solution and
    agrees to 3e-4 turns on the O loop, measured). None: the solution's own choice.
    """
    e = solution.energies_kT()
    wr = solution.writhe_turns(writhe_points)
    tw = solution.twist_turns()
    el = e["energy_bend_kT"] + e["energy_twist_kT"]
    st = stability_verdict(solution) if stability else None
    dmin = min_self_distance_nm(solution)
    return {
        "energy_total_kT": el + electrostatic_kT,
        "energy_elastic_kT": el,
        "energy_bend_kT": e["energy_bend_kT"],
        "energy_twist_kT": e["energy_twist_kT"],
        "energy_electrostatic_kT": electrostatic_kT,
        "twist_turns": tw,
        "excess_twist_turns": solution.excess_twist_turns(),
        "writhe_turns": wr,
        "link_turns": tw + wr,
        "min_self_distance_nm": dmin,
        "self_overlap": self_overlap(dmin),
        "stable": None if st is None else bool(st["stable"]),
        "lowest_eigenvalue": None if st is None else st.get("lowest_eigenvalue"),
        "stability_mesh_nodes": None if st is None else st.get("mesh_nodes"),
        "points_away": points_away(solution),
        "end_forces_pN": solution.end_forces_pN().tolist(),
        "end_torques_pN_nm": solution.end_torques_pN_nm().tolist(),
    }


def ring_guess(problem_model: RodModel, start: ClampedEnd, plane_angle_rad: float) -> tuple[RodProblem, Callable]:
    """Closed exact circle clamped at ``start``, its plane turned by ``plane_angle_rad`` about the start tangent.

    The circle of :func:`dnarod.rod.exact.ring_state` (start frame RING_FRAME at the origin, bending about
    d1) is moved rigidly so that its start frame is ``start.q e3(phi)``, and every section is relabelled by
    e3(-phi) so that the start frame is ``start.q``; for an isotropic rod that relabelling is a symmetry,
    so the result is an exact equilibrium bent about the direction at angle phi from d1.
    """
    L = problem_model.length_nm
    Qs = quat_mul(start.q, quat_from_axis_angle([0, 0, 1], plane_angle_rad))
    G = quat_mul(Qs, np.array([RING_FRAME[0], -RING_FRAME[1], -RING_FRAME[2], -RING_FRAME[3]]))
    Rg = quat_to_matrix(G)
    post = quat_from_axis_angle([0, 0, 1], -plane_angle_rad)

    def guess(s_nm: NDArray) -> NDArray:
        Y = ring_state(problem_model, 0.0, s_nm)
        out = np.empty_like(Y)
        out[0:3] = Rg @ Y[0:3] + start.r_nm[:, None]
        q = quat_mul(quat_mul(G[None, :], Y[3:7].T), post[None, :])
        out[3:7] = q.T
        out[7:10] = Rg @ Y[7:10]
        out[10:13] = Rg @ Y[10:13]
        return out

    omega0L = float(problem_model.omega_0) * L
    end = start.rotated_about_tangent(omega0L)
    return RodProblem(problem_model, BoundaryConditions(start, end), closed=True), guess


# --- the Figure 3 pipeline -----------------------------------------------------------------------------
@dataclass
class Stage:
    """One stage of the pipeline: its name, the solution reached and the wall time (s)."""

    name: str
    solution: RodSolution
    elapsed_s: float
    info: dict[str, Any] = field(default_factory=dict)


def _follow(family: Callable[[float], RodProblem], guess: Any, start: float, stop: float, what: str, *,
            method: str = "natural", max_steps: int = 200, step: float | None = None) -> RodSolution:
    """Continue and insist on reaching ``stop``; failures are raised with the branch's own diagnostics."""
    try:
        br = continuation(family, start, stop, guess=guess, method=method, stability=False, max_steps=max_steps,
                          step=step)
    except ConvergenceError as exc:
        raise ConvergenceError(f"lac pipeline, {what}: {exc}") from exc
    if not br.completed and method == "natural":
        # a fold on the natural path: retry with pseudo-arclength, which can turn round it
        br = continuation(family, start, stop, guess=guess, method="arclength", stability=False, max_steps=max_steps)
    if not br.completed:
        raise ConvergenceError(f"lac pipeline, {what}: continuation stopped ({br.message}) at p = "
                               f"{br.points[-1].parameter:.4g} of [{start}, {stop}]")
    return br.last


def _with_problem(sol: RodSolution, problem: RodProblem) -> RodSolution:
    """Re-solve ``problem`` from ``sol`` (one Newton solve), so the solution object carries that problem."""
    return solve(problem, sol)


def elastic_loops(length_bp: int = PAPER_LOOP_BP, *, ends: LacEnds | None = None, anisotropy: float = 4.0,
                  mean: str = "harmonic", plane_angle_rad: float = 0.0,
                  progress: Callable[[str], None] | None = None) -> dict[str, list[Stage]]:
    """Stages (a)-(d) of Figure 3 for both loops, returning ``{"U": [...], "O": [...]}``.

    (a) exact closed circle (isotropic, A/C = 1, B-DNA intrinsic twist, zero charge) clamped at the loop start;
    (b) move the other end to the second repressor hand, position and frame together (positions linearly,
        frame by slerp; moving the position first and the frame second passes a fold, see docs/lac.md);
    (c) rotate that end about its tangent by -1 turn: the two solutions differ by one unit of linking number,
        the underwound one is U and the overwound one is O (classified by the excess twist);
    (d) A/C from 1 to 2/3, then anisotropy A1/A2 from 1 to ``anisotropy`` at fixed mean rigidity.
    """
    ends = ends or lac_ends()
    say = progress or (lambda _m: None)
    t = time.perf_counter()
    m0 = lac_model(length_bp, a_over_c=1.0)
    ring, g = ring_guess(m0, ends.start, plane_angle_rad)
    a = solve(ring, g)
    ta = time.perf_counter() - t
    say(f"(a) ring: {a.energy_kT:.2f} kT")
    t = time.perf_counter()
    b = _follow(move_end(ring, ends.bc()), a, 0.0, 1.0, "(b) move end", method="arclength")
    tb = time.perf_counter() - t
    say(f"(b) end moved: {b.energy_kT:.2f} kT")
    t = time.perf_counter()
    c = _follow(twist_end(b.problem, -1.0), b, 0.0, 1.0, "(c) rotate end by -1 turn")
    tc = time.perf_counter() - t
    say(f"(c) end rotated by -1 turn: {c.energy_kT:.2f} kT")
    # the two linking-number classes; the one with negative excess twist is underwound
    pair = sorted([(b, tb, 0.0), (c, tc, -1.0)], key=lambda x: x[0].excess_twist_turns())
    out: dict[str, list[Stage]] = {}
    for name, (sol, tt, turns) in zip(("U", "O"), pair):
        st = [Stage("a_ring", a, ta), Stage("b_move_end", b, tb),
              Stage("c_rotate_end", sol, tt, {"extra_end_turns": turns})]
        t = time.perf_counter()
        d1 = _follow(lambda p, pr=sol.problem: pr.with_model(C=float(pr.model.A1) / p), sol, 1.0, 2.0 / 3.0,
                     f"{name} (d) A/C 1 -> 2/3")
        st.append(Stage("d_A_over_C", d1, time.perf_counter() - t))
        say(f"{name} (d) A/C = 2/3: {d1.energy_kT:.2f} kT")
        if anisotropy != 1.0:
            t = time.perf_counter()
            d2 = _follow(lambda p, pr=d1.problem: set_anisotropy(pr, p, mean), d1, 1.0, float(anisotropy),
                         f"{name} (d) anisotropy 1 -> {anisotropy}")
            st.append(Stage("d_anisotropy", d2, time.perf_counter() - t, {"anisotropy": anisotropy, "mean": mean}))
            say(f"{name} (d) A1/A2 = {anisotropy}: {d2.energy_kT:.2f} kT")
        out[name] = st
    return out


# --- (e) electrostatics ------------------------------------------------------------------------------------
OPERATOR_CHAINS = ("E", "F", "G", "H")
"""DNA chains of the two bound operator segments in the LacA model."""


def operator_phosphates(pdb_path: Any, temperature_K: float = 298.15) -> tuple[NDArray, NDArray]:
    """Phosphate point charges (nm, e) of the bound operators read from the LacA model file.

    The model is GPL-3.0 and not shipped with dnarod: pass its path (e.g. from the developers' ../shared).
    """
    from dnarod.rod.electrostatics import phosphate_charges

    return phosphate_charges(pdb_path, chains=list(OPERATOR_CHAINS), temperature_K=temperature_K)


def add_electrostatics(solution: RodSolution, ionic_strengths_mM: Any = (100.0, 25.0, 10.0), *,
                       phosphate_pdb: Any = None, progress: Callable[[str], None] | None = None
                       ) -> list[tuple[float, RodSolution, float]]:
    """Stage (e): switch on Debye-Hueckel electrostatics and lower the salt.

    From the elastic loop the Debye length is grown from 0 to its value at the first ionic strength
    (``debye_fraction`` 0 -> 1), then the ionic strength is continued through the others in order.
    With ``phosphate_pdb`` the rod also interacts with the phosphates of the bound operator segments;
    without it (the package does not ship the GPL model) only the rod's self-interaction is included.

    Returns
    -------
    list of (ionic_strength_mM, solution, electrostatic_energy_kT)
    """
    from dnarod.electrostatics import DebyeHuckel
    from dnarod.rod.electrostatics import electrostatic_energy_kT, ionic_strength_family

    say = progress or (lambda _m: None)
    Is = [V.positive("ionic_strength_mM", i, "mM") for i in np.atleast_1d(ionic_strengths_mM)]
    T = solution.problem.model.temperature_K
    kw: dict[str, Any] = {}
    if phosphate_pdb is not None:
        y, qy = operator_phosphates(phosphate_pdb, T)
        kw = {"sources_nm": y, "source_charges_e": qy}
    base = solution.problem.with_model(external_force=None)
    dh0 = DebyeHuckel(Is[0], temperature_K=T)
    out = []
    # a few large steps suffice (the load is weak at 100 mM); the continuation halves them where needed
    sol = _follow(ionic_strength_family(base, dh0, "debye_fraction", **kw), solution, 0.0, 1.0,
                  f"(e) Debye length 0 -> {dh0.debye_length_nm:.3g} nm", step=0.25)
    for k, I in enumerate(Is):
        if k > 0:
            sol = _follow(ionic_strength_family(base, dh0, "ionic_strength_mM", **kw), sol, Is[k - 1], I,
                          f"(e) ionic strength {Is[k - 1]} -> {I} mM", step=0.5 * abs(I - Is[k - 1]))
        e = electrostatic_energy_kT(sol, DebyeHuckel(I, temperature_K=T), **kw)
        say(f"(e) {I:g} mM: total {sol.energy_kT:.2f} kT, electrostatic {e:.2f} kT")
        out.append((I, sol, float(e)))
    return out
