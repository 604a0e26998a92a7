"""The node group of an estimator written node by node: its per-node blocks (``blocks/ports.py``) behind the
node-group protocol (``blocks.estimators.protocol``), stepped in a Python loop over the nodes. It has none of
the optional capabilities (time-varying weights, restarts, stale messages)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dcukf.blocks.ports import Delivery, Failure, Message


class BlocksGroup:
    """A group made of per-node blocks (the node protocol of ``blocks/ports.py``): how an estimator written
    node by node (a third-party kind that gives no group of its own) runs inside the vectorized master. It
    loops over its nodes in Python."""

    def __init__(self, blocks: Sequence):
        self.blocks = list(blocks)
        self.nodes = tuple(int(b.node) for b in self.blocks)
        self.L = len(self.blocks)
        self.batch = self.blocks[0].batch
        self.n = self.blocks[0].n
        self.rounds = max(int(b.rounds) for b in self.blocks)
        nb = [tuple(dict.fromkeys([b.node] + [int(j) for j in b.neighbours])) for b in self.blocks]
        self.K = max(len(t) for t in nb)
        self.nbr_ids = np.array([t + (t[0],) * (self.K - len(t)) for t in nb], dtype=np.int64)
        self.nbr_valid = np.array([[k < len(t) for k in range(self.K)] for t in nb], dtype=bool)
        self._seen = [0] * self.L
        self.stale, self.horizon = "naive", 0  # node blocks receive messages of their own tick only

    def neighbour_table(self) -> tuple[np.ndarray, np.ndarray]:
        return self.nbr_ids, self.nbr_valid

    def predict(self, tick: int, u) -> None:
        for b in self.blocks:
            b.predict(tick, u)

    def update(self, tick: int, samples) -> None:
        for b in self.blocks:
            b.update(tick, {s: samples[s] for s in b.sensors if s in samples})

    def exchange(
        self, tick: int, round: int, delivered: np.ndarray, ages: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        if ages is not None:  # horizon 0: a late message is not delivered to node blocks
            delivered = np.asarray(delivered, dtype=bool) & (np.asarray(ages) == 0)
        out: dict[int, Message] = {}
        sent = np.zeros(self.L, dtype=bool)
        scalars = np.zeros(self.L, dtype=np.int64)
        for i, b in enumerate(self.blocks):
            if round < b.rounds:
                m = b.outbox(tick, round)
                if m is not None:
                    out[b.node] = m
                    sent[i] = True
                    scalars[i] = m.scalars
        for i, b in enumerate(self.blocks):
            if round < b.rounds:
                inbox = [
                    Delivery(out[int(j)], delivered[k, :, i])
                    for k, j in enumerate(self.nbr_ids[i])
                    if self.nbr_valid[i, k] and int(j) in out
                ]
                b.receive(tick, round, inbox)
        return sent, scalars

    def estimate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ests = [b.estimate() for b in self.blocks]
        return (
            np.stack([e.x for e in ests], axis=1),
            np.stack([e.P for e in ests], axis=1),
            np.stack([e.diverged for e in ests], axis=1),
        )

    def diagnostics(self) -> list[dict[str, np.ndarray]]:
        return [b.diagnostics() for b in self.blocks]

    def take_failures(self) -> list[Failure]:
        new = []
        for i, b in enumerate(self.blocks):
            f = b.failures
            new.extend(f[self._seen[i] :])
            self._seen[i] = len(f)
        return new
