"""CAP's volume as a load carried by the loop (issue 15 s. 2): a rigid body attached to the rod at a site
(:mod:`dnarod.sterics.attached`): derivatives through the placement, internal forces, no contact -> no change,
and the lac O + CAP loop at 76 bp with CAP pushed off the repressor (1CGP and the LacA model from
../shared/reference/structures; skipped when absent)."""

from pathlib import Path

import numpy as np
import pytest
from shapes import hairpin

from dnarod.sterics import CONTACT_TOLERANCE_NM, contact_report, steric_force
from dnarod.sterics.attached import AttachedCloud
from dnarod.sterics.protein import SphereCloud
from dnarod.units import DNA_STERIC_DIAMETER_NM

D = DNA_STERIC_DIAMETER_NM
REF = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "structures"
LACA, CGP = REF / "lacR_tetramer_model_LacA.pdb", REF / "1cgp.pdb"
needs_files = pytest.mark.skipif(not (CGP.is_file() and LACA.is_file()),
                                 reason="1cgp.pdb or the LacA model not in ../shared/reference/structures")


def _hairpin(s, rng):
    return hairpin(s, rng, radius_nm=1.5, lift_nm=0.3)


def _setup(partner: bool):
    """A hairpin rod carrying a body at its U-turn (s 12-16.7 nm): two of the body's spheres press on the first
    leg (s ~ 4-5 nm), one on a fixed partner sphere; the body's reference is the turn itself, displaced."""
    rng = np.random.default_rng(3)
    s = np.sort(np.concatenate([[0, 25.0], rng.uniform(0, 25.0, 90)]))
    r = _hairpin(s, rng)
    site = np.linspace(12.0, 12.0 + np.pi * 1.5, 12)
    Y = np.array([np.interp(site, s, r[:, d]) for d in range(3)]).T
    rot = np.array([[np.cos(0.3), -np.sin(0.3), 0], [np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]])
    X = (Y - 7.0) @ rot.T + 0.05 * rng.standard_normal(Y.shape)          # the body frame: a rigid motion away
    body_lab = np.array([[4.2, -1.6, 0.1], [5.0, -1.7, -0.1], [8.0, -4.0, 0.0]])
    body = (body_lab - 7.0) @ rot.T                                       # same rigid motion as the reference
    partners = [SphereCloud([[8.0, -5.8, 0.2], [9.5, -5.0, 0.0]], [0.8, 0.6], "wall")] if partner else []
    cap = AttachedCloud(body, [1.0, 0.9, 1.2], X, site, (10.0, 19.0), partners=partners, label="CAP")
    return s, r, steric_force(stiffness=1e3, obstacles=[cap], self_contact=False)


@pytest.mark.parametrize("partner", [False, True])
def test_cap_term_force_and_jacobian_match_finite_differences(partner):
    s, r, st = _setup(partner)
    src = {c["source"] for c in st.contacts(s, r)}
    assert src == ({"attached", "attached-partner"} if partner else {"attached"})
    f, J, w = st.force(s, r), st.jacobian(s, r), st._geometry(s)["w"]
    # the site nodes receive force through the placement, the touched leg directly
    site_nodes = (s > 12.5) & (s < 16)
    assert np.abs(f[site_nodes]).max() > 1.0
    rng = np.random.default_rng(5)
    eps = 1e-6
    for i in np.concatenate([rng.choice(np.nonzero(site_nodes)[0], 4, replace=False),
                             rng.choice(np.nonzero((s > 3) & (s < 6))[0], 3, replace=False)]):
        for a in range(3):
            rp, rm = r.copy(), r.copy()
            rp[i, a] += eps
            rm[i, a] -= eps
            dU = (st.energy(s, rp) - st.energy(s, rm)) / (2 * eps)
            assert -dU == pytest.approx(f[i, a] * w[i], rel=1e-6, abs=1e-6)    # virtual work: f w = -dU/dr
            Jd = (st.force(s, rp) - st.force(s, rm)) / (2 * eps)
            assert np.abs(Jd - J[:, :, i, a]).max() < 1e-5 * (1 + np.abs(Jd).max())


