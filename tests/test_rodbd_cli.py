"""``dnarod rod bd``: the free-rod summary has issue 12's keys and its numbers agree with the exact values."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np


def test_rod_bd_free_summary(tmp_path):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "dnarod", "rod", "bd", "--length-bp", "60", "--segment-bp", "10",
                        "--duration-us", "0.3", "--trajectories", "4", "--seed", "3", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "rod_bd_summary.json").read_text())
    for k in ("length_bp", "segment_nm", "dt_ns", "duration_us", "A1_pN_nm2", "A2_pN_nm2", "C_pN_nm2",
              "temperature_K", "equipartition", "twist_variance_turns2", "twist_variance_stderr_turns2",
              "twist_variance_expected_turns2", "com_diffusion_nm2_per_ns", "spin_diffusion_per_ns"):
        assert k in s
    assert round(s["length_bp"]) == 60 and abs(s["segment_nm"] - 3.4) < 1e-12
    for e in s["equipartition"].values():
        assert abs(e["measured"] - e["expected_exact"]) < 4 * e["stderr"]
    assert abs(s["twist_variance_turns2"] - s["twist_variance_exact_turns2"]) < 4 * s["twist_variance_stderr_turns2"]
    assert abs(s["com_diffusion_nm2_per_ns"] / s["com_diffusion_expected_nm2_per_ns"] - 1) < 0.2
    # tangent persistence (fit of <d3(0).d3(s)>) against the same fit of the exact discrete correlation
    assert abs(s["tangent_persistence_nm"] - s["tangent_persistence_exact_nm"]) < 4 * s["tangent_persistence_stderr_nm"]
    assert abs(s["tangent_persistence_exact_nm"] / s["tangent_persistence_expected_nm"] - 1) < 0.05


def test_rod_bd_ring_thermal_and_at_zero_temperature(tmp_path):
    """`--bc ring` relaxes a twisted ring at 0 K (beyond sqrt(3) A/C it writhes); a thermal ring (cyclic Fixman
    metric) reports its energy above the circle beside the harmonic count and the drift of Tw + Wr."""
    p = subprocess.run([sys.executable, "-m", "dnarod", "rod", "bd", "--bc", "ring", "--length-bp", "120",
                        "--duration-us", "0.2", "--trajectories", "4", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "rod_bd_summary.json").read_text())
    assert s["energy_above_circle_harmonic_kT"] == 14.5 and s["link_drift_max_turns"] < 0.05
    # a smoke test of the keys: the statistical test of the thermal ring is tests/test_rodbd_ring.py
    assert 0 < s["energy_above_circle_mean_kT"] < 2 * 14.5 and s["energy_above_circle_stderr_kT"] > 0
    p = subprocess.run([sys.executable, "-m", "dnarod", "rod", "bd", "--bc", "ring", "--delta-lk", "1.5", "--length-bp", "300",
                        "--temperature-K", "0", "--duration-us", "3", "--out", str(tmp_path / "writhe")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "writhe" / "rod_bd_summary.json").read_text())
    assert s["writhed"] and s["michell_twist_turns"] < 1.5 and s["energy_final_kT"] < s["energy_start_kT"]


def test_lac_bd_no_noise_writes_the_zero_temperature_keys(tmp_path):
    """`dnarod lac bd --no-noise` relaxes the discrete loop from the BVP solution and writes energy_final_kT
    with the BVP energy and loads beside it; bad --segment-bp and --ionic-strength-mM are clear errors."""
    import json

    from typer.testing import CliRunner

    from dnarod.cli import app

    j = tmp_path / "s.json"
    r = CliRunner().invoke(app, ["lac", "bd", "--loop", "U", "--anisotropy", "1", "--segment-bp", "4", "--no-noise",
                                 "--relax-ns", "10", "--json", str(j), "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    s = json.loads(j.read_text())
    assert s["loop"] == "U" and s["temperature_K"] == 0.0
    assert s["energy_final_kT"] == s["energy_zero_temperature_kT"] > s["energy_bvp_kT"] > 30
    assert len(s["hand_force_zero_temperature_pN"]) == 2 and len(s["hand_torque_bvp_pN_nm"]) == 2
    r = CliRunner().invoke(app, ["lac", "bd", "--segment-bp", "3", "--out", str(tmp_path / "bad1")])
    assert r.exit_code != 0 and "--segment-bp 3" in r.output
    r = CliRunner().invoke(app, ["lac", "bd", "--segment-bp", "4", "--no-noise", "--mc-iterations", "50",
                                 "--out", str(tmp_path / "bad4")])
    assert r.exit_code != 0 and "mc_iterations = 50: the exact sampler draws the thermal elastic loop" in r.output
    # thermal, with the exact sampler's reference beside the dynamics' averages
    j = tmp_path / "mc.json"
    r = CliRunner().invoke(app, ["lac", "bd", "--anisotropy", "1", "--segment-bp", "4", "--duration-us", "0.01",
                                 "--burn-in-ns", "2", "--relax-ns", "20", "--trajectories", "4", "--no-trajectory",
                                 "--mc-iterations", "60", "--json", str(j), "--out", str(tmp_path / "mc")])
    assert r.exit_code == 0, r.output
    s = json.loads(j.read_text())
    assert np.array(s["hand_force_mc_pN"]).shape == (2, 3) and s["mc_chains"] == 32 and 0 < s["mc_acceptance"] <= 1
    assert abs(s["energy_above_minimum_mc_kT"] - 27.0) < 1.5 and "exact sampler" in r.output
    r = CliRunner().invoke(app, ["lac", "bd", "--ionic-strength-mM", "-1", "--out", str(tmp_path / "bad2")])
    assert r.exit_code != 0 and "--ionic-strength-mM must be >= 0" in r.output
    # with the Debye-Hueckel self-interaction: its zero-temperature energy beside the elastic one
    r = CliRunner().invoke(app, ["lac", "bd", "--loop", "U", "--anisotropy", "1", "--segment-bp", "4", "--no-noise",
                                 "--relax-ns", "5", "--ionic-strength-mM", "100", "--json", str(tmp_path / "e" / "s.json"),
                                 "--out", str(tmp_path / "e")])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "e" / "s.json").read_text())
    assert s["ionic_strength_mM"] == 100.0 and 0 < s["energy_electrostatic_zero_temperature_kT"] < 5
    r = CliRunner().invoke(app, ["rod", "bd", "--bc", "ring", "--temperature-K", "0", "--ionic-strength-mM", "-10",
                                 "--out", str(tmp_path / "bad3")])
    assert r.exit_code != 0 and "--ionic-strength-mM must be >= 0" in r.output


def test_trajectory_h5md_with_quaternions_and_pdb(tmp_path):
    """write_trajectory (used by `dnarod lac bd`): H5MD 1.1 with the nodes, bonds and the segment quaternions
    under /observables/rod_frames, and a PDB of the last nodes."""
    import h5py
    import numpy as np

    from dnarod.cli.rodbd import write_trajectory
    from dnarod.rodbd import RodModel
    from dnarod.rodbd.dynamics import simulate

    model = RodModel(n_segments=5, ds_nm=3.4, kappa0_per_nm=(0.0, 0.0, 0.0))
    res = simulate(model, 200 * 0.01, dt_ns=0.01, record_every=50, seed=1)
    h5, pdb = write_trajectory(res, tmp_path / "t.h5", tmp_path / "t.pdb")
    with h5py.File(h5) as f:
        assert tuple(f["h5md"].attrs["version"]) == (1, 1)
        assert np.allclose(f["particles/rod/position/value"][()], res.positions[0])
        q = f["observables/rod_frames/value"][()]
        assert q.shape == (4, 5, 4) and np.allclose(np.linalg.norm(q, axis=-1), 1)
        assert f["connectivity/rod_bonds"].shape == (5, 2)
    assert pdb.read_text().count("HETATM") + pdb.read_text().count("ATOM  ") == 6


def test_rod_bd_checkpoint_resume_gives_the_uninterrupted_summary(tmp_path, monkeypatch):
    """`rod bd --checkpoint-ns` interrupted after its first piece and continued with `--resume` writes the same
    summary as an uninterrupted run in pieces (electrostatic energies included in the checkpoint)."""
    import json

    from typer.testing import CliRunner

    import dnarod.cli.rodbd as cli
    from dnarod.cli import app

    args = ["rod", "bd", "--length-bp", "60", "--segment-bp", "10", "--duration-us", "0.06", "--trajectories", "2",
            "--ionic-strength-mM", "10", "--checkpoint-ns", "30", "--seed", "3"]
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "full")])
    assert r.exit_code == 0, r.output
    full = json.loads((tmp_path / "full" / "rod_bd_summary.json").read_text())
    save = cli._save_checkpoint

    def save_then_stop(*a, **k):
        save(*a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_save_checkpoint", save_then_stop)
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "cut")])
    assert r.exit_code != 0 and (tmp_path / "cut" / "rod_bd_checkpoint.npz").exists()
    assert not (tmp_path / "cut" / "rod_bd_summary.json").exists()
    monkeypatch.setattr(cli, "_save_checkpoint", save)
    r = CliRunner().invoke(app, [*args, "--resume", "--out", str(tmp_path / "cut")])
    assert r.exit_code == 0, r.output
    resumed = json.loads((tmp_path / "cut" / "rod_bd_summary.json").read_text())
    full.pop("files"), resumed.pop("files")
    assert resumed == full and full["electrostatic_energy_mean_kT"] > 0
    r = CliRunner().invoke(app, [*args[:-2], "--seed", "4", "--resume", "--out", str(tmp_path / "cut")])
    assert r.exit_code != 0 and "other options" in r.output
