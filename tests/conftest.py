"""Shared fixtures. Tests that read ../shared skip cleanly when it is absent (a user's clone has none)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REFERENCE = SHARED / "reference"


@pytest.fixture
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip("../shared/reference is absent (only developers' checkouts have it)")
    return REFERENCE


@pytest.fixture(scope="module")
def client():
    """A Dask client on an in-process LocalCluster (one worker, two threads; skipped without dask.distributed),
    one per test module."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cl, \
            distributed.Client(cl) as c:
        yield c


@pytest.fixture
def rod_loop_toml() -> str:
    """A 40-nm clamped loop for `dnarod rod solve`: the ring, then the end moved to a target clamp (6 steps).
    Tests append further [[continuation]] stages or tables."""
    return ROD_LOOP_TOML


ROD_LOOP_TOML = """
[model]
length_nm = 40.0
[initial]
type = "ring"
[bc]
start_r_nm = [0.0, 0.0, 0.0]
start_d1 = [0.0, 0.0, 1.0]
start_d3 = [1.0, 0.0, 0.0]
end_r_nm = [5.0, 3.0, 2.0]
end_d1 = [0.0, 0.0, 1.0]
end_d3 = [-1.0, 0.0, 0.0]
[[continuation]]
parameter = "move_end"
steps = 6
"""
