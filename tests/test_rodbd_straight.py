"""A straight rod clamped at both ends at the contour length (dnarod.rodbd): the taut state whose nodes have
no freedom. Its constraint Gram matrix is singular (uniform tension moves no node), which once stopped every
thermal run with "non-finite state at step 1"; the kernel now keeps the nodes exactly and lets the frames
spin (src/rodbd/integrator.rs, `taut`). References: the twist of N spins between two clamps is a chain of
springs in series with fixed total angle (N - 1 joints of stiffness C / ds, two half joints of 2 C / ds)."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.geometry import quat_exp, quat_mul
from dnarod.rodbd import Clamp, RodModel
from dnarod.rodbd.dynamics import simulate
from dnarod.stats import batch_mean
from dnarod.units import intrinsic_twist_rad_per_nm

N, DS = 10, 0.68  # 2-bp segments


def _straight(extra_twist_rad: float = 0.0) -> tuple[RodModel, np.ndarray, np.ndarray, float]:
    """B-DNA rod (intrinsic twist w0) along z, clamped at both ends; the end clamp turned by w0 L + extra."""
    w0 = intrinsic_twist_rad_per_nm()
    L = N * DS
    x = np.zeros((N + 1, 3))
    x[:, 2] = DS * np.arange(N + 1)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q = np.stack([quat_exp(np.array([0.0, 0.0, w0 * DS * (j + 0.5)])) for j in range(N)])
    qe = quat_exp(np.array([0.0, 0.0, w0 * L + extra_twist_rad]))
    model = RodModel(n_segments=N, ds_nm=DS, clamp_start=Clamp(tuple(x[0]), tuple(q0)),
                     clamp_end=Clamp(tuple(x[-1]), tuple(qe)))
    return model, x, q, L


def test_taut_straight_rod_relaxes_to_uniform_twist_with_exact_loads():
    """Noise off, extra twist phi put into the last half joint: the nodes never move, the twist relaxes to
    phi / L at every joint, energy C phi^2 / (2 L), clamp torques +-C phi / L along z, clamp forces zero."""
    phi = 0.5
    model, x, q, L = _straight(phi)
    lim = model.stability_limit_ns()
    r = simulate(model, 20_000 * 0.5 * lim, dt_ns=0.5 * lim, record_every=1000, start=(x, q), noise=False)
    assert np.array_equal(r.last_positions[0], x)
    C = model.C_pN_nm2
    assert r.energy_pN_nm[0, -1] == pytest.approx(C * phi**2 / (2 * L), rel=1e-6)
    k = r.strains()[0, -1]
    assert np.abs(k[:, :2]).max() < 1e-12 and np.allclose(k[:, 2], phi / L, rtol=1e-6)
    assert np.abs(r.hand_force_pN[0, -1]).max() < 1e-9
    tau = r.hand_torque_pN_nm[0, -1]
    assert np.allclose(tau[0], [0, 0, C * phi / L], rtol=1e-6, atol=1e-6)
    assert np.allclose(tau[1], [0, 0, -C * phi / L], rtol=1e-6, atol=1e-6)


def test_taut_straight_rod_thermal_twist_obeys_equipartition():
    """298 K, no extra twist: the run stays finite with the nodes fixed exactly and no bend; the mean elastic
    energy is N kT / 2 (N spins, harmonic), and the interior joints' mean square twist strain is
    kT / (C ds) (1 - 1/N) (springs in series at fixed total), each within 4 sigma of the scatter of
    8 trajectory means (twist energy correlation time ~400 steps, each trajectory ~100 of them)."""
    model, x, q, _ = _straight()
    lim = model.stability_limit_ns()
    r = simulate(model, 40_000 * 0.5 * lim, dt_ns=0.5 * lim, record_every=20, start=(x, q), trajectories=8, seed=11)
    assert np.all(np.isfinite(r.frames)) and np.all(r.positions == x)
    keep = slice(100, None)  # 2000 steps (~5 slow-mode times) of burn-in from the exact minimum
    k = r.strains()[:, keep]
    assert np.abs(k[..., :2]).max() < 1e-12
    e = batch_mean((r.energy_pN_nm[:, keep] / model.kT).mean(axis=1))
    assert abs(e.value - N / 2) < 4 * e.stderr, (e, N / 2)
    w2 = batch_mean((k[..., 2] ** 2).mean(axis=(1, 2)))
    expected = model.kT / (model.C_pN_nm2 * DS) * (1 - 1 / N)
    assert abs(w2.value - expected) < 4 * w2.stderr, (w2, expected)
    assert np.abs(r.hand_force_pN).max() < 1e-9


def _zigzag(slack: float) -> tuple[RodModel, np.ndarray, np.ndarray]:
    """The 2-bp rod clamped at both ends as a planar zigzag whose bonds make angles +-arccos(1 - slack) with z:
    the clamps are the relative `slack` short of the contour length."""
    from dnarod.rodbd.loops import transport_frames

    a = np.arccos(1.0 - slack)
    x = np.zeros((N + 1, 3))
    for k in range(N):
        x[k + 1] = x[k] + DS * np.array([(-1) ** k * np.sin(a), 0.0, np.cos(a)])
    q = transport_frames(x, np.tile([1.0, 0.0, 0.0, 0.0], (N, 1)))
    model = RodModel(n_segments=N, ds_nm=DS, kappa0_per_nm=(0.0, 0.0, 0.0), clamp_start=Clamp(tuple(x[0]), tuple(q[0])),
                     clamp_end=Clamp(tuple(x[-1]), tuple(q[-1])))
    return model, x, q


def test_nearly_taut_thermal_rod_is_refused_with_the_slack_and_the_valid_range():
    """Slack 1e-11..1e-6 (the nodes' room ~ds sqrt(slack) below one step's Brownian displacement): a thermal run
    used to stop at step 1 with a projection failure; it is refused up front, the message naming the slack and
    the valid range (taut, or slack >= 2 kT dt / (xi ds^2)). Noise off such rods run, and just above the bound
    (3 x; runs measured to work from ~0.3 x) the thermal run keeps its bonds."""
    from dnarod.rodbd.dynamics import slack_bounds

    for slack in (1e-11, 1e-8, 1e-6):
        model, x, q = _zigzag(slack)
        dt = 0.2 * model.stability_limit_ns()
        s, least = slack_bounds(model, dt)
        assert s == pytest.approx(slack, rel=1e-3, abs=1e-14) and least > 1e-4
        with pytest.raises(ValueError, match=r"short of the taut rod.*slack <= 1e-12.*slack >= "):
            simulate(model, 100 * dt, dt_ns=dt, record_every=50, start=(x, q), seed=1)
        r = simulate(model, 100 * dt, dt_ns=dt, record_every=50, start=(x, q), noise=False)
        assert np.isfinite(r.energy_pN_nm).all()
    model, _, _ = _zigzag(1e-3)
    dt = 0.2 * model.stability_limit_ns()
    least = slack_bounds(model, dt)[1]
    model, x, q = _zigzag(3 * least)
    r = simulate(model, 1000 * dt, dt_ns=dt, record_every=100, start=(x, q), trajectories=2, seed=1)
    bonds = np.linalg.norm(np.diff(r.positions, axis=2), axis=-1)
    assert np.abs(bonds - DS).max() < 1e-9 and np.array_equal(r.positions[:, :, -1], np.broadcast_to(x[-1], (2, 10, 3)))
