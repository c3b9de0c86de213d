"""Electrostatics of the equilibrium rod (issue 6, rod part): the discretised functional, its force and
Jacobian, the BVP with the nonlocal load, continuation in the salt, phosphates from a PDB, reporting."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from dnarod.bvp import solve
from dnarod.bvp.continuation import continuation, move_end
from dnarod.electrostatics import DebyeHuckel
from dnarod.geometry import quat_from_axis_angle, quat_mul
from dnarod.rod import BoundaryConditions, ClampedEnd, dna_model, ring_problem, ring_state
from dnarod.rod.electrostatics import (electrostatic_energy_kT, ionic_strength_family, node_weights,
                                       phosphate_charges, rod_electrostatic_force, with_electrostatics)


def _helix(M: int, L: float = 26.0, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    s = np.linspace(0.0, L, M)
    if seed is not None:  # a non-uniform mesh, like an adapted one
        rng = np.random.default_rng(seed)
        s[1:-1] += rng.uniform(-0.3, 0.3, M - 2) * L / M
    R, pitch = 3.0, 0.3
    t = s / np.hypot(R, pitch * R) * 0.95
    return s, np.stack([R * np.cos(t), R * np.sin(t), pitch * R * t], axis=1)


@pytest.fixture(scope="module")
def loop():
    """A bent clamped loop of 26 nm (ends 4.4 nm apart), from the ring by moving the end (no electrostatics)."""
    m = dna_model(26.0)
    ring = ring_problem(m, 0.0)
    q_end = quat_mul(ring.bc.start.q, quat_from_axis_angle([0.3, -0.5, 0.8], 1.0))
    target = BoundaryConditions(ring.bc.start, ClampedEnd([4.0, -1.5, 1.0], q_end))
    br = continuation(move_end(ring, target), 0.0, 1.0, lambda s: ring_state(m, 0.0, s), step=0.2,
                      stability=False)
    assert br.completed, br.message
    return br.last


def _footprint(s):
    # the charge switched off on 3 nm in the middle, as inside a protein footprint
    return np.where(np.abs(np.asarray(s) - 13.0) < 1.5, 0.0, -1.2)


@pytest.mark.parametrize("profile", [None, _footprint])
def test_force_is_minus_gradient_of_the_discretised_functional(profile):
    s, r = _helix(70, seed=3)
    dh = DebyeHuckel(10.0)
    src = np.array([[0.0, 0.0, -1.5], [1.0, 2.0, 3.0], [-2.0, 1.0, 4.0]])
    ef = rod_electrostatic_force(dh, charge_profile=profile, sources_nm=src,
                                 source_charges_e=np.array([-0.3, -0.5, 0.4]))
    f, w = ef.force(s, r), node_weights(s)
    h = 1e-5
    grad = np.zeros_like(r)
    for i in range(len(s)):
        for a in range(3):
            rp, rm = r.copy(), r.copy()
            rp[i, a] += h
            rm[i, a] -= h
            grad[i, a] = (ef.energy(s, rp) - ef.energy(s, rm)) / (2 * h)
    # central differences: truncation ~h^2 U''' and rounding ~1e-16 U / h, both below 1e-8 of |grad| here
    assert np.abs(w[:, None] * f + grad).max() < 1e-7 * np.abs(grad).max()
    if profile is not None:
        assert np.all(f[np.abs(s - 13.0) < 1.5] == 0.0)


def test_jacobian_matches_finite_differences_of_the_force():
    s, r = _helix(50, seed=4)
    dh = DebyeHuckel(25.0)
    ef = rod_electrostatic_force(dh, sources_nm=[[0.5, 0.0, -1.0]], source_charges_e=[-0.7])
    J = ef.jacobian(s, r)
    h = 1e-5
    Jfd = np.zeros_like(J)
    for j in range(len(s)):
        for a in range(3):
            rp, rm = r.copy(), r.copy()
            rp[j, a] += h
            rm[j, a] -= h
            Jfd[:, :, j, a] = (ef.force(s, rp) - ef.force(s, rm)) / (2 * h)
    assert np.abs(J - Jfd).max() < 1e-7 * np.abs(Jfd).max()


def test_straight_rod_self_energy_converges_at_second_order_on_nonuniform_meshes():
    """Against the line-charge double integral l_B nu^2 int_b^min(L, r_c) (L - u) e^(-u/lambda) / u du."""
    dh = DebyeHuckel(10.0)
    L, b, k = 30.0, dh.exclude_nm, dh.kappa
    exact = dh.bjerrum_length_nm * dh.line_charge**2 * quad(lambda u: (L - u) * np.exp(-k * u) / u, b,
                                                             min(L, dh.cutoff_nm), limit=200)[0]
    errs = []
    for M in (120, 240, 480):
        s, _ = _helix(M, L, seed=M)
        r = np.zeros((M, 3))
        r[:, 2] = s
        e = electrostatic_energy_kT(type("S", (), {"s_nm": s, "r_nm": r})(), dh)
        errs.append(abs(e / exact - 1))
    # second order: the error falls by ~4 per halving of h (the exclusion boundary is integrated exactly to h^2)
    assert errs[-1] < 5e-4
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0


def test_newton_converges_quadratically_with_the_nonlocal_jacobian(loop):
    """The collocation Newton matrix with the load blocks is the exact derivative of the residual.

    Checked twice: the Taylor remainder |R(Y + e v) - R(Y) - e J v| falls like e^2, and undamped Newton
    iterations with that matrix (no chord steps, which the production solver mixes in) converge
    quadratically, r_{k+1} <= C r_k^2.
    """
    import scipy.sparse.linalg as spla

    from dnarod.bvp.collocation import Discretisation

    fam = ionic_strength_family(loop.problem, DebyeHuckel(25.0))
    near = solve(fam(0.9), loop)
    disc = Discretisation(fam(1.0), near.scaled_mesh)
    Y = near.scaled_state.copy()
    R0, J = disc.residual(Y), disc.jacobian(Y)
    v = np.cos(np.arange(Y.size) * 0.37).reshape(Y.shape[1], Y.shape[0]).T * 1e-2
    Jv = J @ v.T.ravel()
    rem = [np.abs(disc.residual(Y + e * v) - R0 - e * Jv).max() for e in (1e-2, 5e-3)]
    assert 3.5 < rem[0] / rem[1] < 4.5
    res = [np.abs(R0).max()]
    for _ in range(5):
        Y = Y - spla.splu(disc.jacobian(Y)).solve(disc.residual(Y)).reshape(Y.shape[1], Y.shape[0]).T
        res.append(np.abs(disc.residual(Y)).max())
        if res[-1] < 1e-11:
            break
    res = np.array(res)
    assert res[-1] < 1e-10
    tail = res[res > 1e-11]
    assert len(tail) >= 3
    # measured 0.14, 2.5e-3, 8.4e-5, 2.9e-9, <1e-11: r_{k+1} / r_k^2 = 0.12, 14, 0.4; C = 50 still rejects any
    # linear rate > 0.005 at the last steps (a chord rate here is ~0.03-0.2)
    assert np.all(tail[1:] <= 50.0 * tail[:-1] ** 2)


def test_salt_dependence_of_the_loop(loop):
    """100 mM barely changes the loop; at 10 mM the energy rises; continuation is smooth and reversible."""
    L = loop.problem.model.length_nm
    out = {}
    for I in (100.0, 10.0):
        br = continuation(ionic_strength_family(loop.problem, DebyeHuckel(I)), 0.0, 1.0, loop,
                          method="natural", step=0.25, stability=False)
        assert br.completed, br.message
        out[I] = br
    s100, s10 = out[100.0].last, out[10.0].last
    d100 = np.linalg.norm(s100.at(loop.s_nm)[0] - loop.r_nm, axis=1)
    d10 = np.linalg.norm(s10.at(loop.s_nm)[0] - loop.r_nm, axis=1)
    e0 = loop.summary()["energy_elastic_kT"]
    # 100 mM: the elastic energy changes by < 0.5 %, and relaxing the loop in the field gains < 0.5 kT:
    # the shape change (measured 0.74 nm rms, the apex of this soft loop swinging) costs less than a thermal
    # fluctuation along the same mode; at 10 mM the displacement is more than twice as large (1.8 nm rms)
    assert abs(s100.summary()["energy_elastic_kT"] / e0 - 1) < 5e-3
    frozen = e0 + electrostatic_energy_kT(loop, DebyeHuckel(100.0))
    assert 0 < frozen - s100.energy_kT < 0.5
    assert np.sqrt(np.mean(d10**2)) > 2 * np.sqrt(np.mean(d100**2))
    # the energy rises with falling salt, electrostatic and total
    e100, e10 = s100.summary(), s10.summary()
    assert e10["energy_electrostatic_kT"] > e100["energy_electrostatic_kT"] > 0
    assert e10["energy_kT"] > e100["energy_kT"] > loop.energy_kT
    # smooth: the energies along the Debye-fraction branch are monotonic
    en = [pt.solution.energy_kT for pt in out[10.0].points]
    assert np.all(np.diff(en) > 0)
    # reversible, in the ionic strength itself: 100 -> 10 -> 100 mM on the fixed mesh of the 100 mM solution
    # comes back to it to the Newton tolerance (on one mesh, so no discretisation difference enters)
    from dnarod.bvp import SolverOptions

    fixed = SolverOptions(adapt=False)
    fam = ionic_strength_family(loop.problem, DebyeHuckel(100.0), parameter="ionic_strength_mM")
    down = continuation(fam, 100.0, 10.0, s100, method="natural", step=30.0, stability=False, options=fixed)
    assert down.completed, down.message
    assert abs(down.last.energy_kT / s10.energy_kT - 1) < 1e-3   # the adapted-mesh 10 mM result
    back = continuation(fam, 10.0, 100.0, down.last, method="natural", step=30.0, stability=False, options=fixed)
    assert back.completed, back.message
    assert np.array_equal(back.last.s_nm, s100.s_nm)
    assert np.abs(back.last.r_nm - s100.r_nm).max() < 1e-8 * L
    assert abs(back.last.energy_kT - s100.energy_kT) < 1e-9 * s100.energy_kT


def test_zero_debye_length_gives_no_interaction(loop):
    s, r = loop.s_nm, loop.r_nm
    ef = rod_electrostatic_force(None)
    assert np.all(ef.force(s, r) == 0) and ef.energy(s, r) == 0.0 and np.all(ef.jacobian(s, r) == 0)
    fam = ionic_strength_family(loop.problem, DebyeHuckel(10.0))
    sol = solve(fam(0.0), loop, adapt=False)
    # the plain solution again, to the Newton tolerance (1e-10 in scaled residual; measured 3e-9 nm)
    assert np.abs(sol.r_nm - loop.r_nm).max() < 1e-8 * loop.problem.model.length_nm
    assert sol.summary()["energy_electrostatic_kT"] == 0.0
    # lambda_D -> 0 continuously: the interaction vanishes like exp(-b / lambda_D)
    e = [electrostatic_energy_kT(loop, fam(p).model.external_force.dh) for p in (0.2, 0.1, 0.05)]
    assert e[0] > e[1] > e[2] >= 0 and e[2] < 1e-12


def test_summary_reports_elastic_and_electrostatic_parts(loop):
    dh = DebyeHuckel(25.0)
    sol = solve(with_electrostatics(loop.problem, dh), loop)
    sm = sol.summary()
    assert np.isclose(sm["energy_elastic_kT"] + sm["energy_electrostatic_kT"], sm["energy_kT"], rtol=1e-12)
    assert np.isclose(sm["energy_electrostatic_kT"], electrostatic_energy_kT(sol, dh), rtol=1e-12)
    assert loop.summary()["energy_electrostatic_kT"] == 0.0


def test_bad_input_gives_clear_errors(loop):
    with pytest.raises(ValueError, match="ionic_strength_mM"):
        DebyeHuckel(-1.0)
    with pytest.raises(ValueError, match="temperature_K"):
        DebyeHuckel(10.0, temperature_K=0.0)
    with pytest.raises(ValueError, match="positions"):
        rod_electrostatic_force(DebyeHuckel(10.0), source_charges_e=[-1.0])
    with pytest.raises(ValueError, match="source_charges_e"):
        rod_electrostatic_force(DebyeHuckel(10.0), sources_nm=[[0, 0, 0], [1, 0, 0]], source_charges_e=[-1.0])
    with pytest.raises(ValueError, match="open rod"):
        with_electrostatics(ring_problem(dna_model(26.0)), DebyeHuckel(10.0))
    with pytest.raises(ValueError, match="temperature_K"):
        with_electrostatics(loop.problem, DebyeHuckel(10.0, temperature_K=310.0))
    with pytest.raises(ValueError, match="parameter"):
        ionic_strength_family(loop.problem, DebyeHuckel(10.0), parameter="salt")
    with pytest.raises(ValueError, match="ionic_strength_mM"):
        ionic_strength_family(loop.problem, DebyeHuckel(10.0), parameter="ionic_strength_mM")(-5.0)


def test_phosphates_of_a_pdb(reference_dir):
    path = reference_dir / "structures" / "1cgp.pdb"
    if not path.is_file():
        pytest.skip("1cgp.pdb is absent")
    import gemmi

    x, q = phosphate_charges(path)
    # independent count: P atoms of DNA residues by a plain scan of the ATOM/HETATM records (first model)
    n = 0
    for line in path.read_text().splitlines():
        if line.startswith("ENDMDL"):
            break
        if line.startswith(("ATOM", "HETATM")) and line[12:16].strip() == "P" and line[17:20].strip() in (
                "DA", "DC", "DG", "DT", "A", "C", "G", "T") and line[16] in " A":
            n += 1
    assert len(x) == n > 0 and x.shape == (n, 3)
    # Manning: each phosphate carries -1/xi e, xi = l_B / 0.17 nm (about -0.24 e at 25 C)
    dh = DebyeHuckel(10.0)
    assert np.allclose(q, -dh.line_charge * 0.34 / 2) and -0.25 < q[0] < -0.23
    xb, qb = phosphate_charges(path, charge_model="bare")
    assert np.allclose(qb, -1.0) and np.allclose(xb, x)
    # positions in nm: neighbouring phosphates of a strand are ~0.6-0.7 nm apart
    st = gemmi.read_pdb(str(path), max_line_length=72)
    chain = next(ch.name for ch in st[0] if any(r.name.strip() in ("A", "C", "G", "T", "DA", "DC", "DG", "DT") for r in ch))
    xc, _ = phosphate_charges(path, chains=chain)
    step = np.linalg.norm(np.diff(xc, axis=0), axis=1)
    assert 0.5 < np.median(step) < 0.8
    with pytest.raises(ValueError, match="chains"):
        phosphate_charges(path, chains="ZZ")


_CFG = """
[model]
length_nm = 26.0
[initial]
type = "ring"
[bc]
end_r_nm = [4.0, -1.5, 1.0]
end_q = [-0.376691494617588, 0.7917679872081037, -0.1712234066443582, 0.4493211739193873]
[[continuation]]
parameter = "move_end"
steps = 5
"""


def test_cli_rod_solve_with_ionic_strength(tmp_path):
    import json

    from typer.testing import CliRunner

    from dnarod.cli import app

    runner = CliRunner()
    cfg = tmp_path / "loop.toml"
    cfg.write_text(_CFG)
    out = {}
    for tag, extra in (("plain", []), ("salt", ["--ionic-strength-mM", "25", "--charge-model", "manning"])):
        js = tmp_path / f"{tag}.json"
        res = runner.invoke(app, ["rod", "solve", str(cfg), "--out", str(tmp_path / tag), "--json", str(js), *extra])
        assert res.exit_code == 0, res.output
        out[tag] = json.loads(js.read_text())
    p, s = out["plain"], out["salt"]
    assert p["energy_electrostatic_kT"] == 0.0 and p["ionic_strength_mM"] is None and p["debye_length_nm"] is None
    assert np.isclose(p["energy_elastic_kT"], p["energy_kT"])
    assert s["ionic_strength_mM"] == 25.0 and np.isclose(s["debye_length_nm"], 1.922, atol=2e-3)
    assert np.isclose(s["energy_elastic_kT"] + s["energy_electrostatic_kT"], s["energy_kT"], rtol=1e-12)
    assert s["energy_electrostatic_kT"] > 0 and s["energy_kT"] > p["energy_kT"]
    assert s["stages"][-1]["parameter"] == "electrostatics"
    # the same through the TOML table
    cfg2 = tmp_path / "loop2.toml"
    cfg2.write_text(_CFG + "[electrostatics]\nionic_strength_mM = 25.0\nsteps = 4\n")
    js = tmp_path / "toml.json"
    res = runner.invoke(app, ["rod", "solve", str(cfg2), "--out", str(tmp_path / "toml"), "--json", str(js)])
    assert res.exit_code == 0, res.output
    assert np.isclose(json.loads(js.read_text())["energy_kT"], s["energy_kT"], rtol=1e-6)
    for bad, word in ((["--ionic-strength-mM", "-10"], "ionic_strength_mM"), (["--charge-model", "bare"], "ionic"),
                      (["--ionic-strength-mM", "10", "--charge-model", "stigter"], "charge_model")):
        res = runner.invoke(app, ["rod", "solve", str(cfg), "--out", str(tmp_path / "bad"), *bad])
        assert res.exit_code == 2 and word in res.output, res.output


def test_loop_with_fixed_charges_balances_forces(loop):
    """Global balance of the solved loop: N(L) - N(0) = -sum_i w_i f_i, and the self-interaction alone sums to
    zero (Newton's third law, pair by pair), so only the fixed charges move the end forces apart."""
    # two rows of "phosphates" 2 nm beyond each clamp, continuing the loop's end tangents
    r, t = loop.r_nm, loop.frames[2]
    d = 2.0 + 0.34 * np.arange(6)
    src = np.concatenate([r[0] - np.outer(d, t[0]), r[-1] + np.outer(d, t[-1])])
    q = np.full(len(src), -0.238)
    dh = DebyeHuckel(25.0)
    br = continuation(ionic_strength_family(loop.problem, dh, sources_nm=src, source_charges_e=q), 0.0, 1.0, loop,
                      method="natural", step=0.25, stability=False)
    assert br.completed, br.message
    sol = br.last
    ef = sol.problem.model.external_force
    f, w = ef.force(sol.s_nm, sol.r_nm), node_weights(sol.s_nm)
    N = sol.force_pN
    total = (w[:, None] * f).sum(axis=0)
    assert np.allclose(N[-1] - N[0], -total, atol=1e-8 * np.abs(N).max())
    self_only = rod_electrostatic_force(dh)
    assert np.abs((w[:, None] * self_only.force(sol.s_nm, sol.r_nm)).sum(axis=0)).max() < 1e-10 * np.abs(f).max()
    # like charges beyond the clamps repel the loop: the electrostatic energy exceeds the self part alone
    assert sol.summary()["energy_electrostatic_kT"] > electrostatic_energy_kT(sol, dh) > 0
