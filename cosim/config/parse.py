"""Parsing a scenario: TOML text -> a validated ``Scenario`` (schema: ``docs/scenarios.md``).

Every problem (unknown key, wrong type, missing value, unknown FMU variable or wrong causality, sensor on a
node that is not in the graph, an FMU file that is missing, not an FMU, has no binary for this platform or
lacks the interface asked for) raises ``ScenarioError`` naming the file and the key path. Data only: the
values derived from code (weights, Q, a built-in linear model's matrices, python entry points) are filled
and checked by ``dcukf.cosim.run.resolve``, which ``load_scenario`` calls; so are the estimator kinds and
options, the process-model kind and its own keys, and the link model, which their registries declare (here
they are only checked to be a string and tables).
"""

from __future__ import annotations

import hashlib
import tomllib
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from types import MappingProxyType

import numpy as np

from dcukf.cosim.config.catalogue import Catalogue, builtin_catalogue, fmu_catalogue
from dcukf.cosim.config.networks import generate_graph, read_edge_list
from dcukf.cosim.config.schema import (
    COMMINUTIONS,
    MAX_RUNS,
    WEIGHT_RULES,
    EstimatorSpec,
    Gaussian,
    as_log_level,
    Metrics,
    ModelSpec,
    Network,
    OutageSpec,
    Plant,
    Scenario,
    Sensor,
    check_ticks,
    default_steady_after,
    frozen,
)
from dcukf.cosim.config.engine import ENGINE_KEYS, engine_table
from dcukf.cosim.config.events import EVENT_KEYS, events_tables
from dcukf.cosim.config.sensor_groups import GROUP_KEYS, expand_groups, group_periods
from dcukf.cosim.config.topology import membership_tables, topology_table
from dcukf.cosim.config.values import (
    Table,
    as_choice,
    as_cov,
    as_float,
    as_int,
    as_list,
    as_matrix,
    as_name,
    as_str,
    as_vector,
    str_list,
    type_name,
)
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.grid import Grid, base_period, positive_fraction, ticks_of, to_fraction
from dcukf.cosim.errors import ScenarioError, warn_scenario
from dcukf.errors import unknown

#: most integration sub-steps per base period a filter's process model may take (each costs one model
#: evaluation per sigma point; more than this is a mistake, not a finer integration)
MAX_SUBSTEPS = 10_000
#: the largest noise standard deviation (process and sensor): its variance, and the covariance products of the
#: filters, stay far inside float64 (a larger std overflowed to inf and NaN in the process-noise covariance)
MAX_STD = 1e50
_TOP = (
    "name",
    "description",
    "duration",
    "runs",
    "seed",
    "log",
    "base_period",
    "plugins",
    "plant",
    "model",
    "initial",
    "estimate",
    "sensors",
    "sensor_groups",
    "network",
    "estimators",
    "metrics",
    "engine",
    "events",
)
_PLANT = (
    "builtin",
    "fmu",
    "ssp",
    "fmi_version",
    "parameters",
    "inputs",
    "noise",
    "state",
    "initial_state",
    "coupling",
    "order",
    "steps",
)
_SYSTEM_ONLY = ("coupling", "order", "steps")
#: the keys of [model] every process-model kind shares (blocks.models.registry.SHARED_KEYS; the kinds declare the rest)
_MODEL_SHARED = ("kind", "substeps", "comminution", "Q", "parameters")
_SENSOR = ("name", "node", "outputs", "std", "period", "offset")
_NETWORK = (
    "nodes",
    "edges",
    "generate",
    "edge_list",
    "weights",
    "matrix",
    "links",
    "outages",
    "topology",
    "membership",
)
_OUTAGE = ("link", "node", "start", "stop")
_ESTIMATOR = ("name", "kind", "options")
_METRICS = ("invisible", "steady_after", "diverge_threshold")


