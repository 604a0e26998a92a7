"""The node block: one filter node over B runs, stepped through its ports (``blocks/ports.py``).

Every estimator derives from :class:`FilterNode`. A node block is a view of a node group of one node
(:mod:`blocks.estimators.group`): the group class of the estimator (``group_class``) holds the math, and the
block feeds it the messages it receives. The master advances whole groups; a node stepped alone through its
ports and the same node inside its group give the same numbers (tests/blocks/test_group.py).

Failures: each stage (prediction, update, fusion) *commits* a new estimate: the new covariance is factorized
right away, and a run whose covariance is not positive definite (or whose state is not finite) is marked
diverged, a :class:`blocks.ports.Failure` (node, tick, run, matrix) is recorded, and the run keeps its last
committed values. From then on the run is frozen: computations still run on the whole batch (no per-run
loop), but the run's inputs are the frozen values and its results are discarded. So for a diverged run
``estimate()`` holds the last estimate accepted before the failure (finite, with a positive definite P),
``diverged`` is True, and its ``diagnostics()`` entries are NaN. The other runs are unaffected.

Timing: the prior (x0, P0) is the estimate x_{0|-1}, P_{0|-1}, so tick 0 updates and fuses without a
prediction; ``predict`` must be called for every tick n >= 1, before ``update``.

A kind defined outside dcukf may subclass :class:`FilterNode` and override the port methods; without a
``group_class`` of its own it runs in the master through :class:`blocks.estimators.blocks_group.BlocksGroup`
(node by node).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.linalg import Factor
from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.ports import Delivery, Estimate, Failure, Message, NodeBlock, NodeConfig
from dcukf.blocks.sensors import SensorModel
from dcukf.blocks.sigma import SigmaRule

if TYPE_CHECKING:
    from dcukf.blocks.estimators.assumptions import NominalBounds


class FilterNode(NodeBlock):
    """A local CUKF node (the ``isolated`` estimator); the base of every other strategy.

    node: id; neighbours: ids including ``node``; weights: c_{j,node} for j in neighbours;
    sensors: the node's own sensor models by name (in order); model: the process model; rule: sigma rule;
    x0 (B, n), P0 (B, n, n): the prior; diagnostics: compute F, H, Sigma^f, Sigma, J every step; any other
    keyword goes to the group class (the estimator's options).
    """

    kind = ""  # set by blocks.estimators.registry.register_estimator
    group_class: type[NodeGroup] = NodeGroup

    @classmethod
    def assumption_report(cls, bounds: "NominalBounds", options: Mapping[str, object]) -> str | None:
        """The kind's own theoretical assumptions checked on the nominal ``bounds``
        (``blocks.estimators.assumptions``) for an estimator with ``options``, in words; None (the default):
        the kind states none beyond the collective detectability every estimator relies on."""
        return None

    def __init__(
        self,
        *,
        node: int,
        neighbours: Sequence[int],
        weights: Mapping[int, float],
        sensors: Mapping[str, SensorModel],
        model: ProcessModel,
        rule: SigmaRule,
        x0: np.ndarray,
        P0: np.ndarray,
        diagnostics: bool = True,
        **options,
    ):
        self.node = int(node)
        self.neighbours = tuple(dict.fromkeys([self.node] + [int(j) for j in neighbours]))
        self.weights = {int(j): float(c) for j, c in weights.items()}
        self.sensor_models = dict(sensors)
        self.sensors = tuple(sensors)
        self.rule = rule
        self.n = model.n
        x0 = np.asarray(x0, dtype=np.float64)
        P0 = np.asarray(P0, dtype=np.float64)
        self.batch = x0.shape[0]
        self.with_diagnostics = bool(diagnostics)
        cfg = NodeConfig(self.node, self.neighbours, self.weights, self.sensors)
        self._g = self.group_class(
            configs=[cfg],
            sensors=self.sensor_models,
            model=model,
            rule=rule,
            x0=x0[:, None],
            P0=P0[:, None],
            diagnostics=diagnostics,
            **options,
        )

    @property
    def group(self) -> NodeGroup:
        """The group of one node this block steps."""
        return self._g

    @property
    def model(self) -> ProcessModel:
        """The process model (settable: the group's)."""
        return self._g.model

    @model.setter
    def model(self, model: ProcessModel) -> None:
        self._g.model = model

    @property
    def rounds(self) -> int:
        """Exchange rounds per tick (the estimator's, unless a subclass sets its own)."""
        return self.__dict__.get("_rounds", self._g.rounds)

    @rounds.setter
    def rounds(self, value: int) -> None:
        self.__dict__["_rounds"] = int(value)

    # ----------------------------------------------------------------------------------------------- state
    @property
    def x(self) -> np.ndarray:
        """Committed state estimate (B, n)."""
        return self._g._x[:, 0]

    @property
    def P(self) -> np.ndarray:
        """Committed covariance (B, n, n)."""
        return self._g.P[:, 0]

    @property
    def _x(self) -> np.ndarray:
        return self._g._x[:, 0]

    @property
    def _fac(self) -> Factor:
        return self._g._fac

    @property
    def diverged(self) -> np.ndarray:
        """(B,) bool: runs in which this node has failed."""
        return self._g.diverged[:, 0]

    @property
    def failures(self) -> list[Failure]:
        return self._g.failures

    def _check_tick(self, tick: int, what: str) -> None:
        self._g._check_tick(tick, what)

    # ------------------------------------------------------------------------------------------- protocol
    def predict(self, tick: int, u: np.ndarray | None = None) -> None:
        self._g.predict(tick, u)

    def _sampled(
        self, tick: int, samples: Mapping[str, np.ndarray], own: Sequence[str] | None = None
    ) -> tuple[list[str], list[np.ndarray]]:
        """This node's sensors present in ``samples`` (in the node's order) and their values (B, p_s)."""
        names, ys = [], []
        for s in self.sensors if own is None else own:
            if s not in samples or samples[s] is None:
                continue
            p = self.sensor_models[s].p
            y = np.asarray(samples[s], dtype=np.float64)
            if y.shape == (self.batch,) and p == 1:
                y = y[:, None]
            if y.shape != (self.batch, p):
                raise BlockError(
                    f"node {self.node}: sample of sensor '{s}' at tick {tick} has shape {y.shape}, "
                    f"expected ({self.batch}, {p})"
                )
            names.append(s)
            ys.append(y)
        return names, ys

    def update(self, tick: int, samples: Mapping[str, np.ndarray]) -> None:
        self._g.update(tick, samples)

    def outbox(self, tick: int, round: int) -> Message | None:
        if round >= self._g.rounds:
            return None
        out = self._g.outgoing(tick, round)
        return None if out is None else self._g.message_of(out, 0, round)

    def receive(self, tick: int, round: int, inbox: Sequence[Delivery]) -> None:
        if round >= self._g.rounds:
            return
        msgs, delivered, own = self._collect(tick, round, inbox)
        c = np.array([self.weights.get(m.sender, 0.0) for m in msgs])
        self._g.fuse(tick, round, self._g.port_inbox(msgs, delivered, c, -1 if own is None else own))

    def estimate(self) -> Estimate:
        x, P, div = self._g.estimate()
        return Estimate(x[:, 0], P[:, 0], div[:, 0])

    def diagnostics(self) -> dict[str, np.ndarray]:
        """This tick's diagnostics (see ``NodeBlock.diagnostics``); NaN in the runs that have diverged."""
        return self._g.diagnostics()[0]

    def _collect(
        self, tick: int, round: int, inbox: Sequence[Delivery]
    ) -> tuple[list[Message], np.ndarray, int | None]:
        """Messages of this round (own included when it sent one), delivered flags (k, B), own index."""
        msgs: list[Message] = []
        dl: list[np.ndarray] = []
        own = None
        seen: set[int] = set()
        for d in inbox:
            m = d.message
            if m.sender not in self.neighbours:
                raise BlockError(
                    f"node {self.node}: message from node {m.sender}, which is not in its "
                    f"neighbourhood {list(self.neighbours)}"
                )
            if m.sender in seen:
                raise BlockError(f"node {self.node}: two messages from node {m.sender} in round {round}")
            if m.round != round:
                raise BlockError(f"node {self.node}: message of round {m.round} delivered in round {round}")
            seen.add(m.sender)
            deliv = np.asarray(d.delivered, dtype=bool)
            if deliv.shape != (self.batch,):
                raise BlockError(
                    f"node {self.node}: Delivery.delivered from node {m.sender} has shape "
                    f"{deliv.shape}, expected ({self.batch},)"
                )
            if m.sender == self.node:
                own = len(msgs)
                deliv = np.ones(self.batch, dtype=bool)  # a node always has its own message
            msgs.append(m)
            dl.append(deliv)
        if own is None:
            m = self.outbox(tick, round)
            if m is not None:
                own = len(msgs)
                msgs.append(m)
                dl.append(np.ones(self.batch, dtype=bool))
        delivered = np.stack(dl) if dl else np.zeros((0, self.batch), dtype=bool)
        return msgs, delivered, own

    # ------------------------------------------------------------------- helpers for node-by-node subclasses
    def _gather(self, tick: int, round: int, inbox: Sequence[Delivery]) -> tuple[list[Message], np.ndarray]:
        """Messages of this round (own included) and the combination weights (k, B) renormalized per run
        over the delivered ones (for a subclass that fuses in its own ``receive``)."""
        from dcukf.blocks.weights import renormalize

        msgs, delivered, own = self._collect(tick, round, inbox)
        if own is None:
            raise BlockError(f"node {self.node}: no own message in round {round}")
        c = np.array([self.weights.get(m.sender, 0.0) for m in msgs])
        return msgs, renormalize(c, delivered, own)

    def _commit(self, tick: int, x: np.ndarray, P: np.ndarray | None = None, stage: str = "") -> None:
        """Accept a new estimate x (B, n) (and P (B, n, n)) per run, with the failure checks of every stage
        (for a subclass that fuses in its own ``receive``)."""
        self._g._commit(
            tick,
            np.asarray(x, dtype=np.float64)[:, None],
            None if P is None else np.asarray(P, dtype=np.float64),
            stage=stage,
        )
