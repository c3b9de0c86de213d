"""``dnarod rod bd``: the free-rod summary has issue 12's keys and its numbers agree with the exact values."""

from __future__ import annotations

import json
import subprocess
import sys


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


def test_rod_bd_refuses_what_is_not_built(tmp_path):
    p = subprocess.run([sys.executable, "-m", "dnarod", "rod", "bd", "--bc", "ring", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "only 'free'" in (p.stderr + p.stdout)
