"""Noise-off relaxation of free and start-clamped rods (``dnarod.rodbd.relax``, ``dnarod rod bd --temperature-K 0``):
from a seeded thermal start the rod reaches the exact zero-temperature state of the discrete model."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dnarod.rodbd import Clamp, RodModel
from dnarod.rodbd.adaptive import DEFAULT_ATOL_NM
from dnarod.rodbd.relax import exact_references, relax_rod, relaxation_time_ns
from dnarod.units import DNA_RISE_NM, intrinsic_twist_rad_per_nm

DS = 10 * DNA_RISE_NM
N = 10
CLAMP = Clamp((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def _twist() -> float:
    """The B-DNA twist per nm modulo one turn per segment (as ``rod bd``)."""
    w0, turn = intrinsic_twist_rad_per_nm(), 2 * math.pi / DS
    return w0 - turn * round(w0 / turn)


def _model(**kw) -> RodModel:
    return RodModel(n_segments=N, ds_nm=DS, kappa0_per_nm=(0.0, 0.0, _twist()), **kw)


@pytest.mark.parametrize("integrator", ["implicit", "explicit"])
def test_free_anisotropic_rod_relaxes_to_zero_energy_and_the_intrinsic_shape(integrator):
    """Free ends, A1 = 2 A2: from an exact 298-K state (~ (N - 1) 3/2 kT) to E = 0 and the intrinsic shape."""
    m = _model(A1_pN_nm2=2 * 150.0, A2_pN_nm2=150.0)
    s, _ = relax_rod(m, 10_000.0, seed=2, integrator=integrator)
    assert s["energy_initial_kT"] > 5 and s["energy_exact_kT"] == 0.0
    assert 0 <= s["energy_final_kT"] < 1e-8
    assert s["shape_rmsd_nm"] < 1e-5 and s["strain_deviation_max_per_nm"] < 1e-5
    assert s["temperature_K"] == 0.0 and s["steps_accepted"] > 0


def test_clamped_rod_under_tension_straightens():
    """Start clamped along z, end force F z: the straight rod (end at N ds z), E = 0, the clamp pulls with -F.
    10 us are ~20 times the slowest bending mode's decay time (~0.5 us for this 34-nm cantilever): explicit steps
    reach it to ~1e-8 nm from a ~10-nm deflection, the error-controlled implicit ones to a small part of atol_nm."""
    F = 2.0
    m = _model(clamp_start=CLAMP, end_force_pN=(0.0, 0.0, F))
    for integrator, tol_nm in (("explicit", 1e-6), ("implicit", 0.1 * DEFAULT_ATOL_NM)):
        s, _ = relax_rod(m, 10_000.0, seed=1, integrator=integrator)
        assert s["energy_initial_kT"] > 3
        assert np.allclose(s["end_position_nm"], [0.0, 0.0, N * DS], atol=tol_nm), s["end_position_nm"]
        # stiffness of the tip against a sideways shift ~ F / L: the clamp force's error follows the node error
        assert np.allclose(s["clamp_force_pN"], [0.0, 0.0, -F], atol=tol_nm * F / (N * DS) + 1e-9), s["clamp_force_pN"]
        assert np.allclose(s["clamp_torque_pN_nm"], 0.0, atol=tol_nm * F + 1e-9)
        assert abs(s["energy_final_kT"]) < (1e-9 if integrator == "explicit" else 1e-3)
        assert s["straight_rod_stable"] is True and s["energy_exact_kT"] == 0.0


def test_clamped_rod_with_end_torque_twists_by_T_L_over_C():
    """End torque T about the clamp axis: the straight rod twisted by T (N - 1/2) ds / C (the half joint at the
    clamp has ds/2), elastic energy T^2 (N - 1/2) ds / (2 C), the clamp torque -T; also with a tension. 30 us:
    without tension the slowest bending mode decays in ~ zeta_perp L^4 / (1.875^4 A) ~ 2 us."""
    T = 5.0
    for F in (0.0, 1.0):
        m = _model(clamp_start=CLAMP, end_torque_pN_nm=(0.0, 0.0, T), end_force_pN=(0.0, 0.0, F))
        leff = (N - 0.5) * DS
        angle, e_kT = T * leff / m.C_pN_nm2, T**2 * leff / (2 * m.C_pN_nm2) / m.kT
        for integrator, tol_nm in (("explicit", 1e-6), ("implicit", 0.1 * DEFAULT_ATOL_NM)):
            s, _ = relax_rod(m, 30_000.0, seed=3, integrator=integrator)
            # the angle to the node tolerance over one segment length; the energy to second order in it
            assert s["twist_angle_rad"] == pytest.approx(angle, abs=tol_nm / DS), (integrator, F)
            e_tol = max(1e-9, 10 * (tol_nm / DS) * e_kT)
            assert s["energy_final_kT"] == pytest.approx(e_kT, abs=e_tol), (integrator, F)
            assert s["clamp_torque_pN_nm"][2] == pytest.approx(-T, abs=tol_nm * T / DS + 1e-9)
            # sideways: the untensioned cantilever's bending mode decays in ~2.3 us (measured), so 30 us leave
            # ~1e-4 nm of the start's ~10-nm deflection (explicit); the twist relaxes much faster
            assert np.allclose(s["end_position_nm"], [0.0, 0.0, N * DS], atol=max(tol_nm, 0.1 * DEFAULT_ATOL_NM))
            assert s["twist_angle_exact_rad"] == pytest.approx(angle, rel=1e-12)
            assert s["energy_exact_kT"] == pytest.approx(e_kT, rel=1e-12)


def test_exact_references_and_bad_input():
    """Euler's clamped-free load decides whether the compressed straight rod is a reference; bad input is refused
    with the parameter and the range."""
    m = _model(clamp_start=CLAMP)
    fc = math.pi**2 * m.A2_pN_nm2 / (4 * (N * DS) ** 2)
    assert exact_references(m)["euler_critical_force_pN"] == pytest.approx(fc)
    below = exact_references(_model(clamp_start=CLAMP, end_force_pN=(0.0, 0.0, -0.5 * fc)))
    beyond = exact_references(_model(clamp_start=CLAMP, end_force_pN=(0.0, 0.0, -2 * fc)))
    assert below["straight_rod_stable"] is True and below["end_position_exact_nm"] == [0.0, 0.0, N * DS]
    assert beyond["straight_rod_stable"] is False and beyond["energy_exact_kT"] is None
    side = exact_references(_model(clamp_start=CLAMP, end_force_pN=(0.1, 0.0, 0.0)))
    assert side["end_position_exact_nm"] is None  # a sideways load bends the rod: no straight reference
    with pytest.raises(ValueError, match="stability limit"):
        relax_rod(m, 100.0, integrator="explicit", dt_ns=10 * m.stability_limit_ns())
    with pytest.raises(ValueError, match="duration_ns"):
        relax_rod(m, -1.0)
    with pytest.raises(ValueError, match="no equilibrium"):
        relax_rod(_model(end_torque_pN_nm=(0.0, 0.0, 1.0)), 100.0)
    with pytest.raises(ValueError, match="integrator"):
        relax_rod(m, 100.0, integrator="rk4")


def test_rod_bd_zero_temperature_cli(tmp_path):
    """`rod bd --bc clamped --temperature-K 0` writes the keys with their exact values; --no-noise is the same
    run; a negative temperature and an unstable explicit dt are one-line errors."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    base = ["rod", "bd", "--bc", "clamped", "--length-bp", "60", "--segment-bp", "10", "--force-pN", "1",
            "--torque-pN-nm", "3", "--seed", "4"]
    j = tmp_path / "a.json"
    r = CliRunner().invoke(app, base + ["--temperature-K", "0", "--json", str(j), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    s = json.loads(j.read_text())
    for k in ("length_bp", "segment_nm", "A1_pN_nm2", "A2_pN_nm2", "C_pN_nm2", "temperature_K", "dt_ns",
              "duration_us", "energy_initial_kT", "energy_final_kT", "energy_exact_kT", "steps_accepted",
              "steps_rejected", "end_position_nm", "end_position_exact_nm", "twist_angle_rad", "twist_angle_exact_rad",
              "clamp_force_pN", "clamp_force_exact_pN", "clamp_torque_pN_nm", "clamp_torque_exact_pN_nm"):
        assert k in s, k
    assert s["temperature_K"] == 0.0 and s["integrator"] == "implicit" and s["length_bp"] == 60
    assert s["duration_default"] and s["duration_us"] == pytest.approx(30 * s["relaxation_time_estimate_ns"] / 1e3)
    assert s["twist_angle_rad"] == pytest.approx(3 * 5.5 * DS / s["C_pN_nm2"], abs=1e-3)
    assert s["clamp_force_pN"][2] == pytest.approx(-1.0, abs=1e-4)
    j2 = tmp_path / "b.json"
    r = CliRunner().invoke(app, base + ["--no-noise", "--json", str(j2), "--out", str(tmp_path / "b")])
    assert r.exit_code == 0, r.output
    assert json.loads(j2.read_text())["energy_final_kT"] == s["energy_final_kT"]
    r = CliRunner().invoke(app, base + ["--temperature-K", "-5", "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "--temperature-K must be >= 0" in r.output
    r = CliRunner().invoke(app, base + ["--temperature-K", "0", "--integrator", "explicit", "--dt-ns", "5",
                                        "--out", str(tmp_path / "d")])
    assert r.exit_code == 2 and "dt_ns = 5 exceeds the explicit stability limit" in r.output


def test_relaxation_time_estimate_brackets_the_measured_decay():
    """The Euler-Bernoulli estimate of the slowest mode's decay time is 10-40 % below the measured decay of the
    noise-off energy (E ~ exp(-2 t / tau)) of a free and a clamped rod: the default duration (30 tau) suffices."""
    from dnarod.rodbd.dynamics import simulate
    from dnarod.rodbd.theory import clamped_equilibrium_states, equilibrium_states

    for clamp in (None, CLAMP):
        m = RodModel(n_segments=N, ds_nm=DS, kappa0_per_nm=(0.0, 0.0, 0.0), clamp_start=clamp)
        tau = relaxation_time_ns(m)
        x, q = (clamped_equilibrium_states if clamp else equilibrium_states)(m, 1, seed=5)
        r = simulate(m, 8 * tau, dt_ns=0.1 * m.stability_limit_ns(), start=(x[0], q[0]), noise=False,
                     integrator="implicit", adaptive=True, record_times_ns=[4 * tau, 8 * tau])
        e = r.energy_pN_nm[0]
        measured = 2 * 4 * tau / math.log(e[0] / e[1])
        assert 1.0 < measured / tau < 1.6, (clamp, measured, tau)


def test_rod_bd_zero_temperature_refuses_thermal_only_options(tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app

    base = ["rod", "bd", "--bc", "clamped", "--no-noise", "--length-bp", "60"]
    r = CliRunner().invoke(app, base + ["--checkpoint-ns", "5", "--out", str(tmp_path / "a")])
    assert r.exit_code == 2 and "--checkpoint-ns: thermal runs only" in r.output
    r = CliRunner().invoke(app, base + ["--hydrodynamics", "rpy", "--out", str(tmp_path / "b")])
    assert r.exit_code == 2 and "freely draining" in r.output
    r = CliRunner().invoke(app, base + ["--record-every", "5", "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "--record-every 5: thermal runs only" in r.output


def test_capped_implicit_relaxation_keeps_converging_with_time():
    """The largest step is MAX_STEP_TIMES x the slowest mode's decay time: the end state then approaches the exact
    one as the run grows (without the cap the slowest mode was reflected once its amplitude fell below the
    tolerance, and the end node stayed ~atol_nm off however long the run). Clamped rod with an end torque:
    measured end-node errors 2.8e-5 / 3e-7 nm at 30 / 3000 decay times."""
    m = _model(clamp_start=CLAMP, end_torque_pN_nm=(0.0, 0.0, 5.0))
    tau = relaxation_time_ns(m)
    errs = []
    for k in (30, 3000):
        s, r = relax_rod(m, k * tau, seed=1)
        assert r.adaptive["h_max_ns"][0] <= 2.0 * tau * (1 + 1e-9)
        errs.append(np.abs(np.subtract(s["end_position_nm"], s["end_position_exact_nm"])).max())
    assert errs[1] < 0.1 * errs[0] and errs[1] < 1e-3 * DEFAULT_ATOL_NM


def test_clamped_rod_with_salt_reports_no_exact_values_and_the_cli_does_not_fail(tmp_path):
    """Debye-Hueckel at 0 K: every clamped exact key is there and None (no closed form), and the CLI prints
    and writes its summary (it failed on the missing twist key)."""
    from typer.testing import CliRunner

    from dnarod.cli import app
    from dnarod.electrostatics import DebyeHuckel

    ref = exact_references(_model(clamp_start=CLAMP, electrostatics=DebyeHuckel(100.0)))
    for k in ("energy_exact_kT", "end_position_exact_nm", "twist_angle_exact_rad", "clamp_force_exact_pN",
              "clamp_torque_exact_pN_nm"):
        assert k in ref and ref[k] is None, k
    j = tmp_path / "s.json"
    r = CliRunner().invoke(app, ["rod", "bd", "--bc", "clamped", "--length-bp", "60", "--segment-bp", "10",
                                 "--temperature-K", "0", "--ionic-strength-mM", "100", "--json", str(j),
                                 "--out", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    s = json.loads(j.read_text())
    assert s["twist_angle_exact_rad"] is None and np.isfinite(s["energy_electrostatic_final_kT"])
    r = CliRunner().invoke(app, ["rod", "bd", "--bc", "clamped", "--length-bp", "60", "--segment-bp", "10",
                                 "--no-noise", "--temperature-K", "310", "--out", str(tmp_path / "t")])
    assert r.exit_code == 2 and "--no-noise with --temperature-K 310" in r.output
    r = CliRunner().invoke(app, ["rod", "bd", "--length-bp", "60", "--segment-bp", "10", "--atol-nm", "0.001",
                                 "--out", str(tmp_path / "u")])
    assert r.exit_code == 2 and "--atol-nm" in r.output


def test_an_hours_long_explicit_relaxation_is_refused_with_its_estimate():
    """The default duration grows as L^4 (30 decay times): a 2000-bp clamped rod at 10 bp would need ~1e10
    explicit segment-steps; refused up front with the estimate, the implicit path runs."""
    m = RodModel(n_segments=200, ds_nm=DS, kappa0_per_nm=(0.0, 0.0, _twist()), clamp_start=CLAMP)
    with pytest.raises(ValueError, match="segment-steps.*integrator='implicit'"):
        relax_rod(m, integrator="explicit")
