"""Loop closure with hydrodynamic interactions over a Dask cluster (a LocalCluster here): every trajectory has
its own random streams, so the first-passage times equal the local run's bit for bit whatever the batching,
through the API (``first_passage(..., client=)``) and the CLI (``wlc looping --hydrodynamics rpy --scheduler``).
Also: the compiled HI step gives the same trajectories on 1 and 2 threads for a chain long enough (60 beads)
that the dense kernels run their SIMD lanes and the Lanczos square root is the noise method."""

from __future__ import annotations

import csv
import json

import numpy as np

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel, simulate
from dnarod.wlc.looping import first_passage

A_NM = 40.0  # reaction radius close to the 50 nm contour: closures within a few thousand steps


def _model() -> BeadRodModel:
    return BeadRodModel(DiscreteWLC(50.0), hydrodynamics="rpy", dt_ns=0.5)


def test_hi_first_passage_over_dask_equals_the_local_run(client):
    m = _model()
    local = first_passage(m, A_NM, 5, seed=8, threads=2, max_time_ms=0.05)
    assert local.events >= 3
    for batch in (1, 2):
        d = first_passage(m, A_NM, 5, seed=8, client=client, batch=batch, max_time_ms=0.05)
        assert np.array_equal(d.times_ns, local.times_ns) and np.array_equal(d.censored, local.censored), batch
    assert local.summary()["hydrodynamics"] == "rpy"


def _csv_times(path):
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and r[0].isdigit()]
    return sorted((int(r[0]), r[1]) for r in rows)


def test_wlc_looping_with_rpy_and_scheduler_equals_the_local_run(client, tmp_path):
    from typer.testing import CliRunner

    from dnarod.cli import app

    args = ["wlc", "looping", "--length-lp", "1", "--a-reac-nm", f"{A_NM:g}", "--events", "4", "--seed", "5",
            "--max-time-ms", "0.05", "--dt-ns", "0.5", "--hydrodynamics", "rpy", "--no-theory", "--no-progress"]
    runner = CliRunner()
    r_loc = runner.invoke(app, args + ["--out", str(tmp_path / "loc")])
    assert r_loc.exit_code == 0, r_loc.output
    r_d = runner.invoke(app, args + ["--out", str(tmp_path / "dask"), "--scheduler", client.scheduler.address])
    assert r_d.exit_code == 0, r_d.output
    rows = [json.loads((tmp_path / sub / "looping_summary.json").read_text()) for sub in ("loc", "dask")]
    for r in rows:
        for row in r:
            row.pop("elapsed_s")
    assert rows[0] == rows[1] and rows[0][0]["hydrodynamics"] == "rpy" and rows[0][0]["events"] >= 1
    name = f"first_passage_l1_a{A_NM:g}.csv"
    assert _csv_times(tmp_path / "loc" / name) == _csv_times(tmp_path / "dask" / name)


def test_hi_step_is_the_same_on_one_or_two_threads_at_60_beads():
    m = BeadRodModel(DiscreteWLC(590.0), hydrodynamics="rpy", dt_ns=0.25)
    assert m.noise_method == "auto"  # Lanczos from 50 beads on
    a = simulate(m, 0.05, n_trajectories=3, seed=2, threads=1, record_ns=2.5, keep_positions=True)
    b = simulate(m, 0.05, n_trajectories=3, seed=2, threads=2, record_ns=2.5, keep_positions=True)
    assert np.array_equal(a.positions_nm, b.positions_nm) and a.positions_nm.shape[-2] == 60
