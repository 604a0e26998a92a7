"""Link models with latency: a message sent at tick s over a directed link arrives at tick s + d (d whole
base ticks), or is lost.

- ``delay``: a fixed delay ``ticks`` on every directed link, or ``per_link`` delays per undirected edge
  ("a-b" -> ticks, both directions); Bernoulli loss ``p`` on top.
- ``random_delay``: a delay drawn per message (per directed link, tick and run) from ``distribution``:
  ``geometric`` (P(d = k) proportional to q (1 - q)^k for k = 0..max, i.e. the geometric law truncated to
  [0, max]) or ``pmf`` (P(d = k) = pmf[k], k = 0..len(pmf) - 1); Bernoulli loss ``p`` on top.

Draws per run and tick, from run k's own link stream only (so run k's delays do not depend on the batch
size): first, when p > 0, one uniform per directed link for the loss (exactly as ``bernoulli``, so
``delay`` with ticks = 0 reproduces ``bernoulli`` with the same p, and ``ideal`` when p = 0); then, for
``random_delay``, one uniform per directed link turned into the delay by the inverse distribution function.
Outages apply on top (a message sent during an outage is lost).

What a receiver does with a message that arrives d ticks after the tick it describes is the estimator's
choice (its options ``stale`` and ``horizon``, ``blocks.estimators``); the master routes the messages
(``cosim.run.delayed``). See ``docs/scenarios.md``, "Message delays".
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dcukf.cosim.core.graph import Graph, Link
from dcukf.cosim.core.links import LinkModel, register_link_model
from dcukf.declare import Param, ParamError

DISTRIBUTIONS = ("geometric", "pmf")
#: the longest delay a link model accepts (ticks): each tick of delay is a slot of the receivers' message
#: history and of the in-flight buffers (``cosim.run.delayed``), counted in the memory estimate
#: (``cosim.campaign.memory``); a delay longer than a run only loses every message
MAX_DELAY_TICKS = 100_000


def _loss(p: float, n_links: int, rngs) -> np.ndarray:
    """(n_links, B) bool delivered flags: one uniform per directed link per run when p > 0 (as ``bernoulli``)."""
    if p <= 0.0:
        return np.ones((n_links, len(rngs)), dtype=bool)
    u = np.empty((len(rngs), n_links))
    for k, g in enumerate(rngs):
        u[k] = g.random(n_links)
    return (u >= p).T


def _hashable(v: Any) -> Any:
    """A value of ``LinkModel.values`` in a hashable, comparable form (tables and arrays as tuples)."""
    if isinstance(v, Mapping):
        return tuple(sorted((str(k), _hashable(x)) for k, x in v.items()))
    if isinstance(v, np.ndarray):
        return tuple(v.tolist())
    return v


class _Comparable(LinkModel):
    """Equality and hash over the values with tables and arrays compared by content."""

    def _key(self) -> tuple:
        return tuple((k, _hashable(v)) for k, v in self.values.items())

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other._key() == self._key()  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self), self._key()))


def _edge_key(text: str) -> tuple[int, int]:
    """'a-b' -> (a, b); ParamError (key per_link) otherwise."""
    parts = str(text).split("-")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = int(parts[0]), int(parts[1])
    except ValueError:
        raise ParamError(
            f"edge {text!r} must be written 'a-b' with node ids a and b (e.g. \"1-2\")", "per_link"
        ) from None
    return a, b


@register_link_model("delay")
class FixedDelay(_Comparable):
    """A fixed delay in whole base ticks on every directed link (or per edge), with Bernoulli loss p on top."""

    params = (
        Param(
            "ticks",
            "integer",
            0,
            "delay d of every directed link (ticks): a message sent at tick s arrives at s + d",
            lo=0,
            hi=MAX_DELAY_TICKS,
        ),
        Param(
            "per_link",
            "table",
            None,
            "delays per undirected edge, \"a-b\" = ticks (both directions); edges not named keep 'ticks'",
            derived="none",
        ),
        Param("p", "number", 0.0, "loss probability per directed link per tick (on top of the delay)", lo=0.0, hi=1.0),
    )
    ticks: int
    per_link: Mapping | None
    p: float

    def __init__(self, **values):
        super().__init__(**values)
        table: dict[tuple[int, int], int] = {}
        for key, v in dict(self.per_link or {}).items():
            edge = _edge_key(key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v <= MAX_DELAY_TICKS:
                raise ParamError(
                    f"delay of edge '{key}' must be an integer from 0 to {MAX_DELAY_TICKS:,} (ticks), got {v!r}",
                    "per_link",
                )
            if frozenset(edge) in {frozenset(e) for e in table}:
                raise ParamError(f"edge '{key}' is given twice", "per_link")
            table[edge] = int(v)
        self._table = {frozenset(e): d for e, d in table.items()}
        self.max_delay = max([int(self.ticks), *self._table.values()])

    def check_graph(self, graph: Graph) -> None:
        edges = {frozenset(e) for e in graph.edges}
        for e in self._table:
            if e not in edges:
                a, b = sorted(e)
                raise ParamError(
                    f"edge '{a}-{b}' is not an edge of the network; edges: "
                    f"{', '.join(f'{x}-{y}' for x, y in sorted(tuple(sorted(f)) for f in edges))}",
                    "per_link",
                )

    def link_delays(self, links: tuple[Link, ...]) -> np.ndarray:
        """(n_links,) int: the delay of each directed link."""
        return np.array([self._table.get(frozenset(lk), int(self.ticks)) for lk in links], dtype=np.int64)

    def draw(self, tick, links, rngs, memory) -> np.ndarray:
        return _loss(self.p, len(links), rngs)

    def delays(self, tick, links, rngs, memory) -> np.ndarray:
        d = memory.get("delays")
        if d is None or d.shape != (len(links), len(rngs)):
            d = memory["delays"] = np.repeat(self.link_delays(links)[:, None], len(rngs), axis=1)
            d.setflags(write=False)
        return d


@register_link_model("random_delay")
class RandomDelay(_Comparable):
    """A delay drawn per message (seeded per run): geometric truncated to [0, max], or a given pmf; loss p."""

    params = (
        Param(
            "distribution",
            "string",
            "geometric",
            "law of the delay d (ticks) of each message: 'geometric' "
            "P(d = k) ~ q (1 - q)^k for k = 0..max, or 'pmf' P(d = k) = pmf[k]",
            choices=DISTRIBUTIONS,
        ),
        Param("q", "number", 0.5, "geometric: success probability (1: no delay)", lo=0.0, hi=1.0, lo_open=True),
        Param(
            "max",
            "integer",
            5,
            "geometric: the largest delay (ticks; the law is truncated there)",
            lo=0,
            hi=MAX_DELAY_TICKS,
        ),
        Param(
            "pmf",
            "vector",
            None,
            "pmf: the probabilities of d = 0, 1, ..., len - 1 (non-negative, sum 1)",
            derived="none (required for 'pmf')",
        ),
        Param("p", "number", 0.0, "loss probability per directed link per tick (on top of the delay)", lo=0.0, hi=1.0),
    )
    distribution: str
    q: float
    max: int
    pmf: np.ndarray | None
    p: float

    def __init__(self, **values):
        super().__init__(**values)
        if self.distribution == "pmf":
            if self.pmf is None:
                raise ParamError("distribution 'pmf' needs the key 'pmf' (probabilities of d = 0, 1, ...)", "pmf")
            w = np.asarray(self.pmf, dtype=np.float64)
            if w.size > MAX_DELAY_TICKS + 1:
                raise ParamError(f"has {w.size:,} entries; delays up to {MAX_DELAY_TICKS:,} ticks are accepted", "pmf")
            if w.size == 0 or (w < 0).any() or abs(w.sum() - 1.0) > 1e-9:
                raise ParamError(
                    f"must be non-negative probabilities summing to 1, got {w.tolist()} (sum {w.sum():g})", "pmf"
                )
            cdf = np.cumsum(w)
            cdf[-1] = 1.0
            self._cdf = cdf
            self.max_delay = int(np.flatnonzero(w > 0)[-1])
        else:
            if "pmf" in values and values["pmf"] is not None:
                raise ParamError("is used only with distribution = 'pmf'", "pmf")
            k = np.arange(int(self.max) + 1)
            w = self.q * (1.0 - self.q) ** k
            cdf = np.cumsum(w) / w.sum()
            cdf[-1] = 1.0
            self._cdf = cdf
            self.max_delay = int(self.max) if self.q < 1.0 else 0

    def probabilities(self) -> np.ndarray:
        """(max_delay + 1,) P(d = k) of the law actually drawn."""
        return np.diff(np.concatenate([[0.0], self._cdf]))[: self.max_delay + 1]

    def draw(self, tick, links, rngs, memory) -> np.ndarray:
        up = _loss(self.p, len(links), rngs)
        u = np.empty((len(rngs), len(links)))
        for k, g in enumerate(rngs):  # after the loss uniforms of the same run and tick
            u[k] = g.random(len(links))
        d = np.searchsorted(self._cdf, u.T, side="right")
        memory["delays"] = np.minimum(d, self.max_delay).astype(np.int64)
        return up

    def delays(self, tick, links, rngs, memory) -> np.ndarray:
        return memory["delays"]
