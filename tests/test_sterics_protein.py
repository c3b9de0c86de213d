"""A protein's volume as a steric obstacle (issue 15 s. 2): residue spheres of a PDB, their k-d tree contacts
against brute force, the lac loop with the repressor's volume and CAP's volume on the loop (LacA model and
1CGP from ../shared/reference/structures; skipped when absent)."""

from pathlib import Path

import numpy as np
import pytest

from dnarod.sterics import steric_force
from dnarod.sterics.protein import ATOM_RADIUS_NM, SphereCloud, residue_spheres
from dnarod.units import ANGSTROM_NM, DNA_STERIC_DIAMETER_NM

D = DNA_STERIC_DIAMETER_NM
REF = Path(__file__).resolve().parent.parent.parent / "shared" / "reference" / "structures"
LACA, CGP = REF / "lacR_tetramer_model_LacA.pdb", REF / "1cgp.pdb"
needs_cgp = pytest.mark.skipif(not CGP.is_file(), reason="1cgp.pdb not in ../shared/reference/structures")
needs_laca = pytest.mark.skipif(not LACA.is_file(), reason="LacA model not in ../shared/reference/structures")


@needs_cgp
def test_residue_spheres_cover_every_heavy_atom():
    from dnarod.structure.pdbio import read_structure

    cl = residue_spheres(CGP, ("A", "B"))
    atoms = np.array([(a.pos.x, a.pos.y, a.pos.z) for ch in read_structure(CGP)[0] if ch.name in "AB"
                      for res in ch if res.name != "HOH" for a in res if a.element.name not in ("H", "D")]) * ANGSTROM_NM
    # every atom lies at least the margin inside some residue sphere (an independent all-pairs check)
    d = np.linalg.norm(atoms[:, None] - cl.centres_nm[None], axis=-1) - cl.radii_nm[None]
    assert d.min(axis=1).max() <= -ATOM_RADIUS_NM + 1e-9
    assert 380 < len(cl) < 420                                     # two CAP monomers, ~200 residues each
    with pytest.raises(ValueError, match="chains must be present"):
        residue_spheres(CGP, ("Z",))


def test_cloud_contacts_and_clearance_against_brute_force():
    rng = np.random.default_rng(3)
    c, R = rng.uniform(-3, 3, (200, 3)), rng.uniform(0.2, 0.7, 200)
    cl = SphereCloud(c, R, "cloud", exclude_ends_nm=(1.0, 2.0))
    sig = np.linspace(0, 20, 201)
    x = rng.uniform(-4, 4, (201, 3))
    i, j, dv = cl.overlaps(x, sig, D / 2)
    dist = np.linalg.norm(x[:, None] - c[None], axis=-1)
    win = (sig >= 1.0) & (sig <= 18.0)
    brute = {(a, b) for a, b in zip(*np.nonzero((dist < R[None] + D / 2) & win[:, None]))}
    assert set(zip(i.tolist(), j.tolist())) == brute and np.allclose(dv, x[i] - c[j])
    assert cl.clearance_nm(x, sig, D / 2) == pytest.approx((dist - R[None])[win].min() - D / 2, abs=1e-12)
    # a cloud is an obstacle of the steric load (its Jacobian: the force-difference check of test_sterics)
    assert steric_force(obstacles=[cl]).record()["obstacles"][0]["spheres"] == 200
    with pytest.raises(ValueError, match="radii_nm"):
        SphereCloud(c, -R)


@needs_laca
@needs_cgp
def test_lac_loop_with_the_repressor_and_cap_volumes(tmp_path):
    from dnarod.lac import solve_loop
    from dnarod.lac.pipeline import add_sterics
    from dnarod.lac.volume import cap_clearance, repressor_volume
    from dnarod.sterics import contact_report

    sol, rep = solve_loop("O", cap=True, cap_pdb=CGP, protein_pdb=LACA)
    cv = rep["cap_volume"]
    # CAP superposed on the loop's CAP site: 1CGP's 28 pair origins within 2-3 A rms (the mimic imposes the kinks)
    assert cv["cap_placement_rms_A"] < 3.0
    # at 76 bp CAP's volume overlaps the repressor (measured -0.53 nm) and the loop (-0.22 nm): the O loop cannot
    # take CAP at the wild-type length (the paper: only at 82-84 bp)
    assert cv["cap_to_repressor_nm"] < -0.3 and not cv["cap_sterically_possible"]
    again = cap_clearance(sol, CGP, LACA)
    assert all(cv[k] == pytest.approx(again[k]) for k in ("cap_to_loop_nm", "cap_to_repressor_nm"))
    # the repressor's volume as an obstacle: the O + CAP loop does not touch it (clearance 0.38 nm), so the
    # solution is the one without it
    st = add_sterics(sol, stiffnesses=(1e3,), obstacles=repressor_volume(LACA))
    c = contact_report(st)
    assert c["contacts"] == [] and c["protein_clearance_nm"] == pytest.approx(0.384, abs=0.01)
    assert np.abs(st.r_nm - sol.r_nm).max() < 1e-7
    # Figures 4a/4b: the PyMOL script and PNG beside the loop's and CAP's PDBs; the model is referenced, not copied
    from dnarod.lac.view import write_complex_views
    from dnarod.structure.pdbio import read_structure

    files = write_complex_views(sol, tmp_path, "oc", repressor_pdb=LACA, cgp_pdb=CGP)
    assert [f.name for f in files] == ["oc_loop_atomic.pdb", "oc_cap.pdb", "oc.pml", "oc_3d.png"]
    pml = (tmp_path / "oc.pml").read_text()
    assert str(LACA.resolve()) in pml and "oc_cap.pdb" in pml and not (tmp_path / LACA.name).exists()
    cap_atoms = np.array([(a.pos.x, a.pos.y, a.pos.z) for ch in read_structure(tmp_path / "oc_cap.pdb")[0]
                          for res in ch for a in res if a.element.name != "H"]) * ANGSTROM_NM
    # the written atoms are the cloud's: every one inside a residue sphere of CAP's volume on this loop
    from dnarod.lac.volume import cap_volume

    cv_cloud = cap_volume(sol, CGP)
    # (to the PDB format's 0.001-A coordinates: 1e-4 nm)
    assert cv_cloud.surface_distance_nm(cap_atoms).max() <= -ATOM_RADIUS_NM + 1e-4


@needs_laca
@needs_cgp
def test_lac_scan_length_cli_with_the_volumes(tmp_path):
    import json

    from typer.testing import CliRunner

    from dnarod.cli import app

    js = tmp_path / "scan.json"
    res = CliRunner().invoke(app, ["lac", "scan-length", "--loop", "O", "--cap", "--from", "76", "--to", "77",
                                   "--sterics", "--protein-pdb", str(LACA), "--cap-pdb", str(CGP), "--json", str(js)])
    assert res.exit_code == 0, res.output
    r = json.loads(js.read_text())
    assert r["sterics"] and r["protein_volume"] and [x["length_bp"] for x in r["rows"]] == [76, 77]
    for x in r["rows"]:
        assert {"d_min_nm", "contacts", "protein_clearance_nm", "cap_volume"} <= set(x)
        assert x["contacts"] == [] and x["protein_clearance_nm"] > 0.3
    # CAP's volume overlaps the repressor at 76 and 77 bp (-0.53, -0.46 nm measured): it fits at neither
    assert r["cap_possible_bp"] == [] and "fits at no length" in res.output
    assert r["rows"][1]["cap_volume"]["cap_to_repressor_nm"] > r["rows"][0]["cap_volume"]["cap_to_repressor_nm"]
