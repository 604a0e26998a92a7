"""Time-varying networks that carry no information are refused as their static equivalents are (a static
graph that is not connected is refused when it is parsed, ``cosim.config.parse``): an edge model that never
raises an edge (``bernoulli`` with p = 0), a schedule whose edges, over all its phases, leave the graph in
parts, a member that is never a member (it joins at or after the end, or leaves at tick 0), and fixed delays
longer than a fusing estimator's ``horizon`` (every message it receives is dropped as too old: that estimator
runs as the isolated filter) are warned about."""

from __future__ import annotations

from dcukf.blocks.estimators import ESTIMATORS
from dcukf.blocks.estimators.registry import HORIZON
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.errors import ScenarioError, warn_scenario


_ADVICE = "one-hop fusion cannot carry information between parts"


def check_degenerate(scenario: Scenario) -> None:
    """ScenarioError (with the key) for a time-varying network that never carries a message; a ScenarioWarning
    for an estimator whose horizon drops every delayed message."""
    net = scenario.network
    top = net.topology
    if top.model == "bernoulli" and top.p == 0.0:
        raise ScenarioError(
            "p = 0.0: no edge is ever up, so the communication graph is not connected at any tick "
            f"({_ADVICE}); use p > 0, or the estimator kind 'isolated' for nodes that never talk",
            key="network.topology.p",
        )
    if top.model == "schedule":
        used = [edges for start, edges in top.schedule if start < scenario.grid.duration]
        union = Graph.from_edges(net.graph.nodes, sorted({e for edges in used for e in edges}))
        parts = union.components()
        if len(parts) > 1:
            raise ScenarioError(
                f"over the whole schedule the communication graph is never connected: the edges of "
                f"its phases join only {[list(p) for p in parts]} ({_ADVICE}); add edges joining "
                f"them to some phase",
                key="network.topology.schedule",
            )
    T = scenario.grid.ticks
    for i, m in enumerate(net.membership):
        key = f"network.membership[{i}]"
        if m.join is not None and scenario.grid.tick_at_or_after(m.join) >= T:
            raise ScenarioError(
                f"node {m.node} joins at {m.join} s, at or after the end of the run "
                f"({scenario.grid.duration} s): it is never a member; drop it from network.nodes or "
                f"join earlier",
                key=f"{key}.join",
            )
        if m.leave is not None and scenario.grid.tick_at_or_after(m.leave) == 0:
            raise ScenarioError(
                f"node {m.node} leaves at {m.leave} s, at tick 0: it is never a member; drop it from "
                f"network.nodes or leave later",
                key=f"{key}.leave",
            )
    _check_delays(scenario)


def _check_delays(scenario: Scenario) -> None:
    from dcukf.cosim.core.links import link_model

    net = scenario.network
    if net.links != "delay" or not net.graph.edges:
        return
    model = link_model(net.links, net.link_values)
    shortest = min(int(d) for d in model.link_delays(net.graph.links))
    for i, e in enumerate(scenario.estimators):
        if e.kind not in ESTIMATORS or not ESTIMATORS.get(e.kind).fuses:
            continue
        horizon = e.options.get("horizon", HORIZON.default)
        if isinstance(horizon, int) and shortest > horizon:
            warn_scenario(
                f"estimator '{e.name}': every message arrives at least {shortest} ticks late "
                f"(network.links), older than its horizon = {horizon} ticks, so it drops every message and "
                f"runs as the isolated filter; raise options.horizon to at least {shortest}, shorten the "
                f"delays, or use kind 'isolated'",
                file=scenario.path,
                key=f"estimators[{i}].options.horizon",
            )
