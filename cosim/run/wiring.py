"""Wiring a scenario's network into filter nodes: combination weights (computed by ``blocks.weights``) and
one ``NodeConfig`` per node."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks.ports import NodeConfig
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.links import NetworkLinks, Outage, link_model
from dcukf.cosim.core.topology import Topology
from dcukf.cosim.errors import ScenarioError


def combination_weights(
    graph: Graph, rule: str = "metropolis", matrix: np.ndarray | None = None, key: str = "network.weights"
) -> np.ndarray:
    """The combination-weight matrix C (L, L) in ``graph.nodes`` order, entry [j, l] = c_{j,l} (the weight
    node l gives to node j's message; columns sum to 1), computed and validated by ``blocks.weights``.

    ``rule``: 'metropolis', 'uniform' or 'matrix' (then ``matrix`` (L, L) in ``graph.nodes`` order). A
    ``blocks`` error (not stochastic, not compatible with the graph) becomes a ``ScenarioError`` at ``key``.
    """
    from dcukf.blocks import weights as bw
    from dcukf.blocks.errors import BlockError

    neigh = {v: graph.neighbours(v) for v in graph.nodes}
    if rule == "matrix":
        if matrix is None:
            raise ScenarioError("weights = 'matrix' needs the matrix", key=key)
        spec: object = np.asarray(matrix, dtype=np.float64)
    elif rule in ("metropolis", "uniform"):
        spec = rule
    else:
        raise ScenarioError(f"unknown weight rule '{rule}'; valid: metropolis, uniform, matrix", key=key)
    try:
        w = bw.resolve(spec, graph.nodes, neigh, None)
    except BlockError as exc:
        raise ScenarioError(str(exc), key=key) from None
    return bw.as_matrix(w, graph.nodes)


def node_configs(
    graph: Graph, weights: np.ndarray, sensors: Mapping[int, Sequence[str]] | None = None
) -> list[NodeConfig]:
    """One ``NodeConfig`` per node (``graph.nodes`` order): neighbourhood (self included), the weights
    c_{j,l} for j in the neighbourhood (column l of ``weights``), and the node's sensor names."""
    sensors = sensors or {}
    out = []
    for node in graph.nodes:
        col = graph.index(node)
        nbr = graph.neighbours(node)
        w = {j: float(weights[graph.index(j), col]) for j in nbr}
        out.append(NodeConfig(node=node, neighbours=nbr, weights=w, sensors=tuple(sensors.get(node, ()))))
    return out


def node_configs_for(scenario: Scenario) -> list[NodeConfig]:
    """One ``NodeConfig`` per node of a resolved scenario: neighbourhood, weights c_{j,l}, sensor names."""
    by_node = {v: tuple(s.name for s in scenario.sensors_of(v)) for v in scenario.nodes}
    return node_configs(scenario.network.graph, scenario.network.weights, by_node)


def link_model_for(scenario: Scenario) -> NetworkLinks:
    """The scenario's links on its grid: the registered link model ``network.links`` with its values, and
    the outages (times converted to ticks exactly)."""
    from dcukf.declare import ParamError

    net = scenario.network
    outs = tuple(Outage.from_times(scenario.grid, o.start, o.stop, link=o.link, node=o.node) for o in net.outages)
    try:
        model = link_model(net.links, net.link_values)
        model.check_graph(net.graph)
    except ParamError as exc:
        raise ScenarioError(exc.detail, key=f"network.links.{exc.key}" if exc.key else "network.links") from None
    return NetworkLinks(net.graph, model, outages=outs)


def switching_rule(scenario: Scenario, options: Mapping[str, object]) -> str:
    """The weight rule an estimator recomputes on a time-varying graph: its option ``weights`` when that
    names a rule, else the network's (``network.weights``); 'matrix' for a given matrix or table (which
    cannot be recomputed)."""
    spec = options.get("weights")
    if spec is None or spec == "config":
        return scenario.network.weight_rule
    return spec if isinstance(spec, str) else "matrix"


def topology_for(scenario: Scenario) -> Topology:
    """The scenario's time-varying graph on its grid (times converted to ticks exactly: an entry starting
    at t is in force from the first tick n with nΔ >= t)."""
    net, grid = scenario.network, scenario.grid
    spec = net.topology
    presence = []
    for m in net.membership:
        a = 0 if m.join is None else grid.tick_at_or_after(m.join)
        b = grid.ticks if m.leave is None else grid.tick_at_or_after(m.leave)
        presence.append((m.node, a, max(a, b)))
    schedule = tuple((grid.tick_at_or_after(start), frozenset(edges)) for start, edges in spec.schedule)
    kw: dict = {}
    if spec.model == "bernoulli":
        kw["p"] = float(spec.p)
    if spec.model == "markov":
        kw["p_fail"], kw["p_repair"] = float(spec.p_fail), float(spec.p_repair)
    return Topology(net.graph, spec.model, schedule=schedule, presence=tuple(presence), **kw)
