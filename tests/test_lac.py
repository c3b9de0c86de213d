"""The lac repressor loop (issue 7): the Figure 3 pipeline, energies, sterics, CLI (the ends: test_lac_frames.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dnarod.geometry import quat_to_matrix
from dnarod.lac import elastic_loops, lac_ends, loop_report, solve_loop
from dnarod.rod.energy import energy_from_frames


@pytest.fixture(scope="module")
def loops():
    return {conv: elastic_loops(76, ends=lac_ends(2, conv)) for conv in ("extend", "ends")}


def _same_rotation(q, p):
    return min(np.max(np.abs(q - p)), np.max(np.abs(q + p)))


def test_boundary_conditions_satisfied(loops):
    for conv, st in loops.items():
        ends = lac_ends(2, conv)
        for k in "UO":
            sol = st[k][-1].solution
            q = sol.quaternion
            assert np.max(np.abs(sol.r_nm[0] - ends.start.r_nm)) < 1e-8
            assert np.max(np.abs(sol.r_nm[-1] - ends.end.r_nm)) < 1e-8
            assert _same_rotation(q[0], ends.start.q) < 1e-8
            # the O loop and the U loop differ by whole turns of the end: same clamp orientation
            assert _same_rotation(q[-1], ends.end.q) < 1e-7


def test_U_and_O_differ_by_one_link_and_are_stable(loops):
    for st in loops.values():
        U, O = st["U"][-1].solution, st["O"][-1].solution
        assert O.link_turns() - U.link_turns() == pytest.approx(1.0, abs=2e-5)
        assert U.excess_twist_turns() < 0 < O.excess_twist_turns()
        assert loop_report(U)["stable"] and loop_report(O)["stable"]


def test_U_lower_than_O_paper_claim(loops):
    """The paper's claim holds with the clamps at the model's terminal base pairs ("ends" convention)."""
    U, O = (loops["ends"][k][-1].solution.energy_kT for k in "UO")
    assert U < O, f"paper: U below O; dnarod ('ends' convention) gives U = {U:.2f} kT, O = {O:.2f} kT"


def test_U_O_order_flips_with_extension_documented(loops):
    """Measured disagreement (docs/lac.md): extending the LacA segments by 1.5 ideal steps each (the paper's
    76-bp bookkeeping) turns both clamps by 51 deg and makes O the lower loop. Fails if that ever changes."""
    U, O = (loops["extend"][k][-1].solution.energy_kT for k in "UO")
    assert O < U, f"documented: with 'extend', O ({O:.2f} kT) below U ({U:.2f} kT); update docs/lac.md"


def test_energy_consistency_and_recomputed_from_frames(loops):
    for k in "UO":
        sol = loops["ends"][k][-1].solution
        rep = loop_report(sol)
        assert rep["energy_total_kT"] == pytest.approx(rep["energy_elastic_kT"] + rep["energy_electrostatic_kT"], rel=1e-14)
        s = np.linspace(0.0, sol.s_nm[-1], 4001)
        r, q = sol.at(s)
        d = [quat_to_matrix(qq) for qq in q]
        R = np.stack(d)
        e = energy_from_frames(sol.problem.model, s, R[:, :, 0], R[:, :, 1], R[:, :, 2])["total"] / sol.kT
        assert e == pytest.approx(rep["energy_elastic_kT"], rel=2e-4)


def test_loops_point_away_and_report_contacts(loops):
    for k in "UO":
        rep = loop_report(loops["extend"][k][-1].solution)
        assert rep["points_away"]
        assert 2.0 < rep["min_self_distance_nm"] < 30.0
        assert rep["self_overlap"] is False  # the plain loops keep the 2-nm duplex clear of itself
        f = np.asarray(rep["end_forces_pN"])
        np.testing.assert_allclose(f[0] + f[1], 0.0, atol=1e-9)  # no distributed load: the hands' forces balance


def test_bending_split_of_the_lac_rod_and_its_report(loops):
    """The anisotropic rod keeps the chosen mean of (A1, A2) at kT 50 nm (rod.model.split_bending_rigidity), and
    every report says which mean (``bending_split``)."""
    from dnarod.lac import lac_model
    from dnarod.units import kT_pN_nm

    A = kT_pN_nm(298.15) * 50.0
    h = lac_model(76, anisotropy=4.0)
    assert float(h.A1) / float(h.A2) == pytest.approx(4.0, rel=1e-14)
    assert 2 * float(h.A1) * float(h.A2) / (float(h.A1) + float(h.A2)) == pytest.approx(A, rel=1e-14)
    a = lac_model(76, anisotropy=4.0, mean="arithmetic")
    assert 0.5 * (float(a.A1) + float(a.A2)) == pytest.approx(A, rel=1e-14)
    st = loops["extend"]["U"]
    assert [s.name for s in st][-1] == "d_anisotropy" and st[-1].info["bending_split"] == "harmonic"
    assert loop_report(st[-1].solution, stability=False)["bending_split"] == "harmonic"
    assert loop_report(st[0].solution, stability=False)["bending_split"] is None  # the isotropic ring: no split
    with pytest.raises(ValueError, match="mean"):
        lac_model(76, anisotropy=4.0, mean="geometric")


def test_bad_input_errors():
    with pytest.raises(ValueError, match="loop"):
        solve_loop("X")
    with pytest.raises(ValueError, match="length_bp"):
        solve_loop("U", length_bp=5)
    with pytest.raises(ValueError, match="convention"):
        lac_ends(2, "middle")
    with pytest.raises(ValueError, match="case"):
        lac_ends(7)


def test_cli_json_keys(tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app
    from dnarod.cli.lac import SOLVE_KEYS

    js = tmp_path / "u.json"
    res = CliRunner().invoke(app, ["lac", "solve", "--loop", "U", "--anisotropy", "1", "--json", str(js),
                                   "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    data = json.loads(js.read_text())
    assert set(SOLVE_KEYS) <= set(data)
    assert list(SOLVE_KEYS) == ["loop", "length_bp", "anisotropy", "bending_split", "ionic_strength_mM", "cap", "energy_total_kT",
                                "energy_elastic_kT", "energy_electrostatic_kT", "twist_turns", "writhe_turns",
                                "link_turns", "min_self_distance_nm", "stable", "end_forces_pN", "end_torques_pN_nm",
                                "elapsed_s"]
    assert data["anisotropy"] == 1.0 and data["ionic_strength_mM"] is None
    assert data["bending_split"] == "harmonic"
    assert (tmp_path / "out" / "lac_U_76bp.h5").exists()
    bad = CliRunner().invoke(app, ["lac", "solve", "--loop", "Q"])
    assert bad.exit_code == 2


@pytest.mark.slow
def test_electrostatics_100mM_with_operator_phosphates(reference_dir):
    """Stage (e) at 100 mM: total = elastic + electrostatic, and the shape is almost that of the uncharged loop
    (the paper: 100 mM is virtually indistinguishable from no electrostatics)."""
    pdb = reference_dir / "structures" / "lacR_tetramer_model_LacA.pdb"
    plain, p = solve_loop("U")
    sol, rep = solve_loop("U", ionic_strength_mM=100.0, phosphate_pdb=pdb)
    assert rep["details"]["phosphates"] is True
    assert rep["energy_electrostatic_kT"] > 0.0
    assert rep["energy_total_kT"] == pytest.approx(rep["energy_elastic_kT"] + rep["energy_electrostatic_kT"], rel=1e-14)
    # the solver's own total (bend + twist + load) is the same sum, computed independently by its quadrature
    assert sol.energy_kT == pytest.approx(rep["energy_total_kT"], rel=1e-3)
    r0, _ = plain.at(np.linspace(0, plain.s_nm[-1], 200))
    r1, _ = sol.at(np.linspace(0, sol.s_nm[-1], 200))
    assert np.max(np.linalg.norm(r1 - r0, axis=1)) < 0.3  # nm


def test_all_atom_pdb_of_the_loop(loops, tmp_path):
    from dnarod.lac import LOOP_SEQUENCE_76, write_all_atom_pdb

    sol = loops["extend"]["U"][-1].solution
    info = write_all_atom_pdb(sol, tmp_path / "u.pdb")
    assert info["n_bp"] == 77 and info["sequence"] == LOOP_SEQUENCE_76
    assert LOOP_SEQUENCE_76[5:10] == "TGTGA"  # CAP half-site TGTGA at loop bp 6-10 (J01636 1177-1181)
    assert (tmp_path / "u.pdb").read_text().count("ATOM") == info["n_atoms"]


def test_cli_scan_length(tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app

    js = tmp_path / "s.json"
    res = CliRunner().invoke(app, ["lac", "scan-length", "--loop", "O", "--from", "76", "--to", "78", "--json", str(js),
                                   "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    data = json.loads(js.read_text())
    assert [r["length_bp"] for r in data["rows"]] == [76, 77, 78]
    # the O loop is overwound: a longer rod between fixed clamps relaxes its excess twist
    e = [r["energy_elastic_kT"] for r in data["rows"]]
    assert e[0] > e[1] > e[2]
    # the plain O loop stays clear of itself (d_min ~7.6 nm): no length is flagged and both optima agree
    assert [r["self_overlap"] for r in data["rows"]] == [False] * 3 and data["self_overlap_bp"] == []
    assert data["optimal_feasible_length_bp"] == data["optimal_length_bp"] == 78
    assert (tmp_path / "lac_scan_O.png").exists()
    bad = CliRunner().invoke(app, ["lac", "scan-length", "--from", "90", "--to", "80"])
    assert bad.exit_code == 2 and "stop_bp" in bad.output


def test_all_atom_loops_do_not_clash_with_the_repressor_model(loops, reference_dir, tmp_path):
    """All-atom U and O loops (default 'extend' ends) against the LacA atoms: no heavy-atom pair closer than
    2.5 A with the bound operator DNA or the protein (non-bonded heavy atoms stay above ~3 A)."""
    from dnarod.lac import write_all_atom_pdb
    from dnarod.lac.sterics import CLASH_CUTOFF_A, contact_report, structure_atoms

    pdb = reference_dir / "structures" / "lacR_tetramer_model_LacA.pdb"
    assert CLASH_CUTOFF_A == 2.5
    for k in "UO":
        sol = loops["extend"][k][-1].solution
        rep = contact_report(sol, pdb)
        assert rep["clashing_loop_atoms_operator_dna"] == 0 and rep["clashing_loop_atoms_protein"] == 0
        assert rep["min_atom_distance_to_operator_dna_A"] > CLASH_CUTOFF_A
        assert rep["min_atom_distance_to_protein_A"] > CLASH_CUTOFF_A
        # the loop body (all but 3 bp at each end) keeps well clear of both
        assert rep["body_min_atom_distance_to_operator_dna_A"] > 8.0 and rep["body_min_atom_distance_to_protein_A"] > 8.0
        # the written PDB holds the same atoms: recompute the operator distance from the file (independent path)
        write_all_atom_pdb(sol, tmp_path / f"{k}.pdb")
        xyz = structure_atoms(tmp_path / f"{k}.pdb", ["A", "B"])
        op = structure_atoms(pdb, ["E", "F", "G", "H"])
        d = np.min(np.linalg.norm(xyz[:, None, :] - op[None, ::7, :], axis=-1))
        assert d >= rep["min_atom_distance_to_operator_dna_A"] - 1e-3


def test_sterics_bad_input(loops, tmp_path):
    from dnarod.lac.sterics import contact_report, structure_atoms

    with pytest.raises(ValueError, match="does not exist"):
        structure_atoms(tmp_path / "none.pdb", ["A"])
    with pytest.raises(ValueError, match="clash_cutoff_A"):
        contact_report(loops["extend"]["U"][-1].solution, tmp_path / "none.pdb", clash_cutoff_A=-1.0)


def test_centroid_offset_agrees_with_points_away(loops):
    from dnarod.lac import points_away
    from dnarod.lac.towards import centroid_offset_nm

    for k in "UO":
        sol = loops["extend"][k][-1].solution
        assert (centroid_offset_nm(sol) < 0) == points_away(sol)


@pytest.mark.slow
def test_push_towards_repressor_returns_to_the_loop(loops):
    """A loop pushed until its centroid is on the protein side costs elastic energy and, released, comes back to
    the loop it started from (no equilibrium pointing towards the repressor on the way)."""
    from dnarod.lac.towards import push_towards_repressor

    sol = loops["extend"]["O"][-1].solution
    r = push_towards_repressor(sol, target_offset_nm=0.5)
    assert r["reached"] and r["pushed"]["offset_nm"] >= 0.5
    assert r["pushed"]["energy_increase_kT"] > 5.0
    e = [x["energy_elastic_kT"] for x in r["rows"]]
    assert all(b > a for a, b in zip(e, e[1:]))  # the push only costs energy along the branch
    assert r["released"]["returns_to_start"] and r["released"]["offset_nm"] < 0
    with pytest.raises(ValueError, match="target_offset_nm"):
        push_towards_repressor(sol, target_offset_nm=0.0)


class _Hairpin:
    """Duck-typed solution: two straight legs ``gap_nm`` apart joined by a semicircle (a hairpin, open ends).

    Independent reference for :func:`min_self_distance_nm`: points more than 10 nm apart along the curve are
    closest across the legs, at exactly the leg gap (the semicircle is only 1.57 gap long; see the test)."""

    closed = False

    def __init__(self, gap_nm: float, leg_nm: float = 15.0) -> None:
        self.gap, self.leg = gap_nm, leg_nm
        self.arc = np.pi * gap_nm / 2
        self.s_nm = np.array([0.0, 2 * leg_nm + self.arc])

    def at(self, s):
        s = np.asarray(s, float)
        r = np.zeros((len(s), 3))
        a = s < self.leg
        r[a, 0] = self.leg - s[a]  # leg 1 along y = 0 towards x = 0
        c = (s >= self.leg) & (s <= self.leg + self.arc)
        th = (s[c] - self.leg) / (self.gap / 2)
        r[c, 0] = -(self.gap / 2) * np.sin(th)
        r[c, 1] = (self.gap / 2) * (1 - np.cos(th))
        b = s > self.leg + self.arc
        r[b, 0] = s[b] - self.leg - self.arc  # leg 2 back along y = gap
        r[b, 1] = self.gap
        return r, None


@pytest.mark.parametrize("gap, overlaps", [(3.0, False), (2.05, False), (1.2, True), (0.3, True)])
def test_min_self_distance_and_self_overlap_of_a_hairpin(gap, overlaps):
    """A hairpin whose legs are ``gap`` apart: d_min is the gap (to the sampling spacing), and the loop is flagged
    as passing through itself exactly when the gap is below the 2-nm DNA diameter."""
    from dnarod.lac import min_self_distance_nm, self_overlap

    h = _Hairpin(gap)
    d = min_self_distance_nm(h, points=801)
    assert d == pytest.approx(gap, abs=0.01)
    assert self_overlap(d) is overlaps


def test_self_overlap_flag_logic():
    from dnarod.lac import DNA_STERIC_DIAMETER_NM, self_overlap

    assert DNA_STERIC_DIAMETER_NM == 2.0
    assert self_overlap(0.96) is True  # the U + CAP loop at 76 bp (docs/lac.md)
    assert self_overlap(1.999) is True and self_overlap(2.0) is False and self_overlap(7.24) is False
    assert self_overlap(np.float64(1.0)) is True
    assert self_overlap(float("nan")) is None  # no pair far enough apart along the rod: undefined
    assert self_overlap(2.5, diameter_nm=3.0) is True
    with pytest.raises(ValueError, match="min_self_distance"):
        self_overlap(-0.1)
    with pytest.raises(ValueError, match="diameter_nm"):
        self_overlap(1.0, diameter_nm=0.0)


def test_first_local_minimum_of_a_scan():
    from dnarod.lac.figures import first_local_minimum

    rows = [{"length_bp": 76 + i, "energy_elastic_kT": e} for i, e in enumerate([5.0, 4.0, 3.0, 4.0, 5.0, 2.0])]
    assert first_local_minimum(rows)["length_bp"] == 78  # not the lower value further out (81 bp)
    assert first_local_minimum(rows[:3])["length_bp"] == 78  # still falling at the end: the last row
    with pytest.raises(ValueError, match="rows"):
        first_local_minimum([])


def test_report_marks_self_overlapping_lengths():
    """The Figure 4 report names the lengths whose loop passes through itself and the optimum without them."""
    from dnarod.lac.claims import overlap_note as _overlap_note, steric_word as _steric_word

    scan = {"self_overlap_bp": [88, 89, 90], "optimal_feasible_length_bp": 79, "optimal_feasible_energy_kT": 52.49}
    note = _overlap_note(scan)
    assert "88-90 bp" in note and "optimum 79 bp (52.49 kT)" in note and "sterically impossible" in note
    assert _overlap_note({"self_overlap_bp": []}) == ""
    assert "no sterically possible length" in _overlap_note({"self_overlap_bp": [77], "optimal_feasible_length_bp": None})
    assert _steric_word({"self_overlap": True}).startswith("NO") and _steric_word({"self_overlap": False}) == "yes"
    from dnarod.lac.claims import other_side_note as _other_side_note

    side = {"U": {"energy_plain_kT": 35.21, "energy_elastic_kT": 43.49, "min_self_distance_nm": 5.34, "self_overlap": False},
            "O": {"energy_plain_kT": 25.21, "energy_elastic_kT": 37.21, "min_self_distance_nm": 5.64, "self_overlap": False}}
    note = _other_side_note(side)
    assert "(+8.3)" in note and "(+12.0)" in note and "both sterically possible" in note and "more cheaply" in note
    side["U"]["self_overlap"] = True
    assert "both sterically possible" not in _other_side_note(side)


def test_length_scan_plot_marks_self_overlap(tmp_path, monkeypatch):
    """Figure 4c: self-overlapping points get a cross with one legend entry; the optimum star skips them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnarod import plot

    rows = [{"length_bp": n, "energy_elastic_kT": e, "self_overlap": n >= 79} for n, e in zip(range(76, 81), [5, 4, 3, 2, 1])]
    captured = {}
    orig = plot._save

    def grab(fig, path, dpi=150):
        captured["fig"] = fig
        return orig(fig, path, dpi)

    monkeypatch.setattr(plot, "_save", grab)
    # the second curve has no self_overlap key (rows of JSON files written before the flag existed)
    p = plot.lac_length_scan({"O + CAP": rows, "O": [{"length_bp": 76, "energy_elastic_kT": 9.0}]}, tmp_path / "s.png")
    assert p.exists()
    ax = captured["fig"].axes[0]
    cross = [ln for ln in ax.lines if ln.get_marker() == "x"]
    assert len(cross) == 1 and list(cross[0].get_xdata()) == [79, 80]
    stars = [ln for ln in ax.lines if ln.get_marker() == "*"]
    assert sorted(float(ln.get_xdata()[0]) for ln in stars) == [76.0, 78.0]  # 78: lowest without overlap
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels.count("passes through itself (d_min < 2 nm)") == 1
    plt.close(captured["fig"])