def _system(t: Table, base_dir: Path):
    """The SSP system of ``[plant] ssp``: a built-in system's name (its archive built on first use) or a path
    (``.ssp`` / ``.ssd``, relative to the scenario file); with its catalogue and its checked coupling keys."""
    from dcukf.cosim.config.catalogue import system_catalogue
    from dcukf.cosim.core.coupling import COUPLINGS, plan_coupling
    from dcukf.cosim.errors import CosimError
    from dcukf.plants.drive.system import BUILTIN_SYSTEMS, build_system
    from dcukf.plants.errors import PlantError
    from dcukf.plants.ssp import read_system

    given = as_str(t.get("ssp"), t.path("ssp"))
    try:
        if given in BUILTIN_SYSTEMS:
            path = build_system(given)
        elif given.lower().endswith((".ssp", ".ssd")):
            path = (base_dir / given).resolve()
        else:
            raise ScenarioError(
                f"'{given}' is neither a built-in SSP system ({', '.join(BUILTIN_SYSTEMS)}) nor an .ssp / .ssd file",
                key=t.path("ssp"),
            )
        system = read_system(path)
    except PlantError as exc:
        raise ScenarioError(str(exc), key=t.path("ssp")) from None
    coupling = as_choice(t.get("coupling", "gauss_seidel"), t.path("coupling"), list(COUPLINGS))
    order = tuple(str_list(t.get("order"), t.path("order"))) if t.has("order") else None
    steps_t = t.get("steps", {})
    if not isinstance(steps_t, dict):
        raise ScenarioError(
            f"expected a table of component = multiple of the base period, got {type_name(steps_t)}",
            key=t.path("steps"),
        )
    names = system.component_names
    if order is not None and sorted(order) != sorted(names):
        raise ScenarioError(
            f"the coupling order {list(order)} must name every component of {path.name} once: {list(names)}",
            key=t.path("order"),
        )
    steps = {}
    for nm, v in steps_t.items():
        if nm not in names:
            raise ScenarioError(unknown(nm, list(names), f"component of {path.name}"), key=f"{t.path('steps')}.{nm}")
        steps[nm] = as_int(v, f"{t.path('steps')}.{nm}", lo=1)
    try:  # algebraic loops are refused here, when the scenario loads
        plan_coupling(system, coupling, order, steps)
    except CosimError as exc:
        raise ScenarioError(str(exc), key=t.path("ssp")) from None
    return path, system, system_catalogue(system), coupling, order, steps


