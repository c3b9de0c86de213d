"""Building DNA on rod solutions: straight twisted rods, bent rods, coarse/all-atom PDB output and the CLI."""

from __future__ import annotations

import json
import math

import gemmi
import numpy as np
import pytest
from typer.testing import CliRunner

from dnarod.structure import analysis, pdbio, rebuild
from dnarod import io, steps
from dnarod.structure import frames as fr
from dnarod.units import DNA_RISE_NM, intrinsic_twist_rad_per_nm

OMEGA = intrinsic_twist_rad_per_nm()  # 10.5 bp per turn


def arc_rod(n_bp: int, radius_nm: float | None, omega: float = OMEGA, nodes: int = 60, rise: float = DNA_RISE_NM):
    """A planar circular arc (or a straight rod) with uniform twist omega: exact frames at the nodes.

    The untwisted frame (u1, u2, t) is transported by a rotation about u2 = y only, so the twist is omega.
    """
    L = (n_bp - 1) * rise
    s = np.linspace(0.0, L, nodes)
    th = s / radius_nm if radius_nm else np.zeros_like(s)
    if radius_nm:
        r = np.column_stack([radius_nm * (1 - np.cos(th)), np.zeros_like(s), radius_nm * np.sin(th)])
    else:
        r = np.column_stack([np.zeros_like(s), np.zeros_like(s), s])
    t = np.column_stack([np.sin(th), np.zeros_like(s), np.cos(th)])
    u1 = np.column_stack([np.cos(th), np.zeros_like(s), -np.sin(th)])
    u2 = np.tile([0.0, 1.0, 0.0], (nodes, 1))
    c, sn = np.cos(omega * s)[:, None], np.sin(omega * s)[:, None]
    return s, r, c * u1 + sn * u2, -sn * u1 + c * u2, t


def _build_and_reread(tmp_path, rod, seq):
    bp = rebuild.frames_on_rod(*rod, seq)
    rep = rebuild.write_atomic_pdb(tmp_path / "m.pdb", bp)
    dup = pdbio.read_duplexes(tmp_path / "m.pdb")
    return bp, rep, dup


def test_straight_twisted_rod_gives_straight_bdna(tmp_path):
    seq = "ACGTTGCAAGCTTAGGCATGCCATGAC"
    bp, rep, dup = _build_and_reread(tmp_path, arc_rod(len(seq), None, nodes=17), seq)
    assert len(dup) == 1 and dup[0].sequence == seq
    p, _, _ = fr.step_parameters(dup[0].R, dup[0].origins)
    # helical repeat 10.5 bp, rise 3.4 A, no bend, no shear
    assert np.allclose(p[:, 5], 360 / 10.5, atol=0.02)
    assert abs(360 / p[:, 5].mean() - 10.5) < 0.01
    assert np.allclose(p[:, 2], 3.4, atol=0.005)
    assert np.abs(p[:, [0, 1]]).max() < 0.005 and np.abs(p[:, [3, 4]]).max() < 0.02
    assert analysis.bend_angle_deg(dup[0]) < 0.05
    st = rep["o3p_distance"]
    assert st["n"] == 2 * (len(seq) - 1)
    assert 1.55 < st["min"] and st["max"] < 1.70  # ideal bond 1.607 A


