"""The outlook iteration (dnarod.md.iterate) on a tiny synthetic case: two 5-bp bound duplexes cut from a B-DNA
built on a circular arc, and a rod solved between their terminal pairs. Needs OpenMM for the MD part."""

from __future__ import annotations

import numpy as np
import pytest

from dnarod.geometry import quat_from_matrix
from dnarod.io import pdb_atom_lines, write_pdb
from dnarod.md.iterate import moved_ends
from dnarod.rod.model import dna_model
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem
from dnarod.rod.solver import solve
from dnarod.steps import rotation_matrix
from dnarod.structure.pdbio import read_duplexes
from dnarod.structure.rebuild import atomic_records, frames_on_rod

OMEGA = 2 * np.pi / (10.5 * 0.34)
N = 16
RADIUS_NM = 6.0


@pytest.fixture(scope="module")
def arc_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("md_iterate")
    s = np.linspace(0, (N - 1) * 0.34, 60)
    th = s / RADIUS_NM
    z = np.zeros_like(s)
    r = np.stack([RADIUS_NM * np.sin(th), z, RADIUS_NM * (1 - np.cos(th))], 1)
    t = np.stack([np.cos(th), z, np.sin(th)], 1)
    n0 = np.stack([-np.sin(th), z, np.cos(th)], 1)
    b = np.cross(t, n0)
    d1 = np.cos(OMEGA * s)[:, None] * n0 + np.sin(OMEGA * s)[:, None] * b
    whole = frames_on_rod(s, r, d1, np.cross(t, d1), t, "GCATGCATGCATGCAT")
    recs, _ = atomic_records(whole.R, whole.origin_A, whole.sequence)
    keep = {("A", k): "C" for k in range(1, 6)} | {("B", k): "D" for k in range(N - 4, N + 1)} | \
           {("A", k): "E" for k in range(N - 4, N + 1)} | {("B", k): "F" for k in range(1, 6)}
    path = d / "bound.pdb"
    write_pdb(path, pdb_atom_lines([(keep[(x[0], x[2])],) + x[1:] for x in recs if (x[0], x[2]) in keep]))
    ends = sorted([p for dup in read_duplexes(path) for p in (dup.pairs[0], dup.pairs[-1])],
                  key=lambda p: p.origin[0])
    p0, p1 = ends[1], ends[2]  # the terminal pairs facing the gap
    u = p1.origin - p0.origin
    R0 = p0.R if p0.R[:, 2] @ u > 0 else p0.R @ np.diag([1.0, -1.0, -1.0])
    R1 = p1.R if p1.R[:, 2] @ u > 0 else p1.R @ np.diag([1.0, -1.0, -1.0])
    L = 7 * 0.34
    s0 = 4 * 0.34  # arclength of bp 5 on the arc
    extra = 0.5  # rad of extra twist at the end clamp: bending and twist together, so the ends carry force too
    bc = BoundaryConditions(ClampedEnd(p0.origin * 0.1, quat_from_matrix(R0)),
                            ClampedEnd(p1.origin * 0.1, quat_from_matrix(R1)).rotated_about_tangent(extra))

    def guess(x):  # the arc with its B-DNA twist and the extra twist spread evenly (quaternions continuous)
        x = np.atleast_1d(x)
        Y = np.zeros((13, len(x)))
        for i, v in enumerate(x):
            th = (s0 + v) / RADIUS_NM
            t_, n_ = np.array([np.cos(th), 0, np.sin(th)]), np.array([-np.sin(th), 0, np.cos(th)])
            ph = OMEGA * (s0 + v) + extra * v / L
            e1 = np.cos(ph) * n_ + np.sin(ph) * np.cross(t_, n_)
            Y[0:3, i] = [RADIUS_NM * np.sin(th), 0, RADIUS_NM * (1 - np.cos(th))]
            Y[3:7, i] = quat_from_matrix(np.column_stack([e1, np.cross(t_, e1), t_]))
            if i and Y[3:7, i] @ Y[3:7, i - 1] < 0:
                Y[3:7, i] *= -1
        if Y[3:7, 0] @ bc.start.q < 0:
            Y[3:7] *= -1
        return Y

    sol = solve(RodProblem(dna_model(L, omega_0=OMEGA), bc), guess)
    return path, sol, (R0, R1, p0.origin, p1.origin)


