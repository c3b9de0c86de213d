"""The continuation stages of the lac loop (seed paper, section 3, Figure 3 (a)-(e)).

Conventions (docs/lac.md)
-------------------------
* Rod: intrinsic twist of B-DNA (omega_0 = 2 pi / 3.57 nm); A = kT 50 nm; A/C = 2/3 after stage (d).
  Anisotropy mu = A1 / A2 with A1 the rigidity about d1 (the base-pair short axis, pointing to the major
  groove: tilt, stiff) and A2 about d2 (the long axis: roll, soft). The default keeps the *harmonic* mean
  2 / (1/A1 + 1/A2) = kT 50 nm, which is the bending persistence length of a rod whose stiff axis turns
  quickly with the helical twist, so l_p stays 50 nm (``mean="arithmetic"`` keeps (A1 + A2)/2 instead). The
  split is :func:`dnarod.rod.model.split_bending_rigidity`; reports state it as ``bending_split``.
* Stages: (a) exact ring clamped at the loop start, (b) the other end moved to the second hand, (c) that end
  rotated by -1 turn (U and O), (d) A/C and anisotropy, (e) Debye-Hueckel electrostatics at decreasing salt.
  The ends are :func:`dnarod.lac.ends.lac_ends`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from dnarod import _validate as V
from dnarod.rod import ConvergenceError, solve
from dnarod.rod.continuation import continuation, move_end, twist_end
from dnarod.electrostatics import DebyeHuckel, electrostatic_energy_kT, ionic_strength_family, phosphate_charges
from dnarod.geometry import quat_from_axis_angle, quat_mul, quat_to_matrix
from dnarod.lac.ends import MAX_LOOP_BP, MIN_LOOP_BP, PAPER_LOOP_BP, LacEnds, lac_ends
from dnarod.rod.exact import ring_state
from dnarod.rod.model import RodModel, dna_model, split_bending_rigidity
from dnarod.rod.problem import RING_FRAME, BoundaryConditions, ClampedEnd, RodProblem
from dnarod.rod.solution import RodSolution
from dnarod.units import (DEFAULT_TEMPERATURE_K, DNA_PERSISTENCE_LENGTH_NM, DNA_RISE_NM, intrinsic_twist_rad_per_nm,
                          kT_pN_nm)

__all__ = ["lac_model", "set_anisotropy", "ring_guess", "Stage", "follow_family",
           "elastic_loops", "OPERATOR_CHAINS", "operator_phosphates", "add_electrostatics"]


def lac_model(length_bp: float, *, anisotropy: float = 1.0, a_over_c: float = 2.0 / 3.0, mean: str = "harmonic",
              temperature_K: float = DEFAULT_TEMPERATURE_K) -> RodModel:
    """DNA rod of ``length_bp`` steps with B-DNA intrinsic twist, A = kT 50 nm, C = A / a_over_c.

    Parameters
    ----------
    length_bp : float
        Rod length in base-pair steps (``length_bp * 0.34`` nm), 40..200.
    anisotropy : float
        A1 / A2, split from A = kT 50 nm by :func:`dnarod.rod.model.split_bending_rigidity` with ``mean``.
    a_over_c : float
        A / C.
    mean : {"harmonic", "arithmetic"}
        The mean of (A1, A2) kept at A (the ``bending_split`` of the reports).
    temperature_K : float
        Temperature (K) of kT.
    """
    L = V.in_range("length_bp", length_bp, MIN_LOOP_BP, MAX_LOOP_BP) * DNA_RISE_NM
    m = dna_model(L, a_over_c=a_over_c, temperature_K=temperature_K, omega_0=intrinsic_twist_rad_per_nm())
    A = float(m.A1)
    A1, A2 = split_bending_rigidity(A, anisotropy, mean)
    return m.replace(A1=A1, A2=A2)


def set_anisotropy(problem: RodProblem, mu: float, mean: str = "harmonic", A: float | None = None) -> RodProblem:
    """The problem with A1 / A2 = mu at fixed (harmonic or arithmetic) mean ``A`` (pN nm^2, default kT 50 nm).

    The split is :func:`dnarod.rod.model.split_bending_rigidity`; the mean used is recorded in the problem's
    ``meta["bending_split"]``, from where :func:`dnarod.lac.report.loop_report` reports it.
    """
    A = kT_pN_nm(problem.model.temperature_K) * DNA_PERSISTENCE_LENGTH_NM if A is None else A
    A1, A2 = split_bending_rigidity(A, mu, mean)
    return problem.with_model(A1=A1, A2=A2).replace(meta={**problem.meta, "bending_split": mean})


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


def follow_family(family: Callable[[float], RodProblem], guess: Any, start: float, stop: float, what: str, *,
            method: str = "natural", max_steps: int = 200, step: float | None = None) -> RodSolution:
    """Continue ``family`` from ``start`` to ``stop`` and insist on reaching it (a lac pipeline step).

    Natural continuation first (``method="natural"``); on a fold it retries with pseudo-arclength, which can
    turn round it. ``what`` names the step in the error message.

    Parameters
    ----------
    family : callable
        ``family(p) -> RodProblem`` for the continuation parameter p.
    guess : RodSolution or callable
        Solution (or state guess) at ``start``.
    start, stop : float
        Continuation interval of p (units of the parameter).
    what : str
        Name of the step, for the error messages.
    method, max_steps, step
        As for :func:`dnarod.rod.continuation.continuation`.

    Returns
    -------
    RodSolution
        The solution at ``stop``.

    Raises
    ------
    ConvergenceError
        If the continuation fails or stops before ``stop``, with the branch's own diagnostics.
    """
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
    b = follow_family(move_end(ring, ends.bc()), a, 0.0, 1.0, "(b) move end", method="arclength")
    tb = time.perf_counter() - t
    say(f"(b) end moved: {b.energy_kT:.2f} kT")
    t = time.perf_counter()
    c = follow_family(twist_end(b.problem, -1.0), b, 0.0, 1.0, "(c) rotate end by -1 turn")
    tc = time.perf_counter() - t
    say(f"(c) end rotated by -1 turn: {c.energy_kT:.2f} kT")
    # the two linking-number classes; the one with negative excess twist is underwound
    pair = sorted([(b, tb, 0.0), (c, tc, -1.0)], key=lambda x: x[0].excess_twist_turns())
    out: dict[str, list[Stage]] = {}
    for name, (sol, tt, turns) in zip(("U", "O"), pair):
        st = [Stage("a_ring", a, ta), Stage("b_move_end", b, tb),
              Stage("c_rotate_end", sol, tt, {"extra_end_turns": turns})]
        t = time.perf_counter()
        d1 = follow_family(lambda p, pr=sol.problem: pr.with_model(C=float(pr.model.A1) / p), sol, 1.0, 2.0 / 3.0,
                     f"{name} (d) A/C 1 -> 2/3")
        st.append(Stage("d_A_over_C", d1, time.perf_counter() - t))
        say(f"{name} (d) A/C = 2/3: {d1.energy_kT:.2f} kT")
        if anisotropy != 1.0:
            t = time.perf_counter()
            d2 = follow_family(lambda p, pr=d1.problem: set_anisotropy(pr, p, mean), d1, 1.0, float(anisotropy),
                         f"{name} (d) anisotropy 1 -> {anisotropy}")
            st.append(Stage("d_anisotropy", d2, time.perf_counter() - t, {"anisotropy": anisotropy, "mean": mean,
                                                                               "bending_split": mean}))
            say(f"{name} (d) A1/A2 = {anisotropy}: {d2.energy_kT:.2f} kT")
        out[name] = st
    return out


# --- (e) electrostatics ------------------------------------------------------------------------------------
OPERATOR_CHAINS = ("E", "F", "G", "H")
"""DNA chains of the two bound operator segments in the LacA model."""


def operator_phosphates(pdb_path: Any, temperature_K: float = DEFAULT_TEMPERATURE_K) -> tuple[NDArray, NDArray]:
    """Phosphate point charges (nm, e) of the bound operators read from the LacA model file.

    The model is GPL-3.0 and not shipped with dnarod: pass its path (e.g. from the developers' ../shared).
    """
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
    sol = follow_family(ionic_strength_family(base, dh0, "debye_fraction", **kw), solution, 0.0, 1.0,
                  f"(e) Debye length 0 -> {dh0.debye_length_nm:.3g} nm", step=0.25)
    for k, I in enumerate(Is):
        if k > 0:
            sol = follow_family(ionic_strength_family(base, dh0, "ionic_strength_mM", **kw), sol, Is[k - 1], I,
                          f"(e) ionic strength {Is[k - 1]} -> {I} mM", step=0.5 * abs(I - Is[k - 1]))
        e = electrostatic_energy_kT(sol, DebyeHuckel(I, temperature_K=T), **kw)
        say(f"(e) {I:g} mM: total {sol.energy_kT:.2f} kT, electrostatic {e:.2f} kT")
        out.append((I, sol, float(e)))
    return out
