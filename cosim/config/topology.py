"""Parsing a time-varying graph: ``[network.topology]`` and ``[[network.membership]]`` (data only; the runtime
edge process is ``cosim.core.topology``). Every error names the key, the bad value and what is valid."""

from __future__ import annotations

from fractions import Fraction

from dcukf.cosim.config.schema import MembershipSpec, TopologySpec
from dcukf.cosim.config.values import Table, as_choice, as_int, as_list, type_name
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.grid import Grid, to_fraction
from dcukf.cosim.core.topology import TOPOLOGY_MODELS
from dcukf.cosim.errors import ScenarioError

TOPOLOGY_KEYS = ("model", "schedule", "p", "p_fail", "p_repair")
SCHEDULE_KEYS = ("start", "edges")
MEMBERSHIP_KEYS = ("node", "join", "leave")
#: the keys each topology model takes besides ``model``
MODEL_KEYS = {"static": (), "schedule": ("schedule",), "bernoulli": ("p",), "markov": ("p_fail", "p_repair")}


def probability(v: object, key: str) -> float:
    """A probability: a number in [0, 1]."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"expected a probability (a number in [0, 1]), got {type_name(v)} {v!r}", key=key)
    x = float(v)
    if not 0.0 <= x <= 1.0:
        raise ScenarioError(f"{v!r} is not a probability: valid values are numbers in [0, 1]", key=key)
    return x


def _time(v: object, key: str) -> Fraction:
    t = to_fraction(v, key)
    if t < 0:
        raise ScenarioError(f"a time must be >= 0 s, got {v!r}", key=key)
    return t


def _edge(v: object, key: str, graph: Graph) -> tuple[int, int]:
    e = as_list(v, key)
    if len(e) != 2:
        raise ScenarioError(f"an edge is a pair [a, b] of node ids, got {e!r}", key=key)
    a, b = (as_int(x, f"{key}[{j}]") for j, x in enumerate(e))
    for node in (a, b):
        if node not in graph.nodes:
            raise ScenarioError(
                f"node {node} in edge [{a}, {b}] is not in the graph; valid nodes: {list(graph.nodes)}", key=key
            )
    pair = (min(a, b), max(a, b))
    if pair not in graph.edges:
        raise ScenarioError(
            f"[{a}, {b}] is not an edge of the network graph; a schedule switches among the "
            f"graph's edges: {[list(x) for x in graph.edges]}",
            key=key,
        )
    return pair


def topology_table(t: Table, graph: Graph, grid: Grid, notes: list[tuple[str, str]]) -> TopologySpec:
    """``[network.topology]`` of the ``[network]`` table ``t`` (default: static)."""
    if not t.has("topology"):
        return TopologySpec()
    tt = t.sub("topology", TOPOLOGY_KEYS)
    model = as_choice(tt.get("model", "static"), tt.path("model"), TOPOLOGY_MODELS)
    for k in TOPOLOGY_KEYS[1:]:
        if tt.has(k) and k not in MODEL_KEYS[model]:
            owners = [m for m, ks in MODEL_KEYS.items() if k in ks]
            valid = ", ".join(MODEL_KEYS[model]) or "none besides model"
            raise ScenarioError(
                f"key '{k}' belongs to topology model '{owners[0]}', not '{model}'; keys of '{model}': {valid}",
                key=tt.path(k),
            )
    for k in MODEL_KEYS[model]:
        if not tt.has(k):
            raise ScenarioError(f"topology model '{model}' needs '{k}'", key=tt.path(k))
    if model == "bernoulli":
        return TopologySpec(model, p=probability(tt.get("p"), tt.path("p")))
    if model == "markov":
        return TopologySpec(
            model,
            p_fail=probability(tt.get("p_fail"), tt.path("p_fail")),
            p_repair=probability(tt.get("p_repair"), tt.path("p_repair")),
        )
    if model == "static":
        return TopologySpec()
    entries = tt.tables("schedule", SCHEDULE_KEYS, required=True)
    if not entries:
        raise ScenarioError(
            "a schedule needs at least one entry (start = 0.0, edges = [[a, b], ...])", key=tt.path("schedule")
        )
    out = []
    last: tuple[Fraction, int, str] | None = None
    for e in entries:
        start = _time(e.get("start"), e.path("start"))
        if last is None and start != 0:
            raise ScenarioError(
                f"the first schedule entry must start at 0 (the graph at tick 0), got {e.get('start')!r}",
                key=e.path("start"),
            )
        if last is not None and start <= last[0]:
            raise ScenarioError(
                f"start times must be strictly increasing: {e.get('start')!r} s is not after the "
                f"previous entry's {last[2]} s",
                key=e.path("start"),
            )
        tick = grid.tick_at_or_after(start)
        if last is not None and tick == last[1]:
            raise ScenarioError(
                f"start = {e.get('start')!r} s falls on the same tick ({tick}) as the previous "
                f"entry's {last[2]} s (base period {grid.delta} s); starts must be on different "
                f"ticks",
                key=e.path("start"),
            )
        if start >= grid.duration:
            notes.append(
                (
                    e.path("start"),
                    f"the schedule entry starts at {e.get('start')!r} s, at or after the "
                    f"end of the run ({grid.duration} s): it has no effect",
                )
            )
        edges: dict[tuple[int, int], int] = {}
        for i, v in enumerate(as_list(e.get("edges"), e.path("edges"))):
            pair = _edge(v, f"{e.path('edges')}[{i}]", graph)
            if pair in edges:
                raise ScenarioError(
                    f"edge {list(pair)} listed twice (also at {e.path('edges')}[{edges[pair]}]); edges are undirected",
                    key=f"{e.path('edges')}[{i}]",
                )
            edges[pair] = i
        out.append((start, tuple(sorted(edges))))
        last = (start, tick, repr(e.get("start")))
    return TopologySpec("schedule", schedule=tuple(out))


def membership_tables(t: Table, graph: Graph, grid: Grid) -> tuple[MembershipSpec, ...]:
    """``[[network.membership]]`` of the ``[network]`` table ``t``: one entry per node at most, each with
    ``join`` and/or ``leave`` [s], leave after join."""
    out = []
    seen: dict[int, str] = {}
    for m in t.tables("membership", MEMBERSHIP_KEYS):
        node = as_int(m.get("node"), m.path("node"))
        if node not in graph.nodes:
            raise ScenarioError(
                f"node {node} is not in the graph; valid nodes: {list(graph.nodes)}", key=m.path("node")
            )
        if node in seen:
            raise ScenarioError(
                f"node {node} has a membership entry already ({seen[node]}); give one entry per "
                f"node with its join and/or leave",
                key=m.path("node"),
            )
        seen[node] = m.key
        if not (m.has("join") or m.has("leave")):
            raise ScenarioError(
                f"a membership entry gives join = <time> and/or leave = <time> [s] for node {node}", key=m.key
            )
        join = _time(m.get("join"), m.path("join")) if m.has("join") else None
        leave = _time(m.get("leave"), m.path("leave")) if m.has("leave") else None
        if join is not None and leave is not None and leave <= join:
            raise ScenarioError(
                f"leave = {m.get('leave')!r} s must be after join = {m.get('join')!r} s", key=m.path("leave")
            )
        if join is not None and leave is not None and grid.tick_at_or_after(leave) <= grid.tick_at_or_after(join):
            raise ScenarioError(
                f"leave = {m.get('leave')!r} s falls on the join tick {grid.tick_at_or_after(join)} "
                f"(base period {grid.delta} s): the node would never be a member",
                key=m.path("leave"),
            )
        out.append(MembershipSpec(node, join, leave))
    return tuple(out)
