"""Exact equilibrium sampling of a rod clamped at both ends: the Boltzmann distribution that the Brownian rod
samples, drawn by Metropolis Monte Carlo instead of dynamics (an independent reference for the thermal loop's
mean energy and its mean loads on the two clamps; issue 12).

Measure. The Brownian rod's stationary distribution on the frames ``Q_j`` of a loop clamped at both ends is
``exp(-E/kT) prod_j dHaar(Q_j) delta^3(ds sum_j d3_j - (r_N - r_0))``: uniform bond directions conditioned on
the end position (the Fixman-corrected constraints), uniform spins, the clamp frames fixed (docs/rod_bd.md).

Chart (:class:`LoopChart`). Body rotations ``theta_j`` of the frames of a reference state (the 0-K loop):
``Q_j = Q_j^ref exp(theta_j)``. The end constraint ``g(theta) = ds sum_j d3_j - (r_N - r_0) = 0`` is solved for
three coordinates: ``theta = V q + W c`` with ``W = G^T`` (G the constraint gradient at the reference), V an
orthonormal basis of its null space, c by Newton. Integrating the delta function over c gives the density of the
3 N - 3 free coordinates q,

    p(q) ~ exp(-U(q)),   U = E / kT - sum_j ln J(|theta_j|) + ln |det(dg/dc)|,

with ``J(t) = 2 (1 - cos t) / t^2`` the Haar density of SO(3) in rotation-vector coordinates. No
approximation: the Gaussian below only proposes moves.

Sampler. Preconditioned Crank-Nicolson (pCN) moves ``y' = rho y + sqrt(1 - rho^2) z`` in the whitened
coordinates of the Hessian H of U at the reference (``q = L^-T y``, ``H = L L^T``), reversible for that
Gaussian, accepted with ``min(1, exp(-(R(y') - R(y))))``, ``R = U - |y|^2 / 2`` the anharmonic remainder; many
independent chains at once (NumPy over chains). At mu = A1/A2 = 4 the remainder has an sd of ~2 kT on the 1-bp
lac loop (docs/design/rod_bd_normal_modes.md), so the acceptance is ~20-40 %; the error bars are batch means
over the independent chains, which see any sticking.

Loads (the thermodynamic ones: what the clamps must supply to hold the loop, averaged over the ensemble). The
force the loop exerts on the end clamp is ``-dA/dR`` with ``A(R) = -kT ln Z(R)`` the free energy at end-to-end
vector R, i.e. ``-kT < dU/dR >`` at fixed q (central differences of the re-solved chart); on the start clamp
its negative (translation invariance). The torque on a clamp is ``- < dE/d eps >`` for a lab rotation
``exp(eps)`` of that clamp's frame about its node (only its half joint changes).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dnarod import _validate as v
from dnarod.geometry import quat_exp, quat_mul, quat_to_matrix
from dnarod.rodbd.model import RodModel, energy
from dnarod.stats import Estimate, batch_mean

__all__ = ["LoopChart", "loop_chart", "sample_clamped_loop", "configurational_loads", "NEWTON_TOL_NM", "FD_STEP_NM", "FD_STEP_RAD"]

NEWTON_TOL_NM = 1e-11
"""End-constraint residual (nm) at which the chart's Newton solve for c stops."""

FD_STEP_NM = 1e-4
"""Central-difference step of the end position for the mean force (nm; error ~ step^2 U''' ~ 1e-8 pN)."""

FD_STEP_RAD = 1e-5
"""Central-difference step of the clamp-frame rotation for the mean torque (rad)."""

HESSIAN_STEP = 1e-4
"""Central-difference step of the body rotations for the Hessian of U (rad); the Hessian only shapes the
proposal, so its error costs acceptance, never correctness."""

_E3HAT = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def _hat(w: np.ndarray) -> np.ndarray:
    z = np.zeros(w.shape[:-1])
    a, b, c = w[..., 0], w[..., 1], w[..., 2]
    return np.stack([np.stack([z, -c, b], -1), np.stack([c, z, -a], -1), np.stack([-b, a, z], -1)], -2)


