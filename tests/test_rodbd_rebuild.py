"""All-atom rebuild of a Brownian-rod frame (issue 12, ``dnarod.rodbd.rebuild``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.geometry import quat_to_matrix
from dnarod.rodbd.dynamics import simulate
from dnarod.rodbd.model import RodModel, intrinsic_configuration
from dnarod.rodbd.rebuild import frame_base_pairs, rebuild_frame
from dnarod.structure.frames import step_parameters
from dnarod.units import DNA_RISE_NM, intrinsic_twist_rad_per_nm


def test_straight_rod_rebuilds_ideal_bdna_at_any_segment_length():
    """The intrinsic (straight, B-DNA-twisted) rod of 1-bp and 5-bp segments: every step has the B-DNA twist
    (34.3 deg) and rise (3.4 A), zero tilt, roll, shift, slide; at 1 bp the pairs are the segment frames at the
    segment midpoints exactly."""
    tw = math.degrees(intrinsic_twist_rad_per_nm() * DNA_RISE_NM)
    for k in (1, 5):
        model = RodModel(n_segments=8, ds_nm=k * DNA_RISE_NM)
        x, q = intrinsic_configuration(model)
        bp = frame_base_pairs(model, x, q)
        assert len(bp.sequence) == 7 * k + 1
        p = step_parameters(bp.R, bp.origin_A)[0]
        assert np.allclose(p[:, 5], tw, atol=1e-6) and np.allclose(p[:, 2], DNA_RISE_NM * 10, atol=1e-6)
        assert np.abs(p[:, [0, 1, 3, 4]]).max() < 1e-6
        if k == 1:
            assert np.allclose(bp.R, quat_to_matrix(q), atol=1e-12)
            assert np.allclose(bp.origin_nm, 0.5 * (x[1:] + x[:-1]), atol=1e-12)


def test_rebuild_of_a_thermal_frame_writes_a_connected_all_atom_pdb(tmp_path):
    """A recorded frame of a thermal 30-bp rod (2-bp segments) rebuilt as all-atom DNA: 2 strands of 29 bp, the
    O3'-P junctions stay near the ideal 1.6 A (thermal bends and twists of a few degrees per step), record
    and trajectory errors name the valid range."""
    model = RodModel(n_segments=15, ds_nm=2 * DNA_RISE_NM)
    x, q = intrinsic_configuration(model)
    lim = model.stability_limit_ns()
    r = simulate(model, 2000 * 0.05 * lim, dt_ns=0.05 * lim, record_every=500, trajectories=2, seed=1, start=(x, q))
    path = tmp_path / "frame.pdb"
    rep = rebuild_frame(r, -1, path, trajectory=1)
    assert path.exists() and rep["n_bp"] == 29 and rep["time_ns"] == pytest.approx(r.times_ns[-1])
    text = path.read_text()
    assert text.count("ATOM") == rep["n_atoms"] > 29 * 2 * 15
    assert 1.0 < rep["o3p_distance"]["min"] and rep["o3p_distance"]["max"] < 3.0, rep["o3p_distance"]
    with pytest.raises(ValueError, match="record = 9 out of range"):
        rebuild_frame(r, 9, path)
    with pytest.raises(ValueError, match="trajectory = 2 out of range"):
        rebuild_frame(r, 0, path, trajectory=2)
    with pytest.raises(ValueError, match="sequence must have 29 bp"):
        rebuild_frame(r, 0, path, sequence="ACGT")


def test_rod_bd_cli_writes_h5md_and_the_rebuilt_frame(tmp_path):
    """`dnarod rod bd --trajectory --rebuild-frame -1`: H5MD with the quaternions, the last-node PDB and the
    all-atom PDB of the last record, listed under "files"."""
    import json

    import h5py
    from typer.testing import CliRunner

    from dnarod.cli import app

    r = CliRunner().invoke(app, ["rod", "bd", "--length-bp", "40", "--segment-bp", "2", "--duration-us", "0.005",
                                 "--trajectories", "1", "--trajectory", "--rebuild-frame", "-1", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "rod_bd_summary.json").read_text())
    assert sorted(s["files"]) == sorted(str(tmp_path / f) for f in ("rod_bd_trajectory.h5", "rod_bd_last.pdb",
                                                                       "rod_bd_frame_-1.pdb"))
    with h5py.File(tmp_path / "rod_bd_trajectory.h5") as f:
        assert f["observables/rod_frames/value"].shape[1:] == (20, 4)
    assert "39 bp" in (tmp_path / "rod_bd_frame_-1.pdb").read_text()
