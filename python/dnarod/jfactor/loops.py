"""Harmonic J factors of protein-mediated loops: the chain's ends must meet two clamp frames.

Closure frame
-------------
A loop of n steps joins the clamp frame g_s = (Q_s, r_s) (its d3 into the loop) to g_e (its d3 out of the
loop into the protein). In the start clamp's frame the end must reach G = g_s^-1 g_e. The chain's steps are
h_j = (S_j, ds e3): translate along the old tangent, then rotate. Read from the other end that is "rotate,
then translate", so the model is not symmetric under exchanging the ends; the symmetric step
T^1/2 R_j T^1/2 (half the rise along each base pair's tangent) is, and closing it on G is closing the
model's chain on T^1/2 G T^-1/2 = (Q, r + ds/2 (e3 - Q e3)) (:func:`clamp_target`). With this target the J
of a loop is the same whichever end is called the start: the reversed chain (frames flipped by
F = diag(1, -1, -1), steps in reverse order, bends (b1, b2) -> (-b1, b2)) closes on F G^-1 F
(tests/test_jfactor_loops.py). The ring (G = e) is unchanged.

Closed minima
-------------
For each clamp pair the closed minima are found by homotopy from the planar ring with the intrinsic twist
(an exact equilibrium of the isotropic chain whose end frame is its start frame turned about e3): the
target moves from the ring's end frame to G (rotation by geodesic, position linearly; Newton on the KKT
system at each step, halving the step on failure), then the end is turned by -1 and +1 turn about its
tangent for the neighbouring linking classes (the U and O loops of :mod:`dnarod.lac.stages` differ by one
such turn). Intrinsic bends (sequence, CAP) and the anisotropy are switched on along the way. Lengths are
followed by continuation: the strains of n steps, resampled at the same fractional arc length and scaled
by n / (n + 1), start Newton at n + 1. Each class is labelled by its excess twist: U (underwound, < 0) or
O (overwound, > 0), as in :mod:`dnarod.lac`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dnarod import _validate as V
from dnarod._blas import single_threaded_blas
from dnarod.jfactor.chain import TwistedChain, dna_chain
from dnarod.jfactor.harmonic import (Target, UnstableMinimum, closed_minimum, free_chain_log_partition, harmonic_class,
                                     kinematics, ring_guess)
from dnarod.jfactor.mc import orientation_factor
from dnarod.units import DNA_BP_PER_TURN, DNA_PERSISTENCE_LENGTH_NM, DNA_RISE_NM, DNA_TWIST_PERSISTENCE_LENGTH_NM

__all__ = ["FLIP", "clamp_target", "reverse_chain", "reverse_target", "LoopClass", "LoopResult", "loop_minima",
           "continue_length", "loop_j", "rigid_motion"]

FLIP = np.diag([1.0, -1.0, -1.0])
"""The frame of the same base pair read from the other strand's direction (d2, d3 reversed)."""


def clamp_target(start_Q: NDArray[np.float64], start_r_nm: NDArray[np.float64], end_Q: NDArray[np.float64],
                 end_r_nm: NDArray[np.float64], ds_nm: float = DNA_RISE_NM) -> Target:
    """The model's closure target for clamp frames (Q (3, 3), r (3,) nm) at the start and the end.

    G = g_s^-1 g_e, conjugated by half a step, T^1/2 G T^-1/2 (see the module docstring), so that the J does
    not depend on which end is called the start.
    """
    Qs, Qe = np.asarray(start_Q, float), np.asarray(end_Q, float)
    Q = Qs.T @ Qe
    r = Qs.T @ (np.asarray(end_r_nm, float) - np.asarray(start_r_nm, float))
    e3 = np.array([0.0, 0.0, 1.0])
    return Target(Q, r + 0.5 * V.positive("ds_nm", ds_nm, "nm") * (e3 - Q @ e3))


def reverse_target(start_Q: NDArray[np.float64], start_r_nm: NDArray[np.float64], end_Q: NDArray[np.float64],
                   end_r_nm: NDArray[np.float64], ds_nm: float = DNA_RISE_NM) -> Target:
    """The target of the same loop read from its end: start clamp = end frame flipped, end = start flipped."""
    return clamp_target(np.asarray(end_Q, float) @ FLIP, end_r_nm, np.asarray(start_Q, float) @ FLIP, start_r_nm,
                        ds_nm)


