"""Quaternions, slerp, twist, writhe and link against exact values."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod import geometry as G


def test_quaternion_matrix_roundtrip_and_product():
    rng = np.random.default_rng(1)
    q = G.quat_normalize(rng.normal(size=(20, 4)))
    p = G.quat_normalize(rng.normal(size=(20, 4)))
    R = G.quat_to_matrix(q)
    assert np.allclose(np.einsum("nij,nkj->nik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    back = G.quat_from_matrix(R)
    assert np.allclose(np.abs(np.sum(back * q, axis=1)), 1.0)
    # the product composes rotations
    assert np.allclose(G.quat_to_matrix(G.quat_mul(p, q)), G.quat_to_matrix(p) @ R, atol=1e-12)


def test_axis_angle_exp_log_slerp():
    q = G.quat_from_axis_angle([0, 0, 1], np.pi / 2)
    assert np.allclose(G.quat_rotate(q, [1, 0, 0]), [0, 1, 0])
    v = np.array([0.3, -0.2, 0.5])
    assert np.allclose(G.quat_log(G.quat_exp(v)), v)
    q0 = G.quat_from_axis_angle([1, 1, 0], 0.2)
    q1 = G.quat_from_axis_angle([1, 1, 0], 1.4)
    mid = G.slerp(q0, q1, 0.5)
    assert np.isclose(G.quat_distance(mid, G.quat_from_axis_angle([1, 1, 0], 0.8)), 0.0, atol=1e-7)
    # slerp is sign-invariant (q and -q are the same frame)
    assert np.isclose(G.quat_distance(G.slerp(q0, -q1, 0.5), mid), 0.0, atol=1e-7)


def test_twist_of_uniform_rate():
    s = np.linspace(0, 10, 101)
    assert np.isclose(G.twist_turns(s, np.full_like(s, 2 * np.pi * 0.3)), 3.0)
    with pytest.raises(ValueError):
        G.twist_turns(s, s[:-1])


def test_writhe_planar_and_symmetric_curves_vanish():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    assert abs(G.writhe_turns(circle, closed=True)) < 1e-12
    # an open straight segment closed by its chord is degenerate but must give 0
    line = np.stack([t, 0 * t, 0 * t], axis=1)
    assert abs(G.writhe_turns(line)) < 1e-12


def _gauss_writhe_quadrature(r):
    """Independent check: midpoint-rule Gauss double integral on a fine closed curve."""
    d = np.roll(r, -1, axis=0) - r
    m = r + 0.5 * d
    diff = m[:, None, :] - m[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    np.fill_diagonal(dist, np.inf)
    cr = np.cross(d[:, None, :], d[None, :, :])
    return float(np.sum(np.einsum("ijk,ijk->ij", cr, diff) / dist**3) / (4 * np.pi))


def test_writhe_of_torus_knot_against_quadrature():
    t = np.linspace(0, 2 * np.pi, 600, endpoint=False)
    p, q = 2, 3
    r = np.stack([(2 + np.cos(q * t)) * np.cos(p * t), (2 + np.cos(q * t)) * np.sin(p * t), np.sin(q * t)], axis=1)
    wr = G.writhe_turns(r, closed=True)
    assert abs(wr - _gauss_writhe_quadrature(r)) < 2e-3
    assert abs(wr) > 1.0


def test_hopf_link_and_calugareanu_white():
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    a = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    b = np.stack([1 + np.cos(t), 0 * t, np.sin(t)], axis=1)
    assert np.isclose(abs(G.linking_number(a, b)), 1.0, atol=1e-9)
    # a non-planar closed curve with a ribbon: Lk(r, r + eps d1) = Tw + Wr
    n = 800
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = np.stack([np.cos(t) * (1 + 0.3 * np.cos(3 * t)), np.sin(t) * (1 + 0.3 * np.cos(3 * t)), 0.4 * np.sin(3 * t)], axis=1)
    tan = np.roll(r, -1, 0) - np.roll(r, 1, 0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    ref = np.cross(tan, [0.0, 0.0, 1.0])
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    k = 3  # extra whole turns of the ribbon about the tangent
    d1 = np.cos(k * t)[:, None] * ref + np.sin(k * t)[:, None] * np.cross(tan, ref)
    lk = G.linking_number(r, r + 1e-3 * d1)
    # twist of the ribbon from the frames: rotation of d1 about the tangent between neighbours
    d1n = np.roll(d1, -1, 0)
    tn = np.roll(tan, -1, 0)
    # parallel-transport d1 to the next tangent, then measure the angle to the next d1
    ax = np.cross(tan, tn)
    sa = np.linalg.norm(ax, axis=1)
    ca = np.sum(tan * tn, axis=1)
    axu = ax / np.maximum(sa, 1e-300)[:, None]
    pt = (d1 * ca[:, None] + np.cross(axu, d1) * sa[:, None] + axu * np.sum(axu * d1, 1)[:, None] * (1 - ca)[:, None])
    ang = np.arctan2(np.sum(np.cross(pt, d1n) * tn, axis=1), np.sum(pt * d1n, axis=1))
    tw = ang.sum() / (2 * np.pi)
    wr = G.writhe_turns(r, closed=True)
    assert np.isclose(round(lk), lk, atol=1e-6)
    assert abs(lk - (tw + wr)) < 2e-3


def test_superpose_recovers_a_rigid_motion_and_never_reflects():
    """Kabsch: a point set moved by a known proper rotation and translation is mapped back exactly; a mirrored
    set gets the best proper rotation (det +1), not the reflection."""
    from dnarod.geometry import quat_from_axis_angle, quat_to_matrix, superpose

    rng = np.random.default_rng(7)
    a = rng.normal(size=(12, 3))
    R0 = quat_to_matrix(quat_from_axis_angle([1.0, 2.0, -0.5] / np.linalg.norm([1.0, 2.0, -0.5]), 2.1))
    t0 = np.array([3.0, -1.0, 0.5])
    R, t = superpose(a, a @ R0.T + t0)
    assert np.allclose(R, R0, atol=1e-12) and np.allclose(t, t0, atol=1e-12)
    R, _ = superpose(a, a * [1.0, 1.0, -1.0])
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
