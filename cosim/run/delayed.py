"""The exchange of one estimator over a delayed link model (``cosim.core.delays``; see ``docs/scenarios.md``,
"Message delays").

Per tick n, per directed link and run, the link state gives the age a = n - s of the freshest message
(sent at tick s) arriving at n (-1: nothing arrives). A message older than the estimator's ``horizon`` is
dropped; the others are handed to the group as ``ages`` (K, B, L) through its neighbour table: slot k then
holds the sender's message of the same round from tick n - a (the group keeps its own past messages and
applies its stale policy). Every round of a tick travels with the same delay.

Accounting (``MessageCounter``, per directed link and run, summed over the rounds): ``lost`` the messages
sent at n that the link lost; ``delivered`` the messages handed to the receiver's estimator at n (the
freshest arrival, if within the horizon, counting the rounds its sender sent at tick s); ``dropped`` the other
messages arriving at n (older than the horizon, or superseded by a fresher one arriving in the same tick);
``in_flight`` the messages sent and not lost that are still travelling at the end of tick n; ``age`` the age of
the delivered message (-1 when none).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import MutableMapping

import numpy as np

from dcukf.cosim.core.links import LinkState, MessageCounter
from dcukf.cosim.run.exchange import Exchange, NeighbourTable


class DelayedExchange(Exchange):
    """The delayed exchange of one estimator's group over one batch (``Exchange``; never on a time-varying
    graph, refused when the scenario is resolved). ``stale``: the kind's ``supports_delays`` flag (a group
    without it gets only the messages of the current tick: horizon 0)."""

    def __init__(
        self, group, table: NeighbourTable, links: LinkState, timing: MutableMapping[str, float], stale: bool = False
    ):
        super().__init__(group, table, links, timing)
        self.horizon = int(group.horizon) if stale else 0
        if stale:
            group.limit_history(links.max_delay)
        self.W = links.max_delay + 1
        n_links, B = len(links.links), links.batch
        self.pending = np.zeros((self.W, n_links, B), dtype=np.int64)  # messages arriving at ticks = slot mod W
        self.sent = deque(maxlen=self.horizon + 1)  # per past tick (newest first): messages per link (n_links,)

    def rounds(self, tick: int, up: np.ndarray | None, scalars: np.ndarray, counter: MessageCounter) -> None:
        clock = time.perf_counter
        group, table = self.group, self.table
        t0 = clock()
        mask = self.links.mask_array(tick)
        delay = self.links.delay_array(tick)
        age = self.links.age_array(tick)
        use = np.where((age >= 0) & (age <= self.horizon), age, -1)
        ages = table.gather(use, 0)  # (K, B, L); self and padding: this tick's own
        delivered = ages >= 0
        self.timing["messaging"] += clock() - t0
        per_link = np.zeros(table.n_links, dtype=np.int64)
        for r in range(group.rounds):
            sent, sc = group.exchange(tick, r, delivered, ages)
            t0 = clock()
            scalars += np.where(sent, sc, 0)
            per_link += table.sent_per_link(sent)
            self.timing["messaging"] += clock() - t0
        t0 = clock()
        self.sent.appendleft(per_link)
        self._account(tick, mask, delay, use, per_link, counter)
        self.timing["messaging"] += clock() - t0

    def _account(
        self,
        tick: int,
        up: np.ndarray,
        delay: np.ndarray,
        use: np.ndarray,
        per_link: np.ndarray,
        counter: MessageCounter,
    ) -> None:
        n = per_link[:, None]
        counter.lost_array += np.where(up, 0, n)
        i, b = np.nonzero(up & (n > 0))
        np.add.at(self.pending, ((tick + delay[i, b]) % self.W, i, b), per_link[i])
        now = tick % self.W
        arrived = self.pending[now].copy()
        self.pending[now] = 0
        history = np.stack(list(self.sent))  # (depth, n_links): index a = sent at tick - a
        got = use >= 0
        links = np.arange(len(per_link))[:, None]
        fused = np.where(got, history[np.minimum(np.maximum(use, 0), len(history) - 1), links], 0)
        fused = np.where(use < len(history), fused, 0)
        counter.delivered_array += fused
        counter.dropped_array += arrived - fused
        counter.in_flight_array += self.pending.sum(axis=0)
        counter.age_array[...] = np.where(fused > 0, use, -1)
