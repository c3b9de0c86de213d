"""The split large step of the Brownian rod (``integrator="split"``: the nodes by the midpoint constraint rows with
the step-metric Fixman force and the spins frozen, then the spins; src/rodbd/implicit_split*.rs): equipartition of
bend1, bend2 and twist at its default step (300 x the explicit limit) against the exact Haar-weighted values; the
1-bp lac loop's thermal energy and loads at 1000 x against the exact sampler of the same measure
(dnarod.rodbd.loopmc); determinism and refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.rodbd import RodModel, strain_mean_square
from dnarod.rodbd.dynamics import DEFAULT_SPLIT_DT_FRACTION, simulate
from dnarod.rodbd.theory import equilibrium_states

A = 205.8


def _bp_rod(n: int, mu: float) -> RodModel:
    """1-bp segments with the B-DNA twist, anisotropic drag (the suite rod of docs/design/rod_bd_midpoint_rows.md)."""
    return RodModel(n_segments=n, ds_nm=0.34, A1_pN_nm2=2 * A / (1 + mu), A2_pN_nm2=2 * A * mu / (1 + mu))


@pytest.mark.parametrize("mu", [1.0, 4.0])
def test_split_equipartition_at_300_times_the_explicit_limit(mu):
    """16 x 1 bp at DEFAULT_SPLIT_DT_FRACTION = 300 x the limit (the default implicit step is 8-12 % cold in
    bending there, docs/design/rod_bd_midpoint_rows.md section 8): every strain's mean square within 4 sigma of the
    exact value (batch means over 16 trajectories of 16 ns from exact equilibrium; stderr ~1-2 %; measured with 8 ns at
    mu = 4: 1.019(11), 0.996(14), 1.008(12))."""
    model = _bp_rod(16, mu)
    m = 16
    x0, q0 = equilibrium_states(model, m, seed=7)
    r = simulate(model, 16.0, trajectories=m, seed=7, start=(x0, q0), record_every=10, integrator="split")
    assert r.dt_ns == pytest.approx(DEFAULT_SPLIT_DT_FRACTION * model.stability_limit_ns())
    d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)
    exact = strain_mean_square(model)[0]
    mean, se = d2.mean(0), d2.std(0, ddof=1) / math.sqrt(m)
    assert np.all(se / exact < 0.025), se / exact
    assert np.all(np.abs(mean - exact) < 4 * se), ((mean / exact).round(4), (se / exact).round(4))
    bonds = np.linalg.norm(np.diff(r.positions, axis=2), axis=-1)
    assert np.abs(bonds - model.ds_nm).max() < 1e-10


def test_split_lac_loop_at_1bp_samples_the_exact_energy_and_loads():
    """The 1-bp U loop (mu = 4, 228 frames, 225 degrees of freedom) at DEFAULT_LOOP_SPLIT_DT_FRACTION = 1000 x the
    explicit limit (9 ps): <E> - E_min and every component of the mean hand forces within 4 combined sigma of
    the exact sampler of the same measure (dnarod.rodbd.loopmc; measured with 3000 moves: 111.83(35) kT, the
    harmonic count 112.5). The default implicit step at this dt gives ~92 kT (docs/rod_bd.md), 20 kT off."""
    from dnarod.rodbd.lacloop import DEFAULT_LOOP_SPLIT_DT_FRACTION, thermal_loop

    s, res = thermal_loop("U", anisotropy=4.0, segment_bp=1, duration_ns=20.0, burn_in_ns=4.0, trajectories=4, seed=2,
                          integrator="split", mc_iterations=200, configurational_loads=True,
                          configurational_records=300)
    assert s["integrator"] == "split" and s["dt_ns"] == pytest.approx(DEFAULT_LOOP_SPLIT_DT_FRACTION * s["stability_limit_ns"])
    assert s["degrees_of_freedom"] == 225
    de, se = s["energy_above_minimum_kT"], s["energy_above_minimum_stderr_kT"]
    mc, mse = s["energy_above_minimum_mc_kT"], s["energy_above_minimum_mc_stderr_kT"]
    assert abs(de - mc) < 4 * math.hypot(se, mse) and se < 2.5 and mse < 1.5, (de, se, mc, mse)
    f, fse = np.array(s["hand_force_mean_pN"]), np.array(s["hand_force_stderr_pN"])
    fm, fmse = np.array(s["hand_force_mc_pN"]), np.array(s["hand_force_mc_stderr_pN"])
    assert np.all(np.abs(f - fm) < 4 * np.hypot(fse, fmse)), (f, fm, fse, fmse)
    fc, fcse = np.array(s["hand_force_configurational_pN"]), np.array(s["hand_force_configurational_stderr_pN"])
    assert np.all(np.abs(fc - fm) < 4 * np.hypot(fcse, fmse)), (fc, fm, fcse, fmse)
    assert int(res.fallbacks.sum()) <= 4 * len(res.times_ns)  # node parts redone as halves: rare


def test_split_same_on_one_and_two_threads_and_refusals(tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app

    model = _bp_rod(16, 4.0)
    x0, q0 = equilibrium_states(model, 3, seed=1)
    kw = dict(trajectories=3, seed=3, start=(x0, q0), record_every=5, integrator="split")
    a, b = (simulate(model, 40 * 300 * model.stability_limit_ns(), threads=t, **kw) for t in (1, 2))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.frames, b.frames)
    with pytest.raises(ValueError, match="open rods"):
        simulate(RodModel(n_segments=30, ring=True), 1.0, integrator="split")
    with pytest.raises(ValueError, match="adaptive=True is the noise-off implicit relaxation"):
        simulate(model, 1.0, integrator="split", noise=False, adaptive=True)
    r = CliRunner().invoke(app, ["rod", "bd", "--no-noise", "--integrator", "split", "--out", str(tmp_path / "a")])
    assert r.exit_code == 2 and "--integrator split: thermal runs only" in r.output
    r = CliRunner().invoke(app, ["rod", "bd", "--bc", "ring", "--integrator", "split", "--out", str(tmp_path / "b")])
    assert r.exit_code == 2 and "--integrator split: open rods only" in r.output
    r = CliRunner().invoke(app, ["lac", "bd", "--integrator", "split", "--hydrodynamics", "rpy", "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "--integrator split has the local drag only" in r.output
