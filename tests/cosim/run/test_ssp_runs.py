"""three_inertia_ssp runs from the CLI with every estimator, its truth co-simulated from five component FMUs;
with the same seed its truth is three_inertia_multirate's (same x0, same noise) up to the coupling error."""

from __future__ import annotations

import json

import numpy as np

from dcukf.commands.cli import main
from dcukf.logs import read


def test_three_inertia_ssp_runs_and_its_truth_is_the_monolithic_one_up_to_the_coupling_error(tmp_path):
    logs = {}
    for name in ("three_inertia_ssp", "three_inertia_multirate"):
        out = tmp_path / name
        assert main(["run", name, "--runs", "1", "--duration", "3", "--workers", "1", "--out", str(out)]) == 0
        logs[name] = read(out / "logs" / "run0000.mcap")
    s = json.loads((tmp_path / "three_inertia_ssp" / "summary.json").read_text())
    assert s["ticks"] == 61 and s["estimators"]["centralized"]["diverged"] == 0
    x_ssp, x_mono = (logs[n].get("/truth", "x") for n in ("three_inertia_ssp", "three_inertia_multirate"))
    assert x_ssp.shape == x_mono.shape == (61, 6)
    np.testing.assert_array_equal(x_ssp[0], x_mono[0])  # the same initial state
    gap = np.abs(x_ssp - x_mono).max()
    # the coupling error at Δ = 0.05 s over 3 s (measured 0.19 on states of size ~1: the zero-order hold of the
    # shaft torques acts as a negative damping k Δ / 2 = 0.025 beside d = 0.05; docs/ssp.md)
    assert 1e-3 < gap < 0.3, gap
    # the sensors read component outputs: s1 is shaft1.twist = th1 - th2 of the composed truth
    log = logs["three_inertia_ssp"]
    ticks = log.get("/sensors/1", "tick")
    np.testing.assert_allclose(
        log.get("/sensors/1", "y_clean")[:, 0], x_ssp[ticks, 0] - x_ssp[ticks, 2], rtol=0, atol=1e-12
    )
    # every connection's value at every tick on /plant/connections, with its input's unit
    names = list(log.get("/plant/connections", "connections")[0])
    units = dict(zip(names, log.get("/plant/connections", "units")[0]))
    value = log.get("/plant/connections", "value")
    assert value.shape == (61, 12) and len(names) == 12
    assert units["inertia1.th -> shaft1.th_a"] == "rad" and units["shaft1.tau_b -> inertia2.tau_l"] == "N.m"
    np.testing.assert_array_equal(value[:, names.index("inertia1.th -> shaft1.th_a")], x_ssp[:, 0])
    np.testing.assert_array_equal(value[:, names.index("inertia3.omega -> shaft2.omega_b")], x_ssp[:, 5])
    tau = value[:, names.index("shaft1.tau_b -> inertia2.tau_l")]  # k twist + d (omega1 - omega2), k = 1, d = 0.05
    np.testing.assert_allclose(tau, (x_ssp[:, 0] - x_ssp[:, 2]) + 0.05 * (x_ssp[:, 1] - x_ssp[:, 3]), atol=1e-12)
    np.testing.assert_array_equal(value[:, names.index("shaft1.tau_a -> inertia1.tau_r")], -tau)
    assert "/plant/connections" not in logs["three_inertia_multirate"].topics  # one FMU: no connections


def test_a_timed_event_on_a_component_parameter_reaches_the_system(tmp_path):
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.cosim.config.files import read_scenario

    text = read_scenario("three_inertia_ssp").text
    logs = {}
    for label, extra in (
        ("plain", ""),
        ("event", '\n[[events]]\nvariable = "shaft1.k"\nkind = "set"\ntime = 0.5\nvalue = 5.0\n'),
    ):
        path = tmp_path / f"{label}.toml"
        path.write_text(text + extra)
        run_campaign(str(path), overrides={"runs": 1, "duration": "1.5"}, out=tmp_path / label, workers=1)
        logs[label] = read(tmp_path / label / "logs" / "run0000.mcap").get("/truth", "x")
    np.testing.assert_array_equal(logs["plain"][:11], logs["event"][:11])  # until t = 0.5 s: the same truth
    assert np.abs(logs["plain"][12:] - logs["event"][12:]).max() > 1e-3  # a stiffer shaft 1 afterwards


def test_power_grid_14_governor_runs_every_estimator_on_the_feedback_system(tmp_path):
    """A short run of the grid + governor system (1.2 s, steady state after 1 s): every estimator runs on the
    composed process model, none diverges, the centralized filter's steady RMSE is below the initial spread
    (0.05 per state), and the logged connections carry machine 1's speed and the governor's power."""
    assert (
        main(
            [
                "run",
                "power_grid_14_governor",
                "--runs",
                "1",
                "--duration",
                "1.2",
                "--workers",
                "1",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["ticks"] == 61 and not s["plant_failed_runs"]
    for name, e in s["estimators"].items():
        assert e["diverged"] == 0, name
        assert np.isfinite(e["steady_state_rmse"]), name
    assert s["estimators"]["centralized"]["steady_state_rmse"] < 0.05
    log = read(tmp_path / "logs" / "run0000.mcap")
    x = log.get("/truth", "x")
    assert x.shape == (61, 11) and np.abs(x[:, 10]).max() > 1e-4  # the governor acts
    names = list(log.get("/plant/connections", "connections")[0])
    value = log.get("/plant/connections", "value")
    np.testing.assert_array_equal(value[:, names.index("grid.omega1 -> governor.omega")], x[:, 1])
    np.testing.assert_array_equal(value[:, names.index("governor.Pg -> grid.Pm_gov")], x[:, 10])
