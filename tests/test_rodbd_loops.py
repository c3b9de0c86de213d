"""Clamped Brownian rods at zero temperature (dnarod.rodbd.loops): the loads on the clamps of an exact arc,
and the lac U and O loops relaxed from perturbed starts against the BVP solution of the same model."""

from __future__ import annotations

import numpy as np
import pytest
from shapes import clamped_arc

from dnarod.geometry import quat_exp, quat_mul, quat_normalize, quat_to_matrix
from dnarod.rodbd import Clamp, RodModel, energy
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.loops import (lac_solution, model_of_solution, perturbed_state, state_of_solution,
                                zero_temperature_reference)
from dnarod.rodbd.model import positions_from_frames, strains

A = 205.8


def _arc(n=12, ds=1.7, kappa=0.08):
    return clamped_arc(A, n, ds, kappa)


def test_clamped_arc_relaxes_to_its_exact_energy_and_loads():
    model, x, q, q0, qe, kappa = _arc()
    e_exact = 0.5 * A * kappa**2 * model.length_nm
    assert energy(model, q) == pytest.approx(e_exact, rel=1e-12)
    xp, qp = perturbed_state(model, x, q, 0.05, 0.05, 2.0, seed=3)
    assert np.allclose(xp[[0, -1]], x[[0, -1]]) and energy(model, qp) > 1.5 * e_exact
    lim = model.stability_limit_ns()
    r = simulate(model, 40_000 * 0.5 * lim, dt_ns=0.5 * lim, record_every=4000, start=(xp, qp), noise=False)
    assert r.energy_pN_nm[0, -1] == pytest.approx(e_exact, rel=1e-6)
    f, tau = r.hand_force_pN[0, -1], r.hand_torque_pN_nm[0, -1]
    # the BVP convention (RodSolution.end_forces_pN / end_torques_pN_nm): M(0) at the start, -M(L) at the end
    m0 = A * kappa * quat_to_matrix(q0)[:, 0]
    mL = A * kappa * quat_to_matrix(qe)[:, 0]
    assert np.abs(f).max() < 1e-5
    assert np.allclose(tau[0], m0, atol=1e-4) and np.allclose(tau[1], -mL, atol=1e-4)


@pytest.fixture(scope="module")
def lac_isotropic():
    return {loop: lac_solution(loop, 1.0) for loop in ("U", "O")}


@pytest.mark.parametrize("loop", ["U", "O"])
def test_lac_loop_relaxes_to_the_bvp_energy_with_second_order_convergence(lac_isotropic, loop):
    """Noise off, from a perturbed start (rms 0.1 nm at wavelengths 1.5-3 nm, spins rms 0.1 rad, tens of kT):
    the relaxed discrete energy at 2 and 1 bp per segment approaches the BVP energy of the same model as
    ds^2 (error ratio 4 within 10 %), and the Richardson extrapolation (4 E_1 - E_2)/3 agrees with the BVP to
    0.05 kT (measured: U 34.64 kT, errors 2.81 / 0.685 kT, extrapolated -0.02 kT; docs/rod_bd.md)."""
    sol = lac_isotropic[loop]
    e_bvp = zero_temperature_reference(sol)["energy_kT"]
    err = {}
    for sb in (2, 1):
        model = model_of_solution(sol, sb)
        x, q = state_of_solution(model, sol)
        xp, qp = perturbed_state(model, x, q, 0.1, 0.1, 3.0, seed=1)
        e_start = energy(model, q) / model.kT
        assert energy(model, qp) / model.kT > e_start + 10.0
        lim = model.stability_limit_ns()
        r = simulate(model, 40_000 * 0.5 * lim, dt_ns=0.5 * lim, record_every=10_000, start=(xp, qp), noise=False)
        e = r.energy_pN_nm[0] / model.kT
        assert np.all(np.diff(e) < 0)
        # at or below the start's energy (the BVP sampled on the discrete rod): the perturbation has relaxed;
        # below it by the slow relaxation of the O(ds^2) shape difference (0.05 kT at 2 bp in this time)
        assert e[-1] < e_start + 0.01
        err[sb] = e[-1] - e_bvp
    assert 3.6 < err[2] / err[1] < 4.4, err
    assert abs((4 * err[1] - err[2]) / 3) < 0.05, err


