"""Toy plugins for tests/cosim/run/test_plugins.py: an estimator kind, a link model and two metrics defined
outside dcukf, registered through the public registries only (``register()``; ``unregister()`` undoes it).

- ``toy_predict``: every node only predicts (it never assimilates a measurement), starting from its prior
  covariance scaled by the option ``inflate`` (>= 1).
- ``every_other``: a link model that loses every message at the ticks n with n % 2 == ``phase`` and
  delivers every other one (no random draws).
- run metric ``final_rmse`` (the network RMSE at the last tick) and summary metric ``worst_final_rmse``.
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.estimators import ESTIMATORS, FilterNode, register_estimator, unregister_estimator
from dcukf.cosim.campaign.reductions import RUN_METRICS, SUMMARY_METRICS, run_metric, summary_metric
from dcukf.cosim.core.links import LINK_MODELS, LinkModel, register_link_model
from dcukf.declare import Param

ESTIMATOR, LINKS, RUN_METRIC, SUMMARY_METRIC = "toy_predict", "every_other", "final_rmse", "worst_final_rmse"


class PredictOnlyNode(FilterNode):
    """Predicts only: never assimilates a measurement, no messages."""

    rounds = 0

    def __init__(self, *, inflate: float = 1.0, **kw):
        kw["P0"] = inflate * kw["P0"]
        super().__init__(**kw)

    def update(self, tick, samples) -> None:
        self._check_tick(tick, "update")


class EveryOtherTick(LinkModel):
    """Loses every message at the ticks n with n % 2 == phase, delivers all others."""

    params = (Param("phase", "integer", 1, "the ticks n with n % 2 == phase lose every message", lo=0, hi=1),)

    def draw(self, tick, links, rngs, memory) -> np.ndarray:
        memory["draws"] = memory.get("draws", 0) + 1  # called once per tick, in order
        assert memory["draws"] == tick + 1
        return np.full((len(links), len(rngs)), tick % 2 != self.phase)


def final_rmse(batch) -> np.ndarray:
    """Network-average RMSE at the last tick."""
    return batch.rmse[:, -1]


def worst_final_rmse(runs) -> float:
    """Largest final RMSE over the runs."""
    return float(runs.data(RUN_METRIC).max())


def register() -> None:
    register_estimator(
        ESTIMATOR,
        fuses=False,
        params=(Param("inflate", "number", 1.0, "factor applied to the prior covariance P0", lo=1.0),),
    )(PredictOnlyNode)
    register_link_model(LINKS)(EveryOtherTick)
    run_metric(RUN_METRIC)(final_rmse)
    summary_metric(SUMMARY_METRIC)(worst_final_rmse)


def unregister() -> None:
    for registry, kind in ((LINK_MODELS, LINKS), (RUN_METRICS, RUN_METRIC), (SUMMARY_METRICS, SUMMARY_METRIC)):
        if kind in registry:
            registry.remove(kind)
    if ESTIMATOR in ESTIMATORS:
        unregister_estimator(ESTIMATOR)
