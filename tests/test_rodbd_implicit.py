"""The large-step (implicit) integrator of the Brownian rod (``integrator="implicit"``, src/rodbd/implicit.rs):
determinism, constraints and refusals; the clamped arc's exact equilibrium and loads at 0 K; equipartition of
bend1, bend2 and twist far above the explicit stability limit (mu = 1 and 4, 1-bp segments) against the exact
Haar-weighted expectation; the diffusion, spin and d1 rotation of a stiff straight rod; and the lac loop's
relaxed energy and thermal energy against the explicit integrator and the harmonic count."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from shapes import clamped_arc

from dnarod.geometry import quat_to_matrix
from dnarod.rodbd import Clamp, RodModel, energy, strain_mean_square
from dnarod.rodbd.dynamics import DEFAULT_IMPLICIT_DT_FRACTION, simulate
from dnarod.rodbd.loops import perturbed_state
from dnarod.rodbd.model import positions_from_frames
from dnarod.rodbd.theory import equilibrium_states

A = 205.8


def _bp_rod(n=20, mu=1.0, **kw):
    """1-bp segments with the B-DNA twist (the resolution the implicit step is for)."""
    return RodModel(n_segments=n, ds_nm=0.34, A1_pN_nm2=2 * A / (1 + mu), A2_pN_nm2=2 * A * mu / (1 + mu), **kw)


def test_implicit_same_on_one_and_two_threads_constraints_and_refusals():
    model = _bp_rod(16)
    x0, q0 = equilibrium_states(model, 3, seed=1)
    lim = model.stability_limit_ns()
    kw = dict(dt_ns=DEFAULT_IMPLICIT_DT_FRACTION * lim, record_every=20, trajectories=3, seed=4, start=(x0, q0),
              integrator="implicit")
    a = simulate(model, 400 * kw["dt_ns"], threads=1, **kw)
    b = simulate(model, 400 * kw["dt_ns"], threads=2, **kw)
    assert np.array_equal(a.frames, b.frames) and np.array_equal(a.positions, b.positions)
    assert not np.array_equal(a.frames, simulate(model, 400 * kw["dt_ns"], threads=2, **{**kw, "seed": 5}).frames)
    with pytest.raises(ValueError, match="exceeds the explicit stability limit"):
        simulate(model, 1.0, dt_ns=kw["dt_ns"])  # the explicit integrator at that step
    bonds = np.diff(a.positions, axis=2)
    d3 = quat_to_matrix(a.frames)[..., :, 2]
    assert np.abs(np.linalg.norm(bonds, axis=-1) - model.ds_nm).max() < 1e-11
    assert np.abs(bonds - model.ds_nm * d3).max() < 1e-8
    with pytest.raises(ValueError, match="integrator must be one of"):
        simulate(model, 1.0, integrator="rk4")
    ring = RodModel(n_segments=12, ds_nm=3.4, kappa0_per_nm=(0.0, 0.0, 0.0), ring=True)
    with pytest.raises(ValueError, match="open rods"):
        simulate(ring, 1.0, integrator="implicit")


def _arc(n=12, ds=1.7, kappa=0.08):
    """The planar clamped arc of test_rodbd_loops: an exact discrete equilibrium, zero force, moment A kappa d1."""
    return clamped_arc(A, n, ds, kappa)


def test_implicit_clamped_arc_relaxes_to_its_exact_energy_and_loads():
    """Noise off from a perturbed arc at 50 x the explicit limit (the explicit test's physical time in 1/100 of
    its steps): the exact energy to 1e-6 and the exact clamp loads (force 0, moments +-A kappa d1)."""
    model, x, q, q0, qe, kappa = _arc()
    e_exact = 0.5 * A * kappa**2 * model.length_nm
    xp, qp = perturbed_state(model, x, q, 0.05, 0.05, 2.0, seed=3)
    lim = model.stability_limit_ns()
    r = simulate(model, 20_000 * lim, dt_ns=50 * lim, record_every=40, start=(xp, qp), noise=False,
                 integrator="implicit")
    e = r.energy_pN_nm[0]
    assert energy(model, qp) > 1.5 * e_exact and e[-1] == pytest.approx(e_exact, rel=1e-6)
    f, tau = r.hand_force_pN[0, -1], r.hand_torque_pN_nm[0, -1]
    m0 = A * kappa * quat_to_matrix(q0)[:, 0]
    mL = A * kappa * quat_to_matrix(qe)[:, 0]
    assert np.abs(f).max() < 1e-5
    assert np.allclose(tau[0], m0, atol=1e-4) and np.allclose(tau[1], -mL, atol=1e-4)


@pytest.mark.parametrize("mu", [1.0, 4.0])
def test_implicit_equipartition_far_above_the_explicit_limit(mu):
    """16 segments of 1 bp with the B-DNA twist and the anisotropic drag, at DEFAULT_IMPLICIT_DT_FRACTION = 30 x
    the explicit stability limit: <(kappa_a - kappa0_a)^2> per joint of bend1, bend2 and twist within 4 sigma of
    the exact Haar-weighted expectation (batch means over 16 trajectories of 2 ns from exact equilibrium; stderr
    ~0.7 % bending, ~1.3 % twist, whose slowest mode relaxes in ~0.15 ns). Resolves what the scheme must get
    right: with the Fixman force held at the start of the step (not iterated with the elastic one) bending comes
    out ~35 % high, without it ~5 % high (measured at N = 40)."""
    model = _bp_rod(16, mu)
    m = 16
    x0, q0 = equilibrium_states(model, m, seed=7)
    lim = model.stability_limit_ns()
    dt = DEFAULT_IMPLICIT_DT_FRACTION * lim
    r = simulate(model, 2.0, dt_ns=dt, record_every=10, trajectories=m, seed=7, start=(x0, q0), integrator="implicit")
    d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)  # per-trajectory means (independent batches)
    exact = strain_mean_square(model)[0]
    mean, se = d2.mean(0), d2.std(0, ddof=1) / math.sqrt(m)
    assert np.all(se / exact < 0.016), se / exact
    assert np.all(np.abs(mean - exact) < 4 * se), ((mean / exact).round(4), (se / exact).round(4))


def test_implicit_stiff_rod_diffusion_spin_and_d1_rotation_at_a_large_step():
    """The dynamics of the slow modes at a step far above the explicit limit: a nearly straight stiff rod
    (20 segments of 1 bp, 6.8 nm, A = C = 20 x DNA, anisotropic drag) at dt = 5 ps (~3000 x its explicit limit,
    all internal modes in the implicit regime): the node centre moves along the axis with kT / ((N + 1)
    xi_par) and across it with kT / ((N + 1) xi_perp), the collective spin diffuses with kT / (lambda_3 L), and
    d1 decorrelates as a symmetric top, <d1(0).d1(t)> = exp(-(D_r + D_spin) t) with D_r from <d3(0).d3(t)> =
    exp(-2 D_r t). Batch means over 16 trajectories of 60 ns, 4 sigma (the explicit test's checks; measured
    D_par, D_perp, D_spin within 1-2 sigma)."""
    model = RodModel(n_segments=20, ds_nm=0.34, A1_pN_nm2=20 * A, A2_pN_nm2=20 * A, C_pN_nm2=20 * A,
                     kappa0_per_nm=(0.0, 0.0, 0.0))
    m = 16
    x0, q0 = equilibrium_states(model, m, seed=2)
    dt, rec = 5e-3, 10
    assert dt > 1000 * model.stability_limit_ns()
    r = simulate(model, 60.0, dt_ns=dt, record_every=rec, trajectories=m, seed=8, start=(x0, q0), integrator="implicit")
    t_rec = rec * dt
    n1 = model.n_segments + 1
    xi_par, xi_perp = model.bead_friction_par_perp
    lag = int(round(2.0 / t_rec))
    com = r.com_nm()
    axis = r.positions[:, :, -1] - r.positions[:, :, 0]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    d = com[:, lag:] - com[:, :-lag]
    e0 = axis[:, :-lag]
    dpar2 = np.sum(d * e0, -1) ** 2
    dperp2 = np.sum(d * d, -1) - dpar2
    t = lag * t_rec
    for meas, expect in ((dpar2.mean(1) / (2 * t), model.kT / (n1 * xi_par)),
                         (dperp2.mean(1) / (4 * t), model.kT / (n1 * xi_perp))):
        se = meas.std(ddof=1) / math.sqrt(m)
        assert abs(meas.mean() - expect) < 4 * se and se / expect < 0.06, (meas.mean() / expect, se / expect)
    lag_s = int(round(1.0 / t_rec))
    sp = r.spin_angle()
    ds_ = ((sp[:, lag_s::lag_s] - sp[:, :-lag_s:lag_s]) ** 2).mean(axis=1) / (2 * lag_s * t_rec)
    d_spin = model.kT / (model.lambda3 * model.length_nm)
    se = ds_.std(ddof=1) / math.sqrt(m)
    assert abs(ds_.mean() - d_spin) < 4 * se and se / d_spin < 0.08, (ds_.mean() / d_spin, se / d_spin)
    R = quat_to_matrix(r.frames)
    lag_r = int(round(10.0 / t_rec))
    c = {}
    for col in (0, 2):
        u = R[..., :, col]
        c[col] = np.sum(u[:, lag_r:] * u[:, :-lag_r], -1).mean(axis=(1, 2))
    tr = lag_r * t_rec
    d_r = -np.log(c[2].mean()) / (2 * tr)
    pred = math.exp(-(d_r + d_spin) * tr)
    se = c[0].std(ddof=1) / math.sqrt(m)
    # measured 0.530(41) against 0.572: the 60-ns runs resolve a doubled spin noise (0.41) by ~3 sigma only
    assert abs(c[0].mean() - pred) < 4 * se and d_spin * tr > 0.25 and se < 0.05, (c[0].mean(), pred, se)


def test_rod_bd_cli_implicit_and_its_refusals(tmp_path):
    """`dnarod rod bd --integrator implicit` at 1 bp runs at 30 x the explicit limit and its equipartition agrees
    with the exact values; a ring or an unknown integrator is refused with a message."""
    p = subprocess.run([sys.executable, "-m", "dnarod", "rod", "bd", "--length-bp", "16", "--segment-bp", "1",
                        "--integrator", "implicit", "--duration-us", "0.002", "--trajectories", "8", "--seed", "3",
                        "--record-every", "10", "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "rod_bd_summary.json").read_text())
    assert s["integrator"] == "implicit" and s["dt_ns"] == pytest.approx(30 * s["stability_limit_ns"])
    for e in s["equipartition"].values():
        assert abs(e["measured"] - e["expected_exact"]) < 4 * e["stderr"]
    for extra, msg in ((["--integrator", "rk4"], "must be explicit, implicit or split"),
                       (["--bc", "ring", "--integrator", "implicit"], "open rods only")):
        p = subprocess.run([sys.executable, "-m", "dnarod", "rod", "bd", "--length-bp", "120", "--duration-us", "0.01",
                            "--out", str(tmp_path / "x"), *extra], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and msg in p.stderr + p.stdout, (p.stdout, p.stderr)


def test_implicit_thermal_lac_loop_energy_is_harmonic():
    """The U loop at 2 bp per segment (N = 38, 3 N - 3 = 111 degrees of freedom), implicit relaxation at 100 x and
    4 trajectories of 60 ns at 30 x the explicit limit: <E> - E_min within 4 sigma of 111/2 kT (batch means;
    docs/rod_bd.md: 56.24(66) kT at 4 x 100 ns), and the loads come with error bars."""
    from dnarod.rodbd.lacloop import thermal_loop
    from dnarod.rodbd.loops import lac_solution

    s, res = thermal_loop("U", solution=lac_solution("U", 1.0), anisotropy=1.0, segment_bp=2, duration_ns=60.0,
                          burn_in_ns=10.0, relax_ns=200.0, trajectories=4, seed=5, integrator="implicit")
    assert s["integrator"] == "implicit" and s["dt_ns"] == pytest.approx(30 * s["stability_limit_ns"])
    de, se = s["energy_above_minimum_kT"], s["energy_above_minimum_stderr_kT"]
    assert s["degrees_of_freedom"] == 111 and abs(de - 55.5) < 4 * se and se < 1.2, (de, se)
    fse = np.array(s["hand_force_stderr_pN"])
    assert fse.shape == (2, 3) and np.all((fse > 0) & (fse < 4))


def test_implicit_step_that_does_not_converge_says_so():
    """A clamped rod 1e-8 short of taut (a zigzag of 2-bp segments): the implicit iteration cannot converge
    (the tension of the bond rows diverges); the run stops with a message naming dt and the way out."""
    n, ds = 10, 0.68
    a = ds * math.sqrt(2e-8)
    x = np.zeros((n + 1, 3))
    x[1::2, 0] = a
    x[:, 2] = math.sqrt(ds**2 - a**2) * np.arange(n + 1)
    b = np.diff(x, axis=0) / ds
    q = np.array([[1.0 + t[2], -t[1], t[0], 0.0] / np.linalg.norm([1.0 + t[2], -t[1], t[0], 0.0]) for t in b])
    model = RodModel(n_segments=n, ds_nm=ds, kappa0_per_nm=(0.0, 0.0, 0.0), clamp_start=Clamp(tuple(x[0]), (1.0, 0, 0, 0)),
                     clamp_end=Clamp(tuple(x[-1]), (1.0, 0, 0, 0)))
    lim = model.stability_limit_ns()
    with pytest.raises(RuntimeError, match=r"implicit step's iteration did not converge at step 1 .*dt_ns = "):
        simulate(model, 100 * 30 * lim, dt_ns=30 * lim, record_every=10, start=(x, q), integrator="implicit")


def test_implicit_steps_far_above_the_limit_are_all_solved_by_the_midpoint():
    """300 x the explicit limit (free rod, 16 x 1 bp, B-DNA twist): every step is solved by the midpoint
    equations (the fixed-point iteration, else Newton), none redone as substeps. Before the Newton rescue ~7 %
    of such steps fell back to 8 substeps with the step's noise held, which damps the stiff modes: bending came
    out 0.53 x exact at N = 40 (docs/rod_bd.md, "Implicit integrator"; now 0.96 / 0.93). The bonds stay exact."""
    model = _bp_rod(16)
    x0, q0 = equilibrium_states(model, 4, seed=11)
    dt = 300 * model.stability_limit_ns()
    r = simulate(model, 150 * dt, dt_ns=dt, record_every=10, trajectories=4, seed=11, start=(x0, q0),
                 integrator="implicit")
    assert int(r.fallbacks.sum()) == 0
    bonds = np.linalg.norm(np.diff(r.positions, axis=2), axis=-1)
    assert np.abs(bonds - model.ds_nm).max() < 1e-11


def test_lac_bd_takes_the_large_steps_at_fine_segments_by_default(tmp_path):
    """`dnarod lac bd` (--integrator auto): the split step at 1000 x the explicit limit at 1 bp per segment
    (docs/rod_bd.md "Split integrator": the exact sampler's energy to ~0.6 %), implicit at 30 x at 2 bp (within
    1.5 sigma of the explicit run in 1/44 of its wall time), explicit at 4 bp (and with RPY hydrodynamics, not
    run here); a bad choice is refused."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    runs = {"1": ["--segment-bp", "1", "--relax-ns", "5", "--duration-us", "0.004", "--burn-in-ns", "1"],
            "2": ["--segment-bp", "2", "--relax-ns", "5", "--duration-us", "0.005", "--burn-in-ns", "2"],
            "4": ["--segment-bp", "4", "--relax-ns", "5", "--duration-us", "0.002", "--burn-in-ns", "1"]}
    for seg, extra in runs.items():
        r = CliRunner().invoke(app, ["lac", "bd", "--anisotropy", "1", "--trajectories", "2", "--no-trajectory",
                                     "--out", str(tmp_path / seg), *extra])
        assert r.exit_code == 0, r.output
        s = json.loads((tmp_path / seg / "lac_bd_summary.json").read_text())
        want, frac = {"1": ("split", 1000.0), "2": ("implicit", 30.0), "4": ("explicit", 0.2)}[seg]
        assert s["integrator"] == want and s["dt_ns"] == pytest.approx(frac * s["stability_limit_ns"])
    r = CliRunner().invoke(app, ["lac", "bd", "--integrator", "rk4", "--out", str(tmp_path / "bad")])
    assert r.exit_code != 0 and "must be explicit, implicit, split or auto" in r.output
