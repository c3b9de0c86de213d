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
