"""Resolving a parsed scenario: the values it derives from code, filled and checked before anything runs.

``parse_text`` / ``read_scenario`` (``dcukf.cosim.config``) validate the file as data. ``resolve`` then
checks the process model (kind and its own keys) against the process-model registry (``blocks.models``:
a built-in linear model's A, B, C come from the plant's twin, python entry points are imported), derives Q
(``process_noise``), computes the combination weights (``blocks.weights``), and checks every estimator
(kind, options, capabilities such as a sensor at every node) against the estimator registry
(``blocks.estimators``) and the link model against the link-model registry (``cosim.core.links``): the declarations decide what is valid,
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
from dcukf.blocks.models.registry import PROCESS_MODELS, ContextError, ModelContext, check_model_values
from dcukf.cosim.config.files import read_scenario
from dcukf.cosim.config.parse import parse_text
from dcukf.cosim.config.schema import ModelSpec, Scenario, frozen
from dcukf.cosim.core.links import LINK_MODELS, link_model
from dcukf.cosim.errors import ScenarioError, warn_scenario
from dcukf.cosim.run.degenerate import check_degenerate
from dcukf.cosim.run.entry_points import import_scenario_module, load_installed_plugins, resolve_entry_point
from dcukf.cosim.run.process_noise import process_noise
from dcukf.cosim.run.wiring import combination_weights, switching_rule
from dcukf.declare import ParamError, Registry, check_params
from dcukf.errors import unknown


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
        model = check_model(scenario)
        check_estimators(scenario)
        check_links(scenario)
        check_topology(scenario)
        check_degenerate(scenario)
        net = scenario.network
        key = "network.matrix" if net.weight_rule == "matrix" else "network.weights"
        W = combination_weights(net.graph, net.weight_rule, net.matrix, key=key)
    except ScenarioError as exc:
        raise exc.at(file=scenario.path or "<scenario>") from None
    return dataclasses.replace(scenario, model=model, network=dataclasses.replace(net, weights=frozen(W)))


def model_f(model: ModelSpec) -> Callable:
    """The model's python vector field f(x (..., n), u (..., n_u) | None, w | None, params) -> (..., n) (the
    entry point its key ``f`` names)."""
    if model.get("f") is None:
        raise ScenarioError(f"model kind '{model.kind}' has no python entry point f", key="model.f")
    return resolve_entry_point(model.get("f"), model.base_dir, "model.f")


def model_h(model: ModelSpec) -> Callable | None:
    """The model's python h(x (..., n), params) -> {output name: (...,)} (its key ``h``), or None."""
    h = model.get("h")
    return None if h is None else resolve_entry_point(h, model.base_dir, "model.h")


def model_context(scenario: Scenario) -> ModelContext:
    """What a process-model kind checks its keys against: the plant, the sensors, the shared model keys."""
    plant, model = scenario.plant, scenario.model
    measured = tuple(
        (f"{s.key}.outputs[{j}]" if s.key.startswith("sensors[") else s.key, o)
        for s in scenario.sensors
        for j, o in enumerate(s.outputs)
    )
    return ModelContext(
        n=plant.n,
        state_names=plant.state,
        input_names=tuple(plant.inputs),
        noise_names=plant.noise_names,
        outputs=plant.outputs,
        sensor_outputs=measured,
        plant=plant.spec,
        label=plant.label,
        model_exchange=plant.model_exchange,
        event_indicators=plant.event_indicators,
        continuous_states=plant.continuous_states,
        parameters=model.parameters,
        substeps=model.substeps,
        comminution=model.comminution,
        entry_point=lambda ref, k: resolve_entry_point(ref, model.base_dir, f"model.{k}"),
    )


def check_model(scenario: Scenario) -> ModelSpec:
    """The model's kind is registered and its own keys are valid for it and for the plant (the kind's
    declaration and checks, ``blocks.models.registry``); then Q, given or derived. Returns the resolved model."""
    model = scenario.model
    if model.kind not in PROCESS_MODELS:
        raise ScenarioError(unknown(model.kind, PROCESS_MODELS.kinds(), "process model kind"), key="model.kind")
    ctx = model_context(scenario)
    try:
        values = check_model_values(model.kind, model.values, ctx)
    except ContextError as exc:
        raise ScenarioError(exc.detail, key=exc.key) from None
    except ParamError as exc:
        raise ScenarioError(exc.detail, key=f"model.{exc.key}" if exc.key else "model") from None
    model = dataclasses.replace(model, values=_frozen(values))
    Q, source = process_noise(model, scenario.plant, scenario.grid, ctx)
    if model.Q is None and not scenario.plant.noise:
        warn_scenario(
            f"{scenario.plant.label} has no process-noise inputs in plant.noise, so the filter's Q is zero "
            f"and it will trust its model completely (overconfident if the model is not exact); give "
            f"model.Q, or name the noise inputs in [plant.noise]",
            file=scenario.path or "<scenario>",
            key="model.Q",
        )
    return dataclasses.replace(model, Q=frozen(Q), Q_source=source)