@pytest.mark.parametrize("partner", [False, True])
def test_batched_hessian_is_the_one_at_a_time_difference(partner):
    """The vectorised Hessian (all perturbed gradients at once) against the loop over terms() (same step)."""
    s, r, st = _setup(partner)
    g = st._geometry(s)
    x = np.asarray(g["P"] @ r)
    (body,) = st.obstacles
    cand = body.candidates(x, g["sigma"], D)
    S, H = body.hessian_blocks(x, cand, g["c"], D, st.stiffness)
    S0, H0 = body.hessian_blocks_reference(x, cand, g["c"], D, st.stiffness)
    assert np.array_equal(S, S0) and len(S) > 12
    # the two differ by rounding only: eps * |g| / step ~ 1e-16 * 1e3 / 1e-6 relative to |H| ~ 1e3 (measured 5e-9)
    assert np.abs(H - H0).max() < 1e-7 * np.abs(H0).max()


def test_cap_internal_forces_cancel_and_the_partner_push_is_carried():
    for partner in (False, True):
        s, r, st = _setup(partner)
        g, t = st._evaluate(s, r)
        x, F = np.asarray(g["P"] @ r), t["F"]
        scale = np.abs(F).sum()
        (term,) = [tm for _, tm in t["attached"]]
        push = np.zeros(3)
        torque = np.zeros(3)
        for _, i, fi, _ in term["partners"]:
            push += fi.sum(axis=0)
            torque += np.cross(term["centres"][i], fi).sum(axis=0)
        # the body and the rod push each other: no net force or torque; only the partner's push remains
        assert np.linalg.norm(F.sum(axis=0) - push) < 1e-11 * scale
        assert np.linalg.norm(np.cross(x, F).sum(axis=0) - torque) < 1e-10 * scale * np.abs(x).max()
        assert (np.linalg.norm(push) > 1.0) == partner


def test_without_contact_the_cap_load_changes_nothing():
    from dnarod.geometry import quat_from_axis_angle
    from dnarod.rod.model import dna_model
    from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem
    from dnarod.rod.solver import solve
    from dnarod.sterics import with_sterics

    q = quat_from_axis_angle([0, 1, 0], np.pi / 2)                      # d3 = +x, clamped at 0, free at 10 nm
    p = RodProblem(dna_model(10.0), BoundaryConditions(ClampedEnd([0, 0, 0], q), None))
    plain = solve(p)
    site = np.linspace(2.0, 8.0, 7)
    X = np.stack([site, 0.3 * np.sin(site), np.zeros(7)], axis=1)
    body = AttachedCloud([[5.0, 6.0, 0.0], [3.0, 5.5, 1.0]], [1.0, 1.5], X, site, (1.0, 9.0), label="CAP")
    st = solve(with_sterics(p, obstacles=[body], self_contact=False), plain)
    assert np.array_equal(st.s_nm, plain.s_nm)
    assert np.abs(st.state - plain.state).max() < 1e-12
    rep = contact_report(st)
    assert rep["contacts"] == [] and rep["cap_clearance_nm"] > 1.0


def test_cap_load_beside_electrostatics():
    """The CAP body and the Debye-Hueckel load together (a CombinedLoad, as with_cap_load builds it for a loop with
    electrostatics): the summed Jacobian factors are the finite differences of the summed force; far apart, the
    combined solve is the electrostatic-only solve and its load the sum of the two single loads (CAP's is zero)."""
    from dnarod.electrostatics import DebyeHuckel, rod_electrostatic_force, with_electrostatics
    from dnarod.electrostatics.examples import clamped_loop
    from dnarod.rod.solver import solve
    from dnarod.sterics import CombinedLoad, load_energies_kT, with_sterics

    s, r, st = _setup(True)
    st = st.with_stiffness(1.0)                                             # forces of the electrostatic size
    el = rod_electrostatic_force(DebyeHuckel(25.0))
    comb = CombinedLoad((el, st))
    M = len(s)
    Lf, Rf = comb.jacobian_factors(s, r)
    J = (Lf.reshape(3 * M, -1) @ Rf.reshape(-1, 3 * M)).reshape(M, 3, M, 3)
    rng = np.random.default_rng(7)
    site_nodes, leg = np.nonzero((s > 12.5) & (s < 16))[0], np.nonzero((s > 3) & (s < 6))[0]
    assert 0.1 < np.abs(el(s, r)).max() / np.abs(st(s, r)).max() < 10       # both loads matter here
    for i in np.concatenate([rng.choice(site_nodes, 2, replace=False), rng.choice(leg, 2, replace=False)]):
        for a in range(3):
            rp, rm = r.copy(), r.copy()
            rp[i, a] += 1e-6
            rm[i, a] -= 1e-6
            Jd = (comb(s, rp) - comb(s, rm)) / 2e-6
            assert np.abs(Jd - J[:, :, i, a]).max() < 1e-5 * (1 + np.abs(Jd).max())
    loop = clamped_loop()
    pe = with_electrostatics(loop.problem, DebyeHuckel(100.0))
    only_el = solve(pe, loop)
    site = np.linspace(2.0, 8.0, 7)
    X = np.stack([site, 0.3 * np.sin(site), np.zeros(7)], axis=1)
    far = AttachedCloud([[40.0, 40.0, 0.0], [38.0, 40.0, 1.0]], [1.0, 1.5], X, site, (1.0, 9.0), label="CAP")
    both = solve(with_sterics(pe, obstacles=[far], self_contact=False), only_el)
    assert isinstance(both.problem.model.external_force, CombinedLoad)
    # the same problem (the penalty is exactly zero): equal to the extra Newton step from a converged state
    # (measured 1.6e-10 in the state, whose internal forces are ~30 pN)
    assert np.array_equal(both.s_nm, only_el.s_nm)
    assert np.abs(both.state - only_el.state).max() < 1e-10 * np.abs(only_el.state).max()
    f_both = both.problem.model.external_force(both.s_nm, both.r_nm)
    f_sum = only_el.problem.model.external_force(both.s_nm, both.r_nm) + sterics_of_force(both)
    assert np.abs(f_both - f_sum).max() < 1e-12 * np.abs(f_both).max()
    e = load_energies_kT(both)
    assert e["contact"] == 0.0 and e["electrostatic"] == pytest.approx(load_energies_kT(only_el)["electrostatic"], rel=1e-12)


