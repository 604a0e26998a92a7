"""The node-group protocol: what the co-simulation master drives in one estimator, every tick.

A node group holds the L nodes of one estimator over B Monte Carlo runs and advances them together. The master
(``cosim.run.master``) calls, per tick n: ``predict(n, u)`` (n >= 1), ``update(n, samples)``, for each round
r < ``rounds`` ``exchange(n, r, delivered[, ages])``, then ``estimate()``, ``diagnostics()`` and
``take_failures()``; ``neighbour_table()`` once, to route the link model's masks into the group's slots.

Some capabilities are optional; an estimator declares which ones its group has as flags of its registry entry
(``blocks.estimators.registry.EstimatorKind``), never by the methods it happens to have:

- ``supports_weights`` (:class:`TimeVaryingWeights`): ``set_current_weights`` recomputed combination weights
  each tick (time-varying graphs);
- ``supports_restart`` (:class:`Restartable`): ``restart`` nodes joining the network from a prior;
- ``supports_delays`` (:class:`DelayTolerant`): keeps its past messages and fuses a message that arrives late
  by its stale policy (``set_stale_policy``, ``limit_history``, ``stale``, ``horizon``); a group without it
  is handed only the messages of the current tick.

Implementations: :class:`blocks.estimators.group.NodeGroup` (numpy, every capability),
:class:`blocks.estimators.chunks.RunChunks` (a group split over its runs, every capability of its parts) and
:class:`blocks.estimators.blocks_group.BlocksGroup` (per-node blocks of a kind written node by node, none).

Shapes: B runs, L nodes, n states, K slots of the neighbour table (own node first, then the neighbours,
padded), ``delivered`` and ``ages`` (K, B, L).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from dcukf.blocks.ports import Failure, SampleFrame


@runtime_checkable
class NodeGroupProtocol(Protocol):
    """The interface every estimator's node group gives the master (see the module docstring)."""

    nodes: tuple[int, ...]  # node ids, group order
    L: int  # number of nodes
    n: int  # state dimension
    batch: int  # number of runs B
    rounds: int  # exchange rounds per tick (0: no messages)

    def neighbour_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids (L, K) int, valid (L, K) bool): each node's neighbourhood, own id first, padded."""
        ...

    def predict(self, tick: int, u: np.ndarray | None) -> None:
        """Advance every node over one base period, tick-1 -> tick; u (B, n_u) known inputs or None."""
        ...

    def update(self, tick: int, samples: SampleFrame | Mapping[str, np.ndarray]) -> None:
        """Assimilate the samples of ``tick`` (sensors of no node of the group are ignored)."""
        ...

    def exchange(
        self, tick: int, round: int, delivered: np.ndarray, ages: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exchange round ``round``: ``delivered`` (K, B, L) bool per slot; ``ages`` (K, B, L) int the age in
        ticks of each delivered message (None: all of this tick). Returns (sent (L,) bool, scalars (L,) int
        broadcast per sending node and run)."""
        ...

    def estimate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x (B, L, n), P (B, L, n, n), diverged (B, L) bool) after this tick."""
        ...

    def diagnostics(self) -> Sequence[Mapping[str, np.ndarray]]:
        """Item l: node l's diagnostics of this tick, key -> (B, ...); a ``stacked(key)`` method giving
        (B, L, ...) is read when present."""
        ...

    def take_failures(self) -> list[Failure]:
        """The failures recorded since the last call, in node order."""
        ...


@runtime_checkable
class TimeVaryingWeights(NodeGroupProtocol, Protocol):
    """Capability ``supports_weights``."""

    def set_current_weights(self, W: np.ndarray | None) -> None:
        """This tick's combination weights W (K, B, L) in place of the nominal ones; None: the nominal ones."""
        ...


@runtime_checkable
class Restartable(NodeGroupProtocol, Protocol):
    """Capability ``supports_restart``."""

    def restart(self, idx: Sequence[int], x0: np.ndarray, P0: np.ndarray) -> None:
        """Restart the nodes at positions ``idx`` from x0 (B, Lg, n), P0 (B, Lg, n, n) in every run."""
        ...


@runtime_checkable
class DelayTolerant(NodeGroupProtocol, Protocol):
    """Capability ``supports_delays``."""

    stale: str  # the stale policy ('propagate' or 'naive', blocks.estimators.stale)
    horizon: int  # the oldest age (ticks) still fused

    def set_stale_policy(self, stale: str = "propagate", horizon: int = 5) -> "DelayTolerant":
        """Set the stale policy; returns the group."""
        ...

    def limit_history(self, max_age: int) -> None:
        """No message will be older than ``max_age`` ticks: keep only what can still be fused."""
        ...


#: capability flag of the registry entry -> the protocol a group with it implements
CAPABILITIES: dict[str, type] = {
    "supports_weights": TimeVaryingWeights,
    "supports_restart": Restartable,
    "supports_delays": DelayTolerant,
}