def reverse_chain(chain: TwistedChain) -> TwistedChain:
    """The chain read from its other end: steps reversed, bend about d1 negated (F S^T F = S(-b1, b2, tw))."""
    sign = np.array([-1.0, 1.0, 1.0])
    return TwistedChain(chain.n_steps, chain.ds_nm, chain.stiffness[::-1].copy(), chain.theta0[::-1] * sign)


def rigid_motion(Q: NDArray[np.float64], r_nm: NDArray[np.float64], R: NDArray[np.float64],
                 t_nm: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A clamp frame moved by the rigid motion x -> R x + t."""
    return np.asarray(R, float) @ np.asarray(Q, float), np.asarray(R, float) @ np.asarray(r_nm, float) + t_nm


@dataclass
class LoopClass:
    """One closed minimum of a loop: label (U/O), link offset, energies (kT), ln p, the strains."""

    label: str
    lk_offset: int
    energy_kT: float
    excess_twist_turns: float
    log_p: float
    theta: NDArray[np.float64]

    def row(self, weight: float) -> dict[str, Any]:
        return {"class": self.label, "lk_offset": self.lk_offset, "energy_kT": self.energy_kT,
                "excess_twist_turns": self.excess_twist_turns, "free_energy_kT": -self.log_p, "weight": weight}


@dataclass
class LoopResult:
    """Classes of one loop and its harmonic J (nm^-3) summed over them (frame constraint)."""

    n_steps: int
    classes: list[LoopClass]
    skipped: list[dict[str, Any]]

    @property
    def j_per_nm3(self) -> float:
        lp = np.array([c.log_p for c in self.classes])
        return orientation_factor("frame") * float(np.exp(lp.max()) * np.sum(np.exp(lp - lp.max())))

    def class_rows(self) -> list[dict[str, Any]]:
        lp = np.array([c.log_p for c in self.classes])
        w = np.exp(lp - lp.max())
        w /= w.sum()
        return [c.row(float(wi)) for c, wi in zip(self.classes, w)]


def _geodesic(Q0: NDArray[np.float64], Q1: NDArray[np.float64], t: float) -> NDArray[np.float64]:
    w = Rotation.from_matrix(Q0.T @ Q1).as_rotvec()
    return Q0 @ Rotation.from_rotvec(t * w).as_matrix()


def _follow(chain: TwistedChain, theta: NDArray[np.float64], path: Callable[[float], Target],
            what: str, dt0: float = 0.1) -> NDArray[np.float64]:
    """Newton along targets path(t), t = 0 -> 1, from a closed minimum at path(0); a secant predictor from
    the last two points, the multipliers carried along, failed steps halved."""
    t, dt = 0.0, dt0
    th, lam = theta, None
    prev: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None
    while t < 1.0 - 1e-12:
        dt = min(dt, 1.0 - t)
        guess, lam_g = th, lam
        if prev is not None and lam is not None:
            a = dt / (t - prev[0])
            guess, lam_g = th + a * (th - prev[1]), lam + a * (lam - prev[2])
        try:
            th_new, lam_new, its = closed_minimum(chain, "frame", guess, target=path(t + dt), max_iter=25,
                                                  lam_start=lam_g)
        except RuntimeError:
            dt *= 0.5
            if dt < 1e-4:
                raise RuntimeError(f"loop homotopy ({what}) failed at t = {t:.4g}: Newton does not converge "
                                   "with steps down to 1e-4") from None
            continue
        if lam is not None:
            prev = (t, th, lam)
        th, lam, t = th_new, lam_new, t + dt
        if its <= 5:
            dt = min(1.5 * dt, 0.34)
    return th


def _excess_twist_turns(chain: TwistedChain, theta: NDArray[np.float64]) -> float:
    return float(np.sum(theta[:, 2] - chain.theta0[:, 2]) / (2 * np.pi))


def _classify(chain: TwistedChain, target: Target, sols: dict[int, NDArray[np.float64]], log_z: float,
              window_kT: float) -> LoopResult:
    classes, skipped = [], []
    for k, th in sorted(sols.items()):
        try:
            hc = harmonic_class(chain, "frame", None, log_z=log_z, theta_start=th, target=target)
        except UnstableMinimum as e:
            skipped.append({"lk_offset": k, "energy_kT": e.energy_kT, "reason": "not a minimum (unstable)"})
            continue
        tw = _excess_twist_turns(chain, hc.theta)
        classes.append(LoopClass("U" if tw < 0 else "O", k, hc.energy_kT, tw, hc.log_p, hc.theta))
    if not classes:
        raise RuntimeError(f"no stable closed loop among the classes {sorted(sols)} at n = {chain.n_steps}")
    e_min = min(c.energy_kT for c in classes)
    keep = [c for c in classes if c.energy_kT <= e_min + window_kT]
    skipped += [{"lk_offset": c.lk_offset, "energy_kT": c.energy_kT, "reason": "above the energy window"}
                for c in classes if c not in keep]
    return LoopResult(chain.n_steps, keep, skipped)


def _dedupe(sols: dict[int, NDArray[np.float64]], chain: TwistedChain) -> dict[int, NDArray[np.float64]]:
    """Drop classes that Newton took to the same minimum (same strains to 1e-6)."""
    out: dict[int, NDArray[np.float64]] = {}
    for k, th in sorted(sols.items()):
        if all(np.max(np.abs(th - o)) > 1e-6 for o in out.values()):
            out[k] = th
    return out


@single_threaded_blas()
def loop_minima(chain: TwistedChain, target: Target, *, plain_chain: TwistedChain | None = None,
                turns: tuple[int, ...] = (-1, 1), arc_rad: float = np.pi,
                failed: list[dict[str, Any]] | None = None) -> dict[int, NDArray[np.float64]]:
    """Closed minima {link offset: strains (n, 3)} of ``chain`` reaching ``target``, by homotopy.

    ``plain_chain``: the isotropic chain without intrinsic bend the homotopy starts on (default: ``chain``
    with A1 = A2 at the harmonic mean and theta0 bends zeroed); the rigidities and intrinsic bends of
    ``chain`` are then switched on by adaptive continuation. ``turns``: the end rotations (turns) giving the
    other classes. ``arc_rad``: total bend of the planar arc the homotopy starts from. ``failed``: a list that receives the classes whose homotopy
    failed (a fold on the way).
    """
    if plain_chain is None:
        k = chain.stiffness.copy()
        kb = 2.0 / (1.0 / k[:, 0] + 1.0 / k[:, 1])
        k[:, 0] = k[:, 1] = kb
        t0 = chain.theta0.copy()
        t0[:, :2] = 0.0
        plain_chain = TwistedChain(chain.n_steps, chain.ds_nm, k, t0)
    # the planar arc of total bend arc_rad with the intrinsic twist: an equilibrium of the isotropic chain (end
    # force along the binormal) whose end frame is not on the start axis, so no zero mode stalls the homotopy
    th0 = ring_guess(plain_chain, None)
    th0[:, :2] *= arc_rad / (2 * np.pi)
    cl = kinematics(plain_chain, th0)
    g0 = Target(cl.Q[-1], cl.r[-1])
    th0 = closed_minimum(plain_chain, "frame", th0, target=g0)[0]
    path = lambda t: Target(_geodesic(g0.Q, target.Q, t), (1 - t) * g0.r_nm + t * target.r_nm)
    th = _follow(plain_chain, th0, path, "move the end to the clamp")
    sols = {0: th}
    for tn in turns:
        Rz = lambda t, tn=tn: Rotation.from_rotvec([0.0, 0.0, 2 * np.pi * tn * t]).as_matrix()
        try:
            sols[tn] = _follow(plain_chain, th, lambda t: Target(target.Q @ Rz(t), target.r_nm),
                               f"turn the end {tn:+d}")
        except RuntimeError as exc:  # e.g. a fold on the way: that class is not found (reported)
            if failed is not None:
                failed.append({"lk_offset": tn, "reason": str(exc)})
    if not (np.allclose(plain_chain.stiffness, chain.stiffness) and np.allclose(plain_chain.theta0, chain.theta0)):
        def mix(lam: float) -> TwistedChain:
            return TwistedChain(chain.n_steps, chain.ds_nm, 1.0 / ((1 - lam) / plain_chain.stiffness
                                                                   + lam / chain.stiffness),
                                (1 - lam) * plain_chain.theta0 + lam * chain.theta0)
        for k_, th in list(sols.items()):
            lam, dl = 0.0, 0.25
            try:
                while lam < 1.0 - 1e-12:
                    dl = min(dl, 1.0 - lam)
                    try:
                        th, _, its = closed_minimum(mix(lam + dl), "frame", th, target=target, max_iter=25)
                    except RuntimeError:
                        dl *= 0.5
                        if dl < 1e-3:
                            raise RuntimeError(f"switching on the chain's rigidities and intrinsic strains failed "
                                               f"at {lam:.3g} of the way") from None
                        continue
                    lam += dl
                    dl = min(2 * dl, 0.5) if its <= 5 else dl
                sols[k_] = th
            except RuntimeError as exc:
                del sols[k_]
                if failed is not None:
                    failed.append({"lk_offset": k_, "reason": str(exc)})
        if not sols:
            raise RuntimeError("loop_minima: no class survived switching on the chain's rigidities and strains")
    return _dedupe(sols, chain)


def continue_length(theta: NDArray[np.float64], n_new: int) -> NDArray[np.float64]:
    """Strains of n steps resampled to ``n_new`` steps at the same fractional arc length, scaled by n / n_new
    (the same shape and total rotation): the start of Newton at the next length."""
    n = theta.shape[0]
    u_old = (np.arange(n) + 0.5) / n
    u_new = (np.arange(n_new) + 0.5) / n_new
    return np.stack([np.interp(u_new, u_old, theta[:, i]) for i in range(3)], axis=1) * (n / n_new)


@single_threaded_blas()
def loop_j(chain: TwistedChain, target: Target, *, start: dict[int, NDArray[np.float64]] | None = None,
           window_kT: float = 15.0) -> tuple[LoopResult, dict[int, NDArray[np.float64]]]:
    """Harmonic frame J of one loop, summed over its closed minima.

    ``start``: strains per link offset (e.g. from :func:`continue_length` of the previous length); without it
    the minima are found by :func:`loop_minima`. Returns the result and the minima (for continuation).
    """
    failed: list[dict[str, Any]] = []
    if start is None:
        sols = loop_minima(chain, target, failed=failed)
    else:
        sols = {}
        for k, th in start.items():
            try:
                sols[k] = closed_minimum(chain, "frame", th, target=target, max_iter=40)[0]
            except RuntimeError:  # a class lost by continuation is recovered by the homotopy below
                pass
        if not sols:
            sols = loop_minima(chain, target, failed=failed)
        sols = _dedupe(sols, chain)
    log_z = free_chain_log_partition(chain)
    res = _classify(chain, target, sols, log_z, window_kT)
    res.skipped += failed
    # keep the lowest class's neighbours (one end turn either way): a class lost by continuation is found
    # again by turning the end of the lowest class by one turn (the homotopy of loop_minima)
    best = min(res.classes, key=lambda c: c.energy_kT).lk_offset
    added = False
    for k in (best - 1, best + 1):
        if k in sols:
            continue
        tn = k - best
        Rz = lambda t, tn=tn: Rotation.from_rotvec([0.0, 0.0, 2 * np.pi * tn * t]).as_matrix()
        try:
            th = _follow(chain, sols[best], lambda t: Target(target.Q @ Rz(t), target.r_nm), f"turn the end {tn:+d}")
        except RuntimeError:
            continue
        if all(np.max(np.abs(th - o)) > 1e-6 for o in sols.values()):  # a new minimum, not a known one
            sols[k] = th
            added = True
    if added:
        res = _classify(chain, target, sols, log_z, window_kT)
        res.skipped += failed
    return res, sols


def loop_chain(n_steps: int, *, anisotropy: float = 1.0, lp_nm: float = DNA_PERSISTENCE_LENGTH_NM,
               ltw_nm: float = DNA_TWIST_PERSISTENCE_LENGTH_NM, bp_per_turn: float = DNA_BP_PER_TURN,
               intrinsic: NDArray[np.float64] | None = None, stiffening: NDArray[np.float64] | None = None
               ) -> TwistedChain:
    """The loop's chain: :func:`dna_chain`, with per-step intrinsic strains (n, 3) rad replacing theta0 and
    per-step rigidity factors (n,) (CAP) when given."""
    ch = dna_chain(n_steps, anisotropy=anisotropy, lp_nm=lp_nm, ltw_nm=ltw_nm, bp_per_turn=bp_per_turn)
    if intrinsic is None and stiffening is None:
        return ch
    t0 = ch.theta0 if intrinsic is None else np.asarray(intrinsic, float).reshape(n_steps, 3)
    k = ch.stiffness if stiffening is None else ch.stiffness * np.asarray(stiffening, float)[:, None]
    return replace(ch, theta0=t0, stiffness=k)