def test_thermal_lac_loop_energy_is_harmonic_and_loads_have_error_bars(lac_isotropic):
    """The U loop at 4 bp per segment (N = 19, 3 N - 3 = 54 degrees of freedom), 4 trajectories of 100 ns at
    298 K from the relaxed state: <E> - E_min within 4 sigma of 54/2 kT (batch means; measured 26.9(1) kT),
    and the mean hand forces come with finite error bars beside the zero-temperature ones."""
    from dnarod.rodbd.lacloop import thermal_loop

    s, res = thermal_loop("U", solution=lac_isotropic["U"], anisotropy=1.0, segment_bp=4, duration_ns=100.0,
                          relax_ns=300.0, trajectories=4, seed=3, mc_iterations=600, configurational_loads=True)
    assert s["degrees_of_freedom"] == 54
    de, se = s["energy_above_minimum_kT"], s["energy_above_minimum_stderr_kT"]
    assert abs(de - 27.0) < 4 * se and se < 0.5, (de, se)
    # a second algorithm: the exact sampler of the same measure (dnarod.rodbd.loopmc, no time step) agrees with
    # the dynamics in the energy and in every component of the mean loads on both hands (4 combined sigma;
    # measured with 2000 moves: 26.955(34) kT, start force 5.78(4), -9.27(3), 2.35(4) pN)
    for key, se_key in (("energy_above_minimum", "energy_above_minimum"), ("hand_force", "hand_force"),
                        ("hand_torque", "hand_torque")):
        unit = {"energy_above_minimum": "kT", "hand_force": "pN", "hand_torque": "pN_nm"}[key]
        bd = np.array(s[f"{key}_mean_{unit}" if key != "energy_above_minimum" else f"{key}_{unit}"])
        bd_se = np.array(s[f"{se_key}_stderr_{unit}"])
        mc, mc_se = np.array(s[f"{key}_mc_{unit}"]), np.array(s[f"{key}_mc_stderr_{unit}"])
        assert np.all(np.abs(bd - mc) < 4 * np.hypot(bd_se, mc_se)), (key, bd, mc, bd_se, mc_se)
        assert np.all(mc_se < bd_se), (key, mc_se, bd_se)  # the reference is the sharper one
    assert abs(s["energy_above_minimum_mc_kT"] - 27.0) < 1.0 and s["mc_acceptance"] > 0.5
    # the loads as functions of the recorded states agree with the sampler too, with smaller errors than the
    # dynamics' own (tension-based) loads
    for key, unit in (("hand_force", "pN"), ("hand_torque", "pN_nm")):
        c, cse = np.array(s[f"{key}_configurational_{unit}"]), np.array(s[f"{key}_configurational_stderr_{unit}"])
        mc, mc_se = np.array(s[f"{key}_mc_{unit}"]), np.array(s[f"{key}_mc_stderr_{unit}"])
        assert np.all(np.abs(c - mc) < 4 * np.hypot(cse, mc_se)), (key, c, mc, cse, mc_se)
    assert np.mean(s["hand_force_configurational_stderr_pN"]) < np.mean(s["hand_force_stderr_pN"])
    f, fse, f0 = (np.array(s[k]) for k in ("hand_force_mean_pN", "hand_force_stderr_pN", "hand_force_zero_temperature_pN"))
    assert f.shape == fse.shape == f0.shape == (2, 3) and np.all((fse > 0) & (fse < 3))
    # zero temperature: the two hands' forces balance once relaxed (no external load on the rod)
    assert np.abs(f0[0] + f0[1]).max() < 0.05
    assert res.hand_force_pN.shape == (4, len(res.times_ns), 2, 3)


def _ring(excess_turns, n=30, ds=3.4):
    """Isotropic ring (A/C = 2/3) of Lk = 1 turn with the intrinsic twist chosen so that the excess link is
    ``excess_turns`` = 1 - N omega_0 ds / (2 pi)."""
    w0 = 2 * np.pi * (1.0 - excess_turns) / (n * ds)
    return RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A, A2_pN_nm2=A, C_pN_nm2=1.5 * A, kappa0_per_nm=(0.0, 0.0, w0),
                    ring=True)


