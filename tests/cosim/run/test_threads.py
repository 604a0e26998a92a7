"""BLAS threads of a batch (cosim/run/threads.py): one per batch process by default, in every engine, the
libraries' setting restored after; the user's own variables and DCUKF_BLAS_THREADS are honoured."""

from __future__ import annotations

import numpy as np  # noqa: F401  (loads the BLAS library threadpoolctl limits)
import pytest
from threadpoolctl import threadpool_info

from dcukf.cosim.run import threads
from dcukf.cosim.campaign.engines import ScenarioSource, run_batch_task
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.resolve import load_scenario


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def no_user_choice(monkeypatch):
    for v in (*threads.USER_VARIABLES, threads.ENV):
        monkeypatch.delenv(v, raising=False)


def test_limit_from_the_environment(no_user_choice, monkeypatch):
    assert threads.batch_blas_threads() == 1
    monkeypatch.setenv(threads.ENV, "3")
    assert threads.batch_blas_threads() == 3
    monkeypatch.setenv(threads.ENV, "0")
    assert threads.batch_blas_threads() is None
    for bad in ("two", "-1"):
        monkeypatch.setenv(threads.ENV, bad)
        with pytest.raises(CosimError, match=f"{threads.ENV} = '{bad}': give a whole number"):
            threads.batch_blas_threads()
    monkeypatch.delenv(threads.ENV)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert threads.batch_blas_threads() is None


def test_blas_threads_limits_and_restores(no_user_choice):
    before = _blas_threads()
    assert before, "numpy's BLAS library is not visible to threadpoolctl"
    with threads.blas_threads():
        assert set(_blas_threads()) == {1}
    assert _blas_threads() == before


@pytest.mark.filterwarnings("ignore::dcukf.cosim.errors.ScenarioWarning")  # a short run
def test_every_batch_runs_with_one_blas_thread(no_user_choice):
    """The batch task itself is limited (the in-process engine, local workers and Dask workers all call it):
    an observer made inside the batch sees one BLAS thread."""
    seen = []

    def observers(setup, runs):
        seen.append(_blas_threads())
        return []

    sc = load_scenario("three_inertia_multirate").with_overrides(runs=1, duration="0.2", log="none")
    run_batch_task(ScenarioSource.of(sc), [0], None, "none", observers=observers)
    assert seen and set(seen[0]) == {1}
