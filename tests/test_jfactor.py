"""The J-factor core: step kinematics, exact free sampling, window normalisations, closure derivatives."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dnarod.jfactor.chain import (TwistedChain, dna_chain, log_haar_derivatives, sample_end_frames,
                                  sample_steps, step_body_derivatives, step_haar_density, step_matrix,
                                  step_quaternion)
from dnarod.jfactor.harmonic import (closed_minimum, closure_jacobian, closure_residual, constraint_hessian,
                                     harmonic_j, kinematics, ring_guess)
from dnarod.jfactor.mc import split_window_counts, window_counts, window_volume, orientation_factor
from dnarod.jfactor.rotations import hat, quat_to_matrix

RNG = np.random.default_rng(12345)


def test_step_rotation_forms_agree_and_derivatives_are_right():
    th = RNG.normal(size=(7, 3)) * 0.4
    assert np.allclose(quat_to_matrix(step_quaternion(th)), step_matrix(th), atol=1e-14)
    S = step_matrix(th)
    assert np.allclose(S @ np.swapaxes(S, 1, 2), np.eye(3), atol=1e-13)
    # the bend turns the tangent by exactly |b| whatever the twist (mid-step splitting)
    assert np.allclose(S[:, 2, 2], np.cos(np.hypot(th[:, 0], th[:, 1])), atol=1e-13)
    om = step_body_derivatives(th)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        dS = (step_matrix(th + e) - step_matrix(th - e)) / (2 * h)
        assert np.allclose(dS, S @ hat(om[:, k]), atol=1e-8)
        g, H = log_haar_derivatives(th)
        f = lambda t: np.log(step_haar_density(t))  # noqa: E731
        assert np.allclose((f(th + e) - f(th - e)) / (2 * h), g[:, k], atol=1e-7)
        gp, _ = log_haar_derivatives(th + e)
        gm, _ = log_haar_derivatives(th - e)
        assert np.allclose((gp - gm) / (2 * h), H[:, :, k], atol=1e-6)


def test_haar_density_of_the_strain_coordinates_integrates_to_8pi2():
    """Volume of SO(3) in the chart |b| < pi, |twist| < pi: 2 pi int_0^pi sin(x) dx * 2 pi = 8 pi^2."""
    x = np.linspace(0, np.pi, 20001)
    dens = step_haar_density(np.stack([x, 0 * x, 0 * x], axis=1))
    assert np.trapezoid(dens * 2 * np.pi * x, x) * 2 * np.pi == pytest.approx(8 * np.pi**2, rel=1e-8)
    # uniform rotations, mapped back to the chart, have the density sin|b|/|b| / (8 pi^2): P(|b| < 1)
    R = Rotation.random(200_000, random_state=1).as_matrix()
    beta = np.arccos(np.clip(R[:, 2, 2], -1, 1))          # the bend angle is the tangent's turning angle
    p = np.mean(beta < 1.0)
    exact = 2 * np.pi * (1 - math.cos(1.0)) * 2 * np.pi / (8 * np.pi**2)
    assert abs(p - exact) < 4 * math.sqrt(exact * (1 - exact) / R.shape[0])


def test_step_sampler_has_the_haar_weight():
    """Soft steps: <cos beta> of the sampler vs the quadrature of exp(-k beta^2/2) sin(beta) (4 sigma)."""
    ch = TwistedChain(1, 1.0, np.array([3.0, 3.0, 2.0]), np.array([0.0, 0.0, 0.6]))
    th = sample_steps(ch, 0, 400_000, np.random.default_rng(2))
    c = np.cos(np.hypot(th[:, 0], th[:, 1]))
    x = np.linspace(0, np.pi, 40001)
    w = np.exp(-1.5 * x * x) * np.sin(x)
    exact = np.trapezoid(w * np.cos(x), x) / np.trapezoid(w, x)
    assert abs(c.mean() - exact) < 4 * c.std() / math.sqrt(c.size)
    # without the Haar factor (plane Gaussian) the mean would be this far off: the test can fail
    wg = np.exp(-1.5 * x * x) * x
    assert abs(np.trapezoid(wg * np.cos(x), x) / np.trapezoid(wg, x) - exact) > 20 * c.std() / math.sqrt(c.size)
    assert abs(np.mean(th[:, 2]) - 0.6) < 4 / math.sqrt(2.0 * th.shape[0])


def test_window_normalisations_with_uniform_orientations():
    """Uniform positions in a cube (density 1/V) and Haar-uniform orientations: J = 1/V for all three."""
    n, side = 400_000, 10.0
    r = (RNG.random((n, 3)) - 0.5) * side
    Q = Rotation.random(n, random_state=3).as_matrix()
    er, et = np.array([3.0, 4.0]), np.array([0.8, 1.2])
    for c in ("position", "tangent", "frame"):
        counts = window_counts(c, Q, r, er, et)
        vol = window_volume(c, er, et)
        j = orientation_factor(c) * counts / (n * vol)
        assert np.all(np.abs(j * side**3 - 1) < 4 / np.sqrt(counts)), (c, j * side**3)
        # split counting with a trivial second half reproduces the plain counts
        nb = 1
        assert np.array_equal(split_window_counts(c, Q, r, np.eye(3)[None].repeat(nb, 0), np.zeros((nb, 3)), er, et),
                              counts)


def test_closure_jacobian_and_constraint_hessian_match_finite_differences():
    ch = dna_chain(12, anisotropy=2.0)
    th = ch.theta0 + 0.1 * RNG.normal(size=(12, 3))
    m = th.size
    for c in ("frame", "tangent", "position"):
        cl = kinematics(ch, th)
        B = closure_jacobian(c, cl)
        lam = RNG.normal(size=B.shape[0])
        Hc = constraint_hessian(c, ch, th, cl, lam)
        h = 1e-6
        for i in range(m):
            d = np.zeros(m)
            d[i] = h
            tp, tm = th + d.reshape(th.shape), th - d.reshape(th.shape)
            fd = (closure_residual(c, kinematics(ch, tp)) - closure_residual(c, kinematics(ch, tm))) / (2 * h)
            assert np.allclose(B[:, i], fd, atol=1e-7)
            fdh = (closure_jacobian(c, kinematics(ch, tp)).T @ lam - closure_jacobian(c, kinematics(ch, tm)).T @ lam) / (2 * h)
            assert np.allclose(Hc[:, i], fdh, atol=1e-6)


def test_closed_minima_energies():
    """Planar rings: 2 pi^2 (lp + ltw dLk^2) / L exactly for the regular polygon; teardrop 14.05 lp / L."""
    ch = dna_chain(200)
    for lk in (19, 20):
        th, lam, _ = closed_minimum(ch, "frame", ring_guess(ch, lk))
        dlk = lk - 200 / 10.5
        L = ch.length_nm
        assert ch.energy(th) == pytest.approx(2 * np.pi**2 * (50 + 75 * dlk**2) / L, rel=1e-6)
        assert np.linalg.norm(closure_residual("frame", kinematics(ch, th))) < 1e-9
    # anisotropic: Newton converges to a closed state below the planar isotropic guess
    cha = dna_chain(200, anisotropy=3.0)
    th, _, its = closed_minimum(cha, "frame", ring_guess(cha, 19))
    assert np.linalg.norm(closure_residual("frame", kinematics(cha, th))) < 1e-9
    assert cha.energy(th) < cha.energy(ring_guess(cha, 19))
    # position only: the teardrop (Yamakawa-Stockmayer), E L / A = 14.05 (discrete: to ~0.1 %)
    ch = dna_chain(300, bp_per_turn=None)
    th, _, _ = closed_minimum(ch, "position", ring_guess(ch, None))
    assert ch.energy(th) * ch.length_nm / 50.0 == pytest.approx(14.05, rel=2e-3)


def test_end_frame_sampler_matches_wlc_moments():
    """<R^2> and <t_n . e3> of sampled free chains vs the WLC with the step's persistence length (4 sigma)."""
    from dnarod.jfactor.theory import discrete_persistence_length
    ch = dna_chain(120)
    Q, r = sample_end_frames(ch, 40_000, np.random.default_rng(5))
    lp = discrete_persistence_length(ch)
    a = math.exp(-ch.ds_nm / lp)
    n, b = ch.n_steps, ch.ds_nm
    r2 = n * b * b * (1 + a) / (1 - a) - 2 * b * b * a * (1 - a**n) / (1 - a) ** 2
    R2 = np.sum(r * r, axis=1)
    assert abs(R2.mean() - r2) < 4 * R2.std() / math.sqrt(R2.size)
    t = Q[:, 2, 2]
    assert abs(t.mean() - a**n) < 4 * t.std() / math.sqrt(t.size)


