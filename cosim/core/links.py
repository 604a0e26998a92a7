"""Link models: which message reaches which neighbour in which Monte Carlo run.

- ``LinkModel``: the base class of the registered link models (``LINK_MODELS``, kind -> class with declared
  parameters): ``ideal`` (every message arrives) and ``bernoulli`` (loss with probability p per directed link
  per tick). A scenario names one in ``[network.links]`` (``model = "bernoulli"``, ``p = 0.1``); a link model
  defined outside dcukf registers with ``register_link_model`` the same way.
- ``Outage``: a scheduled outage of a link (both directions) or a node (everything it sends), silent for
  ticks n with start <= nΔ < stop; outages apply on top of any link model.
- ``NetworkLinks``: the graph, its link model and its outages. ``NetworkLinks.start`` binds one random
  Generator per run; ``LinkState.masks(n)`` gives the (B,) delivered mask of every directed link at tick n,
  self-delivery always True.
- ``MessageCounter``: the messages each estimator sent that were delivered or lost (communication accounting),
  and for a delayed link model the messages in flight, dropped as stale, and each fused message's age.
- Delays (``cosim.core.delays``: ``delay``, ``random_delay``): a model with ``max_delay`` > 0 also gives the
  delay of every message sent (``delays``); ``LinkState.age_array(n)`` gives the age of the freshest message
  arriving on each link at tick n (see ``docs/scenarios.md``, "Message delays").

Loss draws are made per run: at each tick run k draws from its own Generator only (``bernoulli``: one uniform
per directed link, in the fixed order of ``Graph.links``), so run k's losses are the same whatever the batch
size B. Ticks are drawn in order; asking for tick n draws every earlier tick not drawn yet, so the mask of
tick n is always the (n+1)-th draw of each run's stream. A receiver fuses only what arrived, with its weights
renormalized over the delivered messages (done in ``blocks``; see ``docs/scenarios.md``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from dcukf.cosim.core.graph import Graph, Link
from dcukf.cosim.core.grid import Grid
from dcukf.declare import REQUIRED, Param, Registry, check_params


@dataclass(frozen=True)
class Outage:
    """A scheduled outage, silent for ticks n with ``start_tick <= n < stop_tick``.

    Either ``link`` (an undirected edge (a, b): both directions silent) or ``node`` (every message the node
    sends is lost; it still receives).
    """

    start_tick: int
    stop_tick: int
    link: tuple[int, int] | None = None
    node: int | None = None

    def __post_init__(self) -> None:
        if (self.link is None) == (self.node is None):
            raise ValueError("an Outage names exactly one of link or node")

    @classmethod
    def from_times(
        cls,
        grid: Grid,
        start: Fraction,
        stop: Fraction | None,
        *,
        link: tuple[int, int] | None = None,
        node: int | None = None,
    ) -> "Outage":
        """Convert [start, stop) [s] to ticks exactly: silent at ticks n with start <= nΔ < stop
        (``stop`` None: until the end of the run)."""
        a = grid.tick_at_or_after(start)
        b = grid.ticks if stop is None else grid.tick_at_or_after(stop)
        return cls(a, max(a, b), link=link, node=node)

    def silences(self, sender: int, receiver: int) -> bool:
        if self.node is not None:
            return sender == self.node
        return {sender, receiver} == set(self.link)  # type: ignore[arg-type]


class LinkModel(ABC):
    """A link model: per tick, which directed links deliver, per run.

    Subclasses declare ``params`` (``dcukf.declare.Param``) and implement ``draw``; ``register_link_model``
    gives them their ``kind``. ``LinkModel(**values)`` validates the values against ``params`` (raising
    ``dcukf.declare.ParamError`` naming the key and what is valid) and sets each as an attribute.
    """

    kind: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()

    def __init__(self, **values: Any):
        checked = check_params(self.params, values, f"{self.kind or type(self).__name__} link-model key")
        for k, v in checked.items():
            setattr(self, k, v)
        self.values = MappingProxyType(checked)

    @abstractmethod
    def draw(self, tick: int, links: tuple[Link, ...], rngs: Sequence[np.random.Generator], memory: dict) -> np.ndarray:
        """(n_links, B) bool delivered flags of every directed link (``links`` order) at ``tick``.

        Called once per tick, in tick order from 0, for one batch of B = len(rngs) runs: run k draws only
        from ``rngs[k]`` (so its realization does not depend on B). ``memory``: a dict private to the batch,
        for models with state between ticks."""

    #: the largest delay (ticks) a message of this model can have; 0: every message arrives in the tick it is
    #: sent (the delayed exchange of the master is used only for a model with max_delay > 0)
    max_delay: int = 0

    def delays(
        self, tick: int, links: tuple[Link, ...], rngs: Sequence[np.random.Generator], memory: dict
    ) -> np.ndarray | None:
        """(n_links, B) int delays (ticks) of the messages sent at ``tick`` (called right after ``draw`` of the
        same tick), or None: every message arrives in the tick it is sent (the default)."""
        return None

    def check_graph(self, graph: Graph) -> None:
        """Check the values that name parts of the graph (e.g. per-link delays) against ``graph``; raises
        ``dcukf.declare.ParamError`` naming the key. The default checks nothing."""

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"{type(self).__name__}({args})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and dict(other.values) == dict(self.values)  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self), tuple(self.values.items())))


LINK_MODELS: Registry[type[LinkModel]] = Registry("link model")


def register_link_model(kind: str, *, replace: bool = False):
    """Class decorator registering a ``LinkModel`` subclass as ``kind`` (sets ``cls.kind``)."""

    def deco(cls: type[LinkModel]) -> type[LinkModel]:
        if not (isinstance(cls, type) and issubclass(cls, LinkModel)):
            raise TypeError(f"link model '{kind}': {cls!r} is not a LinkModel subclass")
        LINK_MODELS.add(kind, cls, replace=replace)
        cls.kind = kind
        return cls

    return deco


def link_model(kind: str, values: Mapping[str, Any] | None = None) -> LinkModel:
    """The registered link model ``kind`` with parameter ``values``; ``dcukf.declare.ParamError`` for an
    unknown kind (naming the valid ones) or a bad value (naming the key and what is valid)."""
    return LINK_MODELS.get(kind)(**dict(values or {}))


def link_summary(cls: type[LinkModel]) -> str:
    """The one-line doc of a link model class (first line of its docstring)."""
    return (cls.__doc__ or "").strip().split("\n")[0].strip()


@register_link_model("ideal")
class IdealLinks(LinkModel):
    """Every message arrives (no draws)."""

    def draw(self, tick, links, rngs, memory) -> np.ndarray:
        return np.ones((len(links), len(rngs)), dtype=bool)


@register_link_model("bernoulli")
class BernoulliLinks(LinkModel):
    """Each directed link loses a message with probability p per tick, independently per link, tick and run."""

    params = (Param("p", "number", REQUIRED, "loss probability per directed link per tick", lo=0.0, hi=1.0),)
    p: float

    def draw(self, tick, links, rngs, memory) -> np.ndarray:
        u = np.empty((len(rngs), len(links)))
        for k, g in enumerate(rngs):  # one stream per run: run k's draws do not depend on B
            u[k] = g.random(len(links))
        return (u >= self.p).T


@dataclass(frozen=True)
class NetworkLinks:
    """How messages travel over the directed links of ``graph``: the link ``model`` plus scheduled
    ``outages`` on top of it."""

    graph: Graph
    model: LinkModel = field(default_factory=IdealLinks)
    outages: tuple[Outage, ...] = field(default_factory=tuple)

    @property
    def links(self) -> tuple[Link, ...]:
        return self.graph.links

    def outage_windows(self) -> np.ndarray:
        """(n_links, K, 2) int: per directed link the [start, stop) tick windows of the K outages
        (windows of outages that do not concern a link are empty, [0, 0))."""
        links = self.links
        win = np.zeros((len(links), len(self.outages), 2), dtype=np.int64)
        for i, (s, r) in enumerate(links):
            for k, o in enumerate(self.outages):
                if o.silences(s, r):
                    win[i, k] = (o.start_tick, o.stop_tick)
        return win

    def start(self, rngs: Sequence[np.random.Generator]) -> "LinkState":
        """Bind one Generator per run (B = len(rngs)); the state draws the losses tick by tick."""
        return LinkState(self, list(rngs))


class LinkState:
    """The link realization of one batch of B runs: the per-tick delivered masks."""

    def __init__(self, links: NetworkLinks, rngs: list[np.random.Generator]):
        self.network = links
        self.links = links.links
        self.rngs = rngs
        self.batch = len(rngs)
        self._win = links.outage_windows()
        self._memory: dict = {}
        self._last = -1
        self._mask: np.ndarray | None = None
        self._ones = np.ones(self.batch, dtype=bool)
        self._ones.setflags(write=False)
        model = links.model
        self.max_delay = int(getattr(model, "max_delay", 0) or 0)
        # delayed models: arrival[(s + d) % W] holds, per link and run, the freshest send tick s arriving then
        W = self.max_delay + 1
        self._arrival = np.full((W, len(self.links), self.batch), -1, dtype=np.int64) if self.max_delay else None
        self._delay: np.ndarray | None = None
        self._age: np.ndarray | None = None

    def _draw(self, tick: int) -> np.ndarray:
        """(n_links, B) delivered flags of ``tick`` (the next tick of every stream)."""
        shape = (len(self.links), self.batch)
        up = np.array(self.network.model.draw(tick, self.links, self.rngs, self._memory), dtype=bool)
        if up.shape != shape:
            raise ValueError(
                f"link model {self.network.model!r}: draw returned shape {up.shape} at tick {tick}, "
                f"expected (n_links, B) = {shape}"
            )
        if self._win.size:
            silent = ((self._win[..., 0] <= tick) & (tick < self._win[..., 1])).any(axis=1)
            up[silent] = False
        if self._arrival is not None:
            self._delay, self._age = self._travel(tick, up)
        return up

    def _travel(self, tick: int, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delays of the messages sent at ``tick``, ages of the freshest message arriving at ``tick``), both
        (n_links, B) int; a lost message (``up`` False) never arrives; age -1: nothing arrives."""
        model = self.network.model
        shape = (len(self.links), self.batch)
        d = model.delays(tick, self.links, self.rngs, self._memory)
        d = np.zeros(shape, dtype=np.int64) if d is None else np.asarray(d)
        if d.shape != shape or not np.issubdtype(d.dtype, np.integer) or (d < 0).any() or (d > self.max_delay).any():
            raise ValueError(
                f"link model {model!r}: delays at tick {tick} must be integers in [0, max_delay = "
                f"{self.max_delay}] of shape (n_links, B) = {shape}, got {d.dtype} {d.shape}"
            )
        d = d.astype(np.int64)
        W = self.max_delay + 1
        i, b = np.nonzero(up)
        slot = (tick + d[i, b]) % W
        self._arrival[slot, i, b] = np.maximum(self._arrival[slot, i, b], tick)
        now = self._arrival[tick % W]
        age = np.where(now >= 0, tick - now, -1)
        self._arrival[tick % W] = -1
        return d, age

    def delay_array(self, tick: int) -> np.ndarray:
        """(n_links, B) int delays (ticks) of the messages sent at ``tick`` (zeros for an undelayed model)."""
        self.mask_array(tick)
        if self._delay is None or tick != self._last:
            return np.zeros((len(self.links), self.batch), dtype=np.int64)
        return self._delay

    def age_array(self, tick: int) -> np.ndarray:
        """(n_links, B) int age n - s of the freshest message (sent at tick s) arriving on each directed link at
        tick n = ``tick``; -1 where nothing arrives. An undelayed model: 0 where delivered, else -1."""
        m = self.mask_array(tick)
        if self._age is None:
            return np.where(m, 0, -1)
        return self._age

    def mask_array(self, tick: int) -> np.ndarray:
        """(n_links, B) bool delivered flags of every directed link at ``tick`` (``links`` order)."""
        if tick < self._last:
            raise ValueError(f"link masks are drawn in tick order: tick {tick} requested after tick {self._last}")
        while self._last < tick:
            self._last += 1
            self._mask = self._draw(self._last)
        assert self._mask is not None
        return self._mask

    def masks(self, tick: int) -> dict[Link, np.ndarray]:
        """Delivered mask (B,) bool of every directed link (sender, receiver) at ``tick``, including the
        self-delivery (l, l) of every node, always True."""
        m = self.mask_array(tick)
        out = {link: m[i] for i, link in enumerate(self.links)}
        for v in self.network.graph.nodes:
            out[(v, v)] = self._ones
        return out