def _right_jacobian(th: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3) (``exp(th + d) = exp(th) exp(Jr d)`` to first order), (..., 3, 3)."""
    t = np.linalg.norm(th, axis=-1)[..., None, None]
    small = t < 1e-5
    ts = np.where(small, 1.0, t)
    a = np.where(small, 0.5 - t**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - t**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    h = _hat(th)
    return np.eye(3) - a * h + b * (h @ h)


def _log_haar(th: np.ndarray) -> np.ndarray:
    """sum_j ln J(|theta_j|) over the last-but-one axis."""
    t = np.linalg.norm(th, axis=-1)
    small = t < 1e-3
    ts = np.where(small, 1.0, t)
    return np.where(small, -t**2 / 12.0 - t**4 / 1440.0, np.log(2.0 * (1.0 - np.cos(ts)) / ts**2)).sum(-1)


@dataclass(frozen=True)
class LoopChart:
    """The chart of a doubly clamped rod about a reference state (module docstring).

    Attributes
    ----------
    model : RodModel
    x_ref : ndarray (N + 1, 3)
        Reference nodes (nm), ends at the clamps.
    q_ref : ndarray (N, 4)
        Reference frames.
    V : ndarray (3 N, 3 N - 3)
        Orthonormal basis of the free directions (null space of G).
    W : ndarray (3 N, 3)
        The constrained directions, G^T (nm).
    """

    model: RodModel
    x_ref: np.ndarray
    q_ref: np.ndarray
    V: np.ndarray
    W: np.ndarray

    @property
    def dim(self) -> int:
        """Number of free coordinates, 3 N - 3."""
        return self.V.shape[1]

    def frames(self, qv: np.ndarray, shift_nm: np.ndarray | None = None, max_iter: int = 30
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Frames of chart coordinates qv (..., 3 N - 3) with the end moved by shift_nm (..., 3) from the
        reference. Returns (theta (..., N, 3), frames (..., N, 4), ln |det dg/dc| (...), converged (...))."""
        n = self.model.n_segments
        ds = self.model.ds_nm
        target = self.x_ref[-1] - self.x_ref[0] + (0.0 if shift_nm is None else shift_nm)
        th0 = (qv @ self.V.T).reshape(qv.shape[:-1] + (n, 3))
        Wb = self.W.reshape(n, 3, 3)
        c = np.zeros(qv.shape[:-1] + (3,))
        ok = np.zeros(qv.shape[:-1], dtype=bool)
        for _ in range(max_iter):
            th = th0 + np.einsum("...k,jak->...ja", c, Wb)
            Q = quat_mul(self.q_ref, quat_exp(th))
            R = quat_to_matrix(Q)
            g = ds * R[..., :, 2].sum(-2) - target
            # d(ds d3_j)/d theta_j = -ds R_j hat(e3) Jr(theta_j)
            gw = -ds * np.einsum("...jac,jcb->...ab", (R @ _E3HAT) @ _right_jacobian(th), Wb)
            res = np.abs(g).max(-1)
            ok = res < NEWTON_TOL_NM
            if ok.all():
                break
            c = c - np.linalg.solve(gw, g[..., None])[..., 0]
        _, logdet = np.linalg.slogdet(gw)
        ok &= np.linalg.norm(th, axis=-1).max(-1) < np.pi
        return th, Q, logdet, ok

    def potential(self, qv: np.ndarray, shift_nm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(U (kT), elastic energy (kT), frames, converged) at chart coordinates qv (module docstring)."""
        th, Q, logdet, ok = self.frames(qv, shift_nm)
        e = energy(self.model, Q) / self.model.kT
        return e - _log_haar(th) + logdet, e, Q, ok


def loop_chart(model: RodModel, x_ref: np.ndarray, q_ref: np.ndarray) -> LoopChart:
    """The chart of ``model`` (clamped at both ends, no electrostatics) about the state (x_ref, q_ref)."""
    if model.clamp_start is None or model.clamp_end is None or model.ring:
        raise ValueError("loop_chart needs a rod clamped at both ends (clamp_start and clamp_end set)")
    if model.electrostatics is not None:
        raise ValueError("loop_chart samples the elastic loop only (model.electrostatics must be None)")
    x_ref, q_ref = np.asarray(x_ref, dtype=float), np.asarray(q_ref, dtype=float)
    n, ds = model.n_segments, model.ds_nm
    if x_ref.shape != (n + 1, 3) or q_ref.shape != (n, 4):
        raise ValueError(f"reference state must have shapes ({n + 1}, 3) and ({n}, 4), got {x_ref.shape}, {q_ref.shape}")
    R = quat_to_matrix(q_ref)
    if np.abs(np.diff(x_ref, axis=0) - ds * R[:, :, 2]).max() > 1e-8 * ds:
        raise ValueError("reference state: bonds must equal ds_nm * d3 of their frames")
    G = np.zeros((3, n, 3))
    G[:, :, 0] = -ds * R[:, :, 1].T  # a body rotation about d1 turns d3 towards -d2
    G[:, :, 1] = ds * R[:, :, 0].T
    G = G.reshape(3, 3 * n)
    _, _, vt = np.linalg.svd(G)
    return LoopChart(model, x_ref, q_ref, np.ascontiguousarray(vt[3:].T), np.ascontiguousarray(G.T))


def _theta_potential(chart: LoopChart, th: np.ndarray) -> np.ndarray:
    """E / kT - sum ln J at body rotations th (..., N, 3), the end constraint not imposed."""
    Q = quat_mul(chart.q_ref, quat_exp(th))
    return energy(chart.model, Q) / chart.model.kT - _log_haar(th)


def _end_position(chart: LoopChart, th: np.ndarray) -> np.ndarray:
    """ds sum_j d3_j (..., 3) at body rotations th (..., N, 3)."""
    return chart.model.ds_nm * quat_to_matrix(quat_mul(chart.q_ref, quat_exp(th)))[..., :, 2].sum(-2)


def _local_pairs(n: int, reach: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i <= j) of the 3 n coordinates whose segments are at most ``reach`` apart."""
    i, j = np.triu_indices(3 * n)
    keep = (j // 3 - i // 3) <= reach
    return i[keep], j[keep]


def _fd_hessian(f: Callable[[np.ndarray], np.ndarray], n: int, reach: int, h: float) -> np.ndarray:
    """Central-difference Hessian (3 n, 3 n, ...) of f(theta (..., n, 3)) over the pairs within ``reach``
    segments (the other entries are zero for the functions here), one vectorised batch."""
    i, j = _local_pairs(n, reach)
    e = np.eye(3 * n) * h
    d = np.stack([e[i] + e[j], e[i] - e[j], -e[i] + e[j], -e[i] - e[j]]).reshape(4, len(i), n, 3)
    v = f(d)
    vals = (v[0] - v[1] - v[2] + v[3]) / (4 * h * h)
    H = np.zeros((3 * n, 3 * n) + vals.shape[1:])
    H[i, j] = vals
    H[j, i] = vals
    return H


def _hessian(chart: LoopChart) -> np.ndarray:
    """Hessian of U at q = 0 (kT per rad^2): the reduced Hessian V^T (Hess U_theta - lambda . Hess g) V of the
    Lagrangian in the null space of the end constraint, with U_theta = E / kT - sum ln J and lambda the constraint's
    multipliers at the reference (a second-order expansion of U(q) through c(q); the ln |det dg/dc| term is left
    out: it is O(1) against the elastic O(A / (kT ds)) and the Hessian only shapes the proposal). E is a sum of
    joint terms and g a sum over segments, so both Hessians are block tridiagonal / diagonal in theta: one
    batch of O(N) energies instead of O(N^2)."""
    n, h = chart.model.n_segments, HESSIAN_STEP
    e = np.eye(3 * n).reshape(3 * n, n, 3) * h
    grad = (_theta_potential(chart, e) - _theta_potential(chart, -e)) / (2 * h)
    G = chart.W.T
    lam = np.linalg.solve(G @ G.T, G @ grad)
    hu = _fd_hessian(lambda d: _theta_potential(chart, d), n, 1, h)
    hg = _fd_hessian(lambda d: _end_position(chart, d), n, 0, h)
    hl = hu - hg @ lam
    return chart.V.T @ hl @ chart.V


def _clamp_torques(model: RodModel, Q: np.ndarray) -> np.ndarray:
    """Torques (..., 2, 3) the rod exerts on its [start, end] clamp frames (pN nm): minus the central difference of
    the elastic energy under a lab rotation of each clamp frame about its node."""
    from dataclasses import replace

    from dnarod.rodbd.model import Clamp

    out = np.zeros(Q.shape[:-2] + (2, 3))
    h = FD_STEP_RAD
    for end, name in enumerate(("clamp_start", "clamp_end")):
        c = getattr(model, name)
        for k in range(3):
            e = []
            for sgn in (1.0, -1.0):
                rot = quat_exp(sgn * h * np.eye(3)[k])
                moved = replace(model, **{name: Clamp(c.r_nm, tuple(quat_mul(rot, np.asarray(c.q))))})
                e.append(energy(moved, Q))
            out[..., end, k] = -(e[0] - e[1]) / (2 * h)
    return out


def _loads(chart: LoopChart, qv: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Instantaneous thermodynamic loads (forces (m, 2, 3) pN, torques (m, 2, 3) pN nm) on [start, end] clamps of
    the states with chart coordinates qv (m, 3 N - 3) and frames Q (m, N, 4): -kT dU/dR at fixed q (central
    differences, the chart re-solved) and its negative, and :func:`_clamp_torques`."""
    m = len(qv)
    shifts = np.concatenate([np.eye(3), -np.eye(3)]) * FD_STEP_NM
    us = chart.potential(np.repeat(qv[:, None, :], 6, axis=1), np.broadcast_to(shifts, (m, 6, 3)))[0]
    f_end = -chart.model.kT * (us[:, :3] - us[:, 3:]) / (2 * FD_STEP_NM)
    return np.stack([-f_end, f_end], axis=1), _clamp_torques(chart.model, Q)


def configurational_loads(model: RodModel, minimum: tuple[np.ndarray, np.ndarray], frames: np.ndarray,
                          batch: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The thermodynamic hand loads as functions of the configuration, for states of any sampler of the loop's
    Boltzmann distribution (e.g. the records of a Brownian run): their mean is the mean load whatever the time step.

    The dynamics' own load (the elastic force on the clamped node plus its bond's tension, averaged over the steps)
    carries the step's error at large steps; these do not: each state is mapped into the chart about ``minimum``
    (``theta_j = log(Q_j^ref* Q_j)``, ``q = V^T theta``) and the loads of :func:`sample_clamped_loop` are taken there.

    Parameters
    ----------
    model : RodModel
        Clamped at both ends, no electrostatics.
    minimum : (positions (N + 1, 3), frames (N, 4))
        The chart's reference (the 0-K loop).
    frames : ndarray (..., N, 4)
        The states' frames (their nodes follow from them and the start clamp).

    Returns
    -------
    (forces (..., 2, 3) pN, torques (..., 2, 3) pN nm)
        What the rod exerts on its [start, end] clamps (lab), as ``BdResult.hand_force_pN`` / ``hand_torque_pN_nm``.
    """
    from dnarod.geometry import quat_conj, quat_log

    chart = loop_chart(model, *minimum)
    q = np.asarray(frames, dtype=float)
    if q.shape[-2:] != chart.q_ref.shape:
        raise ValueError(f"frames must have shape (..., {model.n_segments}, 4), got {q.shape}")
    lead = q.shape[:-2]
    flat = q.reshape(-1, *chart.q_ref.shape)
    th = quat_log(quat_mul(quat_conj(chart.q_ref), flat)).reshape(len(flat), -1)
    qv = th @ chart.V
    f, t = np.empty((len(flat), 2, 3)), np.empty((len(flat), 2, 3))
    for s in range(0, len(flat), batch):
        part = slice(s, s + batch)
        # every state must be the chart's own point for its q (the end constraint's root found from c = 0)
        _, back, _, ok = chart.frames(qv[part])
        dev = np.abs(np.abs(np.sum(back * flat[part], -1)) - 1.0).max()
        if not ok.all() or dev > 1e-9:
            raise ValueError(f"a state lies outside the chart about the given minimum (frame mismatch {dev:.2g}): "
                             "pass the 0-K state of the same loop")
        f[part], t[part] = _loads(chart, qv[part], flat[part])
    return f.reshape(*lead, 2, 3), t.reshape(*lead, 2, 3)


def sample_clamped_loop(model: RodModel, minimum: tuple[np.ndarray, np.ndarray], *, iterations: int = 2000,
                        chains: int = 32, burn_in: int = 200, rho: float = 0.0, measure_every: int = 10, seed: int = 0,
                        progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Metropolis sampling of the Boltzmann distribution of a rod clamped at both ends (module docstring).

    Parameters
    ----------
    model : RodModel
        Clamped at both ends, no electrostatics.
    minimum : (positions (N + 1, 3), frames (N, 4))
        The 0-K state (e.g. the noise-off relaxation): the chart's reference, the proposal's centre and the
        energy reference ``E_min``.
    iterations, burn_in : int
        pCN moves per chain, and the first ones dropped.
    chains : int
        Independent chains (each from its own draw of the Gaussian); error bars are batch means over them (>= 4).
    rho : float
        pCN correlation in [0, 1): 0 is an independence sampler (each proposal a fresh Gaussian draw).
    measure_every : int
        Moves between evaluations of the loads (each costs 6 chart solves and 12 energies per chain).
    seed : int
        Random seed (``numpy.random.default_rng``).
    progress : callable, optional
        ``progress(done, total)`` after each block of moves.

    Returns
    -------
    dict
        ``energy_above_minimum_kT`` / ``_stderr_kT`` (elastic, over E_min of ``minimum``), ``energy_min_kT``,
        ``hand_force_mean_pN`` / ``hand_force_stderr_pN`` [start, end] (3-vectors, lab), ``hand_torque_mean_pN_nm``
        / ``hand_torque_stderr_pN_nm``, ``acceptance``, ``chart_failures`` (proposals outside the chart's domain,
        rejected), ``degrees_of_freedom`` (3 N - 3), ``samples`` (moves kept per chain), ``chains``, ``rho``.
    """
    it = v.integer("iterations", iterations, minimum=1)
    b = v.integer("burn_in", burn_in, minimum=0)
    if b >= it:
        raise ValueError(f"burn_in = {b} must be below iterations = {it}")
    m = v.integer("chains", chains, minimum=4)
    me = v.integer("measure_every", measure_every, minimum=1)
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"rho = {rho!r} must lie in [0, 1)")
    chart = loop_chart(model, *minimum)
    kT = model.kT
    e_min = float(energy(model, chart.q_ref) / kT)
    H = _hessian(chart)
    try:
        L = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        raise ValueError("the reference state is not a minimum of the loop (its Hessian is not positive definite): "
                         "pass the noise-off relaxation's end state") from None
    to_q = lambda y: np.linalg.solve(L.T, y.T).T  # noqa: E731  (q = L^-T y)
    rng = np.random.default_rng(seed)
    n = chart.dim
    y = rng.normal(size=(m, n))
    u, e, Q, ok = chart.potential(to_q(y))
    r = np.where(ok, u - 0.5 * (y * y).sum(-1), np.inf)
    acc = fails = tried = 0
    es, forces, torques = [], [], []
    for k in range(it):
        y2 = rho * y + np.sqrt(1.0 - rho * rho) * rng.normal(size=(m, n))
        u2, e2, Q2, ok2 = chart.potential(to_q(y2))
        r2 = np.where(ok2, u2 - 0.5 * (y2 * y2).sum(-1), np.inf)
        take = np.log(rng.random(m)) < -(r2 - r)
        y[take], r[take], e[take], Q[take] = y2[take], r2[take], e2[take], Q2[take]
        if k >= b:
            acc += int(take.sum())
            fails += int((~ok2).sum())
            tried += m
            es.append(e.copy())
            if (k - b) % me == 0:
                f, t = _loads(chart, to_q(y), Q)
                forces.append(f)
                torques.append(t)
        if progress is not None and (k + 1) % 100 == 0:
            progress(k + 1, it)
    if not np.isfinite(r).all():
        raise RuntimeError("a chain never left the chart's domain: the reference state is not the loop's minimum")
    es = np.array(es) - e_min  # (samples, chains)
    ee = batch_mean(es.mean(axis=0))
    fa, ta = np.array(forces).mean(axis=0), np.array(torques).mean(axis=0)  # (chains, 2, 3)

    def est(a: np.ndarray) -> tuple[list, list]:
        flat = a.reshape(m, -1)
        ests = [batch_mean(flat[:, j]) for j in range(flat.shape[1])]
        return (np.array([x.value for x in ests]).reshape(a.shape[1:]).tolist(),
                np.array([x.stderr for x in ests]).reshape(a.shape[1:]).tolist())

    f_mean, f_se = est(fa)
    t_mean, t_se = est(ta)
    return {"energy_above_minimum_kT": ee.value, "energy_above_minimum_stderr_kT": ee.stderr, "energy_min_kT": e_min,
            "degrees_of_freedom": n, "hand_force_mean_pN": f_mean, "hand_force_stderr_pN": f_se,
            "hand_torque_mean_pN_nm": t_mean, "hand_torque_stderr_pN_nm": t_se, "acceptance": acc / max(tried, 1),
            "chart_failures": fails, "samples": it - b, "chains": m, "rho": float(rho)}


def energy_estimate(result: dict[str, Any]) -> Estimate:
    """The mean elastic energy above the minimum of a :func:`sample_clamped_loop` result as an Estimate (kT)."""
    return Estimate(result["energy_above_minimum_kT"], result["energy_above_minimum_stderr_kT"])