@pytest.mark.parametrize("radius_nm, lo, hi", [(10.0, 1.30, 1.95), (5.0, 1.15, 2.20)])
def test_bent_rod_keeps_backbone_geometry(tmp_path, radius_nm, lo, hi):
    """Stated bound: O3'-P within [1.30, 1.95] A for a radius of curvature >= 10 nm (2 deg per bp), within
    [1.15, 2.20] A at 5 nm (3.9 deg per bp, the tightest lac-loop bends); rigid templates cannot do better."""
    seq = ("GATTACACGT" * 5)[:44]
    bp, rep, dup = _build_and_reread(tmp_path, arc_rod(len(seq), radius_nm, nodes=23), seq)
    st = rep["o3p_distance"]
    assert lo < st["min"] and st["max"] < hi, st
    assert abs(st["mean"] - rebuild.O3P_BOND_A) < 0.05
    # independent check of the bend: each step turns the pair normal by h / radius
    p, _, _ = fr.step_parameters(dup[0].R, dup[0].origins)
    gamma = np.hypot(p[:, 3], p[:, 4])
    assert np.allclose(gamma, math.degrees(DNA_RISE_NM / radius_nm), atol=0.02)
    total = math.degrees((len(seq) - 1) * DNA_RISE_NM / radius_nm)
    assert abs(analysis.bend_angle_deg(dup[0]) - total) < 0.05
    # pair origins lie on the arc (to PDB precision)
    o = dup[0].origins * 0.1
    d = np.hypot(o[:, 0] - radius_nm, o[:, 2])
    assert np.abs(d - radius_nm).max() < 1e-3


def test_helical_rod_frames_interpolated_between_coarse_nodes():
    """Uniform-twist frames between nodes 1.3 nm apart (130 deg of twist) are recovered exactly by slerp."""
    seq = "A" * 31
    s, r, d1, d2, d3 = arc_rod(len(seq), None, nodes=9)
    bp = rebuild.frames_on_rod(s, r, d1, d2, d3, seq)
    sk = bp.s_nm
    exp_d1 = np.column_stack([np.cos(OMEGA * sk), np.sin(OMEGA * sk), np.zeros_like(sk)])
    assert np.allclose(bp.R[:, :, 0], exp_d1, atol=1e-12)
    assert np.allclose(bp.origin_nm[:, 2], sk, atol=1e-12)


def test_bad_input():
    s, r, d1, d2, d3 = arc_rod(20, 8.0)
    with pytest.raises(ValueError, match=r"sequence length 30 bp does not fit the rod.*valid lengths"):
        rebuild.frames_on_rod(s, r, d1, d2, d3, "ACGTACGTAC" * 3)
    with pytest.raises(ValueError, match="only the letters A, C, G, T"):
        rebuild.frames_on_rod(s, r, d1, d2, d3, "ACGU" * 5)
    with pytest.raises(ValueError, match="shape"):
        rebuild.frames_on_rod(s, r[:-1], d1, d2, d3, "ACGT" * 5)
    with pytest.raises(ValueError, match="increasing"):
        rebuild.frames_on_rod(s[::-1], r, d1, d2, d3, "ACGT" * 5)
    s2, r2, e1, e2, e3 = arc_rod(20, 1.0, nodes=3)  # 3 nodes on a 1-nm circle: 185 deg of bend between nodes
    with pytest.raises(ValueError, match="finer solution"):
        rebuild.frames_on_rod(s2, r2, e1, e2, e3, "ACGT" * 5)


def test_twist_beyond_half_a_turn_between_nodes_needs_omega():
    """Nodes 3.2 nm apart hold 317 deg of twist: omega_per_nm fixes the turn count and the frames are exact."""
    seq = "ACGT" * 5
    s, r, d1, d2, d3 = arc_rod(len(seq), 9.0, nodes=3)
    bp = rebuild.frames_on_rod(s, r, d1, d2, d3, seq, omega_per_nm=np.full(3, OMEGA))
    fine = rebuild.frames_on_rod(*arc_rod(len(seq), 9.0, nodes=len(seq)), seq)
    assert np.allclose(bp.R, fine.R, atol=1e-12)
    assert np.allclose(bp.origin_nm, fine.origin_nm, atol=1e-3)  # cubic Hermite centreline on a 3-node arc