def _plant(t: Table, base_dir: Path) -> tuple[Plant, Catalogue]:
    has_b, has_f, has_s = t.has("builtin"), t.has("fmu"), t.has("ssp")
    from dcukf.plants.registry import builtin_plants

    if has_b + has_f + has_s != 1:
        raise ScenarioError(
            f"name the plant with exactly one of builtin = "
            f"{' | '.join(repr(nm) for nm in sorted(builtin_plants()))}, fmu = 'path/to/model.fmu' "
            f"or ssp = 'path/to/system.ssp'",
            key="plant",
        )
    if not has_s:
        for k in _SYSTEM_ONLY:
            if t.has(k):
                raise ScenarioError(
                    f"'{k}' is only for SSP systems (plant.ssp): it says how their components are coupled",
                    key=t.path(k),
                )
    ssp_path, system, coupling, order, steps = None, None, "gauss_seidel", None, {}
    if has_s:
        if t.has("fmi_version"):
            raise ScenarioError(
                "fmi_version is only for built-in plants; an SSP system's FMUs carry their own",
                key=t.path("fmi_version"),
            )
        ssp_path, system, cat, coupling, order, steps = _system(t, base_dir)
        name, fmu_path, version = None, None, cat.fmi_version
    elif has_b:
        name = as_choice(t.get("builtin"), t.path("builtin"), sorted(builtin_plants()))
        version = as_int(t.get("fmi_version", 2), t.path("fmi_version"))
        if version not in (2, 3):
            raise ScenarioError(f"FMI version {version} is not built; valid: 2, 3", key=t.path("fmi_version"))
        cat = builtin_catalogue(name, version)
        fmu_path = None
    else:
        if t.has("fmi_version"):
            raise ScenarioError(
                "fmi_version is only for built-in plants; an FMU file's version is read from its model description",
                key=t.path("fmi_version"),
            )
        fmu_path = (base_dir / as_str(t.get("fmu"), t.path("fmu"))).resolve()
        cat = fmu_catalogue(fmu_path, t.path("fmu"))
        name = None
        version = cat.fmi_version

    def values(k: str, role: str) -> dict[str, float]:
        sub = t.get(k, {})
        if not isinstance(sub, dict):
            raise ScenarioError(f"expected a table of name = value, got {type_name(sub)}", key=t.path(k))
        return {
            cat.check(nm, role, f"{t.path(k)}.{nm}"): cat.value(nm, v, f"{t.path(k)}.{nm}") for nm, v in sub.items()
        }

    params = values("parameters", "parameter")
    inputs = values("inputs", "input")
    if has_b:  # every known input of a built-in plant, in its order; those not given take their defaults
        spec_inputs = builtin_plants()[name].inputs
        inputs = {u.name: inputs.get(u.name, u.default) for u in spec_inputs}
    noise_t = t.get("noise", {})
    if not isinstance(noise_t, dict):
        raise ScenarioError(f"expected a table of input = std, got {type_name(noise_t)}", key=t.path("noise"))
    noise = {}
    for nm, v in noise_t.items():
        k = f"{t.path('noise')}.{nm}"
        noise[cat.check(nm, "noise", k)] = as_float(v, k, lo=0.0, hi=MAX_STD)
        if nm in inputs:
            raise ScenarioError(f"'{nm}' is both a known input (plant.inputs) and a noise input", key=k)
    if has_b:
        if t.has("state"):
            given = str_list(t.get("state"), t.path("state"))
            if tuple(given) != cat.states:
                raise ScenarioError(
                    f"the state of {cat.label} is fixed: {list(cat.states)}; leave state out", key=t.path("state")
                )
        state = cat.states
    else:
        if not t.has("state") and system is None:
            raise ScenarioError(
                "missing required key 'state': the FMU variables that form the true state x", key="plant"
            )
        given = str_list(t.get("state"), t.path("state")) if t.has("state") else list(system.states)
        state = tuple(cat.check(nm, "state", f"{t.path('state')}[{i}]") for i, nm in enumerate(given))
    if t.has("initial_state"):
        if has_b:
            raise ScenarioError(
                "initial_state is only for FMU files; the built-in plants take x0 on their states",
                key=t.path("initial_state"),
            )
        init = str_list(t.get("initial_state"), t.path("initial_state"))
        if len(init) != len(state):
            raise ScenarioError(
                f"{len(init)} names for a state of dimension {len(state)}; initial_state[i] receives x0[i]",
                key=t.path("initial_state"),
            )
        init_key = t.path("initial_state")
        for i, nm in enumerate(init):
            cat.check(nm, "state", f"{init_key}[{i}]")
    else:
        init = list(state)
        init_key = t.path("state")
    if not has_b:
        for i, nm in enumerate(init):
            v = cat.variables[nm]
            if v.start is None or v.causality in ("input", "independent", "calculatedParameter"):
                raise ScenarioError(
                    f"{cat.label}: '{nm}' cannot take the true initial state (causality '{v.causality}'"
                    f"{', no start value' if v.start is None else ''}); the plant driver sets x0 on variables with a "
                    f"start value before initialization: name such variables (e.g. parameters holding x0) in "
                    f"plant.initial_state",
                    key=f"{init_key}[{i}]",
                )
    plant = Plant(
        builtin=name,
        fmu=fmu_path,
        fmi_version=version,
        parameters=MappingProxyType(params),
        inputs=MappingProxyType(inputs),
        noise=MappingProxyType(noise),
        state=tuple(state),
        initial_state=tuple(init),
        outputs=cat.outputs,
        model_exchange=cat.model_exchange,
        continuous_states=tuple(cat.states),
        event_indicators=cat.event_indicators,
        ssp=ssp_path,
        coupling=coupling,
        order=order,
        steps=MappingProxyType(steps),
    )
    return plant, cat, (system.stop_time if system is not None else None)


