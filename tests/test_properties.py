"""Property tests of the numeric options (issue 16): any value, finite or not, gives a result without NaN
or one clean error line (exit 2, no traceback).

Hypothesis draws each option's value (finite, non-finite, huge, tiny, negative; derandomized, few examples)
into a small base run that finishes in a fraction of a second when the value is valid. Values that are
valid but make a run long (a tiny time step) are skipped with ``assume``: that is a size question, bounded
elsewhere (``_validate.work``), not a correctness one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from dnarod.cli import app

runner = CliRunner()
EDGES = [0.0, -0.0, -1.0, 1e-300, -1e-300, 1e300, -1e300, float("nan"), float("inf"), float("-inf"), 0.5, 2.0]
values = st.one_of(st.sampled_from(EDGES), st.floats(allow_nan=True, allow_infinity=True))
SETTINGS = settings(max_examples=5, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _text(x: float) -> str:
    return repr(x) if math.isfinite(x) else str(x)


def _check(args: list[str], out: Path, finite_keys: tuple[str, ...], nullable: tuple[str, ...] = ()) -> None:
    res = runner.invoke(app, args)
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("note:")]
        assert len(lines) == 1 and lines[0].startswith("error: "), res.output
        return
    assert res.exit_code == 0, (args, res.exit_code, res.output, res.exception)
    assert "nan" not in res.stderr.replace("nanometre", "").lower().split("wrote")[0], res.stderr
    for path in out.rglob("*.json"):
        if path.name == "dnarod_run.json":
            continue
        data = json.loads(path.read_text())
        for row in data if isinstance(data, list) else [data]:
            for k in finite_keys:
                if k in row and not (k in nullable and row[k] is None):
                    assert row[k] is not None and math.isfinite(row[k]), (args, k, row[k])


@pytest.mark.parametrize("flag", ["--lp-nm", "--segment-nm", "--stiffness", "--a-reac-nm", "--excluded-volume-nm"])
@SETTINGS
@given(x=values)
def test_equilibrium_numeric_options(tmp_path_factory, flag: str, x: float):
    out = tmp_path_factory.mktemp("eq")
    if flag in ("--lp-nm", "--segment-nm") and math.isfinite(x) and x > 0:
        lp, b = (x, 10.0) if flag == "--lp-nm" else (50.0, x)
        assume(not 200 < lp / b < 1e7)   # valid but many segments: slow, not wrong
    method = "pivot" if flag == "--excluded-volume-nm" else "direct"
    _check(["wlc", "equilibrium", "--length-lp", "1", "--samples", "400", "--method", method, "--bins", "10",
            "--threads", "1", "--no-progress", "--out", str(out), flag, _text(x)], out,
           ("r2_mean_nm2", "r2_stderr_nm2", "mean_cos_bend"))


@pytest.mark.parametrize("flag", ["--duration-us", "--dt-ns", "--temperature-K", "--viscosity-mPa-s", "--record-ns"])
@SETTINGS
@given(x=values)
def test_bd_numeric_options(tmp_path_factory, flag: str, x: float):
    out = tmp_path_factory.mktemp("bd")
    if math.isfinite(x) and x > 0:
        if flag == "--duration-us":
            assume(x <= 0.5)
        if flag in ("--dt-ns", "--record-ns"):
            assume(x >= 0.05)
        if flag == "--viscosity-mPa-s":
            assume(x >= 1e-3)   # a thinner solvent needs many more steps per record (slow, not wrong)
        if flag == "--temperature-K":
            assume(x <= 1e4)
    base = {"--duration-us": "0.3", "--record-ns": "10"}
    base.pop(flag, None)
    args = ["wlc", "bd", "--length-lp", "1", "--trajectories", "1", "--threads", "1", "--no-progress",
            "--out", str(out), flag, _text(x)]
    for k, val in base.items():
        args += [k, val]
    _check(args, out, ("mean_cos_bend", "r2_mean_nm2", "com_diffusion_nm2_per_ns"))


@pytest.mark.parametrize("flag", ["--dt-ns", "--a-reac-nm", "--max-time-ms"])
@settings(max_examples=5, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(x=values)
def test_looping_numeric_options(tmp_path_factory, flag: str, x: float):
    out = tmp_path_factory.mktemp("loop")
    if math.isfinite(x) and x > 0:
        if flag == "--dt-ns":
            assume(x >= 0.1)
        if flag == "--max-time-ms":
            assume(x <= 0.05)
        if flag == "--a-reac-nm":
            assume(x >= 20.0)   # a small radius is a long first passage (slow, not wrong)
    args = ["wlc", "looping", "--length-lp", "1", "--events", "2", "--no-theory", "--threads", "1",
            "--no-progress", "--out", str(out), flag, _text(x)]
    if flag != "--max-time-ms":
        args += ["--max-time-ms", "0.05"]
    # no closure within the censoring time: the mean is then unknown (null, and said so), not NaN
    _check(args, out, ("tau_mean_ms", "tau_stderr_ms", "dt_ns"), nullable=("tau_mean_ms", "tau_stderr_ms"))


@pytest.mark.parametrize("flag", ["--twist-turns", "--a-over-c", "--length-nm"])
@settings(max_examples=3, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(x=values)
def test_rod_ring_numeric_options(tmp_path_factory, flag: str, x: float):
    out = tmp_path_factory.mktemp("ring")
    _check(["rod", "ring", "--out", str(out), flag, _text(x)], out,
           ("energy_kT", "energy_exact_kT", "twist_turns", "writhe_turns", "lowest_eigenvalue"))
