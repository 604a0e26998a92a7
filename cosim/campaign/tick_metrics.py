"""The per-tick run metrics of a batch, computed as the ticks arrive (an observer of the tick loop), so that the
result store need not keep every estimate and covariance and the memory of a run stays flat in its length.

For each estimator whose run metrics read no whole-run states (``Metric.needs_states``), ``TickMetrics`` hands
every tick to the registered run metrics marked ``per_tick`` as a batch of that one tick
(``reductions.EstimatorBatch``: the same code as for a whole run, so the same numbers), and folds over the
ticks what the other metrics need: whether a run's error diverged (``accuracy.divergence``) and whether its
covariances stayed finite. ``reductions.reduce_batch`` then reads these instead of the states.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from dcukf.cosim.campaign import accuracy
from dcukf.cosim.campaign.reductions import RUN_METRICS, BatchContext, EstimatorBatch
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.run.observers import BatchResult, EstimatorTick, Observer


def stateless_estimators(scenario: Scenario) -> list[str]:
    """The estimators of ``scenario`` none of whose registered run metrics reads the whole run's x and P."""
    return [e.name for e in scenario.estimators if not any(m.needs_states(scenario, e.name) for m in RUN_METRICS)]


class TickedEstimator:
    """One estimator's per-tick metrics over a batch: ``values`` metric -> (B, T), ``diverged`` (B,) its error
    diverged (``accuracy.divergence``), ``finite`` (B,) every covariance was finite, ``lost`` metric -> (B,) a
    'usable' metric failed (NaN) at a tick where the run was usable."""

    def __init__(self, batch: int, ticks: int):
        self.values = {m.name: np.full((batch, ticks), np.nan) for m in RUN_METRICS if m.per_tick}
        self.lost = {m.name: np.zeros(batch, dtype=bool) for m in RUN_METRICS if m.per_tick == "usable"}
        self.diverged = np.zeros(batch, dtype=bool)
        self.finite = np.ones(batch, dtype=bool)

    def finished(self, name: str, usable: np.ndarray) -> np.ndarray:
        """The (B, T) values of per-tick metric ``name``; a 'usable' metric is NaN for the runs not in
        ``usable`` (indices) and for those it failed on."""
        v = self.values[name]
        if name in self.lost:
            bad = np.ones(v.shape[0], dtype=bool)
            bad[usable] = False
            v = np.where((bad | self.lost[name])[:, None], np.nan, v)
        return v


class TickMetrics(Observer):
    """The per-tick metrics of ``estimators`` (names) over a batch of ``runs`` of ``scenario`` with ``ticks``
    ticks: ``ticked[name]`` a ``TickedEstimator``."""

    def __init__(self, scenario: Scenario, runs: Sequence[int], ticks: int, estimators: Iterable[str]):
        self.scenario, self.runs = scenario, list(runs)
        self.ticked = {name: TickedEstimator(len(self.runs), ticks) for name in estimators}
        self.ctx = BatchContext(scenario, None)
        self.per_tick = [m for m in RUN_METRICS if m.per_tick]
        self.x_true = np.zeros((len(self.runs), scenario.n))

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> None:
        self.x_true = x

    def estimator(self, tick: int, step: EstimatorTick) -> None:
        te = self.ticked.get(step.name)
        if te is None:
            return
        one = BatchResult(runs=self.runs, ticks=1, x_true=self.x_true[:, None])
        one.estimates[step.name] = {"x": step.x[:, None], "P": step.P[:, None], "diverged": step.diverged[:, None]}
        one.nodes[step.name] = list(step.nodes)
        if step.members is not None:
            one.present = {step.name: np.asarray(step.members)[None]}
        self.ctx.result = one
        b = EstimatorBatch(self.ctx, step.name)
        usable = np.zeros(len(self.runs), dtype=bool)
        usable[b.usable] = True
        for m in self.per_tick:
            v = m.compute(b)
            if v is None:
                continue
            col = np.asarray(v, dtype=np.float64)[:, 0]
            te.values[m.name][:, tick] = col
            if m.name in te.lost:
                te.lost[m.name] |= usable & np.isnan(col)
        te.finite &= np.isfinite(step.P).all(axis=(1, 2, 3))
        # accuracy.divergence over this tick alone, after a zero tick 0: the threshold counts at index 1 only
        # when this tick is past steady_after; a non-finite error counts at any tick
        m = self.scenario.metrics
        two = np.stack([np.zeros_like(b.err[:, 0]), b.err[:, 0]], axis=1)
        te.diverged |= accuracy.divergence(two, after=0 if tick > m.steady_after else 1, threshold=m.diverge_threshold)
