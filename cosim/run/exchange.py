"""One estimator's message exchange at a tick: the neighbour gather and the exchange interface.

A node group keeps a neighbour table (``ids`` (L, K), own id first, padded); each slot k of node l holds the
message of neighbour ``ids[l, k]`` over the directed link (ids[l, k], l). ``slot_links`` maps a node's slots to
link rows and ``gather`` takes any per-link quantity (n_links, B) (delivered flag, age) to the slots; the own
slot and the padding read a fill row. The master's groups (``NeighbourTable``), the delayed exchange and the
HELICS filter federate's node blocks (``cosim.distributed.nodes``) all gather through these two functions.

``Exchange`` runs every exchange round of one group at a tick and returns what the nodes broadcast and the
communication accounting; ``ImmediateExchange`` delivers in the tick of sending (the link model's mask),
``cosim.run.delayed.DelayedExchange`` after a delay. ``exchange_for`` picks the one the link model needs.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Mapping, MutableMapping, Sequence

import numpy as np

from dcukf.cosim.core.links import LinkState, MessageCounter

Link = tuple[int, int]


def slot_links(
    index: Mapping[Link, int], node: int, neighbours: Sequence[int], valid: Sequence[bool] | None = None
) -> np.ndarray:
    """(K,) the link row of each neighbour slot of ``node`` (``index``: directed link -> row); the own slot and
    the padding (``valid`` False) get the fill row ``len(index)``."""
    fill = len(index)
    return np.array(
        [
            index[(int(j), node)] if (valid is None or valid[k]) and int(j) != node else fill
            for k, j in enumerate(neighbours)
        ],
        dtype=np.int64,
    )


def gather(per_link: np.ndarray, rows: np.ndarray, fill: object) -> np.ndarray:
    """``per_link`` (n_links, B) at link ``rows`` (any shape, values in 0..n_links): (*rows.shape, B); row
    n_links reads ``fill`` (the own slot and padding)."""
    B = per_link.shape[1]
    ext = np.concatenate([per_link, np.full((1, B), fill, dtype=per_link.dtype)])
    return ext[rows]


class NeighbourTable:
    """The neighbour table of one group over the directed ``links``: ``rows`` (K, L) the link of every slot,
    ``sender`` (n_links,) the group position of each link's sender (L: not a node of the group) and ``pos``
    (L, K) the group position of each slot's node."""

    def __init__(self, group, links: Sequence[Link]):
        ids, valid = group.neighbour_table()
        index = {lk: i for i, lk in enumerate(links)}
        nodes = [int(v) for v in group.nodes]
        self.n_links = len(links)
        self.rows = np.ascontiguousarray(
            np.stack([slot_links(index, v, ids[l], valid[l]) for l, v in enumerate(nodes)]).T
        )
        where = {v: i for i, v in enumerate(nodes)}
        self.sender = np.array([where.get(s, len(nodes)) for s, _ in links], dtype=np.int64)
        self.pos = np.array([[where.get(int(j), 0) for j in row] for row in ids], dtype=np.int64)

    def gather(self, per_link: np.ndarray, fill: object) -> np.ndarray:
        """(K, B, L) the per-link quantity (n_links, B) at every slot of every node."""
        return np.swapaxes(gather(per_link, self.rows, fill), 1, 2)

    def sent_per_link(self, sent: np.ndarray) -> np.ndarray:
        """(n_links,) whether each link's sender sent, from the group's (L,) flags."""
        return np.append(sent, False)[self.sender]


class Exchange(ABC):
    """Every exchange round of one estimator's group at a tick, over the links of one batch (``LinkState``);
    time spent outside the group goes to ``timing['messaging']``."""

    def __init__(self, group, table: NeighbourTable, links: LinkState, timing: MutableMapping[str, float]):
        self.group, self.table, self.links, self.timing = group, table, links, timing

    def run(self, tick: int, up: np.ndarray | None = None) -> tuple[np.ndarray, MessageCounter]:
        """Run the rounds of ``tick``; ``up`` (n_links, B): the links whose edge is up (None: all). Returns the
        scalars each node broadcast (L,) and the messages delivered / lost / in flight / dropped per link."""
        scalars = np.zeros(len(self.group.nodes))
        counter = MessageCounter(self.links.links, self.links.batch)
        if self.group.rounds:
            self.rounds(tick, up, scalars, counter)
        return scalars, counter

    @abstractmethod
    def rounds(self, tick: int, up: np.ndarray | None, scalars: np.ndarray, counter: MessageCounter) -> None:
        """The group's exchange rounds at ``tick`` (it has at least one): add what each node broadcast to
        ``scalars`` (L,) and the accounting to ``counter``."""


class ImmediateExchange(Exchange):
    """Messages arrive in the tick they are sent, where the link model's mask (and ``up``) delivers them."""

    def rounds(self, tick: int, up: np.ndarray | None, scalars: np.ndarray, counter: MessageCounter) -> None:
        group, table, clock = self.group, self.table, time.perf_counter
        t0 = clock()
        mask = self.links.mask_array(tick)
        if up is not None:
            mask = mask & up
        delivered = table.gather(mask, True)
        self.timing["messaging"] += clock() - t0
        for r in range(group.rounds):
            sent, sc = group.exchange(tick, r, delivered)
            t0 = clock()
            scalars += np.where(sent, sc, 0)
            counter.record_array(mask, table.sent_per_link(sent), up)
            self.timing["messaging"] += clock() - t0


def exchange_for(
    group, kind: str, links: Sequence[Link], state: LinkState, timing: MutableMapping[str, float]
) -> Exchange:
    """The exchange of ``group`` (of estimator ``kind``) over a batch's link ``state``: delayed when the link
    model delays messages (late messages kept where the kind ``supports`` delays)."""
    table = NeighbourTable(group, links)
    if state.max_delay > 0:
        from dcukf.cosim.run.capabilities import supports
        from dcukf.cosim.run.delayed import DelayedExchange

        return DelayedExchange(group, table, state, timing, supports(kind, "delays"))
    return ImmediateExchange(group, table, state, timing)