def _model_spec(top: Table, plant: Plant, cat: Catalogue, base_dir: Path) -> ModelSpec:
    """``[model]`` as data: the keys every kind shares checked here, the kind and its own keys kept as written
    (``cosim.run.resolve`` checks them against the process-model registry)."""
    if not top.has("model"):
        top.sub("model", (), required=True)  # the missing-table error
    raw = top.get("model")
    t = Table(raw, top.path("model"), tuple(raw) if isinstance(raw, dict) else ())
    kind = as_str(t.get("kind"), t.path("kind"))
    mparams_t = t.get("parameters", {})
    if not isinstance(mparams_t, dict):
        raise ScenarioError(f"expected a table of name = value, got {type_name(mparams_t)}", key=t.path("parameters"))
    mparams = {
        cat.check(k, "parameter", f"{t.path('parameters')}.{k}"): cat.value(k, v, f"{t.path('parameters')}.{k}")
        for k, v in mparams_t.items()
    }
    defaults = plant.spec.default_params() if plant.spec is not None else cat.parameter_starts()
    params = {**defaults, **plant.parameters, **mparams}
    params.pop("max_step", None)
    Q = as_cov(t.get("Q"), t.path("Q"), plant.n, definite=False) if t.has("Q") else None
    return ModelSpec(
        kind=kind,
        substeps=as_int(t.get("substeps", 1), t.path("substeps"), lo=1, hi=MAX_SUBSTEPS),
        comminution=as_choice(t.get("comminution", COMMINUTIONS[0]), t.path("comminution"), COMMINUTIONS),
        Q=None if Q is None else frozen(Q),
        Q_source="given (model.Q)" if Q is not None else "",
        parameters=MappingProxyType(params),
        base_dir=base_dir,
        values=MappingProxyType({k: v for k, v in raw.items() if k not in _MODEL_SHARED}),
    )


def _sensor_periods(tables: list[Table], default: Fraction | None) -> dict[str, Fraction]:
    out = {}
    for s in tables:
        k = s.path("period")
        if s.has("period"):
            out[k] = positive_fraction(s.get("period"), k)
        elif default is not None:
            out[k] = default
        else:
            raise ScenarioError("missing required key 'period' (no base_period given to default to)", key=s.key)
    return out


def _sensors(
    tables: list[Table],
    periods: dict[str, Fraction],
    grid: Grid,
    cat: Catalogue,
    nodes: Sequence[int],
    names: dict[str, str],
) -> tuple[Sensor, ...]:
    """The ``[[sensors]]`` entries; ``names``: sensor name -> key path, filled here."""
    out: list[Sensor] = []
    for i, s in enumerate(tables):
        name = as_str(s.get("name", f"s{i + 1}"), s.path("name"))
        if name in names:
            raise ScenarioError(f"sensor name '{name}' already used by {names[name]}", key=s.path("name"))
        names[name] = s.key
        node = as_int(s.get("node"), s.path("node"))
        if node not in nodes:
            raise ScenarioError(
                f"node {node} is not in the graph; valid nodes: {list(nodes)} (network.nodes)", key=s.path("node")
            )
        outs = str_list(s.get("outputs"), s.path("outputs"))
        outs = [cat.check(o, "output", f"{s.path('outputs')}[{j}]") for j, o in enumerate(outs)]
        std_v = s.get("std")
        if isinstance(std_v, list):
            if len(std_v) != len(outs):
                raise ScenarioError(
                    f"{len(std_v)} stds for {len(outs)} outputs; give one number or one per output", key=s.path("std")
                )
            std = np.array(
                [as_float(x, f"{s.path('std')}[{j}]", positive=True, hi=MAX_STD) for j, x in enumerate(std_v)]
            )
        else:
            std = np.full(len(outs), as_float(std_v, s.path("std"), positive=True, hi=MAX_STD))
        period = periods[s.path("period")]
        every = ticks_of(period, grid.delta, s.path("period"))
        offset = as_int(s.get("offset", 0), s.path("offset"), lo=0)
        if offset > grid.steps:
            raise ScenarioError(
                f"the sensor would never sample: its first sample is tick {offset} but the run ends "
                f"at tick {grid.steps}; valid offsets: 0 .. {grid.steps}",
                key=s.path("offset"),
            )
        out.append(
            Sensor(
                name=name,
                node=node,
                outputs=tuple(outs),
                std=frozen(std),
                period=period,
                every=every,
                offset=offset,
                key=s.key,
            )
        )
    return tuple(out)


