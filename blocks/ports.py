"""The typed ports of a filter node block and the messages that travel between nodes.

Every array carries a leading batch axis of B Monte Carlo runs. A node block is driven by the master, once
per base tick n, in this order::

    if n > 0: block.predict(n, u)          # advance one base period (u: known inputs, (B, n_u) or None)
    block.update(n, samples)               # samples: {sensor name: y (B, p_s)} of the sensors that sampled
    for r in range(block.rounds):          # exchange rounds asked for by the estimator
        msg = block.outbox(n, r)           # Message or None (nothing to send this round)
        ... master delivers messages over one-hop links (loss decided per run) ...
        block.receive(n, r, inbox)         # inbox: Deliveries from the neighbourhood, own message included
    est = block.estimate()                 # Estimate: x (B, n), P (B, n, n), diverged (B,)
    diag = block.diagnostics()             # dict of arrays, see ``Diagnostics`` keys below

The block never reaches into another node's state except through messages.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Message:
    """What node ``sender`` broadcasts to its neighbours in exchange round ``round``.

    ``fields`` maps a name to an array with leading batch axis B. Fields named in ``symmetric`` are symmetric
    (B, n, n) matrices counted as n(n+1)/2 scalars; every other field counts all its entries per run.
    """

    sender: int
    round: int
    fields: Mapping[str, np.ndarray]
    symmetric: frozenset[str] = frozenset()

    @property
    def scalars(self) -> int:
        """Scalars sent per run (the paper's communication count)."""
        total = 0
        for name, arr in self.fields.items():
            if name in self.symmetric:
                k = arr.shape[-1]
                total += k * (k + 1) // 2
            else:
                total += int(np.prod(arr.shape[1:], dtype=np.int64))
        return total


@dataclass(frozen=True)
class Delivery:
    """A message as received: ``delivered`` (B,) bool says in which runs it arrived."""

    message: Message
    delivered: np.ndarray


@dataclass(frozen=True)
class Estimate:
    """A node's estimate after fusion: x (B, n), P (B, n, n) and the per-run divergence flag (B,)."""

    x: np.ndarray
    P: np.ndarray
    diverged: np.ndarray


@dataclass(frozen=True)
class Failure:
    """A detected numerical failure: the covariance ``matrix`` of ``node`` stopped being positive definite."""

    node: int
    tick: int
    run: int
    matrix: str
    detail: str = ""


class NodeBlock(ABC):
    """One filter node of one estimator, advancing B runs in lockstep.

    Attributes set by every implementation: ``node`` (id), ``neighbours`` (ids, own id included),
    ``sensors`` (names of the sensors whose samples this node assimilates), ``rounds`` (exchange rounds per
    tick), ``n`` (state dimension), ``batch`` (B).
    """

    node: int
    neighbours: tuple[int, ...]
    sensors: tuple[str, ...]
    rounds: int
    n: int
    batch: int

    @abstractmethod
    def predict(self, tick: int, u: np.ndarray | None) -> None:
        """Advance the estimate over one base period, from tick-1 to tick."""

    @abstractmethod
    def update(self, tick: int, samples: Mapping[str, np.ndarray]) -> None:
        """Assimilate the samples taken at ``tick`` (an empty mapping: prediction only)."""

    def outbox(self, tick: int, round: int) -> Message | None:
        """The message this node broadcasts in exchange round ``round``; None sends nothing."""
        return None

    def receive(self, tick: int, round: int, inbox: Sequence[Delivery]) -> None:
        """Fuse what arrived in round ``round`` (weights renormalized over the delivered messages)."""

    @abstractmethod
    def estimate(self) -> Estimate:
        """The current (post-fusion) estimate."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Per-tick diagnostics of this node (arrays with leading axis B); keys as computed this tick:
        ``F`` (B,n,n), ``H`` (B,p,n), ``J`` (B,n,n), ``Sigma_f`` (B,n,n), ``Sigma`` (B,p,p),
        ``innovation`` (B,p), ``S`` (B,p,p) innovation covariance, ``nis`` (B,)."""
        return {}

    @property
    def failures(self) -> list[Failure]:
        """Numerical failures detected so far (each also sets ``diverged`` for its run)."""
        return getattr(self, "_failures", [])


@dataclass
class NodeConfig:
    """What a node knows offline: its id, neighbourhood, combination weights c_{j,l} for j in neighbours."""

    node: int
    neighbours: tuple[int, ...]
    weights: Mapping[int, float]
    sensors: tuple[str, ...] = field(default_factory=tuple)


class SensorLayout:
    """The order of a set of sensors in a :class:`SampleFrame`: ``names`` (S,), output dimensions ``p``
    (S,) and column ``offsets`` (S + 1,) of each sensor's outputs in the frame's measurement row."""

    __slots__ = ("names", "p", "offsets", "index")

    def __init__(self, names: Sequence[str], p: Sequence[int]):
        self.names = tuple(names)
        self.p = np.asarray(p, dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.p)]).astype(np.int64)
        self.index = {s: i for i, s in enumerate(self.names)}

    @property
    def width(self) -> int:
        """Total number of measured scalars (the frame's row length)."""
        return int(self.offsets[-1])


class SampleFrame(Mapping):
    """The measurement port of a whole tick as arrays: ``Y`` (B, width) holds every sensor's sample in the
    columns of ``layout``, ``sampled`` (S,) says which sensors sampled at this tick (their columns only are
    meaningful). As a mapping it is {name: y (B, p)} over the sensors that sampled, so a node block's
    ``update`` takes either form."""

    __slots__ = ("layout", "Y", "sampled")

    def __init__(self, layout: SensorLayout, Y: np.ndarray, sampled: np.ndarray):
        self.layout, self.Y, self.sampled = layout, Y, np.asarray(sampled, dtype=bool)

    def __getitem__(self, name: str) -> np.ndarray:
        i = self.layout.index.get(name)
        if i is None or not self.sampled[i]:
            raise KeyError(name)
        o = self.layout.offsets
        return self.Y[:, o[i] : o[i + 1]]

    def __contains__(self, name: object) -> bool:
        i = self.layout.index.get(name)  # type: ignore[arg-type]
        return i is not None and bool(self.sampled[i])

    def __iter__(self):
        return (self.layout.names[i] for i in np.flatnonzero(self.sampled))

    def __len__(self) -> int:
        return int(self.sampled.sum())
