"""OpenMM hand-off (dnarod.md.system, export): rod loads as a CustomExternalForce, restrained minimisation of a
short rod-built duplex, files that reload. Skipped without OpenMM (pip install 'dnarod[md]')."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

openmm = pytest.importorskip("openmm", reason="OpenMM is not installed (optional extra: pip install 'dnarod[md]')")

from dnarod.md.join import duplex_complex  # noqa: E402
from dnarod.md.loads import PN_TO_KJ_MOL_NM  # noqa: E402
from dnarod.md.system import build_system, relax  # noqa: E402
from dnarod.structure.rebuild import frames_on_rod  # noqa: E402

OMEGA = 2 * np.pi / (10.5 * 0.34)


def _arc_duplex(seq: str, radius_nm: float):
    """B-DNA built on a twisted planar arc (radius_nm): bent templates give stretched/compressed O3'-P."""
    L = (len(seq) - 1) * 0.34
    s = np.linspace(0, L, 40)
    th = s / radius_nm
    z = np.zeros_like(s)
    r = np.stack([radius_nm * np.sin(th), z, radius_nm * (1 - np.cos(th))], 1)
    t = np.stack([np.cos(th), z, np.sin(th)], 1)
    n0 = np.stack([-np.sin(th), z, np.cos(th)], 1)
    b = np.cross(t, n0)
    d1 = np.cos(OMEGA * s)[:, None] * n0 + np.sin(OMEGA * s)[:, None] * b
    return frames_on_rod(s, r, d1, np.cross(t, d1), t, seq)


@pytest.fixture(scope="module")
def bent():
    return duplex_complex(_arc_duplex("GATTACAG", 5.0))


def test_loads_exported_as_constant_forces_with_the_rod_resultants(bent):
    cx = bent
    F0, T0 = np.array([7.07, -5.60, 2.34]), np.array([-2.74, 13.21, -36.30])
    F1, T1 = -F0, np.array([-12.04, -54.22, -17.15])
    o = np.array([p["target_A"] for p in cx.pairs]) * 0.1
    cx.clamps = [{"pair": 0, "point_nm": o[0] - np.array([0.3, 0.0, 0.1]), "force_pN": F0, "torque_pN_nm": T0},
                 {"pair": len(cx.pairs) - 1, "point_nm": o[-1], "force_pN": F1, "torque_pN_nm": T1}]
    built = build_system(cx, solvent="vacuum", restraint_k=0.0, loads=True)
    ctx = openmm.Context(built["system"], openmm.VerletIntegrator(0.001),
                         openmm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(built["positions"])
    st = ctx.getState(getForces=True, getPositions=True, groups={6})
    f = np.array(st.getForces().value_in_unit(openmm.unit.kilojoule_per_mole / openmm.unit.nanometer)) / PN_TO_KJ_MOL_NM
    x = np.array(st.getPositions().value_in_unit(openmm.unit.nanometer))
    for c, load in zip(cx.clamps, built["loads"]):
        ids = load.atoms
        assert len(ids) > 30 and np.all(np.abs(f[np.setdiff1d(np.arange(len(f)), np.concatenate(
            [lo.atoms for lo in built["loads"]]))]) == 0)
        Fs = f[ids].sum(axis=0)
        Ts = np.cross(x[ids] - c["point_nm"], f[ids]).sum(axis=0)
        assert np.linalg.norm(Fs - c["force_pN"]) <= 1e-6 * np.linalg.norm(c["force_pN"])
        assert np.linalg.norm(Ts - c["torque_pN_nm"]) <= 1e-6 * np.linalg.norm(c["torque_pN_nm"])
    cx.clamps = []


def test_restrained_minimisation_repairs_the_backbone(bent, tmp_path):
    before = bent.report["o3p"]["all"]
    assert before["min"] < 1.3 and before["max"] > 2.0  # rigid templates on a 5-nm arc (docs table)
    out = relax(bent, solvent="obc2")
    a, b = out["after"], out["before"]
    assert b["o3p"]["all"]["min"] == pytest.approx(before["min"], abs=2e-3)  # same model went in
    assert 1.55 <= a["o3p"]["all"]["min"] and a["o3p"]["all"]["max"] <= 1.70
    assert a["clashes"] == 0
    assert a["rmsd_to_rod_A"] < 1.0  # stated bound: pair centres within 1 A rms of the rod with k = 1000
    assert a["energy_kJ_mol"]["total"] < b["energy_kJ_mol"]["total"]
    assert out["atoms"] == 507 and out["iterations"] > 10
    from dnarod.md.export import write_openmm_files

    files = write_openmm_files(tmp_path, out["topology"], out["positions_nm"], out["system"])
    import gemmi

    st = gemmi.read_structure(files["cif"])
    assert st[0].count_atom_sites() == 507
    # the script runs as written (a few steps), reloading the PDB and the System in a fresh OpenMM
    r = subprocess.run([sys.executable, "run_md.py", "--ps", "0.004"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "ran 2 steps" in r.stdout


def test_bad_solvent(bent):
    with pytest.raises(ValueError, match="solvent"):
        build_system(bent, solvent="water")
