"""One estimator of a batch in the tick loop: its node group (``blocks.estimators.group``) and its exchange,
stepped one tick at a time: predict (n > 0), the manipulators' changes, update with the tick's samples, the
exchange rounds, the estimate, then the divergence watch."""

from __future__ import annotations

import time

import numpy as np

from dcukf.cosim.run.divergence import DivergenceWatch
from dcukf.cosim.run.exchange import Exchange
from dcukf.cosim.run.manipulators import Manipulator
from dcukf.cosim.run.observers import EstimatorTick


class EstimatorRun:
    """Estimator ``name``'s ``group`` and ``exchange`` over one batch; ``wall`` the seconds spent in its tick."""

    def __init__(self, name: str, group, exchange: Exchange):
        self.name, self.group, self.exchange = name, group, exchange
        self.nodes = [int(v) for v in group.nodes]
        self.wall = 0.0

    def tick(
        self,
        tick: int,
        u: np.ndarray,
        samples,
        up: np.ndarray | None,
        manipulator: Manipulator,
        watch: DivergenceWatch,
        x_true: np.ndarray,
    ) -> EstimatorTick:
        """The estimator's tick: known inputs u (B, n_u), the tick's ``samples`` (``SampleFrame``), ``up`` the
        links whose edge is up (n_links, B) or None, the true state x_true (B, n)."""
        t0 = time.perf_counter()
        g, name = self.group, self.name
        if tick > 0:
            g.predict(tick, u)
        manipulator.before_update(tick, name, g, up)
        g.update(tick, samples)
        scalars, counter = self.exchange.run(tick, up)
        x, P, diverged = g.estimate()
        present = manipulator.members(tick, name)
        if present is not None and not present.all():  # an absent node counts nowhere
            diverged = diverged & present
        step = EstimatorTick(
            name=name,
            nodes=self.nodes,
            x=x,
            P=P,
            diverged=diverged,
            exceeded=watch.check(name, tick, x, x_true, present),
            scalars=scalars,
            diagnostics=g.diagnostics(),
            counter=counter,
            links_up=up,
            members=present,
        )
        self.wall += time.perf_counter() - t0
        return step

    def failures(self) -> list[tuple]:
        """The group's new numerical failures as (node, tick, run, matrix, detail), in node order."""
        return [(f.node, f.tick, f.run, f.matrix, f.detail) for f in self.group.take_failures()]
