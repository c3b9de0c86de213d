"""The solvers run their small dense linear algebra with single-threaded BLAS (dnarod._blas)."""

import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")

import scipy.linalg  # noqa: E402,F401  (loads the BLAS libraries the solver uses, as collocation does)

from dnarod._blas import single_threaded_blas  # noqa: E402


def test_blas_is_single_threaded_inside_and_restored_after():
    before = {i["filepath"]: i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}
    with single_threaded_blas():
        inside = [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
        with single_threaded_blas():  # re-entrant (continuation calls solve)
            pass
        assert inside and all(n == 1 for n in inside)
    after = {i["filepath"]: i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}
    assert after == before
