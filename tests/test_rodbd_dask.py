"""Ensembles of Brownian-rod trajectories over Dask (dnarod.rodbd.dynamics.simulate_ensemble, thermal_loop's
``client``): per-trajectory random streams make the result equal to the local run, whatever the grouping."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dnarod.rodbd import RodModel
from dnarod.rodbd.dynamics import simulate, simulate_chunks, simulate_ensemble
from dnarod.rodbd.theory import equilibrium_states

FIELDS = ("positions", "frames", "energy_pN_nm", "last_positions", "last_frames", "fallbacks", "hand_force_pN",
          "hand_torque_pN_nm")


def _same(a, b):
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.times_ns, b.times_ns)


def test_ensemble_over_dask_equals_the_local_run(client):
    model = RodModel(n_segments=12, ds_nm=1.7, A1_pN_nm2=400.0, A2_pN_nm2=100.0)
    start = equilibrium_states(model, 5, seed=2)
    kw = dict(dt_ns=0.2 * model.stability_limit_ns(), record_every=50, seed=7)
    dur = 400 * kw["dt_ns"]
    local = simulate(model, dur, trajectories=5, start=start, threads=2, **kw)
    for batch in (1, 2):
        _same(simulate_ensemble(model, dur, trajectories=5, start=start, client=client, batch=batch, **kw), local)
    # pieces (checkpointed runs) spread over the cluster too
    loc = simulate_chunks(model, dur, dur / 2, start=start, trajectories=5, **kw)
    _same(simulate_chunks(model, dur, dur / 2, start=start, trajectories=5, client=client, batch=3, **kw), loc)


@pytest.mark.parametrize("command", ["rod", "lac", "ring"])
def test_bd_cli_with_scheduler_equals_the_local_run(client, tmp_path, command):
    """``dnarod rod bd --bc clamped``, ``dnarod lac bd`` (thermal_loop's ``client``) and the thermal ring
    ``rod bd --bc ring`` (with RPY hydrodynamics, which travel with the model) with ``--scheduler ADDRESS``:
    the summary JSON is that of the local run."""
    from typer.testing import CliRunner

    from dnarod.cli import app

    if command == "rod":
        args = ["rod", "bd", "--length-bp", "60", "--segment-bp", "10", "--bc", "clamped", "--duration-us", "0.02",
                "--trajectories", "3", "--seed", "4"]
    elif command == "ring":
        args = ["rod", "bd", "--bc", "ring", "--length-bp", "120", "--segment-bp", "10", "--duration-us", "0.01",
                "--trajectories", "3", "--seed", "4", "--hydrodynamics", "rpy"]
    else:
        args = ["lac", "bd", "--segment-bp", "4", "--duration-us", "0.001", "--burn-in-ns", "0.2", "--relax-ns", "2",
                "--trajectories", "4", "--seed", "3", "--no-trajectory"]
    runner = CliRunner()
    r_loc = runner.invoke(app, args + ["--out", str(tmp_path / "loc")])
    assert r_loc.exit_code == 0, r_loc.output
    r_d = runner.invoke(app, args + ["--out", str(tmp_path / "dask"), "--scheduler", client.scheduler.address])
    assert r_d.exit_code == 0, r_d.output
    name = f"{'lac' if command == 'lac' else 'rod'}_bd_summary.json"
    s_loc = json.loads((tmp_path / "loc" / name).read_text())
    s_d = json.loads((tmp_path / "dask" / name).read_text())
    s_loc.pop("files", None), s_d.pop("files", None)  # paths under the two OUT folders
    assert s_d == s_loc and "trajectories" in s_d
