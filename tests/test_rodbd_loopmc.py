"""The exact sampler of a doubly clamped rod (dnarod.rodbd.loopmc): its chart keeps the end constraint and has the
right Jacobian, its loads reduce to the zero-temperature clamp loads of the dynamics' relaxation as T -> 0, and bad
input is refused. (Its agreement with the Brownian dynamics at 298 K is tested in test_rodbd_loops.py.)"""

from dataclasses import replace

import numpy as np
import pytest

from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.loopmc import loop_chart, sample_clamped_loop
from dnarod.rodbd.loops import lac_solution, model_of_solution, state_of_solution
from dnarod.rodbd.model import energy, positions_from_frames


@pytest.fixture(scope="module")
def loop4():
    """The isotropic lac U loop at 4 bp per segment (N = 19) and its noise-off relaxed state with its clamp loads."""
    sol = lac_solution("U", 1.0)
    model = model_of_solution(sol, 4)
    relax = simulate(model, 300.0, dt_ns=0.5 * model.stability_limit_ns(), record_every=1000,
                     start=state_of_solution(model, sol), noise=False)
    return model, relax


def test_chart_keeps_the_end_constraint_and_its_jacobian_is_that_of_the_constraint(loop4):
    model, relax = loop4
    x, q = relax.last_positions[0], relax.last_frames[0]
    ch = loop_chart(model, x, q)
    assert ch.dim == 3 * model.n_segments - 3
    qv = np.random.default_rng(1).normal(size=(5, ch.dim)) * 0.05
    th, Q, logdet, ok = ch.frames(qv)
    assert ok.all()
    ends = positions_from_frames(model, Q, x[0])[:, -1]
    assert np.abs(ends - x[-1]).max() < 1e-9
    # ln |det dg/dc| against central differences of the end position in the constrained directions W
    n, ds, h = model.n_segments, model.ds_nm, 1e-6
    for i in range(2):
        J = np.zeros((3, 3))
        for k in range(3):
            d = ch.W[:, k].reshape(n, 3) * h
            from dnarod.geometry import quat_exp, quat_mul, quat_to_matrix

            g = [ds * quat_to_matrix(quat_mul(q, quat_exp(th[i] + s * d)))[:, :, 2].sum(0) for s in (1, -1)]
            J[:, k] = (g[0] - g[1]) / (2 * h)
        assert np.log(abs(np.linalg.det(J))) == pytest.approx(logdet[i], abs=1e-6)
    # at the reference the potential is the energy (Haar density 1) plus the Jacobian term
    u0, e0, _, _ = ch.potential(np.zeros(ch.dim))
    assert e0 == pytest.approx(energy(model, q) / model.kT, rel=1e-12)
    assert u0 == pytest.approx(e0 + ch.frames(np.zeros(ch.dim))[2], rel=1e-12)


def test_loads_tend_to_the_zero_temperature_clamp_loads_as_T_goes_to_0(loop4):
    """At 0.3 K (kT / 1000; the same stiffnesses) the thermodynamic mean force -kT <dU/dR> and the mean torques are
    the 0-K loads that the dynamics records on its clamps after the relaxation (elastic force plus bond tension;
    half joint): an independent check of the estimators and their signs. The thermal shift at 298 K is ~0.5 pN
    (test_rodbd_loops.py), at 0.3 K ~5e-4 pN; tolerance 0.005 pN / 0.02 pN nm plus 4 sigma (sigma ~0.005 pN and
    0.05-0.15 pN nm, against loads of 2-10 pN and 8-50 pN nm)."""
    model, relax = loop4
    cold = replace(model, temperature_K=0.3)
    r = sample_clamped_loop(cold, (relax.last_positions[0], relax.last_frames[0]), iterations=150, burn_in=30,
                            chains=8, measure_every=5, seed=4)
    assert r["acceptance"] > 0.9 and r["chart_failures"] == 0
    f0, t0 = relax.hand_force_pN[0, -1], relax.hand_torque_pN_nm[0, -1]
    f, fse = np.array(r["hand_force_mean_pN"]), np.array(r["hand_force_stderr_pN"])
    t, tse = np.array(r["hand_torque_mean_pN_nm"]), np.array(r["hand_torque_stderr_pN_nm"])
    assert np.all(np.abs(f - f0) < 0.005 + 4 * fse), (f, f0, fse)
    assert np.all(np.abs(t - t0) < 0.02 + 4 * tse), (t, t0, tse)
    assert np.abs(f[0] + f[1]).max() < 1e-12  # the hands' forces balance (translation invariance)
    # the harmonic limit of the energy: (3 N - 3) / 2 kT, corrections O(kT)
    assert abs(r["energy_above_minimum_kT"] - 27.0) < 4 * r["energy_above_minimum_stderr_kT"] + 0.1


def test_bad_input_is_refused(loop4):
    model, relax = loop4
    state = (relax.last_positions[0], relax.last_frames[0])
    with pytest.raises(ValueError, match="clamped at both ends"):
        loop_chart(RodModel(n_segments=4), *state)
    with pytest.raises(ValueError, match="burn_in = 10 must be below iterations = 10"):
        sample_clamped_loop(model, state, iterations=10, burn_in=10)
    with pytest.raises(ValueError, match="chains"):
        sample_clamped_loop(model, state, chains=2)
    with pytest.raises(ValueError, match=r"rho = 1\.0 must lie in \[0, 1\)"):
        sample_clamped_loop(model, state, rho=1.0)
    with pytest.raises(ValueError, match="shapes"):
        loop_chart(model, state[0][:-1], state[1])
    from dnarod.electrostatics import DebyeHuckel

    with pytest.raises(ValueError, match="elastic loop only"):
        loop_chart(replace(model, electrostatics=DebyeHuckel(100.0)), *state)
    from dnarod.rodbd.lacloop import thermal_loop

    with pytest.raises(ValueError, match="mc_iterations = 100: the exact sampler draws the thermal elastic loop"):
        thermal_loop("U", segment_bp=4, temperature_K=0, mc_iterations=100)


def test_reduced_hessian_is_the_hessian_of_the_chart_potential(loop4):
    """The O(N) reduced Hessian of the Lagrangian (block tridiagonal in the body rotations) against central
    differences of U(q) itself, which re-solve the end constraint at every point (5e-4 measured: the left-out
    ln |det dg/dc| term and the differences' own error)."""
    from dnarod.rodbd.loopmc import _hessian

    model, relax = loop4
    ch = loop_chart(model, relax.last_positions[0], relax.last_frames[0])
    n, h = ch.dim, 1e-3
    u0 = ch.potential(np.zeros(n))[0]
    eye = np.eye(n) * h
    up, um = ch.potential(eye)[0], ch.potential(-eye)[0]
    full = np.diag((up + um - 2 * u0) / h**2)
    i, j = np.triu_indices(n, 1)
    pp, mm = ch.potential(eye[i] + eye[j])[0], ch.potential(-eye[i] - eye[j])[0]
    full[i, j] = full[j, i] = (pp + mm - up[i] - um[i] - up[j] - um[j] + 2 * u0) / (2 * h**2)
    assert np.abs(_hessian(ch) - full).max() < 2e-3 * np.abs(full).max()