def sterics_of_force(sol):
    from dnarod.sterics import sterics_of

    return sterics_of(sol.problem)(sol.s_nm, sol.r_nm)


@needs_files
def test_o_cap_76_with_cap_volume_clears_the_repressor_and_balances():
    from dnarod.lac import solve_loop
    from dnarod.bvp.options import SolverOptions
    from dnarod.lac.volume import cap_clearance, solve_with_cap_volume

    plain, _ = solve_loop("O", cap=True)
    before = cap_clearance(plain, CGP, LACA)
    assert before["cap_to_repressor_nm"] < -0.4 and not before["cap_sterically_possible"]   # the check fails
    # tol 1e-8: the torque balance is the collocation's, 5.8e-5 relative at the default 1e-6, 7.6e-6 at 1e-8
    sol = solve_with_cap_volume(plain, CGP, LACA, options=SolverOptions(tol=1e-8))
    rep = contact_report(sol)
    assert rep["within_tolerance"]
    assert rep["cap_clearance_nm"] >= -CONTACT_TOLERANCE_NM
    assert rep["attached_clearance_nm"]["CAP"]["rod"] >= -CONTACT_TOLERANCE_NM
    srcs = {c["source"] for c in rep["contacts"]}
    assert "attached-partner" in srcs
    # independently: the check's own placement (Hermite centreline, cap_volume) on the solved loop
    after = cap_clearance(sol, CGP, LACA)
    assert after["cap_sterically_possible"]
    assert min(after["cap_to_loop_nm"], after["cap_to_repressor_nm"]) >= -CONTACT_TOLERANCE_NM - 2e-3
    # the whole rod: clamps + contact-grid forces (self, repressor, CAP through its site) balance
    st = sol.problem.model.external_force
    g, t = st._evaluate(sol.s_nm, sol.r_nm)
    x, Fp = np.asarray(g["P"] @ sol.r_nm), t["F"]
    N, M, r = sol.force_pN, sol.moment_pN_nm, sol.r_nm
    Fsum = -N[0] + N[-1] + Fp.sum(0)
    Tsum = -M[0] - np.cross(r[0], N[0]) + M[-1] + np.cross(r[-1], N[-1]) + np.cross(x, Fp).sum(0)
    Fc, Tc = np.abs(Fp).sum(), np.linalg.norm(np.cross(x, Fp), axis=1).sum()
    assert Fc > 10.0
    assert np.linalg.norm(Fsum) < 1e-8 * Fc
    assert np.linalg.norm(Tsum) < 2e-5 * Tc
    # the pushed loop costs elastic energy and keeps its linking-number class
    assert sol.energy_kT > plain.energy_kT + 1.0
    assert sol.link_turns() == pytest.approx(plain.link_turns(), abs=1e-3)


