"""The power-grid built-ins run from the CLI: power_grid_14 and power_grid_39 with every estimator (shortened),
power_grid_npcc shortened to two estimators and three ticks; the full `dcukf run power_grid_npcc --runs 1` is
`slow`."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from dcukf.commands.cli import main
from dcukf.cosim.run.resolve import load_scenario
from dcukf.logs import read


def summary(out) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_power_grid_14_runs_every_estimator(tmp_path, capsys):
    out = tmp_path / "r14"
    assert main(["run", "power_grid_14", "--runs", "1", "--duration", "0.4", "--workers", "1", "--out", str(out)]) == 0
    s = summary(out)
    sc = load_scenario("power_grid_14")
    assert list(s["estimators"]) == [e.name for e in sc.estimators] and s["ticks"] == 21
    for name, e in s["estimators"].items():
        assert e["diverged"] == 0, name
    log = read(out / "logs" / "run0000.mcap")
    x = log.get("/truth", "x")
    assert x.shape == (21, 10) and np.all(np.isfinite(x))
    # the multi-rate groups: node 6 (electrical powers, every 5th tick) reports at ticks 0, 5, 10, ...
    assert log.get("/sensors/6", "tick").tolist() == [0, 5, 10, 15, 20]


def test_power_grid_39_runs_every_estimator(tmp_path):
    """The IEEE 39-bus built-in: every estimator over 21 ticks without a covariance failure (the scaled sigma
    set, centre weight (3 - n)/3 = -17/3 at n = 20, failed at tick 0 at the power concentrators: the scenario
    uses rule = "equal"), the concentrators at 10 frames per second."""
    out = tmp_path / "r39"
    assert main(["run", "power_grid_39", "--runs", "1", "--duration", "0.4", "--workers", "1", "--out", str(out)]) == 0
    s = summary(out)
    sc = load_scenario("power_grid_39")
    assert list(s["estimators"]) == [e.name for e in sc.estimators] and s["ticks"] == 21
    assert {e.kind for e in sc.estimators} == {
        "isolated",
        "state_diffusion",
        "subspace",
        "info_diffusion",
        "hinf",
        "wac_ukf",
        "centralized",
    }
    for name, e in s["estimators"].items():
        assert e["diverged"] == 0, name
    log = read(out / "logs" / "run0000.mcap")
    x = log.get("/truth", "x")
    assert x.shape == (21, 20) and np.all(np.isfinite(x))
    assert log.get("/sensors/11", "tick").tolist() == [0, 5, 10, 15, 20]


def test_power_grid_npcc_runs_shortened(tmp_path):
    out = tmp_path / "npcc"
    assert (
        main(
            [
                "run",
                "power_grid_npcc",
                "--runs",
                "1",
                "--duration",
                "0.04",
                "--estimators",
                "state_diffusion,centralized",
                "--log",
                "estimates",
                "--workers",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    s = summary(out)
    assert s["ticks"] == 3 and list(s["estimators"]) == ["state_diffusion", "centralized"]
    assert all(e["diverged"] == 0 for e in s["estimators"].values())
    x = read(out / "logs" / "run0000.mcap").get("/estimators/centralized/estimate", "x")
    assert x.shape[-1] == 96 and np.all(np.isfinite(x))


@pytest.mark.slow
def test_power_grid_npcc_full_run(tmp_path, capsys):
    """`dcukf run power_grid_npcc --runs 1` as the issue asks: every estimator, full logs; prints the wall time."""
    out = tmp_path / "full"
    start = time.perf_counter()
    assert main(["run", "power_grid_npcc", "--runs", "1", "--workers", "1", "--out", str(out)]) == 0
    wall = time.perf_counter() - start
    s = summary(out)
    assert s["ticks"] == 51 and len(s["estimators"]) == 7
    assert all(e["diverged"] == 0 for e in s["estimators"].values())
    print(
        f"power_grid_npcc, 1 run: {wall:.1f} s wall; "
        + ", ".join(f"{k} {e['wall_s']:.1f} s" for k, e in s["estimators"].items())
    )