def test_gemmi_reads_all_atom_and_coarse_models(tmp_path):
    seq = "ACGTTGCAAGCTTAGG"
    bp = rebuild.frames_on_rod(*arc_rod(len(seq), 12.0), seq)
    rebuild.write_atomic_pdb(tmp_path / "aa.pdb", bp)
    st = gemmi.read_structure(str(tmp_path / "aa.pdb"))
    chains = {ch.name: ch for ch in st[0]}
    assert set(chains) == {"A", "B"}
    assert [r.name for r in chains["A"]] == [f"D{b}" for b in seq]
    assert len(chains["B"]) == len(seq) and chains["B"][0].seqid.num == 1
    # 5' ends carry no phosphate, the others a full one
    assert chains["A"][0].find_atom("P", "*") is None and chains["A"][1].find_atom("OP1", "*") is not None
    rebuild.write_coarse_pdb(tmp_path / "cg.pdb", bp, axes=True)
    cg = gemmi.read_structure(str(tmp_path / "cg.pdb"))
    atoms = [a for res in cg[0]["A"] for a in res]
    assert len(atoms) == 4 * len(seq)
    bpat = np.array([[a.pos.x, a.pos.y, a.pos.z] for a in atoms if a.name == "BP"])
    assert np.allclose(bpat, bp.origin_A, atol=1e-3)
    assert "CONECT" in (tmp_path / "cg.pdb").read_text()


def _write_solution(path, rod):
    s, r, d1, d2, d3 = rod
    q = np.array([fr.rotation_to_quaternion(np.column_stack([a, b, c])) for a, b, c in zip(d1, d2, d3)])
    io.write_hdf5(path, {"solution": {"s_nm": s, "r_nm": r, "d1": d1, "d2": d2, "d3": d3, "quaternion": q,
                                      "omega_per_nm": np.full(len(s), OMEGA)}})


