"""Thermal end loads on the protein (dnarod.md.thermal, ``--loads thermal``): the Brownian rod's means in place
of the BVP's, validated against the solution, carried by the exported OpenMM System.

A tiny case: two 5-bp duplexes cut from B-DNA on a 6-nm arc and the 18-step rod clamped at their facing terminal
pairs with 0.5 rad of extra twist (bending and twist, so the ends carry force and torque), solved by dnarod.rod;
its Brownian rod (9 segments of 2 bp) runs 4 x 2 ns. The OpenMM parts skip without OpenMM.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dnarod.geometry import quat_from_matrix
from dnarod.io import pdb_atom_lines, write_json, write_pdb
from dnarod.md.join import Complex
from dnarod.md.loads import distribute_load, resultants
from dnarod.md.system import openmm_available
from dnarod.md.thermal import bvp_loads, thermal_loads, thermal_loads_from_json, with_loads
from dnarod.rod.model import dna_model
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem
from dnarod.rod.solver import solve
from dnarod.rodbd.lacloop import thermal_loop
from dnarod.structure.pdbio import read_duplexes
from dnarod.structure.rebuild import atomic_records, frames_on_rod

needs_openmm = pytest.mark.skipif(not openmm_available(),
                                  reason="OpenMM is not installed (optional extra: pip install 'dnarod[md]')")
OMEGA = 2 * np.pi / (10.5 * 0.34)
RADIUS_NM = 6.0
N = 27  # bp of the whole helix: 5 bound + 17 new + 5 bound (the rod: 18 steps between the facing terminal pairs)
STEPS = 18
BD = dict(segment_bp=2, duration_us=0.002, burn_in_ns=0.4, relax_ns=2.0, trajectories=4, seed=3)


def _arc(s):
    th = s / RADIUS_NM
    z = np.zeros_like(s)
    r = np.stack([RADIUS_NM * np.sin(th), z, RADIUS_NM * (1 - np.cos(th))], 1)
    t = np.stack([np.cos(th), z, np.sin(th)], 1)
    n0 = np.stack([-np.sin(th), z, np.cos(th)], 1)
    return r, t, n0


def _solve(path, extra):
    ends = sorted([p for dup in read_duplexes(path) for p in (dup.pairs[0], dup.pairs[-1])], key=lambda p: p.origin[0])
    p0, p1 = ends[1], ends[2]  # the terminal pairs facing the gap
    u = p1.origin - p0.origin
    R0 = p0.R if p0.R[:, 2] @ u > 0 else p0.R @ np.diag([1.0, -1.0, -1.0])
    R1 = p1.R if p1.R[:, 2] @ u > 0 else p1.R @ np.diag([1.0, -1.0, -1.0])
    L, s0 = STEPS * 0.34, 4 * 0.34
    bc = BoundaryConditions(ClampedEnd(p0.origin * 0.1, quat_from_matrix(R0)),
                            ClampedEnd(p1.origin * 0.1, quat_from_matrix(R1)).rotated_about_tangent(extra))

    def guess(x):  # the arc with its B-DNA twist and the extra twist spread evenly (quaternions continuous)
        x = np.atleast_1d(x)
        r, t, n0 = _arc(s0 + x)
        ph = OMEGA * (s0 + x) + extra * x / L
        e1 = np.cos(ph)[:, None] * n0 + np.sin(ph)[:, None] * np.cross(t, n0)
        Y = np.zeros((13, len(x)))
        Y[0:3] = r.T
        for i in range(len(x)):
            Y[3:7, i] = quat_from_matrix(np.column_stack([e1[i], np.cross(t[i], e1[i]), t[i]]))
            if i and Y[3:7, i] @ Y[3:7, i - 1] < 0:
                Y[3:7, i] *= -1
        if Y[3:7, 0] @ bc.start.q < 0:
            Y[3:7] *= -1
        return Y

    return solve(RodProblem(dna_model(L, omega_0=OMEGA), bc), guess)


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("md_thermal")
    s = np.linspace(0, (N - 1) * 0.34, 90)
    r, t, n0 = _arc(s)
    d1 = np.cos(OMEGA * s)[:, None] * n0 + np.sin(OMEGA * s)[:, None] * np.cross(t, n0)
    whole = frames_on_rod(s, r, d1, np.cross(t, d1), t, ("GCATGCATGCATGC" * 2)[:N])
    recs, _ = atomic_records(whole.R, whole.origin_A, whole.sequence)
    keep = {("A", k): "C" for k in range(1, 6)} | {("B", k): "D" for k in range(N - 4, N + 1)} | \
           {("A", k): "E" for k in range(N - 4, N + 1)} | {("B", k): "F" for k in range(1, 6)}
    path = d / "bound.pdb"
    write_pdb(path, pdb_atom_lines([(keep[(x[0], x[2])],) + x[1:] for x in recs if (x[0], x[2]) in keep]))
    sol = _solve(path, 0.5)
    h5 = d / "sol.h5"
    sol.save_hdf5(h5)
    from dnarod.rod.solution import RodSolution

    sol = RodSolution.load_hdf5(h5)  # the rod as `structure build` reads it
    summary, _ = thermal_loop("U", segment_bp=2, duration_ns=BD["duration_us"] * 1e3, burn_in_ns=BD["burn_in_ns"],
                              relax_ns=BD["relax_ns"], trajectories=BD["trajectories"], seed=BD["seed"], solution=sol)
    bd_json = d / "bd.json"
    write_json(bd_json, summary)
    return path, sol, h5, bd_json, d


def test_thermal_loads_are_the_brownian_means(case):
    _, sol, _, bd_json, _ = case
    js = json.loads(bd_json.read_text())
    ld = thermal_loads_from_json(bd_json, sol, loop="U")
    assert ld.source == "thermal"
    np.testing.assert_array_equal(ld.force_pN, js["hand_force_mean_pN"])
    np.testing.assert_array_equal(ld.torque_pN_nm, js["hand_torque_mean_pN_nm"])
    np.testing.assert_array_equal(ld.force_stderr_pN, js["hand_force_stderr_pN"])
    np.testing.assert_array_equal(ld.torque_stderr_pN_nm, js["hand_torque_stderr_pN_nm"])
    np.testing.assert_array_equal(ld.bvp_force_pN, sol.end_forces_pN())
    np.testing.assert_array_equal(ld.bvp_torque_pN_nm, sol.end_torques_pN_nm())
    rep = ld.describe()
    assert rep["loads_source"] == "thermal" and rep["thermal"]["trajectories"] == 4
    np.testing.assert_allclose(rep["thermal"]["thermal_shift_torque_pN_nm"],
                               np.array(js["hand_torque_mean_pN_nm"]) - js["hand_torque_zero_temperature_pN_nm"])
    assert np.all(np.array(ld.force_stderr_pN) > 0) and np.abs(sol.end_forces_pN()).max() > 1.0
    # the BVP's own loads: no error bars
    b = bvp_loads(sol).describe()
    assert b["loads_source"] == "bvp" and b["applied_force_stderr_pN"] is None
    # computed in the run with the same options: the same numbers (seeded streams)
    ld2 = thermal_loads(sol, loop="U", **BD)
    np.testing.assert_array_equal(ld2.force_pN, ld.force_pN)
    np.testing.assert_array_equal(ld2.torque_stderr_pN_nm, ld.torque_stderr_pN_nm)


def test_loads_distributed_on_atoms_have_the_thermal_resultants(case):
    _, sol, _, bd_json, _ = case
    ld = thermal_loads_from_json(bd_json, sol)
    rng = np.random.default_rng(4)
    clamps = [{"pair": k, "point_nm": sol.r_nm[-k], "force_pN": sol.end_forces_pN()[k],
               "torque_pN_nm": sol.end_torques_pN_nm()[k]} for k in range(2)]
    cx = with_loads(Complex([], [], clamps, []), ld)
    for k, c in enumerate(cx.clamps):
        assert c["point_nm"] is clamps[k]["point_nm"]  # same clamp points as the BVP path
        x = c["point_nm"] + rng.normal(scale=0.5, size=(38, 3))
        a = distribute_load(x, c["force_pN"], c["torque_pN_nm"], c["point_nm"])
        F, T = resultants(x, a.forces_pN, c["point_nm"])
        assert np.linalg.norm(F - ld.force_pN[k]) <= 1e-9 * np.linalg.norm(ld.force_pN[k])
        assert np.linalg.norm(T - ld.torque_pN_nm[k]) <= 1e-9 * np.linalg.norm(ld.torque_pN_nm[k])


def test_loads_json_for_another_rod_or_run_is_refused(case, tmp_path):
    path, sol, _, bd_json, _ = case
    js = json.loads(bd_json.read_text())
    with pytest.raises(ValueError, match="is for the 'U' loop, this build is for the 'O' loop"):
        thermal_loads_from_json(bd_json, sol, loop="O")
    other = _solve(path, 0.3)  # the same ends turned otherwise: another rod
    with pytest.raises(ValueError, match="another rod"):
        thermal_loads_from_json(bd_json, other)
    zero, _ = thermal_loop("U", segment_bp=2, relax_ns=0.5, temperature_K=0, solution=sol)
    with pytest.raises(ValueError, match="no thermal means"):
        thermal_loads_from_json(zero, sol)
    with pytest.raises(ValueError, match="rod bd"):
        thermal_loads_from_json({"bc": "free", "equipartition": {}}, sol)
    with pytest.raises(ValueError, match="hand_torque_mean_pN_nm"):
        thermal_loads_from_json({**js, "hand_torque_mean_pN_nm": [[0.0, float("nan"), 1.0], [1.0, 2.0, 3.0]]}, sol)
    with pytest.raises(ValueError, match="does not exist"):
        thermal_loads_from_json(tmp_path / "none.json", sol)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        thermal_loads_from_json(tmp_path / "bad.json", sol)
    with pytest.raises(ValueError, match="segment"):
        thermal_loads(sol, segment_bp=4, duration_us=0.002, burn_in_ns=0.4)  # 18 steps: not whole 4-bp segments


@needs_openmm
def test_structure_build_thermal_loads_exported_and_run(case, tmp_path):
    """`structure build --loads-json`: the System's forces sum to the thermal means (1e-6), the JSON has the
    stderrs and the BVP loads beside, and the exported clamped system runs with its script on the CPU."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    path, sol, h5, bd_json, _ = case
    js = json.loads(bd_json.read_text())
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["structure", "build", str(h5), "--protein", str(path), "--loads-json", str(bd_json),
                                   "--threads", "1", "--json", str(tmp_path / "r.json"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["loads_source"] == "thermal"
    for k in range(2):
        for key, ref in (("applied_force_pN", "hand_force_mean_pN"), ("applied_torque_pN_nm", "hand_torque_mean_pN_nm")):
            a, b = np.array(rep[key][k]), np.array(js[ref][k])
            assert np.linalg.norm(a - b) <= 1e-6 * np.linalg.norm(b), (key, k)
        assert rep["loads"][k]["force_rel_error"] < 1e-6 and rep["loads"][k]["torque_rel_error"] < 1e-6
    assert rep["applied_force_stderr_pN"] == js["hand_force_stderr_pN"]
    assert rep["applied_torque_stderr_pN_nm"] == js["hand_torque_stderr_pN_nm"]
    np.testing.assert_allclose(rep["zero_temperature_force_pN"], sol.end_forces_pN(), rtol=1e-12)
    np.testing.assert_allclose(rep["zero_temperature_torque_pN_nm"], sol.end_torques_pN_nm(), rtol=1e-12)
    script = out / "clamped" / "run_md.py"
    assert "Rod loads in this System: thermal means of the Brownian rod" in script.read_text()
    run = subprocess.run([sys.executable, "run_md.py", "--ps", "0.004"], cwd=script.parent, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "ran 2 steps" in run.stdout
    # in-run thermal loads that cannot be computed, and loads options without --protein, are refused clearly
    res = CliRunner().invoke(app, ["structure", "build", str(h5), "--protein", str(path), "--loads", "thermal",
                                   "--segment-bp", "4", "--out", str(tmp_path / "o2")])
    assert res.exit_code != 0 and "segment" in res.output
    res = CliRunner().invoke(app, ["structure", "build", str(h5), "--sequence", "A" * 17, "--loads", "thermal"])
    assert res.exit_code != 0 and "--protein" in res.output


@needs_openmm
def test_lac_build_refuses_a_lac_bd_json_of_the_other_loop(tmp_path):
    """A real `lac bd --loop O` summary given to `lac build --loop U` is refused before anything is built."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    r = CliRunner()
    res = r.invoke(app, ["lac", "bd", "--loop", "O", "--segment-bp", "4", "--duration-us", "0.01", "--burn-in-ns", "2",
                         "--relax-ns", "5", "--trajectories", "2", "--no-trajectory", "--json", str(tmp_path / "o.json"),
                         "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    protein = tmp_path / "p.pdb"  # exists (the input-file preflight comes first) but is never read: refused before
    protein.write_text("END\n")
    res = r.invoke(app, ["lac", "build", "--loop", "U", "--protein", str(protein), "--loads-json",
                         str(tmp_path / "o.json"), "--out", str(tmp_path / "u")])
    assert res.exit_code != 0 and "'O' loop, this build is for the 'U' loop" in res.output
    res = r.invoke(app, ["lac", "build", "--loop", "U", "--protein", str(protein), "--loads", "bvp", "--loads-json",
                         str(tmp_path / "o.json")])
    assert res.exit_code != 0 and "--loads-json" in res.output
    res = r.invoke(app, ["lac", "build", "--loop", "U", "--protein", str(protein), "--cap", "--cap-pdb", str(protein), "--loads",
                         "thermal"])
    assert res.exit_code != 0 and "CAP" in res.output
    assert not (tmp_path / "u").exists()


@needs_openmm
def test_outlook_iteration_runs_with_thermal_loads(case, monkeypatch):
    """The outlook iteration's loaded run carries the loads given (read back from the System it builds)."""
    import dnarod.md.iterate as it

    path, sol, _, bd_json, _ = case
    ld = thermal_loads_from_json(bd_json, sol)
    seen = {}
    build = it.build_system

    def spy(cx, **kw):
        seen["clamps"] = cx.clamps
        return build(cx, **kw)

    monkeypatch.setattr(it, "build_system", spy)
    rep = it.outlook_iteration(sol, path, ps=0.004, threads=1, solvent="vacuum", cutoff_nm=None, max_iterations=20)
    assert rep["loads_source"] == "bvp"
    np.testing.assert_array_equal(seen["clamps"][0]["force_pN"], sol.end_forces_pN()[0])
    rep = it.outlook_iteration(sol, path, ps=0.004, threads=1, solvent="vacuum", cutoff_nm=None, max_iterations=20,
                               loads=ld)
    assert rep["loads_source"] == "thermal" and rep["md"]["steps"] == 2
    for k in range(2):
        np.testing.assert_array_equal(seen["clamps"][k]["force_pN"], ld.force_pN[k])
        np.testing.assert_array_equal(seen["clamps"][k]["torque_pN_nm"], ld.torque_pN_nm[k])
    np.testing.assert_allclose(rep["end_forces_pN"]["before"], sol.end_forces_pN())  # the re-solve is the BVP's