def _node_ids(t: Table) -> list[int]:
    nodes = [as_int(v, f"{t.path('nodes')}[{i}]", lo=1) for i, v in enumerate(as_list(t.get("nodes"), t.path("nodes")))]
    if not nodes:
        raise ScenarioError(
            "expected at least one node id (ids are integers >= 1; 0 is the centralized filter)", key=t.path("nodes")
        )
    return nodes


def _graph(t: Table, base_dir: Path) -> tuple[Graph, list[int], str]:
    """The graph of ``[network]`` from exactly one of ``edges`` (with ``nodes``), ``generate`` or
    ``edge_list``; also the node ids in the order written (rows of a weight matrix) and where it came from."""
    sources = [k for k in ("edges", "generate", "edge_list") if t.has(k)]
    if len(sources) > 1:
        raise ScenarioError(
            f"give the graph one way: {' and '.join(sources)} are both given; use edges (with "
            f"nodes), generate = {{ kind = ... }} or edge_list = 'file'",
            key=t.path(sources[1]),
        )
    source = sources[0] if sources else "edges"
    if source == "generate":
        if t.has("nodes"):
            raise ScenarioError(
                "a generated graph has the nodes 1..N of its generator; leave network.nodes out "
                "(the node count is network.generate.nodes)",
                key=t.path("nodes"),
            )
        nodes, edges, origin = generate_graph(t.get("generate"), t.path("generate"))
        return Graph(tuple(nodes), tuple(edges)), nodes, origin
    if source == "edge_list":
        given = _node_ids(t) if t.has("nodes") else None
        nodes, edges, origin = read_edge_list(t.get("edge_list"), t.path("edge_list"), base_dir, given)
        graph = Graph.from_edges(nodes, edges, key=t.key)
        _connected(graph, t.path("edge_list"))
        return graph, nodes, origin
    if not t.has("nodes"):
        raise ScenarioError(
            "missing required key 'nodes' (the node ids; or give the graph as generate = "
            "{ kind = ... } or edge_list = 'file')",
            key=t.key,
        )
    nodes = _node_ids(t)
    edges_v = as_list(t.get("edges", []), t.path("edges"))
    edges = []
    for i, e in enumerate(edges_v):
        e = as_list(e, f"{t.path('edges')}[{i}]")
        edges.append([as_int(v, f"{t.path('edges')}[{i}][{j}]") for j, v in enumerate(e)])
    graph = Graph.from_edges(nodes, edges, key=t.key)
    _connected(graph, t.path("edges"))
    return graph, nodes, "edges"


def _connected(graph: Graph, key: str) -> None:
    parts = graph.components()
    if len(parts) > 1:
        shown = [list(p) for p in parts[:10]]
        raise ScenarioError(
            f"the communication graph is not connected: its parts are "
            f"{shown}{' ...' if len(parts) > 10 else ''}; add edges joining them (one-hop fusion "
            f"cannot carry information between parts), or run each part as its own scenario",
            key=key,
        )