@needs_files
def test_lac_solve_cli_with_the_cap_load(tmp_path):
    """U + CAP at 76 bp: the checked loop passes through CAP (0.87 nm); with the load CAP pushes the loop away."""
    import json

    from typer.testing import CliRunner

    from dnarod.cli import app

    js = tmp_path / "u.json"
    res = CliRunner().invoke(app, ["lac", "solve", "--loop", "U", "--cap", "--sterics", "--protein-pdb", str(LACA),
                                   "--cap-pdb", str(CGP), "--cap-load", "--json", str(js)])
    assert res.exit_code == 0, res.output
    d = json.loads(js.read_text())
    assert d["cap_load"] is True and d["cap_clearance_nm"] >= -CONTACT_TOLERANCE_NM
    assert d["cap_volume"]["cap_sterically_possible"] and d["cap_volume"]["cap_to_loop_nm"] > -0.03
    cap = [c for c in d["contacts"] if c["source"] == "attached"]
    assert cap and cap[0]["obstacle"] == "CAP" and cap[0]["s1_nm"] > (30 - 2) * 0.34 and cap[0]["force_pN"] > 1.0
    assert d["link_turns"] == pytest.approx(7.0, abs=1e-3)
    assert d["details"]["within_tolerance"] is True
    # the CAP segment's share is that of the loaded loop (it was the sterics-only loop's, 85.06 kT in all)
    split = d["details"]["energy_elastic_inside_cap_kT"] + d["details"]["energy_elastic_outside_cap_kT"]
    assert split == pytest.approx(d["energy_elastic_kT"], abs=0.05)
    # the CLI takes the one-pass CAP-load solve (no sterics-only report in between, issue 15 s. 6's cost): the same
    # loop as the two-step path, solve_loop with sterics and then with_cap_load
    from dnarod.lac import solve_loop
    from dnarod.lac.volume import with_cap_load

    _, one = with_cap_load(*solve_loop("U", cap=True, sterics=True, protein_pdb=LACA, cap_pdb=CGP), CGP, LACA)
    assert set(one) >= set(d) - {"details"}
    for k in ("energy_elastic_kT", "energy_total_kT", "writhe_turns", "link_turns", "cap_clearance_nm", "d_min_nm",
              "min_self_distance_nm", "end_forces_pN", "end_torques_pN_nm", "stable"):
        assert np.ravel(one[k]).tolist() == pytest.approx(np.ravel(d[k]).tolist(), rel=1e-12, abs=1e-12), k
    assert [(c["source"], c["force_pN"]) for c in one["contacts"]] == \
        [(c["source"], pytest.approx(c["force_pN"], rel=1e-12)) for c in d["contacts"]]
    for k in ("cap_to_loop_nm", "cap_to_repressor_nm", "cap_to_operator_dna_nm", "cap_sterically_possible"):
        assert one["cap_volume"][k] == pytest.approx(d["cap_volume"][k], rel=1e-12, abs=1e-12), k
    assert one["cap_load"] is True
    for k in ("energy_elastic_inside_cap_kT", "penetration_nm"):
        assert one["details"][k] == pytest.approx(d["details"][k], rel=1e-12), k
    assert one["details"]["within_tolerance"] is True and one["details"]["citation"] == d["details"]["citation"]
    assert [(g["name"], g["energy_kT"]) for g in one["details"]["stages"]] == \
        [(g["name"], pytest.approx(g["energy_kT"], rel=1e-12)) for g in d["details"]["stages"]]
    bad = CliRunner().invoke(app, ["lac", "solve", "--loop", "U", "--cap", "--cap-load"])
    assert bad.exit_code != 0 and "--cap-load needs" in bad.output


def test_attached_cloud_bad_input():
    X = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.0]])
    with pytest.raises(ValueError, match="collinear"):
        AttachedCloud([[0, 0, 0]], [1.0], [[0, 0, 0], [1, 0, 0], [2, 0, 0.0]], [0, 1, 2], (0, 3))
    with pytest.raises(ValueError, match="site_s_nm"):
        AttachedCloud([[0, 0, 0]], [1.0], X, [0, 2, 1], (0, 3))
    with pytest.raises(ValueError, match="exclude_nm"):
        AttachedCloud([[0, 0, 0]], [1.0], X, [0, 1, 2], (3, 1))
    with pytest.raises(ValueError, match="radii"):
        AttachedCloud([[0, 0, 0]], [-1.0], X, [0, 1, 2], (0, 3))
    with pytest.raises(TypeError, match="partners"):
        AttachedCloud([[0, 0, 0]], [1.0], X, [0, 1, 2], (0, 3), partners=[object()])
    body = AttachedCloud([[0, 0, 0]], [1.0], X, [0, 1, 30.0], (0, 3))
    s = np.linspace(0, 10.0, 11)
    with pytest.raises(ValueError, match="beyond the rod"):
        steric_force(obstacles=[body]).force(s, np.stack([s, 0 * s, 0 * s], axis=1))