class _Rows(Mapping):
    """A read-only mapping link -> row (B,) of a (n_links, B) array."""

    def __init__(self, links: Sequence[Link], index: Mapping[Link, int], arr: np.ndarray):
        self._links, self._index, self._arr = links, index, arr

    def __getitem__(self, link: Link) -> np.ndarray:
        return self._arr[self._index[link]]

    def __iter__(self):
        return iter(self._links)

    def __len__(self) -> int:
        return len(self._links)


class MessageCounter:
    """Counts, for one estimator, the messages it actually sent that were delivered or lost, per directed
    link and run: ``delivered[link]``, ``lost[link]`` (B,) int64 (rows of ``delivered_array``, ``lost_array``
    (n_links, B) in ``links`` order). Summed over the tick's exchange rounds.

    Also ``in_flight`` (messages sent and not lost that have not arrived by the end of the tick), ``dropped``
    (messages that arrived but were not fused: older than the estimator's horizon, or superseded by a fresher
    message arriving on the same link in the same tick) and ``age`` (the age in ticks of the message fused on
    the link this tick, -1 when none): always 0, 0 and 0 / -1 for an undelayed link model."""

    def __init__(self, links: Sequence[Link], batch: int):
        self.links = tuple(links)
        self._index = {link: i for i, link in enumerate(self.links)}
        shape = (len(self.links), batch)
        self.delivered_array = np.zeros(shape, dtype=np.int64)
        self.lost_array = np.zeros(shape, dtype=np.int64)
        self.in_flight_array = np.zeros(shape, dtype=np.int64)
        self.dropped_array = np.zeros(shape, dtype=np.int64)
        self.age_array = np.full(shape, -1, dtype=np.int64)
        self.delivered = _Rows(self.links, self._index, self.delivered_array)
        self.lost = _Rows(self.links, self._index, self.lost_array)
        self.in_flight = _Rows(self.links, self._index, self.in_flight_array)
        self.dropped = _Rows(self.links, self._index, self.dropped_array)
        self.age = _Rows(self.links, self._index, self.age_array)

    def record(self, masks: Mapping[Link, np.ndarray], senders: Iterable[int]) -> None:
        """Record one exchange round in which the nodes ``senders`` broadcast a message."""
        sent = set(senders)
        for link, i in self._index.items():
            if link[0] in sent:
                m = masks[link]
                self.delivered_array[i] += m
                self.lost_array[i] += ~m
                self.age_array[i][m] = 0

    def record_array(self, mask: np.ndarray, sent: np.ndarray, up: np.ndarray | None = None) -> None:
        """Record one round from the (n_links, B) delivered mask and ``sent`` (n_links,) bool: did the link's
        sender broadcast (every message arrives in the tick it is sent: age 0); ``up`` (n_links, B): on a
        time-varying graph, the links whose edge is up (a message is counted only where the link exists at this
        tick)."""
        s = np.asarray(sent, dtype=bool)[:, None]
        if up is not None:
            s = s & up
        got = mask & s
        self.delivered_array += got
        self.lost_array += ~mask & s
        self.age_array[got] = 0


# the link models with latency register themselves (a module of their own; imported here so that every user of
# LINK_MODELS sees them)
from dcukf.cosim.core import delays as _delays  # noqa: E402,F401
