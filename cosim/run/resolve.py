"""Resolving a parsed scenario: the values it derives from code, filled and checked before anything runs.

``parse_text`` / ``read_scenario`` (``dcukf.cosim.config``) validate the file as data. ``resolve`` then
computes the combination weights (``blocks.weights``), a built-in linear model's A, B, C (the plant's twin)
and Q (``process_noise``), imports the python entry points, and checks every estimator (kind, options,
capabilities such as a sensor at every node) against the estimator registry (``blocks.estimators``) and the
link model against the link-model registry (``cosim.core.links``): the declarations decide what is valid,
and every error names the file and the key path. ``load_scenario`` and ``parse_scenario`` are parse +
resolve: what users call.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from dcukf.blocks.estimators import ESTIMATORS
from dcukf.cosim.config.files import read_scenario
from dcukf.cosim.config.parse import parse_text
from dcukf.cosim.config.schema import Model, Scenario, frozen
from dcukf.errors import unknown
from dcukf.cosim.core.links import LINK_MODELS, link_model
from dcukf.cosim.errors import ScenarioError, warn_scenario
from dcukf.cosim.run.degenerate import check_degenerate
from dcukf.cosim.run.entry_points import import_scenario_module, resolve_entry_point
from dcukf.cosim.run.process_noise import process_noise, twin_functions
from dcukf.cosim.run.wiring import combination_weights, switching_rule
from dcukf.declare import ParamError, Registry, check_params


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a scenario ready to run: a path to a TOML file, or the name of a built-in scenario."""
    return resolve(read_scenario(path_or_name))


def parse_scenario(text: str, path: str | Path | None = None) -> Scenario:
    """A scenario ready to run from TOML ``text``; ``path`` names the file in errors and anchors relative
    FMU paths and python entry points (default: the working directory)."""
    return resolve(parse_text(text, path))


def resolve(scenario: Scenario) -> Scenario:
    """Fill the derived values of a parsed scenario (weights, linear matrices, Q) and check its entry points,
    estimators and link model against their registries; errors name the scenario file and the key."""
    try:
        import_plugins(scenario)
        check_estimators(scenario)
        check_links(scenario)
        check_topology(scenario)
        check_degenerate(scenario)
        model = _resolve_model(scenario)
        net = scenario.network
        key = "network.matrix" if net.weight_rule == "matrix" else "network.weights"
        W = combination_weights(net.graph, net.weight_rule, net.matrix, key=key)
    except ScenarioError as exc:
        raise exc.at(file=scenario.path or "<scenario>") from None
    return dataclasses.replace(scenario, model=model, network=dataclasses.replace(net, weights=frozen(W)))


def model_f(model: Model) -> Callable:
    """The python model's f(x (..., n), u (..., n_u) | None, w | None, params) -> (..., n)."""
    if model.f is None:
        raise ScenarioError(f"model kind '{model.kind}' has no python entry point f", key="model.f")
    return resolve_entry_point(model.f, model.base_dir, "model.f")


def model_h(model: Model) -> Callable | None:
    """The python model's h(x (..., n), params) -> {output name: (...,)}, or None."""
    return None if model.h is None else resolve_entry_point(model.h, model.base_dir, "model.h")


def _resolve_model(scenario: Scenario) -> Model:
    model, plant = scenario.model, scenario.plant
    if model.kind == "python":
        model_f(model)
        model_h(model)
    if model.linear_from_plant:
        spec = plant.spec
        if "matrices" not in twin_functions(spec.name):
            raise ScenarioError(f"no matrices given (A, C) and {plant.label} has no linear model; give A and "
                                f"C, or use another model kind", key="model.kind")
        A, Bu, Cm = (np.asarray(m, dtype=np.float64) for m in twin_functions(spec.name)["matrices"](model.parameters))
        model = dataclasses.replace(model, A=frozen(A), B=frozen(Bu) if Bu.size else None,
                                    C=MappingProxyType({nm: frozen(Cm[i]) for i, nm in enumerate(spec.channel_names)}))
    if model.discrete and model.substeps > 1 and model.comminution == "per_substep":
        raise ScenarioError(f"substeps = {model.substeps} with comminution = 'per_substep' needs a continuous A "
                            f"(a discrete one-period map has no sub-step); use substeps = 1 or comminution = "
                            f"'per_period'", key="model.comminution")
    Q, source = process_noise(model, plant, scenario.grid)
    if model.Q is None and not plant.noise:
        warn_scenario(f"{plant.label} has no process-noise inputs in plant.noise, so the filter's Q is zero and "
                      f"it will trust its model completely (overconfident if the model is not exact); give "
                      f"model.Q, or name the noise inputs in [plant.noise]", file=scenario.path or "<scenario>",
                      key="model.Q")
    return dataclasses.replace(model, Q=frozen(Q), Q_source=source)