def _network(t: Table, grid: Grid, notes: list[tuple[str, str]], base_dir: Path) -> Network:
    graph, nodes, origin = _graph(t, base_dir)
    rule = as_choice(t.get("weights", "metropolis"), t.path("weights"), WEIGHT_RULES)
    matrix = None
    if rule == "matrix":
        L = len(graph.nodes)
        matrix = as_matrix(
            t.get("matrix") if t.has("matrix") else _raise_missing(t, "matrix", "weights = 'matrix'"),
            t.path("matrix"),
            (L, L),
        )
        order = list(nodes)
        if order != list(graph.nodes):  # matrix rows follow network.nodes as written
            perm = [order.index(v) for v in graph.nodes]
            matrix = matrix[np.ix_(perm, perm)]
    elif t.has("matrix"):
        raise ScenarioError(
            f"a weight matrix is given but weights = '{rule}'; set weights = 'matrix' or drop it", key=t.path("matrix")
        )
    links, link_values = _links(t)
    outages = []
    for o in t.tables("outages", _OUTAGE):
        if o.has("link") == o.has("node"):
            raise ScenarioError("an outage names exactly one of link = [a, b] or node = a", key=o.key)
        link = node = None
        if o.has("link"):
            pair = [as_int(v, f"{o.path('link')}[{j}]") for j, v in enumerate(as_list(o.get("link"), o.path("link")))]
            if len(pair) != 2 or (min(pair), max(pair)) not in graph.edges:
                raise ScenarioError(
                    f"{pair} is not an edge of the graph; edges: {[list(e) for e in graph.edges]}", key=o.path("link")
                )
            link = (pair[0], pair[1])
        else:
            node = as_int(o.get("node"), o.path("node"))
            if node not in graph.nodes:
                raise ScenarioError(
                    f"node {node} is not in the graph; valid nodes: {list(graph.nodes)}", key=o.path("node")
                )
        start = to_fraction(o.get("start"), o.path("start"))
        if start < 0:
            raise ScenarioError(f"must be >= 0, got {o.get('start')!r}", key=o.path("start"))
        stop = None
        if o.has("stop"):
            stop = to_fraction(o.get("stop"), o.path("stop"))
            if stop <= start:
                raise ScenarioError(
                    f"stop ({o.get('stop')!r}) must be after start ({o.get('start')!r})", key=o.path("stop")
                )
        if start >= grid.duration:
            notes.append(
                (
                    o.path("start"),
                    f"the outage starts at {o.get('start')!r} s, at or after the end of the "
                    f"run ({grid.duration} s): it has no effect",
                )
            )
        outages.append(OutageSpec(start=start, stop=stop, link=link, node=node))
    return Network(
        graph=graph,
        weight_rule=rule,
        matrix=None if matrix is None else frozen(matrix),
        weights=None,
        links=links,
        link_values=MappingProxyType(link_values),
        outages=tuple(outages),
        origin=origin,
        topology=topology_table(t, graph, grid, notes),
        membership=membership_tables(t, graph, grid),
    )


def _links(t: Table) -> tuple[str, dict]:
    """``[network.links]`` as data: the link model's kind (``model``, default 'ideal') and its other keys as
    written; ``cosim.run.resolve`` checks both against the link-model registry."""
    key = t.path("links")
    raw = t.get("links", {})
    if not isinstance(raw, dict):
        raise ScenarioError(
            f"expected a table (model = '<link model>' and its keys), got {type_name(raw)} {raw!r}", key=key
        )
    kind = as_str(raw.get("model", "ideal"), f"{key}.model")
    return kind, {k: v for k, v in raw.items() if k != "model"}


def _raise_missing(t: Table, k: str, why: str):
    raise ScenarioError(f"missing required key '{k}' ({why})", key=t.key)


