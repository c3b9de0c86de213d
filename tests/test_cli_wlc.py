"""The command line as a user runs it: `dnarod ...` in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXE = [sys.executable, "-m", "dnarod"]

SUMMARY_KEYS = {"length_lp", "n_segments", "method", "samples", "seed", "elapsed_s", "r2_mean_nm2",
                "r2_stderr_nm2", "mean_cos_bend", "p_within", "j_factor_nM"}


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=300)
    if check and p.returncode != 0:
        raise AssertionError(f"exit {p.returncode}\nstdout:{p.stdout}\nstderr:{p.stderr}")
    return p


def test_version_and_help():
    from dnarod import __version__

    assert run("--version").stdout.strip() == f"dnarod {__version__}"
    for cmd in ([], ["wlc"], ["wlc", "equilibrium"], ["reproduce"]):
        out = run(*cmd, "--help").stdout
        assert "Usage" in out


SHARED = {"--lp-nm": "50.0", "--segment-nm": "10.0", "--law": "quadratic", "--ionic-strength-mM": None,
          "--charge-model": "manning", "--charge-e-per-nm": None, "--threads": "0", "--out": None, "--json": None}
BD_SHARED = {"--temperature-K": "298.15", "--viscosity-mPa-s": "1.0", "--dt-ns": None,
             "--scheme": "leimkuhler-matthews"}


@pytest.mark.parametrize("cmd", ["equilibrium", "bd", "looping"])
def test_wlc_commands_share_their_common_options(cmd: str):
    """The options defined once in cli/options.py are listed by every command, with the same defaults."""
    p = subprocess.run([*EXE, "wlc", cmd, "--help"], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "COLUMNS": "250"})
    lines = {ln.split()[1]: ln for ln in p.stdout.splitlines() if ln.startswith("│ --")}
    for flag, default in (SHARED | (BD_SHARED if cmd != "equilibrium" else {})).items():
        assert flag in lines, flag
        if default is not None:
            assert f"[default: {default}]" in lines[flag], lines[flag]
    assert "--progress" in lines and "--no-progress" in lines["--progress"]


@pytest.mark.parametrize("method", ["direct", "split", "pivot"])
def test_wlc_equilibrium_outputs(tmp_path: Path, method: str):
    j = tmp_path / "s.json"
    run("wlc", "equilibrium", "--length-lp", "1,2", "--length-lp", "3", "--samples", "20000",
        "--method", method, "--a-reac-nm", "5", "--a-reac-nm", "10", "--seed", "3", "--threads", "1",
        "--out", str(tmp_path / "o"), "--json", str(j), "--no-progress")
    data = json.loads(j.read_text())
    assert [d["length_lp"] for d in data] == [1, 2, 3]
    for d in data:
        expected = SUMMARY_KEYS | ({"acceptance", "autocorrelation_time"} if method == "pivot" else set())
        assert set(d) == expected
        assert set(d["p_within"]) == {"5", "10"} == set(d["j_factor_nM"])
        assert set(d["p_within"]["5"]) == {"value", "stderr"}
        assert d["method"] == method and d["seed"] == 3
    for f in ("figure5a.png", "wlc_equilibrium.h5", "wlc_equilibrium_distributions.csv"):
        assert (tmp_path / "o" / f).stat().st_size > 0
    import h5py

    with h5py.File(tmp_path / "o" / "wlc_equilibrium.h5") as h:
        assert set(h) == {"length_lp_1", "length_lp_2", "length_lp_3"}
        assert h["length_lp_1"]["density"].shape == (100,)


@pytest.mark.parametrize("args,needle", [
    (["--length-lp", "-1"], "length_nm must be > 0"),
    (["--length-lp", "1.05"], "segment_nm must divide length_nm"),
    (["--segment-nm", "100", "--length-lp", "1"], "segment_nm must be <= length_nm"),
    (["--a-reac-nm", "0"], "a_reac_nm[0] must be > 0"),
    (["--samples", "0"], "samples must be >= 1"),
    (["--method", "magic"], "method must be one of"),
    (["--length-lp", "abc"], "must be numbers"),
])
def test_wlc_equilibrium_bad_input_is_a_clear_error(tmp_path: Path, args, needle):
    p = run("wlc", "equilibrium", *args, "--samples" if "--samples" not in args else "--seed",
            "100" if "--samples" not in args else "0", "--out", str(tmp_path), "--no-progress", check=False)
    assert p.returncode == 2
    assert needle in (p.stderr + p.stdout)
    assert "Traceback" not in p.stderr


BD_KEYS = {"length_lp", "n_segments", "dt_ns", "duration_us", "mean_cos_bend", "mean_cos_bend_stderr", "r2_mean_nm2",
           "r2_stderr_nm2", "com_diffusion_nm2_per_ns", "com_diffusion_expected_nm2_per_ns", "max_bond_rel_error",
           "elapsed_s",
           # issue 14: the mobility and its expected COM diffusion, and the error of the measured one
           "hydrodynamics", "bead_radius_nm", "viscosity_mPa_s", "temperature_K", "com_diffusion_kirkwood_nm2_per_ns",
           "com_diffusion_stderr_nm2_per_ns", "scheme"}
LOOP_KEYS = {"length_lp", "a_reac_nm", "events", "censored", "tau_mean_ms", "tau_stderr_ms", "tau_std_ms",
             "tau_median_ms", "dt_ns", "theory_sss_ms", "elapsed_s"}


def test_wlc_bd_outputs_h5md_and_snapshots(tmp_path: Path):
    import gemmi
    import h5py

    j = tmp_path / "bd.json"
    run("wlc", "bd", "--length-lp", "1", "--duration-us", "2", "--trajectories", "2", "--seed", "1",
        "--trajectory", str(tmp_path / "t.h5"), "--snapshot", str(tmp_path / "s.pdb"), "--out", str(tmp_path),
        "--json", str(j), "--no-progress")
    d = json.loads(j.read_text())
    assert set(d) == BD_KEYS and d["n_segments"] == 5
    with h5py.File(tmp_path / "t.h5") as h:
        assert list(h["h5md"].attrs["version"]) == [1, 1]
        assert h["h5md/creator"].attrs["name"] == "dnarod"
        pos = h["particles/chain/position/value"]
        assert pos.shape[1:] == (6, 3) and pos.attrs["unit"] == "nm"
        assert h["particles/chain/position/time"].shape == (pos.shape[0],)
        assert h["particles/chain/box"].attrs["dimension"] == 3
        assert np.allclose(np.linalg.norm(np.diff(pos[-1], axis=0), axis=1), 10.0)
    st = gemmi.read_structure(str(tmp_path / "s.pdb"))
    assert sum(1 for _ in st[0].all()) == 6
    run("wlc", "bd", "--length-lp", "1", "--duration-us", "1", "--snapshot", str(tmp_path / "s.xyz"),
        "--out", str(tmp_path), "--no-progress")
    assert (tmp_path / "s.xyz").read_text().splitlines()[0] == "6"


def test_wlc_looping_outputs_and_resume(tmp_path: Path):
    args = ("wlc", "looping", "--length-lp", "2", "--a-reac-nm", "15,20", "--events", "4", "--seed", "2",
            "--out", str(tmp_path), "--no-progress")
    run(*args)
    data = json.loads((tmp_path / "looping_summary.json").read_text())
    assert [(d["length_lp"], d["a_reac_nm"]) for d in data] == [(2, 15), (2, 20)]
    assert all(set(d) == LOOP_KEYS for d in data)
    assert (tmp_path / "figure5b.png").stat().st_size > 0
    csv = tmp_path / "first_passage_l2_a15.csv"
    assert len(csv.read_text().splitlines()) == 5
    run(*args, "--resume", "--no-theory")
    again = json.loads((tmp_path / "looping_summary.json").read_text())
    assert [d["tau_mean_ms"] for d in again] == [d["tau_mean_ms"] for d in data]


@pytest.mark.parametrize("args,needle", [
    (["wlc", "looping", "--length-lp", "1", "--a-reac-nm", "60", "--events", "2"], "a_reac_nm must be < the contour"),
    (["wlc", "looping", "--length-lp", "1", "--events", "0"], "events must be >= 1"),
    (["wlc", "bd", "--dt-ns", "500"], "exceeds the stability limit"),
    (["wlc", "bd", "--duration-us", "-1"], "duration_us must be > 0"),
    (["wlc", "looping", "--method", "magic"], "method must be one of 'brute', 'ffs'; got 'magic'"),
    (["wlc", "bd", "--charge-model", "bare"], "--charge-model/--charge-e-per-nm need --ionic-strength-mM"),
])
def test_bd_commands_bad_input(tmp_path: Path, args, needle):
    p = run(*args, "--out", str(tmp_path), "--no-progress", check=False)
    assert p.returncode == 2, p.stderr
    assert needle in (p.stderr + p.stdout)
    assert "Traceback" not in p.stderr


def test_wlc_commands_accept_ionic_strength(tmp_path: Path):
    j = tmp_path / "e.json"
    run("wlc", "equilibrium", "--length-lp", "1", "--method", "pivot", "--samples", "4000", "--ionic-strength-mM", "10",
        "--out", str(tmp_path), "--json", str(j), "--no-progress")
    d = json.loads(j.read_text())[0]
    assert d["ionic_strength_mM"] == 10 and d["debye_length_nm"] == pytest.approx(3.04, abs=0.01)
    run("wlc", "bd", "--length-lp", "1", "--duration-us", "1", "--ionic-strength-mM", "25", "--out", str(tmp_path),
        "--json", str(j), "--no-progress")
    assert json.loads(j.read_text())["ionic_strength_mM"] == 25
    p = run("wlc", "equilibrium", "--length-lp", "1", "--method", "direct", "--samples", "100", "--ionic-strength-mM",
            "-1", "--out", str(tmp_path), "--no-progress", check=False)
    assert p.returncode == 2 and "ionic_strength_mM must be >= 0" in p.stderr and "Traceback" not in p.stderr
