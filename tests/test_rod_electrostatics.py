"""Electrostatics of the equilibrium rod (issue 6, rod part): the discretised functional, its force and
Jacobian, the BVP with the nonlocal load, continuation in the salt, phosphates from a PDB, reporting."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from dnarod.rod import solve
from dnarod.rod.continuation import continuation
from dnarod.electrostatics import (DEFAULT_CHARGE_SPACING_NM, DebyeHuckel, electrostatic_energy_kT,
                                   ionic_strength_family, node_weights, phosphate_charges, read_solution,
                                   rod_electrostatic_force, with_electrostatics)
from dnarod.electrostatics.examples import clamped_loop
from dnarod.rod import dna_model, ring_problem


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
    return clamped_loop()


def _central_differences(ef, s, r, h=1e-5, jacobian=False):
    """Central differences of the energy (-> gradient, (M, 3)) and optionally of the force (-> (M, 3, M, 3))."""
    grad = np.zeros_like(r)
    Jfd = np.zeros((len(s), 3, len(s), 3)) if jacobian else None
    for i in range(len(s)):
        for a in range(3):
            rp, rm = r.copy(), r.copy()
            rp[i, a] += h
            rm[i, a] -= h
            grad[i, a] = (ef.energy(s, rp) - ef.energy(s, rm)) / (2 * h)
            if jacobian:
                Jfd[:, :, i, a] = (ef.force(s, rp) - ef.force(s, rm)) / (2 * h)
    return grad, Jfd


def _footprint(s):
    # the charge switched off on 3 nm in the middle, as inside a protein footprint
    return np.where(np.abs(np.asarray(s) - 13.0) < 1.5, 0.0, -1.2)


@pytest.mark.parametrize("spacing", [None, DEFAULT_CHARGE_SPACING_NM])
@pytest.mark.parametrize("profile", [None, _footprint])
def test_force_is_minus_gradient_of_the_discretised_functional(profile, spacing):
    """Charges at the nodes and on the (default) charge grid; with q(s) = 0 in a footprint, too."""
    s, r = _helix(70, seed=3)
    dh = DebyeHuckel(10.0)
    src = np.array([[0.0, 0.0, -1.5], [1.0, 2.0, 3.0], [-2.0, 1.0, 4.0]])
    ef = rod_electrostatic_force(dh, charge_profile=profile, sources_nm=src,
                                 source_charges_e=np.array([-0.3, -0.5, 0.4]), charge_spacing_nm=spacing)
    f, w = ef.force(s, r), node_weights(s)
    grad, _ = _central_differences(ef, s, r)
    # central differences: truncation ~h^2 U''' and rounding ~1e-16 U / h, both below 1e-8 of |grad| here
    assert np.abs(w[:, None] * f + grad).max() < 1e-7 * np.abs(grad).max()
    if profile is not None:
        # no charge, no force: exactly inside the footprint with charges at the nodes; on the grid the node
        # force collects the point forces within two grid steps (hat average and its curvature correction)
        inside = np.abs(s - 13.0) < 1.5 - (0.0 if spacing is None else 2 * spacing + np.diff(s).max())
        assert inside.sum() >= 2 and np.all(f[inside] == 0.0)
        assert np.abs(f[~(np.abs(s - 13.0) < 1.5)]).min(axis=1).max() > 0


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


def test_straight_rod_self_energy_against_the_line_charge_double_integral():
    """Against l_B nu^2 int_b^min(L, r_c) (L - u) e^(-u/lambda) / u du, charges at the nodes (perturbed meshes)
    and on the charge grid (independent of the mesh by construction)."""
    dh = DebyeHuckel(10.0)
    L, b, k = 30.0, dh.exclude_nm, dh.kappa
    exact = dh.bjerrum_length_nm * dh.line_charge**2 * quad(lambda u: (L - u) * np.exp(-k * u) / u, b,
                                                             min(L, dh.cutoff_nm), limit=200)[0]
    def energy(M, spacing):
        s, _ = _helix(M, L, seed=M)
        r = np.zeros((M, 3))
        r[:, 2] = s
        return rod_electrostatic_force(dh, charge_spacing_nm=spacing).energy_forces_kT(s, r)[0]

    # nodes: the exclusion boundary integrated to second order with an Euler-Maclaurin end slope; measured
    # 5.6e-3, 1.1e-3, 2.2e-4, 4.4e-5 at 60, 120, 240, 480 nodes
    errs = [abs(energy(M, None) / exact - 1) for M in (60, 120, 240, 480)]
    assert errs[-1] < 1e-4 and all(e1 > 2.5 * e2 for e1, e2 in zip(errs, errs[1:]))
    # grid: the same energy on any mesh, within 1e-3 at the default spacing (measured 2.9e-4)
    eg = [energy(M, DEFAULT_CHARGE_SPACING_NM) for M in (60, 240, 480)]
    assert np.ptp(eg) < 1e-3 * eg[0] and abs(eg[-1] / exact - 1) < 1e-3
    assert abs(energy(240, DEFAULT_CHARGE_SPACING_NM / 4) / exact - 1) < 1e-4


def test_charge_grid_keeps_the_loop_energy(loop):
    """The default grid against a fine grid (0.02 nm) on the converged loop, 10-100 mM (~1e-3 of U)."""
    s, r = loop.s_nm, loop.r_nm
    for I in (10.0, 25.0, 100.0):
        dh = DebyeHuckel(I)
        fine = rod_electrostatic_force(dh, charge_spacing_nm=0.02).energy_forces_kT(s, r)[0]
        grid = rod_electrostatic_force(dh).energy_forces_kT(s, r)[0]
        assert abs(grid / fine - 1) < 1.5e-3, (I, grid, fine)   # measured 1.0e-3 at 100 mM (0.0024 kT)


def test_newton_converges_quadratically_with_the_nonlocal_jacobian(loop):
    """The collocation Newton matrix with the load blocks is the exact derivative of the residual.

    Checked twice: the Taylor remainder |R(Y + e v) - R(Y) - e J v| falls like e^2, and undamped Newton
    iterations with that matrix (no chord steps, which the production solver mixes in) converge
    quadratically, r_{k+1} <= C r_k^2.
    """
    import scipy.sparse.linalg as spla

    from dnarod.rod.discretisation import RodDiscretisation as Discretisation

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
    from dnarod.rod import SolverOptions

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
    with pytest.raises(ValueError, match="closed ring.*charge grid"):
        with_electrostatics(ring_problem(dna_model(26.0)), DebyeHuckel(10.0), charge_spacing_nm=None)
    with pytest.raises(ValueError, match="ends apart"):
        with_electrostatics(ring_problem(dna_model(26.0)).replace(closed=False), DebyeHuckel(10.0))
    with pytest.raises(ValueError, match="charge_spacing_nm"):
        rod_electrostatic_force(DebyeHuckel(10.0), charge_spacing_nm=0.0)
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
    # Stigter's effective charge, chosen on the command line
    js = tmp_path / "stigter.json"
    res = runner.invoke(app, ["rod", "solve", str(cfg), "--out", str(tmp_path / "st"), "--json", str(js),
                              "--ionic-strength-mM", "25", "--charge-model", "stigter"])
    assert res.exit_code == 0, res.output
    st = json.loads(js.read_text())
    from dnarod.electrostatics import stigter_charge_e_per_nm

    assert st["charge_model"] == "stigter" and st["line_charge_e_per_nm"] == pytest.approx(stigter_charge_e_per_nm(25))
    # 2.2 times Manning's charge: about 4.8 times its electrostatic energy (U ~ nu^2, the shape relaxes a little)
    assert 3.5 * s["energy_electrostatic_kT"] < st["energy_electrostatic_kT"] < 4.84 * s["energy_electrostatic_kT"]
    for bad, word in ((["--ionic-strength-mM", "-10"], "ionic_strength_mM"), (["--charge-model", "bare"], "ionic"),
                      (["--ionic-strength-mM", "10", "--charge-model", "stigter-1977"], "charge_model")):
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


# --- closed rings -----------------------------------------------------------------------------------------

def _circle(M: int, L: float, seed: int | None = None, wobble: float = 0.0):
    s = np.linspace(0.0, L, M)
    if seed is not None:
        rng = np.random.default_rng(seed)
        s[1:-1] += rng.uniform(-0.3, 0.3, M - 2) * L / M
    R = L / (2 * np.pi)
    ph = s / R
    rad = R * (1 + wobble * np.sin(3 * ph))
    r = np.c_[rad * np.sin(ph), R - rad * np.cos(ph), wobble * R * np.sin(2 * ph)]
    r[-1] = r[0]                                                     # the coincident end nodes of a ring
    return s, r


def test_circle_energy_against_an_independent_quadrature():
    """U of a circle = L l_B nu^2 int_b^(L/2) exp(-r(u)/lambda) / r(u) du, chord r(u) = (L/pi) sin(pi u / L):
    the periodic exclusion wraps across s = 0 = L (without it the energy differs by far more)."""
    L = 30.0
    dh = DebyeHuckel(25.0)
    k, lb, nu, b = dh.kappa, dh.bjerrum_length_nm, dh.line_charge, dh.exclude_nm
    chord = lambda u: L / np.pi * np.sin(np.pi * u / L)               # noqa: E731
    assert chord(L / 2) < dh.cutoff_nm
    exact = L * lb * nu**2 * quad(lambda u: np.exp(-k * chord(u)) / chord(u), b, L / 2, limit=200)[0]
    s, r = _circle(600, L, seed=2)           # fine enough that the polygon's own error (~h^2 / 8R) is < 1e-5
    errs = []
    for h in (0.68, 0.34, 0.17):
        ef = rod_electrostatic_force(dh, charge_spacing_nm=h, period_nm=L)
        errs.append(abs(ef.energy_forces_kT(s, r)[0] / exact - 1))
    # measured 3.7e-3, 2.3e-4, 5.6e-5 (U = 9.4926 kT): second order or better
    assert errs[1] < 1e-3 and errs[0] > 3 * errs[1] > 9 * errs[2]
    # the force on a circle is radial and uniform; each end node averages the density over its half of the
    # junction (tangential part ~ h / (3R)), the two together carry the radial force of the junction
    ef = rod_electrostatic_force(dh, period_nm=L)
    f, w = ef.force(s, r), node_weights(s)
    R = L / (2 * np.pi)
    out = (r - [0, R, 0]) / R
    fr = np.einsum("ij,ij->i", f, out)
    # a node's density is an average over its own (asymmetric, on this perturbed mesh) hat: the radial
    # direction of the hat's centroid, a tangential part of ~(centroid offset) / R, measured <= 3.7e-3
    assert np.ptp(fr[1:-1]) < 2e-3 * fr[1] and np.abs(f - fr[:, None] * out)[1:-1].max() < 5e-3 * fr[1]
    junction = w[0] * f[0] + w[-1] * f[-1]
    assert np.linalg.norm(junction - (w[0] + w[-1]) * fr[1] * out[0]) < 2e-3 * (w[0] + w[-1]) * fr[1]
    # an open rod on the same circle (no periodic exclusion): the ends interact across the junction
    assert abs(electrostatic_energy_kT(type("S", (), {"s_nm": s, "r_nm": r})(), dh) / exact - 1) > 0.05


def test_ring_force_is_minus_gradient_and_jacobian():
    L = 20.0
    s, r = _circle(60, L, seed=5, wobble=0.1)
    ef = rod_electrostatic_force(DebyeHuckel(10.0), period_nm=L, sources_nm=[[0.0, 4.0, 1.5]],
                                 source_charges_e=[0.5])
    f, w = ef.force(s, r), node_weights(s)
    J = ef.jacobian(s, r)
    grad, Jfd = _central_differences(ef, s, r, jacobian=True)
    assert np.abs(w[:, None] * f + grad).max() < 1e-7 * np.abs(grad).max()
    assert np.abs(J - Jfd).max() < 1e-7 * np.abs(Jfd).max()
    Lf, Rf = ef.jacobian_factors(s, r)
    assert np.abs(np.einsum("mar,rnb->manb", Lf, Rf) - J).max() < 1e-12 * np.abs(J).max()


def test_ring_bvp_with_electrostatics_stays_a_circle_under_hoop_tension():
    """The repelled circle is still an equilibrium: same shape and elastic energy, tension N.t = f_r R."""
    from dnarod.rod import ring_state

    L = 30.0
    m = dna_model(L)
    ring = ring_problem(m, 0.0)
    plain = solve(ring, lambda s: ring_state(m, 0.0, s))
    sol = solve(with_electrostatics(ring, DebyeHuckel(25.0)), plain)
    R = L / (2 * np.pi)
    d = np.linalg.norm(sol.r_nm - [0, R, 0], axis=1)
    assert np.abs(d - R).max() < 1e-4
    sm = sol.summary()
    assert sm["energy_elastic_kT"] == pytest.approx(plain.energy_kT, rel=1e-6)
    assert sm["energy_electrostatic_kT"] == pytest.approx(electrostatic_energy_kT(sol, DebyeHuckel(25.0)), rel=1e-12)
    f = sol.problem.model.external_force.force(sol.s_nm, sol.r_nm)
    fr = np.einsum("ij,ij->i", f, (sol.r_nm - [0, R, 0]) / d[:, None])
    T = np.einsum("ij,ij->i", sol.force_pN, sol.frames[2])
    assert np.allclose(T[1:-1], fr[1:-1] * R, rtol=1e-3) and fr.min() > 0


# --- continuation from lambda_D = 0 and back; reloading -------------------------------------------------------

def test_debye_fraction_continuation_from_zero_is_reversible(loop):
    """0 (infinite ionic strength) -> 1 -> 0 in lambda_D / lambda_D(10 mM) on one mesh: the same energies at the
    same p on the way down, and the plain loop again at p = 0.

    Down, each point is solved from the previous one (no predictor), then by the continuation driver. Its
    secant predictor with steps of 0.25 overshoots on the last step down (the shape hardly changes below
    p = 0.25, but the secant from p = 0.5 extrapolates the steep part), and Newton used to land on another
    equilibrium (47.8 kT instead of 35.9 kT); the driver now refuses a corrector that moves further than
    twice the predicted change, halves the step and comes back to the plain loop (checked for 0.25 and 0.125)."""
    from dnarod.rod import SolverOptions

    fam = ionic_strength_family(loop.problem, DebyeHuckel(10.0))
    fixed = SolverOptions(adapt=False)
    up = continuation(fam, 0.0, 1.0, loop, method="natural", step=0.25, stability=False, options=fixed)
    assert up.completed, up.message
    e_up = {round(pt.parameter, 9): pt.solution.energy_kT for pt in up.points}
    assert sorted(e_up) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert np.all(np.diff([e_up[p] for p in sorted(e_up)]) > 0)
    sol = up.last
    for p in (0.75, 0.5, 0.25, 0.0):
        sol = solve(fam(p), sol, fixed)
        assert abs(sol.energy_kT - e_up[p]) < 1e-9 * e_up[p], (p, sol.energy_kT, e_up[p])
    assert np.abs(sol.r_nm - loop.r_nm).max() < 1e-8 * loop.problem.model.length_nm
    assert sol.summary()["energy_electrostatic_kT"] == 0.0
    for step in (0.25, 0.125):
        down = continuation(fam, 1.0, 0.0, up.last, method="natural", step=step, stability=False, options=fixed)
        assert down.completed, down.message
        assert abs(down.last.energy_kT - loop.energy_kT) < 1e-9 * loop.energy_kT, (step, down.last.energy_kT)
    # and on the way: lambda_D -> 0 at p = 1e-9 (a cutoff 1e-8 nm) costs nothing and gives no interaction
    assert electrostatic_energy_kT(loop, fam(1e-9).model.external_force.dh) == 0.0


def test_hdf5_round_trip_restores_the_load(loop, tmp_path):
    """Save a loop solved with a footprint, fixed charges and Stigter's charge; the loaded solution carries the
    same load (same energy and force on its mesh) and re-solves in no Newton step."""
    src = np.array([[0.0, 0.0, -2.5], [0.5, 0.3, -3.0]])
    dh = DebyeHuckel(25.0, charge_model="stigter")
    prob = with_electrostatics(loop.problem, dh, charge_profile=_footprint, sources_nm=src,
                               source_charges_e=[-0.3, -0.3])
    sol = solve(prob, loop)
    path = sol.save_hdf5(tmp_path / "elec.h5")
    back = read_solution(path)
    ef0, ef1 = sol.problem.model.external_force, back.problem.model.external_force
    assert ef1.dh == dh and ef1.charge_spacing_nm == ef0.charge_spacing_nm
    np.testing.assert_array_equal(ef1.sources_nm, src)
    assert ef1.energy(back.s_nm, back.r_nm) == pytest.approx(ef0.energy(sol.s_nm, sol.r_nm), rel=1e-12)
    np.testing.assert_allclose(ef1.force(back.s_nm, back.r_nm), ef0.force(sol.s_nm, sol.r_nm), rtol=0, atol=1e-12)
    assert back.summary()["energy_electrostatic_kT"] == pytest.approx(sol.summary()["energy_electrostatic_kT"])
    again = solve(back.problem, back, adapt=False)
    assert again.energy_kT == pytest.approx(sol.energy_kT, rel=1e-9)
    assert again.diagnostics["newton_iterations"] <= 1
    rec = back.problem.meta["electrostatics"]
    assert rec["charge_model"] == "stigter" and rec["fixed_charges"] == 2
    # and it can be continued under the reloaded load: a 5 % stiffer twist keeps the load in the model
    from dnarod.rod.continuation import model_parameter

    C = float(back.problem.model.C)
    br = continuation(model_parameter(back.problem, "C"), C, 1.05 * C, back, method="natural", step=0.05 * C,
                      stability=False)
    assert br.completed, br.message
    last = br.last
    assert last.problem.model.external_force is ef1
    assert last.summary()["energy_electrostatic_kT"] == pytest.approx(
        electrostatic_energy_kT(last, dh, charge_profile=_footprint, sources_nm=src, source_charges_e=[-0.3, -0.3]),
        rel=1e-9)


def test_rod_reader_records_the_load_and_read_solution_rebuilds_it(loop, tmp_path):
    """The rod room's reader keeps only the load's record (``load_parameters``; rod does not import
    electrostatics); ``read_solution`` rebuilds the same load from it."""
    from dnarod.rod.solution import RodSolution

    dh = DebyeHuckel(25.0)
    sol = solve(with_electrostatics(loop.problem, dh, sources_nm=[[0.0, 0.0, -2.5]], source_charges_e=[-0.3]),
                loop)
    path = sol.save_hdf5(tmp_path / "rec.h5")
    plain = RodSolution.load_hdf5(path)
    assert plain.problem.model.external_force is None
    assert plain.load_parameters == plain.problem.meta["electrostatics"]
    back = read_solution(path)
    ef0, ef1 = sol.problem.model.external_force, back.problem.model.external_force
    assert ef1 is not None and ef1.dh == dh
    np.testing.assert_array_equal(ef1.sources_nm, [[0.0, 0.0, -2.5]])
    assert ef1.energy(back.s_nm, back.r_nm) == ef0.energy(sol.s_nm, sol.r_nm)