def _estimators(tables: list[Table]) -> tuple[EstimatorSpec, ...]:
    if not tables:
        raise ScenarioError("at least one [[estimators]] entry is required", key="estimators")
    out: list[EstimatorSpec] = []
    seen: dict[str, str] = {}
    for e in tables:
        kind = as_str(e.get("kind"), e.path("kind"))  # a registered kind: checked by cosim.run.resolve
        name = as_str(e.get("name", kind), e.path("name"))
        if not name or any(c in name for c in "/ ,"):
            raise ScenarioError(
                f"estimator name {name!r} must be non-empty without '/', ',' or spaces (it names "
                f"log topics and CLI selections)",
                key=e.path("name"),
            )
        if name in seen:
            raise ScenarioError(
                f"estimator name '{name}' already used by {seen[name]}; give each a distinct name", key=e.path("name")
            )
        seen[name] = e.key
        opts = e.get("options", {})
        if not isinstance(opts, dict):
            raise ScenarioError(f"expected a table of options, got {type_name(opts)}", key=e.path("options"))
        out.append(EstimatorSpec(name=name, kind=kind, options=MappingProxyType(dict(opts))))
    return tuple(out)


def _estimates(t: Table, initial: Gaussian, nodes: Sequence[int], n: int) -> dict[int, Gaussian]:
    mean = as_vector(t.get("mean"), t.path("mean"), n) if t.has("mean") else initial.mean
    cov = as_cov(t.get("cov"), t.path("cov"), n, definite=True)
    default = Gaussian(frozen(mean), frozen(cov))
    out = {0: default}
    per = t.get("nodes", {})
    if not isinstance(per, dict):
        raise ScenarioError(f"expected a table of node id = {{ mean, cov }}, got {type_name(per)}", key=t.path("nodes"))
    overrides: dict[int, Gaussian] = {}
    for k, v in per.items():
        key = f"{t.path('nodes')}.{k}"
        try:
            node = int(k)
        except ValueError:
            raise ScenarioError(f"'{k}' is not a node id (an integer)", key=key) from None
        if node not in nodes:
            raise ScenarioError(f"node {node} is not in the graph; valid nodes: {list(nodes)}", key=key)
        nt = Table(v, key, ("mean", "cov"))
        m = as_vector(nt.get("mean"), nt.path("mean"), n) if nt.has("mean") else default.mean
        c = as_cov(nt.get("cov"), nt.path("cov"), n, definite=True) if nt.has("cov") else default.cov
        overrides[node] = Gaussian(frozen(m), frozen(c))
    for v in nodes:
        out[v] = overrides.get(v, default)
    return out


def _metrics(t: Table, n: int, steps: int) -> Metrics:
    inv = None
    if t.has("invisible"):
        raw = as_list(t.get("invisible"), t.path("invisible"))
        if raw and not isinstance(raw[0], list):
            raw = [raw]
        vecs = [as_vector(v, f"{t.path('invisible')}[{i}]", n) for i, v in enumerate(raw)]
        if not vecs:
            raise ScenarioError("expected one or more vectors spanning the invisible subspace", key=t.path("invisible"))
        V = np.stack(vecs, axis=1)
        if np.linalg.matrix_rank(V) < V.shape[1]:
            raise ScenarioError(
                "the invisible-subspace vectors are linearly dependent (or zero)", key=t.path("invisible")
            )
        if V.shape[1] >= n:
            raise ScenarioError(
                f"{V.shape[1]} vectors span the whole state space (n = {n}): nothing would be "
                f"visible to the quotient metrics; give a proper subspace (at most {n - 1} vectors)",
                key=t.path("invisible"),
            )
        inv = frozen(V)
    given = t.has("steady_after")
    after = as_int(t.get("steady_after"), t.path("steady_after"), lo=0) if given else default_steady_after(steps)
    return Metrics(
        invisible=inv,
        steady_after=after,
        steady_given=given,
        diverge_threshold=as_float(t.get("diverge_threshold", 1e3), t.path("diverge_threshold"), positive=True),
    )


