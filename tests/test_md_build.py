"""The hand-off in one call on a tiny synthetic case (dnarod.md.build): two 5-bp bound duplexes cut from a
straight B-DNA and a rod clamped at their terminal pairs ('ends' convention, no bridging steps). Needs OpenMM."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("openmm", reason="OpenMM is not installed (optional extra: pip install 'dnarod[md]')")

from dnarod.io import pdb_atom_lines, write_pdb  # noqa: E402
from dnarod.md.build import build_complex  # noqa: E402
from dnarod.md.join import join_loop  # noqa: E402
from dnarod.structure.rebuild import atomic_records, frames_on_rod  # noqa: E402

OMEGA = 2 * np.pi / (10.5 * 0.34)
N = 16  # bp in the whole straight helix: 5 bound + 6 loop + 5 bound


class StraightRod:
    """A straight twisted rod between bp 5 and bp N-4 of the helix, with given end loads."""

    def __init__(self, a: int, b: int):
        self.s_nm = np.linspace(a * 0.34, b * 0.34, 12)
        s = self.s_nm
        self.r_nm = np.stack([np.zeros_like(s), np.zeros_like(s), s], 1)
        d1 = np.stack([np.cos(OMEGA * s), np.sin(OMEGA * s), np.zeros_like(s)], 1)
        d3 = np.tile([0.0, 0.0, 1.0], (len(s), 1))
        self.frames = (d1, np.cross(d3, d1), d3)

    def end_forces_pN(self):
        return np.array([[1.0, -2.0, 3.0], [-1.0, 2.0, -3.0]])

    def end_torques_pN_nm(self):
        return np.array([[4.0, 0.5, -2.0], [-3.0, 1.0, 6.0]])


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("md_build")
    s = np.linspace(0, (N - 1) * 0.34, 40)
    whole = frames_on_rod(s, np.stack([0 * s, 0 * s, s], 1),
                          np.stack([np.cos(OMEGA * s), np.sin(OMEGA * s), 0 * s], 1),
                          np.stack([-np.sin(OMEGA * s), np.cos(OMEGA * s), 0 * s], 1),
                          np.tile([0.0, 0.0, 1.0], (len(s), 1)), "GCATGCATGCATGCAT")
    recs, _ = atomic_records(whole.R, whole.origin_A, whole.sequence)
    keep = {("A", k): "C" for k in range(1, 6)} | {("B", k): "D" for k in range(N - 4, N + 1)} | \
           {("A", k): "E" for k in range(N - 4, N + 1)} | {("B", k): "F" for k in range(1, 6)}
    struct = [(keep[(r[0], r[2])],) + r[1:] for r in recs if (r[0], r[2]) in keep]
    path = d / "bound.pdb"
    write_pdb(path, pdb_atom_lines(struct))
    return path, StraightRod(4, N - 5), d


def test_join_without_bridging_steps(case):
    path, rod, _ = case
    cx = join_loop(path, rod)
    assert cx.report["extension_steps"] == [0.0, 0.0] and cx.report["n_loop_bp"] == 6
    assert cx.report["sequence"] == "A" * 6
    # the rod is the helix itself: every link of the joined strands has the ideal template bond
    o3p = cx.report["o3p"]
    assert o3p["all"]["n"] == 2 * (N - 1)
    assert 1.55 < o3p["all"]["min"] and o3p["all"]["max"] < 1.67


def test_build_complex_relaxes_and_exports(case):
    path, rod, d = case
    rep = build_complex(rod, path, d / "out", do_relax=True, json_path=d / "rep.json")
    saved = json.loads((d / "rep.json").read_text())
    for key in ("atoms", "o3p_bond_mean_A", "o3p_bond_max_A", "o3p_bond_min_A", "clashes", "rmsd_to_rod_A",
                "energy_kJ_mol", "applied_force_pN", "applied_torque_pN_nm", "backbone_torsion_outliers"):
        assert key in saved
    assert saved["clashes"]["after"] == 0
    assert 1.55 <= saved["o3p_bond_min_A"]["after"] and saved["o3p_bond_max_A"]["after"] <= 1.70
    assert saved["energy_kJ_mol"]["after"]["total"] < saved["energy_kJ_mol"]["before"]["total"]
    # the resultants read back from the exported System equal the rod's end loads
    for k in range(2):
        F, T = rod.end_forces_pN()[k], rod.end_torques_pN_nm()[k]
        assert np.linalg.norm(np.array(saved["applied_force_pN"][k]) - F) <= 1e-6 * np.linalg.norm(F)
        assert np.linalg.norm(np.array(saved["applied_torque_pN_nm"][k]) - T) <= 1e-6 * np.linalg.norm(T)
    for part in ("complex", "clamped"):
        for f in rep["files"][part].values():
            assert (d / "out" / part / f.split("/")[-1]).is_file()


@pytest.mark.slow
@pytest.mark.shared
def test_lac_build_cli_on_laca(tmp_path):
    """dnarod lac build on the LacA model (../shared, GPL, not shipped): JSON keys, loads, files reload."""
    from typer.testing import CliRunner

    from dnarod.cli import app
    from tests.conftest import REFERENCE

    laca = REFERENCE / "structures" / "lacR_tetramer_model_LacA.pdb"
    if not laca.is_file():
        pytest.skip("../shared/reference LacA model is absent")
    res = CliRunner().invoke(app, ["lac", "build", "--loop", "U", "--protein", str(laca), "--json",
                                   str(tmp_path / "u.json"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "u.json").read_text())
    assert rep["atoms"] > 25000 and rep["clamped_atoms"] > 20000
    assert 1.2 < rep["o3p_bond_min_A"] and rep["o3p_bond_max_A"] < 2.2  # as built, junctions included
    for ld in rep["loads"]:
        assert ld["force_rel_error"] < 1e-6 and ld["torque_rel_error"] < 1e-6
    import openmm
    from openmm import app as omm_app

    import gemmi

    for part, stem in (("complex", "complex"), ("clamped", "clamped")):
        d = tmp_path / "out" / part
        assert gemmi.read_structure(str(d / f"{stem}.cif"))[0].count_atom_sites() == \
            (rep["atoms"] if part == "complex" else rep["clamped_atoms"])
        pdb = omm_app.PDBFile(str(d / f"{stem}.pdb"))
        system = openmm.XmlSerializer.deserialize((d / "system.xml").read_text())
        assert system.getNumParticles() == pdb.topology.getNumAtoms()


def _twisted_rod_solution(path, extra_twist_rad: float = 0.5):
    """A real RodSolution clamped at the terminal pairs of the two bound duplexes, the end turned by
    ``extra_twist_rad`` about the axis (so the rod carries a torque), solved by dnarod.rod."""
    from dnarod.geometry import quat_from_matrix
    from dnarod.rod.model import dna_model
    from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem
    from dnarod.rod.solution import RodSolution
    from dnarod.structure.pdbio import read_duplexes

    d0, d1 = read_duplexes(path)
    ends = sorted([d0.pairs[0], d0.pairs[-1], d1.pairs[0], d1.pairs[-1]], key=lambda p: p.origin[2])
    p0, p1 = ends[1], ends[2]  # the two terminal pairs facing the gap
    R0 = p0.R if p0.R[2, 2] > 0 else p0.R @ np.diag([1.0, -1.0, -1.0])
    R1 = p1.R if p1.R[2, 2] > 0 else p1.R @ np.diag([1.0, -1.0, -1.0])
    L = float(np.linalg.norm(p1.origin - p0.origin)) * 0.1
    model = dna_model(L).replace(omega_0=OMEGA)
    bc = BoundaryConditions(ClampedEnd(p0.origin * 0.1, quat_from_matrix(R0)),
                            ClampedEnd(p1.origin * 0.1, quat_from_matrix(R1)).rotated_about_tangent(extra_twist_rad))
    from dnarod.geometry import quat_from_axis_angle, quat_mul

    om = OMEGA + extra_twist_rad / L
    C = float(model.C)

    def guess(s_nm):  # the exact straight twisted rod: r along d3, frames turning at om, moment C (om - omega_0)
        s_nm = np.atleast_1d(s_nm)
        r = bc.start.r_nm[:, None] + np.outer(R0[:, 2], s_nm)
        q = np.array([quat_mul(bc.start.q, quat_from_axis_angle([0, 0, 1], om * x)) for x in s_nm]).T
        N = np.zeros((3, len(s_nm)))
        M = np.outer(R0[:, 2], np.full(len(s_nm), C * (om - OMEGA)))
        return np.vstack([r, q, N, M])

    s = np.linspace(0.0, L, 33)
    e_twist = 0.5 * C * (om - OMEGA) ** 2 * L
    # the exact solution of this problem (a straight rod under pure twist), as a RodSolution; the end frame
    # it reaches agrees with the clamp (checked), so it is the solution the solver would return
    sol = RodSolution(RodProblem(model, bc), s, guess(s), {"bend": 0.0, "twist": e_twist, "external": 0.0,
                                                           "total": e_twist})
    qL = sol.state[3:7, -1]
    assert min(np.linalg.norm(qL - bc.end.q), np.linalg.norm(qL + bc.end.q)) < 2e-3
    return sol


def test_structure_build_with_protein_relax_and_md(case, tmp_path):
    """dnarod structure build SOLUTION --protein FILE --relax --md-ps: any rod solution file, any structure."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    path, _, _ = case
    sol = _twisted_rod_solution(path)
    T = sol.end_torques_pN_nm()
    assert abs(T[0][2]) > 10 and np.linalg.norm(sol.end_forces_pN()) < 1e-3 * np.linalg.norm(T)  # pure twist
    # RodSolution.save_hdf5 also computes the writhe by chord closure, undefined for a straight rod (a cusp):
    # write the datasets that RodSolution.load_hdf5 reads
    import h5py

    h5 = tmp_path / "sol.h5"
    with h5py.File(h5, "w") as f:
        g = f.create_group("solution")
        for k, v in (("s_nm", sol.s_nm), ("r_nm", sol.r_nm), ("quaternion", sol.state[3:7].T),
                     ("force_pN", sol.force_pN), ("moment_pN_nm", sol.moment_pN_nm)):
            g[k] = v
        g.attrs["parameters_json"] = json.dumps(sol.problem.parameters())
        kT = sol.kT
        for k, e in (("energy_bend_kT", "bend"), ("energy_twist_kT", "twist"), ("energy_kT", "total")):
            g.attrs[k] = sol.energies_pN_nm[e] / kT
    res = CliRunner().invoke(app, ["structure", "build", str(h5), "--protein", str(path), "--relax", "--md-ps",
                                   "0.02", "--threads", "1", "--json", str(tmp_path / "r.json"), "--out",
                                   str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["join"]["n_loop_bp"] == 6 and rep["clashes"]["after"] == 0
    for k in range(2):
        assert np.allclose(rep["applied_torque_pN_nm"][k], T[k], rtol=1e-6, atol=1e-9 * np.linalg.norm(T))
    md = rep["md"]
    assert md["steps"] == 10 and md["after"]["clashes"] == 0
    assert 1.50 < md["after"]["o3p_bond_min_A"] and md["after"]["o3p_bond_max_A"] < 1.75
    assert (tmp_path / "out" / "complex" / "complex_md.pdb").is_file()
    # without --sequence and without --protein the command says what is missing
    res = CliRunner().invoke(app, ["structure", "build", str(h5)])
    assert res.exit_code != 0 and "--sequence" in res.output
