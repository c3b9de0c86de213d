"""Debye-Hueckel electrostatics against exact line-charge results and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import exp1, k0

from dnarod.electrostatics import (
    DebyeHuckel,
    bjerrum_length_nm,
    debye_length_nm,
    dna_charge_e_per_nm,
    line_charges,
    water_relative_permittivity,
)


def test_screening_constants():
    assert water_relative_permittivity(298.15) == pytest.approx(78.30, abs=0.02)
    # e^2 / (4 pi eps0 k_B) = 1.67101e-5 m K
    assert bjerrum_length_nm(298.15) == pytest.approx(1.67101e-5 / (78.303 * 298.15) * 1e9, rel=1e-4)
    # the familiar 0.304 / sqrt(I [M]) nm at 25 C (0.3038: docs/electrostatics.md, test_numbers_quoted_in_the_docs)
    for I in (10.0, 25.0, 100.0):
        assert debye_length_nm(I) == pytest.approx(0.304 / math.sqrt(I / 1000.0), rel=0.01)
    assert debye_length_nm(0.0) == math.inf
    # Manning: effective charge e / l_B
    assert dna_charge_e_per_nm("manning") == pytest.approx(1.0 / bjerrum_length_nm(), rel=1e-12)
    assert dna_charge_e_per_nm("bare") == pytest.approx(2 / 0.34)


@pytest.mark.parametrize("h", [0.2, 0.1, 0.05])
def test_parallel_lines_converge_to_k0(h):
    # energy per length of two parallel line charges: 2 l_B nu1 nu2 K0(d / lambda) kT
    dh = DebyeHuckel(25.0, cutoff_debye=40.0)
    lam, d = dh.debye_length_nm, 2.5
    L = 80 * lam
    s = np.arange(0.0, L + h / 2, h)
    x1 = np.c_[np.zeros_like(s), np.zeros_like(s), s]
    x2 = x1 + [d, 0, 0]
    q = line_charges(s, 1.0)
    mid = np.abs(s - L / 2) < 10 * lam
    e, _ = dh.external_energy_forces(x1[mid], q[mid], x2, q)
    exact = 2 * dh.bjerrum_length_nm * k0(d / lam)
    # trapezoidal quadrature of a kernel analytic in a strip of half-width ~d about the line converges
    # geometrically (error ~ exp(-2 pi d / h) < 1e-27 here): measured 1e-15 - 2e-14 at 10 / 25 / 100 mM
    assert e / q[mid].sum() == pytest.approx(exact, rel=1e-11)


def test_straight_rod_self_energy_matches_the_line_charge_result():
    # E_self / L = nu^2 l_B E1(delta / lambda) for a long rod with the |s - s'| < delta pairs excluded;
    # delta halfway between nodes makes the node sum the midpoint rule of that integral (second order)
    h = 0.04
    dh = DebyeHuckel(10.0, cutoff_debye=12.0, exclude_nm=50.5 * h)
    lam = dh.debye_length_nm
    s = np.arange(0.0, 120 * lam, h)
    x = np.c_[np.zeros_like(s), np.zeros_like(s), s]
    q = line_charges(s, dh.line_charge)
    e, f = dh.self_energy_forces(x, q, s)
    # subtract the end effects with two lengths: the difference is bulk only
    s2 = s[: len(s) // 2]
    e2, _ = dh.self_energy_forces(x[: len(s2)], q[: len(s2)], s2)
    per_length = (e - e2) / (s[-1] - s2[-1])
    assert per_length == pytest.approx(dh.line_charge**2 * dh.bjerrum_length_nm * exp1(50.5 * h / lam), rel=2e-3)
    # the middle of a straight rod feels no net force
    assert np.abs(f[len(s) // 2]).max() < 1e-9


def test_forces_are_minus_the_energy_gradient_and_jacobian():
    rng = np.random.default_rng(3)
    x = rng.random((60, 3)) * 8.0
    q = rng.random(60) - 0.4
    dh = DebyeHuckel(50.0, exclude_nm=0.0)
    e, f = dh.self_energy_forces(x, q)
    jac = dh.self_force_jacobian(x, q)
    h = 1e-6
    for i in (0, 31):
        for a in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, a] += h
            xm[i, a] -= h
            ep, fp = dh.self_energy_forces(xp, q)
            em, fm = dh.self_energy_forces(xm, q)
            assert -(ep - em) / (2 * h) == pytest.approx(f[i, a], rel=1e-6, abs=1e-9)
            np.testing.assert_allclose((fp - fm).ravel() / (2 * h), jac[:, 3 * i + a], rtol=1e-5, atol=1e-8)
    y = rng.random((10, 3)) * 8.0 + 10
    qy = rng.random(10)
    e, f = dh.external_energy_forces(x, q, y, qy)
    xp = x.copy()
    xp[5, 1] += h
    xm = x.copy()
    xm[5, 1] -= h
    fd = -(dh.external_energy_forces(xp, q, y, qy)[0] - dh.external_energy_forces(xm, q, y, qy)[0]) / (2 * h)
    assert fd == pytest.approx(f[5, 1], rel=1e-6)


def test_screening_limits():
    rng = np.random.default_rng(1)
    x = rng.random((50, 3)) * 10
    q = np.ones(50)
    # infinite ionic strength: no interaction at all
    e, f = DebyeHuckel(1e12).self_energy_forces(x, q)
    assert abs(e) < 1e-300 and not f.any()
    # lower salt, longer range, more repulsion
    energies = [DebyeHuckel(I).self_energy_forces(x, q)[0] for I in (100.0, 25.0, 10.0)]
    assert energies[0] < energies[1] < energies[2]


def test_bad_input():
    with pytest.raises(ValueError, match="ionic_strength_mM must be >= 0"):
        DebyeHuckel(-5.0)
    with pytest.raises(ValueError, match="temperature_K must be > 0"):
        DebyeHuckel(10.0, temperature_K=0.0)
    with pytest.raises(ValueError, match="charges need positions"):
        DebyeHuckel(10.0).self_energy_forces(None, np.ones(3))
    with pytest.raises(ValueError, match="charges_e must have shape"):
        DebyeHuckel(10.0).self_energy_forces(np.zeros((3, 3)), np.ones(4))
    with pytest.raises(ValueError, match="charge_model must be one of"):
        DebyeHuckel(10.0, charge_model="stigter-1977")
    with pytest.raises(ValueError, match="needs charge_e_per_nm"):
        DebyeHuckel(10.0, charge_model="user")


# --- the discrete chain (pivot MC and BD) ---------------------------------------------------------------

def _reweighted_r2(chain, dh, n, seed):
    """<R^2> with electrostatics by reweighting exact phantom samples with exp(-E_elec): a second algorithm."""
    from dnarod import _core
    from dnarod.wlc.bd import initial_configurations

    x = initial_configurations(chain, np.arange(n), seed=seed)
    e = np.asarray(_core.chain_elec_energy(x, dh.chain_kernel_args(chain.segment_nm), 0))
    w = np.exp(-(e - e.min()))
    r2 = np.sum((x[:, -1] - x[:, 0]) ** 2, axis=1)
    m = float(np.sum(w * r2) / w.sum())
    # delta-method standard error of the ratio estimator
    se = float(np.sqrt(np.sum(w**2 * (r2 - m) ** 2)) / w.sum())
    return m, se


def test_chain_electrostatics_pivot_and_bd_agree_with_reweighting():
    from dnarod.wlc import DiscreteWLC, r2_exact, sample_pivot
    from dnarod.wlc.bd import BeadRodModel, simulate

    chain = DiscreteWLC(100.0)
    dh = DebyeHuckel(2.0)  # lambda_D = 6.8 nm: a visible swelling
    ref, se = _reweighted_r2(chain, dh, 200_000, seed=5)
    phantom = r2_exact(10, 10.0, chain.mean_cos_bend)
    assert ref - phantom > 10 * se  # the interaction matters here
    mc = sample_pivot(chain, 100_000, seed=6, electrostatics=dh)
    assert abs(mc.r2_nm2.value - ref) < 4 * math.hypot(mc.r2_nm2.stderr, se), (mc.r2_nm2, ref, se)
    bd = simulate(BeadRodModel(chain, electrostatics=dh), 100.0, n_trajectories=16, seed=7)
    assert abs(bd.r2_nm2.value - ref) < 4 * math.hypot(bd.r2_nm2.stderr, se), (bd.r2_nm2, ref, se)


def test_chain_electrostatics_screening_limit():
    from dnarod import _core
    from dnarod.wlc import DiscreteWLC
    from dnarod.wlc.bd import initial_configurations

    x = initial_configurations(DiscreteWLC(100.0), np.arange(50), seed=1)
    e_high = np.asarray(_core.chain_elec_energy(x, DebyeHuckel(1e9).chain_kernel_args(10.0), 0))
    e_low = np.asarray(_core.chain_elec_energy(x, DebyeHuckel(10.0).chain_kernel_args(10.0), 0))
    assert np.all(np.abs(e_high) < 1e-12) and np.all(e_low >= 0) and e_low.max() > 0
    nq, qp, kappa, cutoff, lb, ex = DebyeHuckel(10.0).chain_kernel_args(10.0)
    assert nq * qp == pytest.approx(DebyeHuckel(10.0).line_charge * 10.0)
    assert ex == 1 and nq >= 2 * 10.0 / DebyeHuckel(10.0).debye_length_nm


# --- Stigter's effective charge ---------------------------------------------------------------------------

def _pb_amplitude_by_collocation(kappa_a: float, surface_field: float) -> float:
    """Second algorithm for the far-field amplitude: solve_bvp (collocation) of the PB equation in t = ln x,
    u_tt = x^2 sinh u, with the Gauss condition at the surface and the linear tail's Robin condition
    x u_x = -x K1(x) / K0(x) u at x = kappa a + 30, continued in the surface charge from a weak one."""
    from scipy.integrate import solve_bvp
    from scipy.special import k1

    xa, xf = kappa_a, kappa_a + 30.0
    t = np.linspace(np.log(xa), np.log(xf), 400)
    x = np.exp(t)
    y = np.vstack([1e-3 * k0(x), -1e-3 * x * k1(x)])
    for field in surface_field * np.geomspace(1e-3, 1.0, 12):
        sol = solve_bvp(lambda t, y: np.vstack([y[1], np.exp(2 * t) * np.sinh(y[0])]),
                        lambda ya, yb: np.array([ya[1] + xa * field, yb[1] + xf * k1(xf) / k0(xf) * yb[0]]),
                        t, y, tol=1e-8, max_nodes=100_000)
        assert sol.success, sol.message
        t, y = sol.x, sol.y
    xt = xa + 12.0                                           # in the linear tail: y = A K0(x)
    return float(sol.sol(np.log(xt))[0] / k0(xt))


def test_stigter_charge():
    from scipy.special import k1

    from dnarod.electrostatics import pb_far_field_amplitude, stigter_charge_e_per_nm

    lb = bjerrum_length_nm()
    # weakly charged cylinder: PB is linear, nu_eff = nu / (kappa a K1(kappa a)) (Debye-Hueckel cylinder)
    for I in (10.0, 100.0):
        ka = 1.0 / debye_length_nm(I)
        assert stigter_charge_e_per_nm(I, bare_e_per_nm=1e-4) / 1e-4 == pytest.approx(1 / (ka * k1(ka)), rel=1e-6)
    # DNA: shooting (the module) against collocation (solve_bvp) of the nonlinear PB equation
    for I in (10.0, 100.0):
        ka = 1.0 / debye_length_nm(I)
        field = 2 * lb * (2 / 0.34) / ka
        assert pb_far_field_amplitude(ka, field) == pytest.approx(_pb_amplitude_by_collocation(ka, field), rel=1e-4)
    nu = [stigter_charge_e_per_nm(I) for I in (10.0, 25.0, 100.0)]
    # nonlinear screening near the surface: far below the bare charge, above Manning's, rising with the salt
    assert dna_charge_e_per_nm("manning") < nu[0] < nu[1] < nu[2] < 2 / 0.34
    assert nu == pytest.approx([2.377, 3.079, 5.621], abs=2e-3)       # the values quoted in docs/electrostatics.md
    dh = DebyeHuckel(25.0, charge_model="stigter")
    assert dh.line_charge == pytest.approx(nu[1], rel=1e-12) and dh.describe()["charge_model"] == "stigter"
    with pytest.raises(ValueError, match="stigter.*ionic_strength_mM > 0"):
        DebyeHuckel(0.0, charge_model="stigter")
    with pytest.raises(ValueError, match="charge_model must be one of.*stigter"):
        DebyeHuckel(10.0, charge_model="debye")


def test_periodic_arclength_exclusion_on_a_circle():
    # K equal charges on a circle: with the periodic distance every charge has the same neighbours, so the
    # forces are radial and equal; open, the charges next to s = 0 = L lose their partners across the junction
    K, L = 60, 30.0
    R = L / (2 * np.pi)
    s = np.arange(K) * L / K
    x = np.c_[R * np.cos(s / R), R * np.sin(s / R), np.zeros(K)]
    q = np.full(K, -0.5)
    dh = DebyeHuckel(25.0)
    e, f = dh.self_energy_forces(x, q, s, period_nm=L)
    fr = np.einsum("ij,ij->i", f, x / R)
    assert np.allclose(fr, fr[0], rtol=1e-12) and fr[0] > 0
    assert np.abs(f - fr[:, None] * x / R).max() < 1e-12 * fr[0]
    e_open, f_open = dh.self_energy_forces(x, q, s)
    # open: the pairs across the junction with |s - s'| >= b but L - |s - s'| < b now interact (and are close)
    assert e_open > e and abs(np.einsum("ij,ij->i", f_open, x / R)[0] - fr[0]) > 0.1 * fr[0]
    with pytest.raises(ValueError, match="period_nm"):
        dh.self_energy_forces(x, q, s, period_nm=-1.0)


def test_wlc_cli_json_carries_the_energies(tmp_path):
    """``dnarod wlc bd`` (time averages of the frames) and ``wlc equilibrium --method pivot`` (reweighted exact
    samples) report energy_elastic_kT, energy_electrostatic_kT, debye_length_nm, ionic_strength_mM: two
    algorithms for the same ensemble agree; --charge-model stigter is accepted, unknown names are not."""
    import json

    from typer.testing import CliRunner

    from dnarod.cli import app

    runner = CliRunner()
    common = ["--length-lp", "2", "--lp-nm", "50", "--segment-nm", "10", "--ionic-strength-mM", "2",
              "--no-progress", "--seed", "3"]
    js = tmp_path / "bd.json"
    res = runner.invoke(app, ["wlc", "bd", *common, "--duration-us", "100", "--trajectories", "16",
                              "--record-ns", "100", "--out", str(tmp_path / "bd"), "--json", str(js)])
    assert res.exit_code == 0, res.output
    bd = json.loads(js.read_text())
    js = tmp_path / "eq.json"
    res = runner.invoke(app, ["wlc", "equilibrium", *common, "--method", "pivot", "--samples", "2000",
                              "--a-reac-nm", "5", "--out", str(tmp_path / "eq"), "--json", str(js)])
    assert res.exit_code == 0, res.output
    eq = json.loads(js.read_text())[0]
    for row in (bd, eq):
        for k in ("energy_elastic_kT", "energy_electrostatic_kT", "debye_length_nm", "ionic_strength_mM"):
            assert row[k] is not None, k
        assert row["ionic_strength_mM"] == 2.0 and row["debye_length_nm"] == pytest.approx(debye_length_nm(2.0))
        assert row["energy_electrostatic_kT"] > 0
    for k in ("energy_elastic_kT", "energy_electrostatic_kT"):
        se = math.hypot(bd[k.replace("_kT", "_stderr_kT")], eq[k.replace("_kT", "_stderr_kT")])
        assert abs(bd[k] - eq[k]) < 4 * se, (k, bd[k], eq[k], se)
    assert eq["energy_effective_samples"] > 1000
    js = tmp_path / "st.json"
    res = runner.invoke(app, ["wlc", "bd", "--length-lp", "2", "--ionic-strength-mM", "10", "--charge-model", "stigter",
                              "--duration-us", "2", "--trajectories", "2", "--no-progress", "--out",
                              str(tmp_path / "st"), "--json", str(js)])
    assert res.exit_code == 0, res.output
    from dnarod.electrostatics import stigter_charge_e_per_nm

    assert json.loads(js.read_text())["line_charge_e_per_nm"] == pytest.approx(stigter_charge_e_per_nm(10.0))
    for bad, word in ((["--ionic-strength-mM", "10", "--charge-model", "nonsense"], "charge_model"),
                      (["--charge-model", "bare"], "ionic-strength"),
                      (["--ionic-strength-mM", "10", "--charge-model", "user"], "charge_e_per_nm")):
        res = runner.invoke(app, ["wlc", "bd", "--duration-us", "1", "--no-progress", "--out", str(tmp_path / "b"),
                                  *bad])
        assert res.exit_code == 2 and word in res.output, res.output


def test_numbers_quoted_in_the_docs():
    """docs/electrostatics.md quotes the model's numbers in a table of (code expression, value): every value is
    the expression, evaluated in dnarod.electrostatics, rounded to the digits shown; the prose quotes the same."""
    import re
    from pathlib import Path

    import dnarod.electrostatics as E

    doc = (Path(__file__).resolve().parents[1] / "docs" / "electrostatics.md").read_text()
    block = doc.split("<!-- numbers: begin")[1].split("<!-- numbers: end -->")[0]
    rows = re.findall(r"^\| ([^|]+?) \| `([^`]+)` \| (-?[0-9.]+) \|$", block, flags=re.M)
    assert len(rows) == 13, rows
    names = {k: getattr(E, k) for k in E.__all__}
    quoted = {}
    for label, expr, value in rows:
        got = eval(expr, {"__builtins__": {}, "math": math, **names})  # noqa: S307 - the project's own doc
        decimals = len(value.split(".")[1]) if "." in value else 0
        assert abs(got - float(value)) <= 0.5 * 10.0**-decimals * (1 + 1e-9), (label, expr, got, value)
        quoted[label] = value
    # the prose states the same numbers
    assert f"l_B = {quoted['Bjerrum length l_B (nm)']} nm" in doc
    assert f"lambda_D = {quoted['lambda_D sqrt(I / M) (nm)']} / sqrt(I / M) nm" in doc
    assert f"eps_r = {quoted['relative permittivity of water eps_r']} at 25 C" in doc
    assert f"nu = e / l_B = **{quoted['Manning charge nu = e / l_B (e/nm)']} e/nm**" in doc
    assert f"xi = l_B / (0.17 nm) = {quoted['Manning parameter xi = l_B / (0.17 nm)']}" in doc
    for mM in ("100", "25", "10"):
        assert f"{quoted[f'Debye length at {mM} mM (nm)']} nm ({mM} mM)" in doc.replace("\n  ", " ")
