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
    np.testing.assert_array_equal(x_ssp[0], x_mono[0])             # the same initial state
    gap = np.abs(x_ssp - x_mono).max()
    # the coupling error at Δ = 0.05 s over 3 s (measured 0.19 on states of size ~1: the zero-order hold of the
    # shaft torques acts as a negative damping k Δ / 2 = 0.025 beside d = 0.05; docs/ssp.md)
    assert 1e-3 < gap < 0.3, gap
    # the sensors read component outputs: s1 is shaft1.twist = th1 - th2 of the composed truth
    log = logs["three_inertia_ssp"]
    ticks = log.get("/sensors/1", "tick")
    np.testing.assert_allclose(log.get("/sensors/1", "y_clean")[:, 0], x_ssp[ticks, 0] - x_ssp[ticks, 2],
                               rtol=0, atol=1e-12)


def test_a_timed_event_on_a_component_parameter_reaches_the_system(tmp_path):
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.cosim.config.files import read_scenario
    text = read_scenario("three_inertia_ssp").text
    logs = {}
    for label, extra in (("plain", ""), ("event", '\n[[events]]\nvariable = "shaft1.k"\nkind = "set"\n'
                                                  'time = 0.5\nvalue = 5.0\n')):
        path = tmp_path / f"{label}.toml"
        path.write_text(text + extra)
        run_campaign(str(path), overrides={"runs": 1, "duration": "1.5"}, out=tmp_path / label, workers=1)
        logs[label] = read(tmp_path / label / "logs" / "run0000.mcap").get("/truth", "x")
    np.testing.assert_array_equal(logs["plain"][:11], logs["event"][:11])   # until t = 0.5 s: the same truth
    assert np.abs(logs["plain"][12:] - logs["event"][12:]).max() > 1e-3     # a stiffer shaft 1 afterwards
