"""Foxglove layouts of dcukf run logs (behind ``dcukf layout``): one tab per estimator with plot panels, in the
layout file format the Foxglove app imports (*Layouts → Import from file*): ``configById`` (panel id →
config), ``layout`` (the mosaic tree of panel ids), ``globalVariables``, ``userNodes``, ``playbackConfig``.

Each estimator's tab has, for every state, the truth with every node's estimate and its ±3σ band (the
message's ``lower`` / ``upper`` fields, dashed), then the NIS of every node, its NEES, and the scalars the
network carried per tick (in total and per node). A plant made of several FMUs (an SSP system) adds a tab
``plant`` with the value of every connection (``/plant/connections.value[k]``, titled with its unit). Series use message paths into log format 2, e.g.
``/estimators/hinf/estimate.nodes[2].x.omega1``; ``message_paths`` lists them and ``logs.paths.evaluate``
evaluates one on a decoded message. The same layout serves a file and the live view (``dcukf run --live``).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .errors import LogError
from .protospec import field_names
from .reader import read
from .schemas import ESTIMATE, PLANT, TRUTH, topic_parts
from .units import log_units, with_unit

_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
_TRUTH_COLOR = "#000000"


@dataclass(frozen=True)
class LayoutSource:
    """What a layout shows: ``states`` (names as the scenario gives them), per estimator its node ids in
    message order, which estimators have diagnostics (NIS) and network topics, and the states' units."""

    name: str
    states: tuple[str, ...]
    estimators: Mapping[str, tuple[int, ...]]
    diagnostics: frozenset[str]
    network: frozenset[str]
    units: Mapping[str, str] = field(default_factory=dict)  # state name -> unit (axis labels)
    connections: tuple[tuple[str, str], ...] = ()  # an SSP plant's connections: (label, unit) in log order


def source_from_log(path: str | os.PathLike[str]) -> LayoutSource:
    """The layout source of a run log: its state names (metadata ``states``) and units (``units``), and the
    estimators, nodes and topics it holds."""
    index = read(path, topics=(), recover=True)
    topics = {t: c for t, c in index.channels.items() if c.message_count}
    ests = [topic_parts(t)["estimator"] for t, c in topics.items() if c.schema == ESTIMATE.name]
    if not ests:
        raise LogError(f"{index.path}: no /estimators/<name>/estimate topic: nothing to lay out")
    data = read(path, topics=[f"/estimators/{e}/estimate" for e in ests], recover=True)
    nodes = {e: tuple(int(k) for k in data.topics[f"/estimators/{e}/estimate"]["nodes"][0]) for e in ests}
    connections: tuple[tuple[str, str], ...] = ()
    if PLANT.example in topics:
        plant = read(path, topics=[PLANT.example], recover=True).topics[PLANT.example]
        connections = tuple(zip(map(str, plant["connections"][0]), map(str, plant["units"][0])))
    states = tuple(s.strip() for s in index.metadata.get("states", "").split(",") if s.strip())
    n = data.topics[f"/estimators/{ests[0]}/estimate"]["x"].shape[-1]
    if len(states) != n:
        states = tuple(f"x{i}" for i in range(n))
    return LayoutSource(
        name=index.metadata.get("scenario", index.path.stem),
        states=states,
        estimators=nodes,
        diagnostics=frozenset(e for e in ests if f"/estimators/{e}/diagnostics" in topics),
        network=frozenset(e for e in ests if f"/estimators/{e}/network" in topics),
        units=log_units(index.metadata),
        connections=connections,
    )


def _panel_id(kind: str, *parts: object) -> str:
    return f"{kind}!" + "_".join(re.sub(r"[^A-Za-z0-9]", "_", str(p)) for p in parts)


def _series(path: str, label: str, color: str, dashed: bool = False) -> dict[str, Any]:
    s: dict[str, Any] = {
        "value": path,
        "enabled": True,
        "timestampMethod": "receiveTime",
        "label": label,
        "color": color,
        "showLine": True,
        "lineSize": 1.0,
    }
    if dashed:
        s["lineStyle"] = "dashed"
        s["lineSize"] = 0.6
    return s


def _plot(title: str, series: list[dict[str, Any]], ylabel: str = "") -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "foxglovePanelTitle": title,
        "paths": series,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }
    if ylabel:
        cfg["yAxisLabel"] = ylabel
    return cfg