def test_twist_kernel_estimates_the_twist_density_at_zero():
    """R = swing(t) Rz(phi), phi wrapped-normal(mu, s): mean D_M(phi) = 2 pi p(0) = 1 + 2 sum e^{-m^2 s^2/2} cos(m mu)."""
    from dnarod.jfactor.mc import twist_kernel
    n, mu, s = 200_000, 1.1, 0.9
    phi = mu + s * RNG.standard_normal(n)
    t = np.stack([0.2 * RNG.standard_normal(n), 0.2 * RNG.standard_normal(n)], axis=1)
    swing = Rotation.from_rotvec(np.column_stack([t, np.zeros(n)]))        # axis in the xy-plane
    R = (swing * Rotation.from_rotvec(np.column_stack([np.zeros((n, 2)), phi]))).as_matrix()
    D = twist_kernel(R, 8)
    m = np.arange(1, 9)
    exact = 1 + 2 * np.sum(np.exp(-0.5 * m**2 * s**2) * np.cos(m * mu))
    assert abs(D.mean() - exact) < 4 * D.std() / math.sqrt(n)


def test_harmonic_j_is_continuous_as_the_anisotropy_goes_to_one():
    """The exact orbit integral of the isotropic ring and the softened orbit of A1 != A2 join continuously."""
    j = [harmonic_j(dna_chain(120, anisotropy=mu), "frame").j_per_nm3 for mu in (1.0, 1.0001, 1.01)]
    assert j[1] == pytest.approx(j[0], rel=1e-6)
    assert j[2] == pytest.approx(j[0], rel=1e-3)
    assert j[2] != j[0]


def test_step_strains_invert_the_step_and_the_normaliser_has_the_haar_factor():
    from dnarod.jfactor.chain import step_log_normaliser, step_strains
    th = RNG.normal(size=(500, 3)) * 0.5 + np.array([0.0, 0.0, 0.6])
    assert np.allclose(step_strains(step_matrix(th), np.array([0.0, 0.0, 0.6])), th, atol=1e-10)
    ch = dna_chain(3)
    k = ch.stiffness[0]
    gauss = 1.5 * math.log(2 * math.pi) - 0.5 * math.log(np.prod(k))
    # <sin b / b> = 1 - <b^2>/6 = 1 - 2 / (6 k1) to O(1/k^2)
    assert step_log_normaliser(ch, 0) - gauss == pytest.approx(math.log(1 - 1 / (3 * k[0])), abs=2e-5)
