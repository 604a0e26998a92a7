"""A time-varying graph in the tick loop (``cosim.core.topology``) as a manipulator: per tick the directed links
whose edge is up (n_links, B), each estimator's combination weights recomputed on them, the nodes that join
restarted from their ``[estimate]``, and the membership of each estimator's nodes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks.weights import current_weights
from dcukf.cosim.core.topology import Topology
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.capabilities import supports
from dcukf.cosim.run.exchange import NeighbourTable
from dcukf.cosim.run.manipulators import Manipulator


class TopologySchedule(Manipulator):
    """``topology`` over one batch: ``rngs`` one Generator per run (drawn from only on a random graph);
    ``estimators`` (spec, group) pairs with their neighbour ``tables``; ``priors`` node -> its initial
    estimate (a Gaussian: ``mean`` (n,), ``cov`` (n, n)); ``ticks`` the run length."""

    def __init__(
        self,
        topology: Topology,
        rngs: Sequence[np.random.Generator],
        estimators: Sequence[tuple],
        tables: Mapping[str, NeighbourTable],
        priors: Mapping[int, object],
        ticks: int,
    ):
        self.restarts = {spec.name: supports(spec.kind, "restart") for spec, _ in estimators}
        for spec, g in estimators:
            weights_ok = not g.rounds or supports(spec.kind, "weights")
            if not weights_ok or (topology.presence and not self.restarts[spec.name]):
                raise CosimError(
                    f"estimator '{spec.name}' ({spec.kind}) cannot recompute its weights or restart a "
                    f"joining node on a time-varying graph (network.topology / network.membership): "
                    f"its kind lacks supports_weights / supports_restart (a kind written node by "
                    f"node has neither); use a static graph with it"
                )
        self.topology, self.tables, self.priors = topology, tables, priors
        streams: list = list(rngs) if topology.random else [None] * len(rngs)  # drawn from on a random graph only
        self.state = topology.start(streams)
        self.batch = len(rngs)
        self.rules = {spec.name: spec.switch_rule for spec, _ in estimators}
        graph = topology.graph
        cols = {
            spec.name: np.array([graph.index(v) if v in graph.nodes else -1 for v in g.nodes], dtype=np.int64)
            for spec, g in estimators
        }
        pres = topology.presence_table(ticks)
        #: per estimator (T, L) bool: which of its nodes are members at each tick
        self.present = {name: np.where(c[None, :] >= 0, pres[:, np.maximum(c, 0)], True) for name, c in cols.items()}

    def links_up(self, tick: int) -> np.ndarray:
        return self.state.links_up(tick)

    def before_update(self, tick: int, name: str, group, up: np.ndarray | None) -> None:
        if self.restarts[name]:
            self._join(group, tick)
        if group.rounds and up is not None:
            slot_up = self.tables[name].gather(up, False)  # (K, B, L); own slot and padding False
            group.set_current_weights(current_weights(self.rules[name], slot_up, self.tables[name].pos))

    def members(self, tick: int, name: str) -> np.ndarray:
        return self.present[name][tick]

    def _join(self, group, tick: int) -> None:
        """Restart the nodes of ``group`` that join at ``tick`` from their initial estimate."""
        joining = self.topology.joining(tick)
        if not joining:
            return
        nodes = list(group.nodes)
        idx = [nodes.index(v) for v in joining if v in nodes]
        if not idx:
            return
        B = self.batch
        x0 = np.stack(
            [np.broadcast_to(self.priors[nodes[i]].mean, (B, len(self.priors[nodes[i]].mean))) for i in idx], axis=1
        )
        P0 = np.stack(
            [np.broadcast_to(self.priors[nodes[i]].cov, (B,) + np.shape(self.priors[nodes[i]].cov)) for i in idx],
            axis=1,
        )
        group.restart(idx, x0, P0)