def parse_text(text: str, path: str | Path | None = None) -> Scenario:
    """Validate TOML ``text`` into an unresolved ``Scenario``; ``path`` names the file in errors and anchors relative FMU
    paths and python entry points (default: the working directory)."""
    label = str(path) if path is not None else "<scenario>"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}", file=label) from None
    base_dir = Path(path).resolve().parent if path is not None else Path.cwd()
    notes: list[tuple[str, str]] = []  # (key, detail) of the suspicious things, warned once parsed
    try:
        scenario = _build(data, text, Path(path) if path is not None else None, base_dir, notes)
    except ScenarioError as exc:
        raise exc.at(file=label) from None
    for key, detail in notes:
        warn_scenario(detail, file=label, key=key)
    return scenario


def _build(data: dict, text: str, path: Path | None, base_dir: Path, notes: list[tuple[str, str]]) -> Scenario:
    top = Table(data, "", _TOP)
    name = as_name(top.get("name", path.stem if path is not None else "scenario"), "name")
    description = as_str(top.get("description", ""), "description")
    runs = as_int(top.get("runs", 1), "runs", lo=1, hi=MAX_RUNS)
    seed = as_int(top.get("seed", 0), "seed", lo=0)
    log = as_log_level(top.get("log", "full"), "log")
    plugins = tuple(str_list(top.get("plugins", []), "plugins", nonempty=False))  # imported by cosim.run.resolve
    plant, cat, stop_time = _plant(top.sub("plant", _PLANT, required=True), base_dir)
    # an SSP system's default experiment gives the duration where the scenario is silent
    duration = positive_fraction(
        top.get("duration") if stop_time is None or top.has("duration") else stop_time, "duration"
    )
    n = plant.n
    net_t = top.sub("network", _NETWORK, required=True)
    sensor_t = top.tables("sensors", _SENSOR)
    group_t = top.tables("sensor_groups", GROUP_KEYS)
    if not sensor_t and not group_t:
        raise ScenarioError("at least one [[sensors]] or [[sensor_groups]] entry is required", key="sensors")
    given = positive_fraction(top.get("base_period"), "base_period") if top.has("base_period") else None
    periods = _sensor_periods(sensor_t, given)
    periods.update(group_periods(group_t, given))
    delta = base_period(periods, given)
    grid = Grid.for_duration(delta, duration)
    check_ticks(grid, "duration")
    network = _network(net_t, grid, notes, base_dir)
    names: dict[str, str] = {}
    sensors = _sensors(sensor_t, periods, grid, cat, network.graph.nodes, names)
    sensors += expand_groups(group_t, periods, grid, cat, network.graph.nodes, names)
    model = _model_spec(top, plant, cat, base_dir)
    it = top.sub("initial", ("mean", "cov"), required=True)
    initial = Gaussian(
        frozen(as_vector(it.get("mean"), it.path("mean"), n)),
        frozen(as_cov(it.get("cov", 0.0), it.path("cov"), n, definite=False)),
    )
    estimates = _estimates(
        top.sub("estimate", ("mean", "cov", "nodes"), required=True), initial, network.graph.nodes, n
    )
    estimators = _estimators(top.tables("estimators", _ESTIMATOR, required=True))
    metrics = _metrics(top.sub("metrics", _METRICS), n, grid.steps)
    engine = engine_table(top.sub("engine", ENGINE_KEYS))
    events = events_tables(top.tables("events", EVENT_KEYS), cat, plant, grid)
    if metrics.steady_after >= grid.steps:
        raise ScenarioError(
            f"the run has {grid.steps} steps (duration / base period), so no tick is after "
            f"steady_after = {metrics.steady_after}: the steady-state window would be empty; "
            f"valid: 0 .. {grid.steps - 1}",
            key="metrics.steady_after",
        )
    return Scenario(
        name=name,
        description=description,
        path=path,
        text=text,
        hash=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        plant=plant,
        model=model,
        initial=initial,
        estimates=MappingProxyType(estimates),
        sensors=sensors,
        network=network,
        estimators=estimators,
        grid=grid,
        runs=runs,
        seed=seed,
        log=log,
        metrics=metrics,
        overrides=MappingProxyType({}),
        plugins=plugins,
        engine=engine,
        events=events,
    )
