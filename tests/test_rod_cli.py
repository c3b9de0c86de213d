"""The ``dnarod rod`` commands: JSON keys and values."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from dnarod.cli import app

runner = CliRunner()


def test_rod_ring_json(tmp_path):
    js = tmp_path / "ring.json"
    res = runner.invoke(app, ["rod", "ring", "--twist-turns", "0.5", "--a-over-c", "1.0", "--scan-to", "2.0",
                              "--steps", "5", "--json", str(js), "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    d = json.loads(js.read_text())
    for key in ("energy_kT", "energy_exact_kT", "twist_turns", "writhe_turns", "link_turns", "stable",
                "bifurcation_twist_turns"):
        assert key in d
    assert abs(d["energy_kT"] / d["energy_exact_kT"] - 1) < 1e-6
    assert np.isclose(d["twist_turns"], 0.5, atol=1e-6) and d["stable"] is True
    assert abs(d["bifurcation_twist_turns"] / np.sqrt(3) - 1) < 1e-2
    assert (tmp_path / "ring.h5").exists() and (tmp_path / "ring.png").exists()


def test_rod_ring_bad_input(tmp_path):
    res = runner.invoke(app, ["rod", "ring", "--a-over-c", "-1", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "a_over_c" in res.output


def test_rod_solve_json(tmp_path, rod_loop_toml):
    cfg = tmp_path / "loop.toml"
    cfg.write_text(rod_loop_toml + """[[continuation]]
parameter = "A_over_C"
to = 1.0
steps = 3
""")
    js = tmp_path / "s.json"
    res = runner.invoke(app, ["rod", "solve", str(cfg), "--out", str(tmp_path), "--json", str(js)])
    assert res.exit_code == 0, res.output
    d = json.loads(js.read_text())
    for key in ("energy_kT", "energy_bend_kT", "energy_twist_kT", "twist_turns", "writhe_turns", "link_turns",
                "stable", "end_force_pN", "end_torque_pN_nm", "newton_iterations", "mesh_nodes", "elapsed_s"):
        assert key in d, key
    assert np.isclose(d["energy_kT"], d["energy_bend_kT"] + d["energy_twist_kT"])
    assert d["bending_split"] == "harmonic"   # the documented default of [model] mean
    F = np.array(d["end_force_pN"])
    assert F.shape == (2, 3) and np.allclose(F[0], -F[1], atol=1e-8)  # no load: the supports balance
    assert (tmp_path / "solution.h5").exists() and (tmp_path / "solution.png").exists()


def test_rod_solve_bad_config(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[model]\nlength_nm = 10\nbogus = 1\n")
    res = runner.invoke(app, ["rod", "solve", str(cfg), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "bogus" in res.output


def test_rod_config_anisotropy_keeps_the_chosen_mean():
    """A [model] anisotropy reached by a continuation stage ends at the configured split of A."""
    from dnarod.rod.config import build_model, run_config
    from dnarod.rod.model import bending_mean

    base = {"model": {"length_nm": 30.0, "anisotropy": 2.0}, "initial": {"type": "ring"},
            "continuation": [{"parameter": "anisotropy", "to": 2.0, "steps": 2, "method": "natural"}]}
    for mean in ("harmonic", "arithmetic"):
        cfg = {**base, "model": {**base["model"], "mean": mean}}
        target = build_model(cfg["model"])
        sol, rep = run_config(cfg)
        assert rep["bending_split"] == mean
        m = sol.problem.model
        assert np.isclose(float(m.A1) / float(m.A2), 2.0)
        assert np.isclose(bending_mean(float(m.A1), float(m.A2), mean),
                          bending_mean(float(target.A1), float(target.A2), mean), rtol=1e-12)