def import_plugins(scenario: Scenario) -> None:
    """Import the scenario's ``plugins`` (the scenario's folder searched first), which register their
    estimator kinds, link models or metrics; every process that resolves the scenario (each campaign
    worker too) imports them."""
    base_dir = Path(scenario.path).resolve().parent if scenario.path is not None else Path.cwd()
    for i, name in enumerate(scenario.plugins):
        key = f"plugins[{i}]"
        try:
            import_scenario_module(name, base_dir, key)
        except ScenarioError:
            raise
        except Exception as exc:   # the plugin's own code failed (e.g. a kind registered twice)
            raise ScenarioError(f"importing plugin module '{name}' failed: {type(exc).__name__}: {exc}",
                                key=key) from None


def _check_values(registry: Registry, kind: str, given: Mapping[str, Any], key: str, what: str) -> None:
    """Check the table ``given`` (at ``key``) against the parameters ``kind`` declares in ``registry``."""
    params = registry.get(kind).params
    names = [p.name for p in params]
    for k in given:
        if k not in names:
            owners = [o for o in registry.owners_of(k) if o != kind]
            where = f" ('{k}' belongs to {registry.role} {', '.join(repr(o) for o in owners)})" if owners else ""
            raise ScenarioError(unknown(k, names, what) + where, key=f"{key}.{k}")
    try:
        check_params(params, given, what)
    except ParamError as exc:
        raise ScenarioError(exc.detail, key=f"{key}.{exc.key}" if exc.key else key) from None


def check_estimators(scenario: Scenario) -> None:
    """Every estimator's kind is registered, its options are valid for that kind (type, range, choices,
    required ones given) and the scenario has what the kind needs (a sensor at every node)."""
    with_sensor = {s.node for s in scenario.sensors}
    bare = [v for v in scenario.nodes if v not in with_sensor]
    for i, e in enumerate(scenario.estimators):
        key = f"estimators[{i}]"
        if e.kind not in ESTIMATORS:
            raise ScenarioError(unknown(e.kind, ESTIMATORS.kinds(), "estimator kind"), key=f"{key}.kind")
        try:   # a fusion-weight rule that does not apply to this kind, or bad rule parameters
            ESTIMATORS.get(e.kind).check_fusion(e.options)
        except ParamError as exc:
            raise ScenarioError(f"estimator '{e.name}' ({e.kind}): {exc.detail}", key=f"{key}.options.{exc.key}") from None
        _check_values(ESTIMATORS, e.kind, e.options, f"{key}.options", f"{e.kind} option")
        if ESTIMATORS.get(e.kind).needs_own_sensor and bare:
            raise ScenarioError(f"estimator '{e.name}' ({e.kind}) needs a sensor at every node; nodes without one: "
                                f"{bare}", key=f"{key}.kind")


def check_links(scenario: Scenario) -> None:
    """The link model (``network.links.model``) is registered and its keys are valid for it."""
    net = scenario.network
    if net.links not in LINK_MODELS:
        raise ScenarioError(unknown(net.links, LINK_MODELS.kinds(), "link model"), key="network.links.model")
    _check_values(LINK_MODELS, net.links, net.link_values, "network.links", f"{net.links} link-model key")
    try:   # what only the model can check (e.g. a delay table's entries and that its edges are the network's)
        link_model(net.links, net.link_values).check_graph(net.graph)
    except ParamError as exc:
        raise ScenarioError(exc.detail, key=f"network.links.{exc.key}" if exc.key else "network.links") from None


def check_topology(scenario: Scenario) -> None:
    """On a time-varying graph (``network.topology`` other than static, or ``network.membership``) every
    estimator that fuses recomputes its weights per tick on the edges that are up, so its rule must be one
    that can be recomputed (``blocks.weights.SWITCHING_RULES``): a given matrix or table cannot."""
    from dcukf.blocks.weights import SWITCHING_RULES
    net = scenario.network
    if not net.switching:
        return
    what = (f"network.topology.model = '{net.topology.model}'" if net.topology.model != "static"
            else "network.membership")
    if getattr(link_model(net.links, net.link_values), "max_delay", 0) > 0:
        raise ScenarioError(f"link model '{net.links}' delays messages, which this version cannot combine with a "
                            f"time-varying graph ({what}): use one of them, or delays of 0 ticks",
                            key="network.links.model")
    valid = " or ".join(repr(r) for r in SWITCHING_RULES)
    if net.weight_rule not in SWITCHING_RULES:
        raise ScenarioError(f"weights = '{net.weight_rule}' cannot be used with a time-varying graph ({what}): "
                            f"the weights are recomputed per tick on the edges that are up, which a given matrix "
                            f"cannot be; use weights = {valid}", key="network.weights")
    for i, e in enumerate(scenario.estimators):
        if not ESTIMATORS.get(e.kind).fuses:
            continue
        rule = switching_rule(scenario, e.options)
        if rule not in SWITCHING_RULES:
            shown = e.options.get("weights")
            shown = "a matrix" if not isinstance(shown, str) and not isinstance(shown, Mapping) else (
                "a table" if isinstance(shown, Mapping) else repr(shown))
            raise ScenarioError(f"estimator '{e.name}': weights = {shown} cannot be used with a time-varying graph "
                                f"({what}): the weights are recomputed per tick on the edges that are up; use "
                                f"weights = {valid}", key=f"estimators[{i}].options.weights")