def test_cli_build(tmp_path):
    from dnarod.cli import app

    seq = "GATTACAGATTACAGATTAC"
    _write_solution(tmp_path / "sol.h5", arc_rod(len(seq), 15.0))
    runner = CliRunner()
    res = runner.invoke(app, ["structure", "build", str(tmp_path / "sol.h5"), "--sequence", seq,
                              "--out", str(tmp_path / "loop.pdb"), "--json", str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["n_bp"] == len(seq) and 1.3 < rep["o3p_distance"]["min"] < rep["o3p_distance"]["max"] < 1.95
    assert pdbio.read_duplexes(tmp_path / "loop.pdb")[0].sequence == seq
    (tmp_path / "seq.fa").write_text(">loop\n" + seq[:10] + "\n" + seq[10:] + "\n")
    res = runner.invoke(app, ["structure", "build", str(tmp_path / "sol.h5"), "--sequence", str(tmp_path / "seq.fa"),
                              "--out", str(tmp_path / "cg.pdb"), "--coarse"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["structure", "build", str(tmp_path / "sol.h5"), "--sequence", seq + "ACGTA",
                              "--out", str(tmp_path / "x.pdb")])
    assert res.exit_code == 2 and "does not fit the rod" in res.output
    res = runner.invoke(app, ["structure", "build", str(tmp_path / "none.h5"), "--sequence", seq])
    assert res.exit_code == 2 and "does not exist" in res.output


def test_join_loop_to_bound_segments(tmp_path):
    """Two B-DNA segments cut from one ideal 40-bp duplex; a straight twisted rod between their end frames
    (from ``ends``) rebuilds the missing 20 bp, and the joined file is again one bonded 40-bp duplex."""
    seq = "GATTACACGTTGCAAGCTTAGGCATGCCATGACGTACGTA"
    n = len(seq)
    P = np.tile([0, 0, DNA_RISE_NM * 10, 0, 0, 360 / 10.5], (n - 1, 1))
    R, o = steps.frames_from_step_parameters(P, R0=fr.rotation_matrix(np.array([1.0, 2, 3]), 0.7),
                                          o0=np.array([5.0, -3.0, 8.0]))
    seg1, _ = rebuild.atomic_records(R[:10], o[:10], seq[:10], chains=("C", "D"), keep_5p_phosphate=True)
    seg2, _ = rebuild.atomic_records(R[30:], o[30:], seq[30:], chains=("E", "F"), keep_5p_phosphate=True)
    ops = io.write_pdb(tmp_path / "ops.pdb", io.pdb_atom_lines(seg1 + seg2))
    case = analysis.ends_report(ops)["cases"][2]  # last pair of segment 1 -> first pair of segment 2
    assert case["start_bp"] == "C10T:D1A" and case["end_bp"].startswith("E1")
    R0 = np.column_stack([case["d1_0"], case["d2_0"], case["d3_0"]])
    RL = np.column_stack([case["d1_L"], case["d2_L"], case["d3_L"]])
    nloop = 22
    L = (nloop - 1) * DNA_RISE_NM
    s = np.linspace(0, L, 15)
    r = np.asarray(case["r0"]) * 0.1 + s[:, None] * R0[:, 2]
    rot = [R0 @ fr.rotation_matrix(np.array([0, 0, 1.0]), OMEGA * x) for x in s]
    # the rod that starts on the first end frame ends on the second one: the frame conventions agree
    assert fr.rotation_angle_deg(rot[-1], RL) < 0.05
    assert np.linalg.norm(r[-1] * 10 - np.asarray(case["rL"])) < 0.01
    bp = rebuild.frames_on_rod(s, r, *[np.array([m[:, c] for m in rot]) for c in range(3)], seq[9:31])
    rep = rebuild.join_to_structure(tmp_path / "joined.pdb", ops, bp)
    assert rep["n_bp"] == 20 and rep["chains"] == ["A", "B"]
    assert len(rep["junctions"]) == 4
    for j in rep["junctions"]:
        assert 1.5 < j["distance_A"] < 1.7, j
    dup = pdbio.read_duplexes(tmp_path / "joined.pdb")
    assert len(dup) == 1 and dup[0].sequence == seq
    # the same through the CLI
    from dnarod.cli import app

    _write_solution(tmp_path / "rod.h5", (s, r, *[np.array([m[:, c] for m in rot]) for c in range(3)]))
    res = CliRunner().invoke(app, ["structure", "build", str(tmp_path / "rod.h5"), "--sequence", seq[9:31],
                                   "--join", str(ops), "--out", str(tmp_path / "cli.pdb")])
    assert res.exit_code == 0, res.output
    assert pdbio.read_duplexes(tmp_path / "cli.pdb")[0].sequence == seq
    # and its frames are those of the original duplex
    assert np.abs(dup[0].origins - o).max() < 0.01


def _integrate_rod(strains: np.ndarray, h: float, n_sub: int = 8):
    """Rod with piecewise-constant body strains (one row per step): exact frames, centreline by Gauss-Legendre."""
    from scipy.linalg import expm

    xg, wg = np.polynomial.legendre.leggauss(n_sub)
    R = [np.eye(3)]
    r = [np.zeros(3)]
    for k in strains:
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        t = 0.5 * h * (xg + 1)
        dr = sum(w * 0.5 * h * (R[-1] @ expm(ti * K))[:, 2] for ti, w in zip(t, wg))
        r.append(r[-1] + dr)
        R.append(R[-1] @ expm(h * K))
    R = np.array(R)
    return np.arange(len(R)) * h, np.array(r), R[:, :, 0], R[:, :, 1], R[:, :, 2]


def test_sequence_to_rod_to_atoms_recovers_the_table(tmp_path):
    """Olson 1998 intrinsic shape -> rod -> all-atom model -> 3DNA analysis returns the table's tilt, roll, twist."""
    from dnarod import sequence as sq

    seq = "GATTACAGGCCTTAAGCGCATG"
    shape = sq.intrinsic_shape(seq)
    rod = _integrate_rod(np.column_stack([shape.kappa1, shape.kappa2, shape.omega]), shape.step_nm)
    bp, rep, dup = _build_and_reread(tmp_path, rod, seq)
    got, _, _ = fr.step_parameters(dup[0].R, dup[0].origins)
    table = sq.step_parameters(seq)
    assert np.abs(got[:, 3:] - table[:, 3:]).max() < 0.02
    # the inextensible rod has no shift/slide; rise is the chord of a 0.34-nm arc
    assert np.abs(got[:, :2]).max() < 0.05 and np.allclose(got[:, 2], 3.4, atol=0.01)
    # rigid templates at the table twists (29-38 deg) stretch or squeeze the backbone by up to ~0.35 A
    assert 1.45 < rep["o3p_distance"]["min"] and rep["o3p_distance"]["max"] < 2.0


def test_solution_file_with_quaternions_only(tmp_path):
    s, r, d1, d2, d3 = arc_rod(12, 7.0)
    q = np.array([fr.rotation_to_quaternion(np.column_stack(m)) for m in zip(d1, d2, d3)])
    io.write_hdf5(tmp_path / "q.h5", {"solution": {"s_nm": s, "r_nm": r, "quaternion": q}})
    sol = pdbio.read_rod_solution(tmp_path / "q.h5")
    assert np.allclose(sol["d1"], d1) and np.allclose(sol["d3"], d3)
    io.write_hdf5(tmp_path / "bad.h5", {"other": {"x": s}})
    with pytest.raises(ValueError, match="no group 'solution'"):
        pdbio.read_rod_solution(tmp_path / "bad.h5")
    io.write_hdf5(tmp_path / "bad2.h5", {"solution": {"s_nm": s, "r_nm": r}})
    with pytest.raises(ValueError, match="lacks datasets"):
        pdbio.read_rod_solution(tmp_path / "bad2.h5")


def test_closed_minicircle(tmp_path):
    """105-bp circle with 10 helical turns: closed strands, every link (including N -> 1) within the 5-nm bound."""
    n, turns = 105, 10
    L = n * DNA_RISE_NM
    Rc = L / (2 * math.pi)
    om = 2 * math.pi * turns / L
    s = np.linspace(0.0, L, 211)
    th = s / Rc
    r = np.column_stack([Rc * (1 - np.cos(th)), np.zeros_like(s), Rc * np.sin(th)])
    t = np.column_stack([np.sin(th), np.zeros_like(s), np.cos(th)])
    u1 = np.column_stack([np.cos(th), np.zeros_like(s), -np.sin(th)])
    u2 = np.tile([0.0, 1.0, 0.0], (len(s), 1))
    c, sn = np.cos(om * s)[:, None], np.sin(om * s)[:, None]
    seq = ("GATTACACGTTGCA" * 8)[:n]
    _write_solution(tmp_path / "ring.h5", (s, r, c * u1 + sn * u2, -sn * u1 + c * u2, t))
    import h5py

    with h5py.File(tmp_path / "ring.h5", "a") as f:
        f["solution"].attrs["closed"] = True
    from dnarod.cli import app

    res = CliRunner().invoke(app, ["structure", "build", str(tmp_path / "ring.h5"), "--sequence", seq,
                                   "--out", str(tmp_path / "ring.pdb"), "--json", str(tmp_path / "ring.json")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "ring.json").read_text())
    st = rep["o3p_distance"]
    assert rep["closed"] and st["n"] == 2 * n
    assert 1.15 < st["min"] and st["max"] < 2.2
    dup = pdbio.read_duplexes(tmp_path / "ring.pdb")
    assert len(dup) == 1 and len(dup[0]) == n and dup[0].sequence == seq
    R = np.concatenate([dup[0].R, dup[0].R[:1]])
    o = np.concatenate([dup[0].origins, dup[0].origins[:1]])
    p, _, _ = fr.step_parameters(R, o)  # all n steps, the closing one included
    assert np.allclose(p[:, 5], 360.0 * turns / n, atol=0.05)
    assert np.allclose(np.hypot(p[:, 3], p[:, 4]), math.degrees(DNA_RISE_NM / Rc), atol=0.05)
