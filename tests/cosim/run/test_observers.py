"""The tick loop's observers: an observer from outside dcukf sees every signal, the result store and the log
writer are observers too, and divergence by the error threshold is recorded like a covariance failure."""

from __future__ import annotations

import numpy as np

from dcukf import logs
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.observers import EstimatorTick, Observer
from dcukf.cosim.run.resolve import load_scenario


class Recorder(Observer):
    def __init__(self):
        self.truth_ticks, self.steps, self.closed = [], [], False

    def truth(self, tick, x, w, u):
        self.truth_ticks.append(tick)

    def estimator(self, tick, step: EstimatorTick):
        self.steps.append((tick, step.name, step.x.copy()))

    def close(self):
        self.closed = True


def test_an_outside_observer_sees_every_tick_of_every_estimator():
    setup = assemble(load_scenario("wac_multirate").with_overrides(duration="3", runs=2))
    rec = Recorder()
    res = run_batch(setup, [0, 1], log_level="none", observers=[rec])
    T = setup.scenario.grid.ticks
    assert rec.truth_ticks == list(range(T)) and rec.closed
    names = [e.name for e in setup.estimators]
    assert [(t, n) for t, n, _ in rec.steps] == [(t, n) for t in range(T) for n in names]
    for t, name, x in rec.steps:  # the same numbers as the result store
        np.testing.assert_array_equal(x, res.estimates[name]["x"][:, t])


def test_threshold_divergence_is_logged_flagged_and_stored(tmp_path):
    """State-only diffusion on the three-inertia network exceeds the 1e3 threshold right after steady_after
    (the transient of the paper's Remark on Algorithm 1): an /events entry per node, the node's diverged
    flag in the log from that tick on, and the result store's `exceeded` array."""
    sc = load_scenario("three_inertia_multirate").with_overrides(
        duration="1.5", runs=1, estimators=["state_diffusion", "centralized"]
    )
    res = run_batch(assemble(sc), [0], log_dir=tmp_path, log_level="estimates")
    after = sc.metrics.steady_after
    exceeded = res.estimates["state_diffusion"]["exceeded"][0]  # (T, L)
    assert not exceeded[: after + 1].any() and exceeded[-1].all()
    first = int(np.argmax(exceeded.any(axis=1)))
    assert not res.estimates["centralized"]["exceeded"].any()
    assert not res.estimates["state_diffusion"]["diverged"].any()  # no covariance failure: a metric only
    data = logs.read(tmp_path / "run0000.mcap")
    flags = data.get("/estimators/state_diffusion/estimate", "diverged")  # (T, L)
    assert not flags[:first].any() and flags[first:].all()
    texts = [str(t) for t in data.get("/events", "text")]
    assert texts == [
        f"state_diffusion: node {v} diverged at tick {first}: error norm above "
        f"metrics.diverge_threshold = 1000 after steady_after = {after}"
        for v in sc.nodes
    ]
    assert res.events[0] == texts


def test_summary_lists_which_runs_diverged():
    from dcukf.cosim.campaign.engines import run_campaign

    res = run_campaign(
        "three_inertia_multirate",
        overrides={"runs": 2, "duration": "1.5", "estimators": ["state_diffusion", "centralized"]},
        workers=1,
        log_level="none",
    )
    summary = res.summary()
    assert summary["state_diffusion"]["diverged_runs"] == [0, 1] and summary["state_diffusion"]["diverged"] == 2
    assert summary["centralized"]["diverged_runs"] == []