def _grid(ids: Sequence[str], columns: int = 2) -> Any:
    """A mosaic tree placing ``ids`` in rows of ``columns`` panels."""
    rows = [_split(list(ids[i : i + columns]), "row") for i in range(0, len(ids), columns)]
    return _split(rows, "column")


def _split(items: list[Any], direction: str) -> Any:
    if len(items) == 1:
        return items[0]
    half = len(items) // 2
    return {
        "first": _split(items[:half], direction),
        "second": _split(items[half:], direction),
        "direction": direction,
        "splitPercentage": round(100.0 * half / len(items), 3),
    }


def foxglove_layout(src: LayoutSource) -> dict[str, Any]:
    """The layout of ``src`` (see the module docstring), as a dict ready for ``json.dumps``."""
    fields = field_names(src.states)
    config: dict[str, Any] = {}
    tabs = []
    for est, nodes in src.estimators.items():
        topic = f"/estimators/{est}/estimate"
        ids = []
        for state, f in zip(src.states, fields):
            series = [_series(f"{TRUTH.example}.x.{f}", "truth", _TRUTH_COLOR)]
            for k, node in enumerate(nodes):
                color = _COLORS[k % len(_COLORS)]
                series.append(_series(f"{topic}.nodes[{k}].x.{f}", f"node {node}", color))
                series.append(_series(f"{topic}.nodes[{k}].lower.{f}", f"node {node} -3σ", color, dashed=True))
                series.append(_series(f"{topic}.nodes[{k}].upper.{f}", f"node {node} +3σ", color, dashed=True))
            pid = _panel_id("Plot", est, "state", f)
            config[pid] = _plot(
                f"{est}: {state} (truth, estimates ±3σ)", series, with_unit(state, src.units.get(state))
            )
            ids.append(pid)
        if est in src.diagnostics:
            pid = _panel_id("Plot", est, "nis")
            config[pid] = _plot(
                f"{est}: NIS per node",
                [
                    _series(f"/estimators/{est}/diagnostics.nodes[{k}].nis", f"node {node}", _COLORS[k % len(_COLORS)])
                    for k, node in enumerate(nodes)
                ],
                "NIS",
            )
            ids.append(pid)
        pid = _panel_id("Plot", est, "nees")
        config[pid] = _plot(
            f"{est}: NEES per node",
            [
                _series(f"{topic}.nodes[{k}].nees", f"node {node}", _COLORS[k % len(_COLORS)])
                for k, node in enumerate(nodes)
            ],
            "NEES",
        )
        ids.append(pid)
        if est in src.network:
            net = f"/estimators/{est}/network"
            pid = _panel_id("Plot", est, "scalars")
            config[pid] = _plot(
                f"{est}: scalars sent per tick",
                [_series(f"{net}.total_scalars", "network", _TRUTH_COLOR)]
                + [
                    _series(f"{net}.nodes[{k}].scalars", f"node {node}", _COLORS[k % len(_COLORS)])
                    for k, node in enumerate(nodes)
                ],
                "scalars",
            )
            ids.append(pid)
        tabs.append({"title": est, "layout": _grid(ids)})
    if src.connections:
        ids = []
        for k, (label, unit) in enumerate(src.connections):
            pid = _panel_id("Plot", "plant", "connection", k)
            config[pid] = _plot(
                f"plant: {label}" + (f" [{unit}]" if unit else ""),
                [_series(f"{PLANT.example}.value[{k}]", label, _TRUTH_COLOR)],
                unit,
            )
            ids.append(pid)
        tabs.append({"title": "plant", "layout": _grid(ids, 3)})
    root = _panel_id("Tab", "estimators")
    config[root] = {"activeTabIdx": 0, "tabs": tabs}
    return {
        "configById": config,
        "layout": root,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
    }


def message_paths(layout: Mapping[str, Any]) -> list[str]:
    """Every series path of the plot panels of ``layout`` (a layout as ``foxglove_layout`` writes it)."""
    out = []
    for cfg in layout.get("configById", {}).values():
        for s in cfg.get("paths", ()) if isinstance(cfg, Mapping) else ():
            out.append(s["value"])
    return out


def panel_ids(node: Any, config: Mapping[str, Any]) -> list[str]:
    """The panel ids a mosaic tree (or a tab panel's tabs) refers to, depth first."""
    if isinstance(node, str):
        found = [node]
        for tab in config.get(node, {}).get("tabs", []) if isinstance(config.get(node), Mapping) else []:
            found += panel_ids(tab["layout"], config)
        return found
    return panel_ids(node["first"], config) + panel_ids(node["second"], config)
