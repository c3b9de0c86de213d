"""The discrete Kirchhoff rod of dnarod.rodbd: strains, energy, analytic gradient (vs finite differences),
the intrinsic minimum, the continuum energy of uniform configurations and the exact equipartition values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.geometry import quat_exp, quat_mul, quat_normalize, quat_to_matrix
from dnarod.rodbd import RodModel, energy, gradient, intrinsic_configuration, strain_mean_square, strains
from dnarod.rodbd.model import positions_from_frames
from dnarod.rodbd.theory import haar_density, leading_mean_square, twist_variance_turns2


def _random_rod(model, rng, scale=0.3):
    q = quat_normalize(rng.normal(size=(model.n_segments, 4)))
    # a rod-like chain: neighbouring frames differ by moderate rotations
    q[0] = quat_normalize(q[0])
    for j in range(1, model.n_segments):
        q[j] = quat_mul(q[j - 1], quat_exp(rng.normal(scale=scale, size=3)))
    return q


def _transport(q, d_new):
    """Frames carried by the minimal rotation from their d3 to the unit vectors d_new."""
    d3 = quat_to_matrix(q)[:, :, 2]
    c = np.sum(d3 * d_new, axis=1)
    rot = np.concatenate([(1.0 + c)[:, None], np.cross(d3, d_new)], axis=1)
    return quat_mul(quat_normalize(rot), q)


@pytest.mark.parametrize("aniso", [1.0, 4.0])
def test_torques_match_finite_differences(aniso):
    kt = 4.1164
    model = RodModel(n_segments=6, ds_nm=1.0, A1_pN_nm2=205.8, A2_pN_nm2=205.8 * aniso, C_pN_nm2=300.0,
                     kappa0_per_nm=(0.1, -0.05, 0.5))
    rng = np.random.default_rng(3)
    q = _random_rod(model, rng)
    tau, _ = gradient(model, q)
    h = 1e-6
    for j in range(model.n_segments):
        for a in range(3):
            e = np.zeros(3)
            e[a] = h
            qp, qm = q.copy(), q.copy()
            qp[j] = quat_mul(quat_exp(e), q[j])
            qm[j] = quat_mul(quat_exp(-e), q[j])
            fd = -(energy(model, qp) - energy(model, qm)) / (2 * h)
            assert fd == pytest.approx(tau[j, a], rel=1e-6, abs=1e-6 * kt)


def test_node_forces_match_finite_differences():
    model = RodModel(n_segments=5, ds_nm=0.8, A1_pN_nm2=150.0, A2_pN_nm2=400.0, C_pN_nm2=250.0,
                     kappa0_per_nm=(0.2, 0.0, 1.0))
    rng = np.random.default_rng(5)
    q = _random_rod(model, rng)
    r = positions_from_frames(model, q, r0=(1.0, 2.0, 3.0))
    _, f = gradient(model, q)

    def e_of(rr):
        b = np.diff(rr, axis=0)
        return energy(model, _transport(q, b / np.linalg.norm(b, axis=1, keepdims=True)))

    h = 1e-6
    for k in range(model.n_segments + 1):
        for a in range(3):
            rp, rm = r.copy(), r.copy()
            rp[k, a] += h
            rm[k, a] -= h
            fd = -(e_of(rp) - e_of(rm)) / (2 * h)
            assert fd == pytest.approx(f[k, a], rel=1e-6, abs=1e-6)
    # a free rod: no net force
    assert np.abs(f.sum(0)).max() < 1e-10


def test_intrinsic_helix_is_the_minimum():
    model = RodModel(n_segments=12, kappa0_per_nm=(0.3, -0.2, 1.76))
    r, q = intrinsic_configuration(model)
    assert np.abs(strains(model, q) - model.kappa0).max() < 1e-12
    assert energy(model, q) < 1e-20
    tau, f = gradient(model, q)
    assert np.abs(tau).max() < 1e-10 and np.abs(f).max() < 1e-10
    assert np.allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), model.ds_nm)
    # default: straight B-DNA with its intrinsic twist
    d = RodModel(n_segments=4)
    assert d.kappa0[0] == pytest.approx([0.0, 0.0, 2 * math.pi / (10.5 * 0.34)])


def test_uniform_configuration_has_the_continuum_energy():
    model = RodModel(n_segments=20, ds_nm=0.5, A1_pN_nm2=100.0, A2_pN_nm2=300.0, C_pN_nm2=250.0)
    kappa = np.array([0.05, -0.08, 0.4])
    q = np.empty((model.n_segments, 4))
    q[0] = quat_normalize([0.3, -0.2, 0.5, 0.1])
    for j in range(1, model.n_segments):
        q[j] = quat_mul(q[j - 1], quat_exp(kappa * model.ds_nm))
    L = (model.n_segments - 1) * model.ds_nm  # the strained length between the first and last joints
    expect = 0.5 * L * np.sum(model.stiffness * (kappa - model.kappa0[0]) ** 2)
    assert energy(model, q) == pytest.approx(expect, rel=1e-12)


def test_drag_and_stability_formulas():
    m = RodModel(n_segments=76)
    p = m.length_nm / 2.4
    assert m.zeta_perp == pytest.approx(4 * math.pi / (math.log(p) + 0.839 + 0.185 / p + 0.233 / p**2))
    assert m.zeta_par < m.zeta_perp < 2.2 * m.zeta_par
    assert m.lambda3 == pytest.approx(4 * math.pi * 1.2**2)
    # the design numbers: bending limit ~0.03 ps at 1 bp
    assert 1e-5 < m.stability_limit_ns() < 1e-4


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="ds_nm"):
        RodModel(n_segments=4, ds_nm=-1)
    with pytest.raises(ValueError, match="kappa0_per_nm"):
        RodModel(n_segments=4, kappa0_per_nm=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="pi"):
        RodModel(n_segments=4, ds_nm=3.4)  # B-DNA twist is ~1 turn per 10 bp: beyond the strain range


def test_exact_equipartition_against_monte_carlo():
    """The quadrature of the Haar-weighted joint density against direct sampling of that density."""
    model = RodModel(n_segments=3, ds_nm=3.4, A1_pN_nm2=100.0, A2_pN_nm2=400.0, C_pN_nm2=300.0,
                     kappa0_per_nm=(0.0, 0.0, 0.3))
    ex = strain_mean_square(model)[0]
    lead = leading_mean_square(model)
    assert np.all(ex < lead) and np.all(ex > 0.9 * lead)
    # rejection sampling from the Gaussian with acceptance haar_density (<= 1)
    rng = np.random.default_rng(11)
    sig = np.sqrt(model.kT * model.ds_nm / model.stiffness)
    th = model.kappa0[0] * model.ds_nm + sig * rng.normal(size=(400_000, 3))
    keep = rng.random(len(th)) < haar_density(np.linalg.norm(th, axis=1))
    d2 = ((th[keep] / model.ds_nm - model.kappa0[0]) ** 2)
    se = d2.std(0) / math.sqrt(len(d2))
    assert np.all(np.abs(d2.mean(0) - ex) < 4 * se)
    tw, tw_lead = twist_variance_turns2(model)
    assert tw == pytest.approx(tw_lead * ex[2] / lead[2], rel=1e-12)


def test_twisted_anisotropic_persistence_converges_to_the_harmonic_mean():
    """Exact discrete tangent correlation (M^k)_33 of an A1/A2 = 4 rod with the B-DNA twist: the apparent
    persistence length over 20 nm tends to 2 A1 A2 / ((A1 + A2) kT) with an O(ds^2) error
    (3.2 % at 1 bp, 0.83 % at 0.5 bp, 0.23 % at 0.25 bp)."""
    from dnarod.rodbd.theory import persistence_length_twisted_nm, tangent_correlation_exact

    err = []
    for ds in (0.34, 0.17, 0.085):
        n = int(round(20 / ds))
        m = RodModel(n_segments=n + 1, ds_nm=ds, A1_pN_nm2=0.4 * 205.8, A2_pN_nm2=1.6 * 205.8)
        c = tangent_correlation_exact(m, n)
        err.append(-n * ds / np.log(c[n]) / persistence_length_twisted_nm(m) - 1)
    assert 0.02 < err[0] < 0.05
    assert 3.3 < err[0] / err[1] < 4.7 and 3.3 < err[1] / err[2] < 4.7


def test_exact_tangent_correlation_against_sampled_chains():
    from dnarod.rodbd.theory import equilibrium_states, tangent_correlation_exact

    m = RodModel(n_segments=12, ds_nm=1.7, A1_pN_nm2=82.3, A2_pN_nm2=329.3, kappa0_per_nm=(0.0, 0.0, 1.0))
    ex = tangent_correlation_exact(m, 11)
    _, q = equilibrium_states(m, 4000, seed=8)
    d3 = quat_to_matrix(q)[..., :, 2]
    for k in (1, 4, 8, 11):
        c = np.sum(d3[:, : 12 - k] * d3[:, k:], -1).mean(1)
        assert abs(c.mean() - ex[k]) < 4 * c.std() / math.sqrt(len(c))
