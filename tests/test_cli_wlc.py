"""The command line as a user runs it: `dnarod ...` in a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
