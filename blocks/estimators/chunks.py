"""One estimator's node group split over its runs into parts (:class:`RunChunks`), each part a group of its
own, so that every array of a step stays small; the master sees one group (``blocks.estimators.protocol``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks.estimators.diagnostics import ChunkedDiagnostics
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.ports import Failure, SampleFrame


class RunChunks:
    """One estimator's group split over its runs into parts of at most ``CHUNK`` node-runs each (the runs
    are independent, and each run's numbers do not depend on the runs it shares a part with): every array
    of a part stays small enough for the processor's caches. The master sees one group; the parts are
    stepped in a loop over parts (never over nodes)."""

    def __init__(self, parts: Sequence[NodeGroup], bounds: Sequence[tuple[int, int]]):
        self.parts = list(parts)
        self.bounds = list(bounds)
        first = self.parts[0]
        self.nodes, self.rounds, self.n, self.L = first.nodes, first.rounds, first.n, first.L
        self.batch = self.bounds[-1][1]
        self.kind = first.kind

    @property
    def stale(self) -> str:
        return self.parts[0].stale

    @property
    def horizon(self) -> int:
        return self.parts[0].horizon

    def set_stale_policy(self, stale: str = "propagate", horizon: int = 5) -> "RunChunks":
        for g in self.parts:
            g.set_stale_policy(stale, horizon)
        return self

    def limit_history(self, max_age: int) -> None:
        for g in self.parts:
            g.limit_history(max_age)

    def neighbour_table(self) -> tuple[np.ndarray, np.ndarray]:
        return self.parts[0].neighbour_table()

    def predict(self, tick: int, u) -> None:
        for g, (a, b) in zip(self.parts, self.bounds):
            g.predict(tick, None if u is None else u[a:b])

    def update(self, tick: int, samples) -> None:
        for g, (a, b) in zip(self.parts, self.bounds):
            if isinstance(samples, SampleFrame):
                part = SampleFrame(samples.layout, samples.Y[a:b], samples.sampled)
            else:
                part = {k: (None if v is None else np.asarray(v)[a:b]) for k, v in samples.items()}
            g.update(tick, part)

    def exchange(
        self, tick: int, round: int, delivered: np.ndarray, ages: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        sent = np.zeros(self.L, dtype=bool)
        scalars = np.zeros(self.L, dtype=np.int64)
        for g, (a, b) in zip(self.parts, self.bounds):
            s, c = g.exchange(tick, round, delivered[:, a:b], None if ages is None else ages[:, a:b])
            sent |= s
            scalars = np.maximum(scalars, np.where(s, c, 0))
        return sent, scalars

    def set_current_weights(self, W: np.ndarray | None) -> None:
        """As ``NodeGroup.set_current_weights``, W (K, B, L) split over the parts' runs."""
        for g, (a, b) in zip(self.parts, self.bounds):
            g.set_current_weights(None if W is None else W[:, a:b])

    def restart(self, idx: Sequence[int], x0: np.ndarray, P0: np.ndarray) -> None:
        """As ``NodeGroup.restart``, x0 (B, Lg, n) and P0 split over the parts' runs."""
        for g, (a, b) in zip(self.parts, self.bounds):
            g.restart(idx, x0[a:b], P0[a:b])

    def estimate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        outs = [g.estimate() for g in self.parts]
        return tuple(np.concatenate([o[i] for o in outs], axis=0) for i in range(3))

    def diagnostics(self) -> Sequence[Mapping[str, np.ndarray]]:
        return ChunkedDiagnostics([g.diagnostics() for g in self.parts])

    @property
    def failures(self) -> list[Failure]:
        return [
            Failure(f.node, f.tick, f.run + a, f.matrix, f.detail)
            for g, (a, _) in zip(self.parts, self.bounds)
            for f in g.failures
        ]

    def take_failures(self) -> list[Failure]:
        new = [
            Failure(f.node, f.tick, f.run + a, f.matrix, f.detail)
            for g, (a, _) in zip(self.parts, self.bounds)
            for f in g.take_failures()
        ]
        pos = {v: i for i, v in enumerate(self.nodes)}
        return sorted(new, key=lambda f: pos[f.node])
