"""Time-varying graphs: which undirected edges of the network are up at each tick, per run, and which nodes
are members of the network.

- ``TopologySpec``-driven models (``model`` in ``[network.topology]``):
  ``static`` (every edge up at every tick: today's behaviour, no draws), ``schedule`` (edge sets with start
  ticks: the set of the last entry started is up), ``bernoulli`` (each edge up with probability p per tick,
  i.i.d. per edge, tick and run), ``markov`` (each edge an on/off chain that starts up; an up edge fails with
  probability ``p_fail`` per tick, a down edge is repaired with probability ``p_repair``).
- ``Membership``: nodes that join and/or leave at given ticks; a node is present at ticks n with
  join <= n < leave, and every edge of an absent node is down.

Draws are made per run from its own Generator (``cosim.run.streams.SOURCE_TOPOLOGY``): at each tick run k draws one
uniform per undirected edge (``Graph.edges`` order) from its stream only, so its realization does not depend
on the batch size. ``bernoulli`` draws at every tick from 0; ``markov`` starts up at tick 0 and draws for the
transitions of ticks 1, 2, ... ``TopologyState.edges_up(tick)`` must be asked in tick order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dcukf.cosim.core.graph import Graph

TOPOLOGY_MODELS = ("static", "schedule", "bernoulli", "markov")


@dataclass(frozen=True)
class Topology:
    """How the edges of ``graph`` come and go (ticks already converted from times).

    ``model``: one of ``TOPOLOGY_MODELS``; ``schedule``: (start tick, edge set) pairs, start ticks strictly
    increasing from 0 (schedule only); ``p`` (bernoulli); ``p_fail``, ``p_repair`` (markov); ``presence``:
    per node id the [join, leave) tick window of a node with a membership entry (absent outside it)."""

    graph: Graph
    model: str = "static"
    schedule: tuple[tuple[int, frozenset[tuple[int, int]]], ...] = ()
    p: float = 1.0
    p_fail: float = 0.0
    p_repair: float = 1.0
    presence: tuple[tuple[int, int, int], ...] = field(default_factory=tuple)  # (node, join tick, leave tick)

    def __post_init__(self) -> None:
        if self.model not in TOPOLOGY_MODELS:
            raise ValueError(f"topology model {self.model!r}: valid are {', '.join(TOPOLOGY_MODELS)}")

    @property
    def switching(self) -> bool:
        """True when some edge can be down at some tick (anything but a static graph with every node present)."""
        return self.model != "static" or bool(self.presence)

    @property
    def random(self) -> bool:
        """The edges are drawn per run (bernoulli, markov)."""
        return self.model in ("bernoulli", "markov")

    def present(self, tick: int) -> np.ndarray:
        """(L,) bool in ``graph.nodes`` order: which nodes are members at ``tick``."""
        out = np.ones(len(self.graph.nodes), dtype=bool)
        for node, a, b in self.presence:
            out[self.graph.index(node)] = a <= tick < b
        return out

    def presence_table(self, ticks: int) -> np.ndarray:
        """(ticks, L) bool in ``graph.nodes`` order: ``present`` at every tick 0..ticks-1."""
        out = np.ones((ticks, len(self.graph.nodes)), dtype=bool)
        t = np.arange(ticks)
        for node, a, b in self.presence:
            out[:, self.graph.index(node)] = (a <= t) & (t < b)
        return out

    def joining(self, tick: int) -> list[int]:
        """Node ids that join at ``tick`` (> 0; a node present from tick 0 starts from the prior anyway)."""
        return [node for node, a, _ in self.presence if a == tick and tick > 0]

    def scheduled(self, tick: int) -> np.ndarray:
        """(E,) bool: the edges (``graph.edges`` order) of the schedule entry in force at ``tick``."""
        current: frozenset = frozenset(self.graph.edges)
        for start, edges in self.schedule:
            if start <= tick:
                current = edges
            else:
                break
        return np.array([e in current for e in self.graph.edges], dtype=bool)

    def distinct_topologies(self) -> list[tuple[int, tuple[tuple[int, int], ...]]]:
        """The distinct edge sets a schedule (or the static graph) goes through: (first tick, edges), in order
        of first appearance (membership not applied)."""
        if self.model == "schedule":
            seen: dict[tuple, int] = {}
            for start, edges in self.schedule:
                key = tuple(sorted(edges))
                seen.setdefault(key, start)
            return [(t, e) for e, t in seen.items()]
        return [(0, self.graph.edges)]

    def start(self, rngs: Sequence[np.random.Generator]) -> "TopologyState":
        """Bind one Generator per run (B = len(rngs))."""
        return TopologyState(self, list(rngs))


class TopologyState:
    """The edge realization of one batch of B runs, tick by tick."""

    def __init__(self, topology: Topology, rngs: list[np.random.Generator]):
        self.topology = topology
        self.rngs = rngs
        self.batch = len(rngs)
        g = topology.graph
        self._E = len(g.edges)
        self._last = -1
        self._up: np.ndarray | None = None
        ends = np.array(g.edges, dtype=np.int64).reshape(-1, 2)
        self._ends = np.array([[g.index(int(a)), g.index(int(b))] for a, b in ends], dtype=np.int64).reshape(-1, 2)
        self._entries = [
            (start, np.array([e in edges for e in g.edges], dtype=bool)) for start, edges in topology.schedule
        ]
        eid = {e: i for i, e in enumerate(g.edges)}
        self.link_edge = np.array([eid[(min(s, r), max(s, r))] for s, r in g.links], dtype=np.int64)

    def _uniforms(self) -> np.ndarray:
        u = np.empty((self.batch, self._E))
        for k, g in enumerate(self.rngs):  # one stream per run: run k's draws do not depend on B
            u[k] = g.random(self._E)
        return u.T

    def _draw(self, tick: int, prev: np.ndarray | None) -> np.ndarray:
        t = self.topology
        E, B = self._E, self.batch
        if t.model == "bernoulli":
            return self._uniforms() < t.p
        if t.model == "markov":
            if prev is None:
                return np.ones((E, B), dtype=bool)
            u = self._uniforms()
            return np.where(prev, u >= t.p_fail, u < t.p_repair)
        if t.model == "schedule":
            current = np.ones(E, dtype=bool)
            for start, up in self._entries:
                if start > tick:
                    break
                current = up
            return np.repeat(current[:, None], B, axis=1)
        return np.ones((E, B), dtype=bool)

    def chain_up(self, tick: int) -> np.ndarray:
        """(E, B) bool: the edge process alone (membership not applied) at ``tick``."""
        if tick < self._last:
            raise ValueError(f"topology is drawn in tick order: tick {tick} requested after tick {self._last}")
        while self._last < tick:
            self._last += 1
            self._up = self._draw(self._last, self._up)
        assert self._up is not None
        return self._up

    def edges_up(self, tick: int) -> np.ndarray:
        """(E, B) bool: edge (``graph.edges`` order) up at ``tick`` in each run: the edge process and both
        ends present."""
        up = self.chain_up(tick)
        if self.topology.presence:
            pres = self.topology.present(tick)
            up = up & (pres[self._ends[:, 0]] & pres[self._ends[:, 1]])[:, None]
        return up

    def links_up(self, tick: int) -> np.ndarray:
        """(n_links, B) bool: directed link (``graph.links`` order) over an edge that is up at ``tick``."""
        return self.edges_up(tick)[self.link_edge]