def test_rigid_motion_of_both_ends_keeps_the_energy_and_turns_the_loads(arc_case):
    _, sol, (R0, R1, o0, o1) = arc_case
    assert np.linalg.norm(sol.end_forces_pN()[0]) > 1.0  # a bent rod: real loads to carry
    G = rotation_matrix(np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5]), 0.4)
    c = np.array([3.0, -2.0, 5.0])
    Ra, oa = np.stack([R0, R1]), np.stack([o0, o1])
    Rb, ob = np.einsum("ij,kjl->kil", G, Ra), (oa - c) @ G.T + c + np.array([1.0, 2.0, -0.5])
    bc, rep = moved_ends(sol.problem.bc, Ra, oa, Rb, ob)
    assert rep[0]["rotation_deg"] == pytest.approx(np.degrees(0.4)) == pytest.approx(rep[1]["rotation_deg"])
    new = solve(sol.problem.replace(bc=bc), sol)
    assert new.energy_kT == pytest.approx(sol.energy_kT, rel=1e-6)
    F, T = sol.end_forces_pN(), sol.end_torques_pN_nm()
    assert np.allclose(new.end_forces_pN(), F @ G.T, atol=1e-5 * np.abs(F).max())
    assert np.allclose(new.end_torques_pN_nm(), T @ G.T, atol=1e-5 * np.abs(T).max())


def test_outlook_iteration_tiny(arc_case):
    pytest.importorskip("openmm", reason="OpenMM is not installed (optional extra: pip install 'dnarod[md]')")
    from dnarod.md.iterate import outlook_iteration

    path, sol, _ = arc_case
    rep = outlook_iteration(sol, path, ps=0.1, threads=1, seed=3)
    assert rep["md"]["steps"] == 50
    new = rep.pop("solution")
    assert rep["frames"] == "segment"
    for e in rep["ends"]:
        assert 0 < e["shift_A"] < 3.0 and 0 < e["rotation_deg"] < 20.0
        assert 0 < e["terminal_pair"]["shift_A"] < 3.0
    # the re-solved rod meets the moved clamps, and its loads are what the report says
    assert np.allclose(new.end_forces_pN(), rep["end_forces_pN"]["after"])
    dF = np.linalg.norm(new.end_forces_pN() - sol.end_forces_pN(), axis=1)
    assert np.allclose(dF, rep["end_forces_pN"]["force_change_pN"])
    assert rep["energy_kT"]["change"] == pytest.approx(new.energy_kT - sol.energy_kT)


def test_build_complex_runs_the_outlook_iteration(arc_case, tmp_path):
    pytest.importorskip("openmm", reason="OpenMM is not installed (optional extra: pip install 'dnarod[md]')")
    import json

    from dnarod.md.build import build_complex

    path, sol, _ = arc_case
    build_complex(sol, path, tmp_path / "out", outlook_ps=0.02, threads=1, json_path=tmp_path / "r.json")
    o = json.loads((tmp_path / "r.json").read_text())["outlook"]
    assert o["md"]["steps"] == 10 and len(o["ends"]) == 2
    assert o["energy_kT"]["before"] == pytest.approx(sol.energy_kT)
    assert np.allclose(o["end_forces_pN"]["before"], sol.end_forces_pN())


def test_outlook_iteration_bad_frames(arc_case):
    pytest.importorskip("openmm", reason="OpenMM is not installed (optional extra: pip install 'dnarod[md]')")
    from dnarod.md.iterate import outlook_iteration

    with pytest.raises(ValueError, match="frames"):
        outlook_iteration(arc_case[1], arc_case[0], frames="middle")
