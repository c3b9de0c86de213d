"""The 13-state equations: Jacobians against finite differences, the quaternion invariant, validation."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.rod.discretisation import RodDiscretisation
from dnarod.geometry import quat_from_axis_angle, quat_mul, quat_normalize, quat_to_matrix
from dnarod.rod import BoundaryConditions, ClampedEnd, DistributedForce, RodModel, RodProblem, dna_model
from dnarod.rod.equations import jacobian_local, jacobian_local_complex_step, lab_rotation_matrix, rhs_local


def _random_state(rng, m):
    Y = rng.normal(size=(13, m))
    Y[3:7] = quat_normalize(Y[3:7].T).T
    return Y


def test_local_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    Y = _random_state(rng, 5)
    B = 1 + rng.random((3, 5))
    u0 = rng.normal(size=(3, 5))
    J = jacobian_local(Y, B, u0)
    eps = 1e-6
    for k in range(13):
        Yp, Ym = Y.copy(), Y.copy()
        Yp[k] += eps
        Ym[k] -= eps
        fd = (rhs_local(Yp, B, u0) - rhs_local(Ym, B, u0)) / (2 * eps)
        assert np.allclose(J[:, :, k].T, fd, atol=1e-7)
    # the analytic N and M columns agree with the all-columns complex step to rounding
    assert np.allclose(J, jacobian_local_complex_step(Y, B, u0), atol=1e-13)


def test_quaternion_norm_is_invariant_and_attracting():
    rng = np.random.default_rng(3)
    Y = _random_state(rng, 4)
    F = rhs_local(Y, np.ones((3, 4)), np.zeros((3, 4)))
    assert np.allclose(np.sum(Y[3:7] * F[3:7], axis=0), 0.0, atol=1e-14)  # d|q|^2/ds = 0 on |q| = 1
    Y[3:7] *= 1.1
    F = rhs_local(Y, np.ones((3, 4)), np.zeros((3, 4)))
    assert np.all(np.sum(Y[3:7] * F[3:7], axis=0) < 0)  # pulled back towards |q| = 1


def test_lab_rotation_map():
    q = quat_normalize(np.array([0.3, -0.4, 0.5, 0.7]))
    dth = np.array([1e-6, -2e-6, 3e-6])
    q2 = quat_mul(quat_from_axis_angle(dth, np.linalg.norm(dth)), q)
    P = lab_rotation_matrix(q[:, None])[0]
    assert np.allclose(P @ (q2 - q), dth, rtol=1e-5, atol=1e-12)
    assert np.allclose(quat_to_matrix(q2) @ quat_to_matrix(q).T - np.eye(3),
                       np.array([[0, -dth[2], dth[1]], [dth[2], 0, -dth[0]], [-dth[1], dth[0], 0]]), atol=1e-11)


def _collocation_fd_check(problem, Y, s):
    d = RodDiscretisation(problem, s)
    J = d.jacobian(Y).toarray()
    # the band LU used by Newton solves the same matrix
    if problem.model.external_force is None:
        b = np.arange(J.shape[0], dtype=float)
        assert np.allclose(J @ d.factorise(Y).solve(b), b, atol=1e-8 * np.abs(b).max())
    x = Y.T.ravel()
    R0 = d.residual(Y)
    fd = np.zeros_like(J)
    for k in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[k] += 1e-6
        xm[k] -= 1e-6
        fd[:, k] = (d.residual(xp.reshape(-1, 13).T) - d.residual(xm.reshape(-1, 13).T)) / 2e-6
    assert R0.shape == (13 * len(s),)
    return np.abs(J - fd).max()


def test_collocation_jacobian_clamped_and_free_end():
    rng = np.random.default_rng(5)
    m = dna_model(30.0, kappa1_0=lambda s: 0.05 * np.sin(s / 5), omega_0=0.3, anisotropy=2.0)
    bc = BoundaryConditions(ClampedEnd([0, 0, 0], [1, 0, 0, 0]), ClampedEnd([1, 2, 20], [0.5, 0.5, 0.5, 0.5]))
    s = np.linspace(0, 1, 7)
    Y = _random_state(rng, 7)
    assert _collocation_fd_check(RodProblem(m, bc), Y, s) < 1e-6
    bc_free = BoundaryConditions(bc.start, None)
    assert _collocation_fd_check(RodProblem(m, bc_free), Y, s) < 1e-6


def test_collocation_jacobian_with_nonlocal_load():
    """A nonlocal load (every node pulled towards the centroid) adds a dense block; FD must agree."""

    def force(s, r):
        return -0.01 * (r - r.mean(axis=0))

    def jac(s, r):
        M = len(s)
        J = -0.01 * (np.eye(M)[:, None, :, None] - 1.0 / M) * np.eye(3)[None, :, None, :]
        return J

    rng = np.random.default_rng(7)
    s = np.linspace(0, 1, 6)
    Y = _random_state(rng, 6)
    bc = BoundaryConditions(ClampedEnd([0, 0, 0], [1, 0, 0, 0]), ClampedEnd([0, 0, 20], [1, 0, 0, 0]))
    for load in (DistributedForce(force, jac), DistributedForce(force)):
        m = dna_model(30.0, external_force=load)
        assert _collocation_fd_check(RodProblem(m, bc), Y, s) < 1e-5


def test_model_validation_messages():
    with pytest.raises(ValueError, match="length_nm"):
        RodModel(length_nm=-1)
    with pytest.raises(ValueError, match="A1"):
        RodModel(length_nm=10, A1=0.0)
    with pytest.raises(ValueError, match="r_nm"):
        ClampedEnd([0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError, match="rigidities"):
        RodModel(length_nm=10, C=lambda s: -1 + 0 * s).rigidities(np.linspace(0, 10, 3))


# --- the compiled kernels (src/rod.rs) against the NumPy reference -------------------------------------
_core = pytest.importorskip("dnarod._core")
needs_rust = pytest.mark.skipif(not hasattr(_core, "rod_residual"), reason="extension built without src/rod.rs")


@needs_rust
def test_rust_rhs_and_jacobian_equal_numpy():
    rng = np.random.default_rng(11)
    Y = _random_state(rng, 9)
    Y[3:7, ::2] *= 1.2   # off the unit sphere: the normalisation and the stabilising term both enter
    B = 1 + rng.random((3, 9))
    u0 = rng.normal(size=(3, 9))
    assert np.abs(_core.rod_rhs(Y, B, u0) - rhs_local(Y, B, u0)).max() < 1e-13
    assert np.abs(_core.rod_jacobian(Y, B, u0) - jacobian_local(Y, B, u0)).max() < 1e-13
    # the NumPy Jacobian is itself checked against the all-columns complex step above
    assert np.abs(_core.rod_jacobian(Y, B, u0) - jacobian_local_complex_step(Y, B, u0)).max() < 1e-13


def _both_paths(monkeypatch, problem, Y, s):
    from dnarod.rod import kernels

    out = {}
    for flag in (False, True):
        monkeypatch.setattr(kernels, "RUST_KERNELS", flag)
        d = RodDiscretisation(problem, s)
        F, Ym, Fm, _ = d.stages(Y)
        R = d.residual(Y.copy())
        A, B, J, Jm = d.interval_blocks(Y, Ym)
        b = np.cos(np.arange(d.n))
        out[flag] = dict(F=F, Ym=Ym, Fm=Fm, R=R, A=A, B=B, J=J, Jm=Jm, x=d.factorise(Y).solve(b),
                         Jmat=d.jacobian(Y).toarray(), err=d.estimate_error(Y),
                         energy=np.concatenate(d.energy_densities(Y)),
                         Jloc=np.concatenate(d.local_jacobians(Y)))
    return out


@needs_rust
@pytest.mark.parametrize("end", ["clamped", "free", "load"])
def test_rust_residual_blocks_and_lu_equal_numpy(monkeypatch, end):
    rng = np.random.default_rng(13)
    load = None
    if end == "load":
        def force(s, r):
            return -0.01 * (r - r.mean(axis=0))

        load = DistributedForce(force)
    m = dna_model(30.0, kappa1_0=lambda s: 0.05 * np.sin(s / 5), omega_0=0.3, anisotropy=2.0, mean="arithmetic",
                  external_force=load)
    start = ClampedEnd([0, 0, 0], [1, 0, 0, 0])
    bc = BoundaryConditions(start, None if end == "free" else ClampedEnd([1, 2, 20], [0.5, 0.5, 0.5, 0.5]))
    s = np.sort(np.concatenate([[0.0, 1.0], rng.random(9)]))
    Y = _random_state(rng, len(s))
    out = _both_paths(monkeypatch, RodProblem(m, bc), Y, s)
    for key, ref in out[False].items():
        got = out[True][key]
        assert got.shape == ref.shape, key
        scale = max(1.0, float(np.abs(ref).max()))
        assert np.abs(got - ref).max() <= 1e-13 * scale, (key, np.abs(got - ref).max())


@needs_rust
def test_rust_kernels_name_the_bad_parameter():
    Y = _random_state(np.random.default_rng(1), 4)
    B, u0 = np.ones((3, 4)), np.zeros((3, 4))
    with pytest.raises(ValueError, match="y must have shape"):
        _core.rod_rhs(Y[:12], B, u0)
    with pytest.raises(ValueError, match="u0"):
        _core.rod_rhs(Y, B, u0[:, :3])
    with pytest.raises(ValueError, match="b .*> 0"):
        _core.rod_jacobian(Y, 0 * B, u0)
    h = np.full(3, 1 / 3)
    args = (Y, B, u0, B[:, :3], u0[:, :3])
    with pytest.raises(ValueError, match="h must hold 3"):
        _core.rod_stages(*args, h[:2])
    with pytest.raises(ValueError, match="h must hold"):
        _core.rod_stages(*args, -h)
    with pytest.raises(ValueError, match="r1 and vq1"):
        _core.rod_residual(*args, h, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    with pytest.raises(ValueError, match="g .*shape"):
        _core.rod_stages(*args, h, np.zeros((3, 3)))
    _, Ym, _ = _core.rod_stages(*args, h)
    with pytest.raises(ValueError, match="bb must have shape"):
        _core.rod_factor(Y, Ym, *args[1:], h, np.eye(7, 13), np.eye(5, 13))
    with pytest.raises(RuntimeError, match="singular"):
        _core.rod_factor(Y, Ym, *args[1:], h, np.zeros((7, 13)), np.eye(6, 13))
    lu = _core.rod_factor(Y, Ym, *args[1:], h, np.eye(7, 13), np.eye(6, 13, 7))[0]
    with pytest.raises(ValueError, match=r"b must have shape \(52,\)"):
        lu.solve(np.zeros(51))


def test_split_bending_rigidity_keeps_the_chosen_mean():
    from dnarod.rod.model import split_bending_rigidity

    A = 205.0
    for mu in (1.0, 2.0, 4.0, 0.5):
        A1, A2 = split_bending_rigidity(A, mu)
        assert np.isclose(A1 / A2, mu) and np.isclose(2 * A1 * A2 / (A1 + A2), A)
        B1, B2 = split_bending_rigidity(A, mu, "arithmetic")
        assert np.isclose(B1 / B2, mu) and np.isclose(0.5 * (B1 + B2), A)
    # the arithmetic split is the one dna_model and the continuation families used before the choice existed
    assert split_bending_rigidity(A, 4.0, "arithmetic") == (4.0 * (2 * A / 5.0), 2 * A / 5.0)
    with pytest.raises(ValueError):
        split_bending_rigidity(A, 2.0, "geometric")
    with pytest.raises(ValueError):
        split_bending_rigidity(A, -1.0)


def test_bending_mean_inverts_the_split():
    from dnarod.rod.model import bending_mean, split_bending_rigidity

    for mean in ("harmonic", "arithmetic"):
        A1, A2 = split_bending_rigidity(205.0, 3.0, mean)
        assert np.isclose(bending_mean(A1, A2, mean), 205.0, rtol=1e-14)
        assert bending_mean(205.0, 205.0, mean) == 205.0   # isotropic: exactly A
        assert np.allclose(bending_mean(np.array([A1, 205.0]), np.array([A2, 205.0]), mean), 205.0, rtol=1e-14)