@pytest.mark.parametrize("excess, writhes", [(0.9, False), (1.4, True)])
def test_twisted_ring_writhes_beyond_the_michell_zajac_threshold(excess, writhes):
    """Noise off, from a slightly non-planar ring (rms 0.05 nm): below sqrt(3) A/C = 1.155 turns of excess link
    (the threshold of `dnarod rod ring`, michell_twist_turns) the ring relaxes back to the flat circle (writhe
    -> 0, twist energy only); beyond it the circle is unstable and the ring writhes (|Wr| > 0.3 turn, energy
    below the circle's). Lk is kept: Tw + Wr stays the start's to 3e-3 turn (1.1e-3 measured)."""
    from dnarod.geometry import writhe_turns
    from dnarod.rodbd.loops import ring_state

    model = _ring(excess)
    x, q = ring_state(model, 1, out_of_plane_nm=0.05, seed=2)
    e_circle = (0.5 * A * (2 * np.pi / model.length_nm) ** 2 * model.length_nm
                + 0.5 * 1.5 * A * (2 * np.pi * excess / model.length_nm) ** 2 * model.length_nm)
    lim = model.stability_limit_ns()
    r = simulate(model, 60_000 * 0.5 * lim, dt_ns=0.5 * lim, record_every=6000, start=(x, q), noise=False)
    pos = r.positions[0, -1]
    wr = writhe_turns(pos[:-1], closed=True)
    tw = (r.strains()[0, -1, :, 2] * model.ds_nm).sum() / (2 * np.pi)
    wr0 = writhe_turns(x[:-1], closed=True)
    tw0 = (strains(model, q)[:, 2] - model.kappa0[:, 2]).sum() * model.ds_nm / (2 * np.pi)
    # the rotation-vector twist plus the polygon writhe is Lk up to O(ds^2): measured 1.1e-3 turn off after writhing
    assert abs((tw + wr) - (tw0 + wr0)) < 3e-3, (tw, wr, tw0, wr0)
    e = r.energy_pN_nm[0, -1]
    if writhes:
        assert abs(wr) > 0.3 and e < 0.98 * e_circle, (wr, e / e_circle)
    else:
        # the discrete circle is 0.28 % below the continuum energy at 30 segments (O(ds^2))
        assert abs(wr) < 1e-3 and e == pytest.approx(e_circle, rel=5e-3), (wr, e / e_circle)
    assert np.sqrt(3) * (2 / 3) == pytest.approx(1.1547, abs=1e-4)


def test_end_force_and_torque_on_a_clamped_cantilever():
    """Start clamped (d3 = z), end free with a tweezers load, noise off. An end torque T about z twists the
    straight rod uniformly: the last frame turns by T (L - ds/2) / C (exact: every joint and the half joint
    carry the moment T), and the clamp receives T. A transverse end force F bends the cantilever: at
    equilibrium the clamp receives F and the moment (r_N - r_0) x F (force and moment balance, exact), and
    the tip deflection is the linear F L^3 / (3 A) to the discretisation and geometric-nonlinearity error."""
    n, ds, T, F = 10, 3.4, 20.0, 0.01
    L = n * ds
    clamp = Clamp((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    for torque, force in (((0.0, 0.0, T), (0.0, 0.0, 0.0)), ((0.0, 0.0, 0.0), (F, 0.0, 0.0))):
        model = RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0),
                         clamp_start=clamp, end_force_pN=force, end_torque_pN_nm=torque)
        q0 = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        x0 = positions_from_frames(model, q0)
        lim = model.stability_limit_ns()
        r = simulate(model, 300_000 * 0.5 * lim, dt_ns=0.5 * lim, record_every=50_000, start=(x0, q0), noise=False)
        x, q = r.positions[0, -1], r.frames[0, -1]
        f, tau = r.hand_force_pN[0, -1, 0], r.hand_torque_pN_nm[0, -1, 0]
        if torque[2]:
            phi = 2 * np.arctan2(q[-1, 3], q[-1, 0])
            assert phi == pytest.approx(T * (L - ds / 2) / model.C_pN_nm2, rel=1e-6)
            assert np.allclose(tau, torque, atol=1e-6) and np.allclose(f, 0, atol=1e-6)
            assert np.allclose(x[:, :2], 0, atol=1e-9)
        else:
            assert np.allclose(f, force, atol=1e-6)
            assert np.allclose(tau, np.cross(x[-1] - x[0], force), atol=1e-4)
            assert x[-1, 0] == pytest.approx(F * L**3 / (3 * A), rel=0.03)


def test_thermal_loop_in_pieces_resumes_to_the_same_numbers(lac_isotropic, tmp_path):
    """A thermal run in two pieces, interrupted after the first and resumed from a checkpoint written and read
    by the CLI helpers, gives exactly the arrays of the uninterrupted run."""
    from dnarod.cli.rodbd import _load_checkpoint, _save_checkpoint
    from dnarod.rodbd.lacloop import thermal_loop

    kw = dict(solution=lac_isotropic["U"], anisotropy=1.0, segment_bp=4, duration_ns=8.0, burn_in_ns=1.0,
              relax_ns=5.0, trajectories=2, seed=4, record_every=100, chunk_ns=4.0)
    _, full = thermal_loop("U", **kw)

    class Stop(Exception):
        pass

    def stop_after_first(k, total, res):
        _save_checkpoint(tmp_path / "ck.npz", "key", res, k)
        raise Stop

    with pytest.raises(Stop):
        thermal_loop("U", on_chunk=stop_after_first, **kw)
    done = _load_checkpoint(tmp_path / "ck.npz", "key")
    assert done[1] == 1 and 3.5 < done[0].times_ns[-1] <= 4.0  # whole records of the first piece
    s, res = thermal_loop("U", resume=done, **kw)
    for name in ("positions", "frames", "energy_pN_nm", "hand_force_pN", "times_ns"):
        assert np.array_equal(getattr(res, name), getattr(full, name)), name
    assert s["hand_force_stderr_pN"] is not None