def _frozen(values: Mapping[str, Any]) -> Mapping[str, Any]:
    """A read-only copy of validated values: arrays frozen, tables (e.g. a linear model's C rows) too."""

    def freeze(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return frozen(v)
        if isinstance(v, Mapping):
            return MappingProxyType({k: freeze(x) for k, x in v.items()})
        return v

    return MappingProxyType({k: freeze(v) for k, v in values.items()})


def import_plugins(scenario: Scenario) -> None:
    """Load the installed plugins (entry-point group ``dcukf.plugins``), then import the scenario's
    ``plugins`` (the scenario's folder searched first), which register their estimator kinds, process
    models, link models or metrics; every process that resolves the scenario (each campaign worker too)
    imports them."""
    load_installed_plugins()
    base_dir = Path(scenario.path).resolve().parent if scenario.path is not None else Path.cwd()
    for i, name in enumerate(scenario.plugins):
        key = f"plugins[{i}]"
        try:
            import_scenario_module(name, base_dir, key)
        except ScenarioError:
            raise
        except Exception as exc:  # the plugin's own code failed (e.g. a kind registered twice)
            raise ScenarioError(
                f"importing plugin module '{name}' failed: {type(exc).__name__}: {exc}", key=key
            ) from None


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
        try:  # a fusion-weight rule that does not apply to this kind, or bad rule parameters
            ESTIMATORS.get(e.kind).check_fusion(e.options)
        except ParamError as exc:
            raise ScenarioError(
                f"estimator '{e.name}' ({e.kind}): {exc.detail}", key=f"{key}.options.{exc.key}"
            ) from None
        _check_values(ESTIMATORS, e.kind, e.options, f"{key}.options", f"{e.kind} option")
        if ESTIMATORS.get(e.kind).needs_own_sensor and bare:
            raise ScenarioError(
                f"estimator '{e.name}' ({e.kind}) needs a sensor at every node; nodes without one: {bare}",
                key=f"{key}.kind",
            )


def check_links(scenario: Scenario) -> None:
    """The link model (``network.links.model``) is registered and its keys are valid for it."""
    net = scenario.network
    if net.links not in LINK_MODELS:
        raise ScenarioError(unknown(net.links, LINK_MODELS.kinds(), "link model"), key="network.links.model")
    _check_values(LINK_MODELS, net.links, net.link_values, "network.links", f"{net.links} link-model key")
    try:  # what only the model can check (e.g. a delay table's entries and that its edges are the network's)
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
    what = (
        f"network.topology.model = '{net.topology.model}'" if net.topology.model != "static" else "network.membership"
    )
    if getattr(link_model(net.links, net.link_values), "max_delay", 0) > 0:
        raise ScenarioError(
            f"link model '{net.links}' delays messages, which this version cannot combine with a "
            f"time-varying graph ({what}): use one of them, or delays of 0 ticks",
            key="network.links.model",
        )
    valid = " or ".join(repr(r) for r in SWITCHING_RULES)
    if net.weight_rule not in SWITCHING_RULES:
        raise ScenarioError(
            f"weights = '{net.weight_rule}' cannot be used with a time-varying graph ({what}): "
            f"the weights are recomputed per tick on the edges that are up, which a given matrix "
            f"cannot be; use weights = {valid}",
            key="network.weights",
        )
    for i, e in enumerate(scenario.estimators):
        if not ESTIMATORS.get(e.kind).fuses:
            continue
        rule = switching_rule(scenario, e.options)
        if rule not in SWITCHING_RULES:
            shown = e.options.get("weights")
            shown = (
                "a matrix"
                if not isinstance(shown, str) and not isinstance(shown, Mapping)
                else ("a table" if isinstance(shown, Mapping) else repr(shown))
            )
            raise ScenarioError(
                f"estimator '{e.name}': weights = {shown} cannot be used with a time-varying graph "
                f"({what}): the weights are recomputed per tick on the edges that are up; use "
                f"weights = {valid}",
                key=f"estimators[{i}].options.weights",
            )
