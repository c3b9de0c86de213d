"""No lost work (issue 16): runs killed with SIGKILL at random moments, then resumed or rerun, give the
uninterrupted result; a torn CSV tail is repaired, a damaged or foreign log refused.

The killed runs are subprocesses (`python -m dnarod`), the reference and the final runs in-process.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dnarod.cli import app

runner = CliRunner()
REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO / "python") + os.pathsep + os.environ.get("PYTHONPATH", "")}
LOOP = ["wlc", "looping", "--length-lp", "1", "--a-reac-nm", "20", "--events", "8", "--seed", "2", "--no-theory",
        "--threads", "1", "--no-progress"]
EQ = ["wlc", "equilibrium", "--length-lp", "1,2", "--samples", "20000", "--method", "direct", "--seed", "4",
      "--threads", "1", "--no-progress"]
CSV = "first_passage_l1_a20.csv"


def _rows(csv: Path) -> dict[str, list[str]]:
    lines = [ln for ln in csv.read_text().splitlines() if ln and not ln.startswith(("#", "trajectory"))]
    return {ln.split(",")[0]: ln.split(",") for ln in lines}


def _summary(path: Path) -> list[dict]:
    data = json.loads(path.read_text())
    for d in data:
        d.pop("elapsed_s", None)
    return data


def _kill_when(args: list[str], ready, extra_s: float, timeout_s: float = 120.0) -> int | None:
    """Start ``dnarod args``; SIGKILL it ``extra_s`` after ``ready()`` first holds. Returns the exit status
    when it finished first, else None."""
    p = subprocess.Popen([sys.executable, "-m", "dnarod", *args], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, env=ENV)
    t0 = time.monotonic()
    try:
        while p.poll() is None and not ready() and time.monotonic() - t0 < timeout_s:
            time.sleep(0.01)
        time.sleep(extra_s)
        if p.poll() is not None:
            return p.returncode
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        return None
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_sigkill_during_looping_then_resume_gives_the_uninterrupted_result(tmp_path: Path):
    ref = tmp_path / "ref"
    r = runner.invoke(app, [*LOOP, "--out", str(ref)])
    assert r.exit_code == 0, r.output
    want = _rows(ref / CSV)
    assert len(want) == 8
    out = tmp_path / "run"
    rng = np.random.default_rng(16)
    killed = 0
    # kills: one during start-up (before any row), then after a random number of finished rows
    for rows_before in (0, int(rng.integers(1, 4)), int(rng.integers(4, 7))):
        csv = out / CSV

        def ready(n=rows_before) -> bool:
            return n == 0 or (csv.exists() and len(_rows(csv)) >= n)

        status = _kill_when([*LOOP, "--out", str(out), "--resume"], ready, float(rng.uniform(0.0, 0.05)))
        killed += status is None
    assert killed >= 2
    if (out / CSV).exists():   # a write torn by a kill, as a kill in the middle of os.write leaves it
        with open(out / CSV, "a") as fh:
            fh.write("7,12345.0")
    r = runner.invoke(app, [*LOOP, "--out", str(out), "--resume"])
    assert r.exit_code == 0, r.output
    got = _rows(out / CSV)
    assert {k: v[1:] for k, v in got.items()} == {k: v[1:] for k, v in want.items()}
    assert _summary(out / "looping_summary.json") == _summary(ref / "looping_summary.json")
    assert not list(out.glob(".*.tmp"))
    assert json.loads((out / "dnarod_run.json").read_text())["status"] == "complete"

    # the log is refused when damaged in the middle, or when its rows belong to another run
    lines = (out / CSV).read_text().splitlines()
    (out / CSV).write_text("\n".join(lines[:3] + ["3,garbage"] + lines[3:]) + "\n")
    r = runner.invoke(app, [*LOOP, "--out", str(out), "--resume"])
    assert r.exit_code == 2 and f"{CSV}: line 4" in r.stderr and "Traceback" not in r.output
    (out / CSV).write_text("\n".join(lines) + "\n")
    (out / f"{CSV}.meta.json").unlink()          # without the sidecar the rows' run ids still tell
    other = [a if a != "2" else "3" for a in LOOP]  # another seed
    r = runner.invoke(app, [*other, "--out", str(out), "--resume"])
    assert r.exit_code == 2 and "written by another run" in r.stderr, r.output
    (out / f"{CSV}.meta.json").write_text("{ not json")
    r = runner.invoke(app, [*LOOP, "--out", str(out), "--resume"])
    assert r.exit_code == 2 and f"{CSV}.meta.json is not valid JSON" in r.stderr, r.output


def _complete_or_absent(out: Path) -> None:
    import h5py

    for f in out.iterdir():
        if f.name.startswith("."):
            continue
        if f.suffix == ".json":
            json.loads(f.read_text())
        elif f.suffix == ".h5":
            with h5py.File(f) as h:
                assert len(h) > 0
        elif f.suffix == ".csv":
            text = f.read_text()
            assert text.endswith("\n") and len(text.splitlines()) > 2
        elif f.suffix == ".png":
            assert f.read_bytes()[-8:-4] == b"IEND"


def test_sigkill_during_equilibrium_leaves_whole_files_and_a_rerun_gives_the_result(tmp_path: Path):
    ref = tmp_path / "ref"
    r = runner.invoke(app, [*EQ, "--out", str(ref)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "run"
    rng = np.random.default_rng(7)
    for _ in range(2):
        t_start = time.monotonic()
        delay = float(rng.uniform(0.5, 4.0))
        _kill_when([*EQ, "--out", str(out)], lambda: time.monotonic() - t_start > delay, 0.0)
        if out.exists():
            _complete_or_absent(out)   # every file under its final name is whole (atomic writes)
    r = runner.invoke(app, [*EQ, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert _summary(out / "summary.json") == _summary(ref / "summary.json")
    assert not list(out.glob(".*.tmp"))
    assert json.loads((out / "dnarod_run.json").read_text())["status"] == "complete"


def test_api_torn_tail_is_repaired(tmp_path: Path):
    from dnarod.wlc import DiscreteWLC
    from dnarod.wlc.bd import BeadRodModel
    from dnarod.wlc.looping import first_passage

    m = BeadRodModel(DiscreteWLC(50.0))
    f = tmp_path / "fp.csv"
    ref = first_passage(m, 20.0, 4, seed=5, threads=1, output=f)
    with open(f, "ab") as fh:
        fh.write(b"9,1.0,0,1e-1")           # torn mid-line
    res = first_passage(m, 20.0, 5, seed=5, threads=1, output=f, resume=True)
    assert res.extra["repaired_bytes"] == len(b"9,1.0,0,1e-1") and res.extra["resumed"] == 4
    assert np.array_equal(res.times_ns[:4], ref.times_ns)
    assert all(len(ln.split(",")) == 6 for ln in f.read_text().splitlines()[1:])
    with pytest.raises(ValueError, match="written by another run"):
        (tmp_path / "fp.csv.meta.json").unlink()
        first_passage(m, 20.0, 5, seed=6, threads=1, output=f, resume=True)
