"""Memory flat in the run length: the campaign's per-tick metrics computed as the run goes
(``cosim.campaign.tick_metrics``) equal those of a whole stored run, bit for bit, and the result store then
keeps no estimates or covariances for those estimators."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from dcukf.cosim.campaign.engines import batch_records
from dcukf.cosim.campaign.reductions import RUN_METRICS, run_metric
from dcukf.cosim.campaign.tick_metrics import TickMetrics, stateless_estimators
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import load_scenario, parse_scenario


def _membership():
    text = resources.files("dcukf.scenarios").joinpath("wac_single_rate.toml").read_text()
    extra = (
        '[network.topology]\nmodel = "bernoulli"\np = 0.7\n[[network.membership]]\nnode = 4\njoin = 1.1\nleave = 2.0\n'
    )
    text = text.replace('links = { model = "ideal" }', 'links = { model = "ideal" }\n' + extra)
    return parse_scenario(text).with_overrides(runs=3, duration="2.5")


def _diverging():
    """wac_multirate with a threshold low enough that some nodes cross it after steady_after."""
    text = resources.files("dcukf.scenarios").joinpath("wac_multirate.toml").read_text()
    text = text.replace("steady_after = 20 ", "steady_after = 5 ").replace(
        "diverge_threshold = 1e3", "diverge_threshold = 0.65"
    )
    return parse_scenario(text).with_overrides(runs=2, duration="3")


def _records(sc, *, ticked: bool):
    setup = assemble(sc)
    runs = list(range(sc.runs))
    try:
        if not ticked:
            return batch_records(sc, run_batch(setup, runs, log_level="none"), None), None
        names = stateless_estimators(sc)
        tm = TickMetrics(sc, runs, setup.ticks, names)
        res = run_batch(
            setup,
            runs,
            log_level="none",
            observers=[tm],
            states=[e.name for e in setup.estimators if e.name not in names],
        )
        return batch_records(sc, res, None, tm.ticked), res
    finally:
        setup.close()


@pytest.mark.parametrize(
    "make",
    [
        lambda: load_scenario("three_inertia_multirate").with_overrides(runs=3, duration="3"),
        lambda: load_scenario("power_grid_14").with_overrides(runs=2, duration="1.5"),
        lambda: _diverging(),
        _membership,
    ],
    ids=["three_inertia", "power_grid_14", "wac_diverging", "membership"],
)
def test_metrics_computed_tick_by_tick_equal_those_of_the_stored_run(make):
    sc = make()
    full, _ = _records(sc, ticked=False)
    red, res = _records(sc, ticked=True)
    if sc.metrics.diverge_threshold < 1:
        assert any(r.data[e]["diverged"] for r in full for e in r.data) and not all(
            r.data[e]["diverged"] for r in full for e in r.data
        )
    stateless = stateless_estimators(sc)
    assert stateless
    for name, est in res.estimates.items():  # states kept only where a metric reads them (subspace's ob_*)
        assert ("x" in est) == (name not in stateless)
    for a, b in zip(full, red):
        assert a.data.keys() == b.data.keys()
        for est in a.data:
            assert a.data[est].keys() == b.data[est].keys()
            for key, v in a.data[est].items():
                np.testing.assert_array_equal(np.asarray(b.data[est][key]), np.asarray(v), err_msg=f"{est}.{key}")


def test_a_metric_that_does_not_say_keeps_the_states():
    sc = load_scenario("three_inertia_multirate")
    before = set(stateless_estimators(sc))
    run_metric("test_final_error", "final error")(lambda b: b.store["x"][:, -1, 0, 0])
    try:
        assert stateless_estimators(sc) == []
    finally:
        RUN_METRICS.remove("test_final_error")
    assert set(stateless_estimators(sc)) == before != set()
