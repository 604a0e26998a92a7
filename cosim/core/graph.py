"""The sensor network's graph: integer node ids and undirected edges; a node's neighbourhood includes the node
itself. Data only (no filter code), so the scenario schema can hold it."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import networkx
import numpy as np

from dcukf.cosim.errors import ScenarioError

Link = tuple[int, int]  # (sender, receiver)


@dataclass(frozen=True)
class Graph:
    """An undirected graph on integer node ids. ``edges`` are normalized (a < b), unique and sorted."""

    nodes: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]

    @classmethod
    def from_edges(cls, nodes: Iterable[int], edges: Iterable[Sequence[int]], key: str = "network") -> "Graph":
        """Build and validate: every edge joins two distinct listed nodes, no edge twice, no node twice."""
        nodes = tuple(int(v) for v in nodes)
        if len(set(nodes)) != len(nodes):
            dup = sorted({v for v in nodes if nodes.count(v) > 1})
            raise ScenarioError(f"node ids listed more than once: {dup}", key=f"{key}.nodes")
        known = set(nodes)
        seen: dict[tuple[int, int], int] = {}
        for i, e in enumerate(edges):
            ek = f"{key}.edges[{i}]"
            if len(e) != 2:
                raise ScenarioError(f"an edge is a pair [a, b] of node ids, got {list(e)!r}", key=ek)
            a, b = int(e[0]), int(e[1])
            for v in (a, b):
                if v not in known:
                    raise ScenarioError(f"node {v} is not in the graph; valid nodes: {sorted(known)}", key=ek)
            if a == b:
                raise ScenarioError(f"self-loop [{a}, {b}]: neighbourhoods include the node itself already", key=ek)
            pair = (min(a, b), max(a, b))
            if pair in seen:
                raise ScenarioError(
                    f"edge {list(pair)} listed twice (also at {key}.edges[{seen[pair]}]); edges are undirected", key=ek
                )
            seen[pair] = i
        return cls(tuple(sorted(nodes)), tuple(sorted(seen)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "_nbr", self._neighbourhoods())

    def _neighbourhoods(self) -> dict[int, tuple[int, ...]]:
        nbr: dict[int, set[int]] = {v: {v} for v in self.nodes}
        for a, b in self.edges:
            nbr[a].add(b)
            nbr[b].add(a)
        return {v: tuple(sorted(s)) for v, s in nbr.items()}

    def neighbours(self, node: int) -> tuple[int, ...]:
        """The neighbourhood N_l of ``node``, the node itself included, ascending."""
        return self._nbr[node]  # type: ignore[attr-defined]

    def degree(self, node: int) -> int:
        """Number of neighbours other than the node itself."""
        return len(self.neighbours(node)) - 1

    @property
    def links(self) -> tuple[Link, ...]:
        """Every directed link (sender, receiver), sender != receiver, in lexicographic order."""
        out = [(a, b) for a, b in self.edges] + [(b, a) for a, b in self.edges]
        return tuple(sorted(out))

    def components(self) -> list[tuple[int, ...]]:
        """The connected parts of the graph (each ascending), largest first; one part when connected."""
        g = networkx.Graph()
        g.add_nodes_from(self.nodes)
        g.add_edges_from(self.edges)
        parts = [tuple(sorted(c)) for c in networkx.connected_components(g)]
        return sorted(parts, key=lambda c: (-len(c), c))

    def index(self, node: int) -> int:
        """Position of ``node`` in ``nodes`` (row/column of the weight matrix)."""
        return self.nodes.index(node)

    def adjacency(self) -> np.ndarray:
        """(L, L) bool in ``nodes`` order, True on the diagonal and on every edge (both directions)."""
        L = len(self.nodes)
        A = np.eye(L, dtype=bool)
        for a, b in self.edges:
            i, j = self.index(a), self.index(b)
            A[i, j] = A[j, i] = True
        return A
