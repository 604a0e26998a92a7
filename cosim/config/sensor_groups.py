"""``[[sensor_groups]]``: one entry assigns a pattern of sensors to many nodes (data only).

An entry picks its nodes (``nodes``: "all", a list of ids, or a range ``{ first, last, step }``) and gives each
picked node one sensor. The node at position ``index`` (1-based, in the group's node order) with id ``node``
measures

- ``outputs``: a list of output names in which ``{...}`` holds an integer expression of ``node`` and
  ``index`` (``+ - * // %``, parentheses, integers), e.g. ``"h_omega{node}"`` or ``"h_omega{3*index-2}"``; or
- ``cycle``: a list of such lists, node ``index`` taking entry ``(index - 1) mod len(cycle)``;

with ``std`` (one number, or one per output), ``period`` and ``offset`` (one value, or a list cycled over
the nodes in the same way). The sensors are named ``<name>_<node>``. Every expanded name is checked like a
``[[sensors]]`` entry's, and an error names the group's key, the node and the template.
"""

from __future__ import annotations

import ast
import string
from collections.abc import Mapping, Sequence
from fractions import Fraction

import numpy as np

from dcukf.cosim.config.catalogue import Catalogue
from dcukf.cosim.config.schema import Sensor, frozen
from dcukf.cosim.config.values import Table, as_float, as_int, as_list, as_str, type_name
from dcukf.cosim.core.grid import Grid, positive_fraction, ticks_of
from dcukf.cosim.errors import ScenarioError

GROUP_KEYS = ("name", "nodes", "outputs", "cycle", "std", "period", "offset")
_NAMES = ("node", "index")
_OPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.FloorDiv: lambda a, b: a // b,
    ast.Mod: lambda a, b: a % b,
}


def _evaluate(expr: str, env: Mapping[str, int], where: str, key: str) -> int:
    """An integer expression of ``node`` and ``index`` (no other names, calls or attributes)."""
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        raise ScenarioError(
            f"{where}: '{{{expr}}}' is not an integer expression of node and index (e.g. {{node}}, {{3*index-2}})",
            key=key,
        ) from None

    def ev(n: ast.AST) -> int:
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant) and isinstance(n.value, int) and not isinstance(n.value, bool):
            return n.value
        if isinstance(n, ast.Name):
            if n.id not in env:
                raise ScenarioError(f"{where}: '{{{expr}}}' uses '{n.id}'; valid names: {', '.join(_NAMES)}", key=key)
            return env[n.id]
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = ev(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.BinOp) and type(n.op) in _OPS:
            a, b = ev(n.left), ev(n.right)
            if isinstance(n.op, (ast.FloorDiv, ast.Mod)) and b == 0:
                raise ScenarioError(f"{where}: '{{{expr}}}' divides by zero", key=key)
            return _OPS[type(n.op)](a, b)
        raise ScenarioError(
            f"{where}: '{{{expr}}}' may only use integers, node, index, + - * // % and parentheses", key=key
        )

    return ev(tree)


def expand(template: str, node: int, index: int, key: str) -> str:
    """``template`` with every ``{expression}`` replaced by its value at ``node`` / ``index``."""
    where = f"'{template}' at node {node}"
    out = []
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise ScenarioError(f"'{template}': {exc} (write {{{{ and }}}} for literal braces)", key=key) from None
    for literal, field, spec, conversion in parts:
        out.append(literal)
        if field is None:
            continue
        if spec or conversion:
            raise ScenarioError(f"{where}: format specs (':' or '!') are not supported in '{{...}}'", key=key)
        if not field.strip():
            raise ScenarioError(f"{where}: empty '{{}}'; write an expression such as {{node}}", key=key)
        out.append(str(_evaluate(field, {"node": node, "index": index}, where, key)))
    return "".join(out)


def _cycled(v: object, key: str) -> list:
    """A value or a non-empty list of values cycled over the group's nodes."""
    if isinstance(v, list):
        if not v:
            raise ScenarioError("expected a value or a non-empty array cycled over the group's nodes", key=key)
        return v
    return [v]


def group_periods(tables: Sequence[Table], default: Fraction | None) -> dict[str, Fraction]:
    """Key path -> sampling period [s] of every period a group names (for the base period)."""
    out: dict[str, Fraction] = {}
    for g in tables:
        k = g.path("period")
        if not g.has("period"):
            if default is None:
                raise ScenarioError("missing required key 'period' (no base_period given to default to)", key=g.key)
            out[k] = default
            continue
        raw = g.get("period")
        if isinstance(raw, list):
            for j, v in enumerate(_cycled(raw, k)):
                out[f"{k}[{j}]"] = positive_fraction(v, f"{k}[{j}]")
        else:
            out[k] = positive_fraction(raw, k)
    return out


def _group_nodes(g: Table, graph_nodes: Sequence[int]) -> list[int]:
    key = g.path("nodes")
    raw = g.get("nodes", "all")
    valid = (
        f"valid nodes: {list(graph_nodes)}"
        if len(graph_nodes) <= 20
        else f"valid nodes: {graph_nodes[0]} .. {graph_nodes[-1]} ({len(graph_nodes)} nodes)"
    )
    if raw == "all":
        return list(graph_nodes)
    if isinstance(raw, dict):
        rt = Table(raw, key, ("first", "last", "step"))
        first = as_int(rt.get("first", graph_nodes[0]), rt.path("first"))
        last = as_int(rt.get("last", graph_nodes[-1]), rt.path("last"))
        step = as_int(rt.get("step", 1), rt.path("step"), lo=1)
        if last < first:
            raise ScenarioError(f"last ({last}) is before first ({first})", key=key)
        picked = list(range(first, last + 1, step))
    elif isinstance(raw, list):
        picked = [as_int(v, f"{key}[{i}]") for i, v in enumerate(raw)]
        dup = sorted({v for v in picked if picked.count(v) > 1})
        if dup:
            raise ScenarioError(f"node ids listed more than once: {dup}", key=key)
    else:
        raise ScenarioError(
            f'expected "all", an array of node ids or a table {{ first, last, step }}, got {type_name(raw)} {raw!r}',
            key=key,
        )
    if not picked:
        raise ScenarioError("the group picks no node", key=key)
    known = set(graph_nodes)
    for v in picked:
        if v not in known:
            raise ScenarioError(f"node {v} is not in the graph; {valid}", key=key)
    return picked


def _templates(g: Table) -> tuple[str, list[list[str]]]:
    """('outputs' | 'cycle', the list of template lists to cycle over)."""
    if g.has("outputs") == g.has("cycle"):
        raise ScenarioError(
            "give exactly one of outputs = [names] (every node) or cycle = [[names], ...] (cycled over the nodes)",
            key=g.key,
        )
    if g.has("outputs"):
        names = as_list(g.get("outputs"), g.path("outputs"))
        if not names:
            raise ScenarioError("expected a non-empty array of output names", key=g.path("outputs"))
        return "outputs", [[as_str(v, f"{g.path('outputs')}[{j}]") for j, v in enumerate(names)]]
    entries = as_list(g.get("cycle"), g.path("cycle"))
    if not entries:
        raise ScenarioError("expected a non-empty array of output-name arrays", key=g.path("cycle"))
    out = []
    for i, e in enumerate(entries):
        k = f"{g.path('cycle')}[{i}]"
        names = as_list(e, k)
        if not names:
            raise ScenarioError("expected a non-empty array of output names", key=k)
        out.append([as_str(v, f"{k}[{j}]") for j, v in enumerate(names)])
    return "cycle", out


def expand_groups(
    tables: Sequence[Table],
    periods: Mapping[str, Fraction],
    grid: Grid,
    cat: Catalogue,
    graph_nodes: Sequence[int],
    taken: dict[str, str],
) -> tuple[Sensor, ...]:
    """The sensors of every group, in group order then node order. ``periods``: from :func:`group_periods`;
    ``taken``: sensor name -> key path of the names already used (extended here)."""
    out: list[Sensor] = []
    for gi, g in enumerate(tables):
        name = as_str(g.get("name", f"g{gi + 1}"), g.path("name"))
        if not name or any(c in name for c in "/ ,"):
            raise ScenarioError(
                f"group name {name!r} must be non-empty without '/', ',' or spaces (it prefixes "
                f"the sensor names <name>_<node>)",
                key=g.path("name"),
            )
        picked = _group_nodes(g, graph_nodes)
        which, lists = _templates(g)
        std_raw = g.get("std")
        pk = g.path("period")
        if g.has("period") and isinstance(g.get("period"), list):
            cycle_periods = [periods[f"{pk}[{j}]"] for j in range(len(g.get("period")))]
        else:
            cycle_periods = [periods[pk]]
        ok = g.path("offset")
        raw_offset = g.get("offset", 0)
        offsets = [
            as_int(v, f"{ok}[{j}]" if isinstance(raw_offset, list) else ok, lo=0)
            for j, v in enumerate(_cycled(raw_offset, ok))
        ]
        for index, node in enumerate(picked, start=1):
            c = (index - 1) % len(lists)
            base_key = g.path(which) if which == "outputs" else f"{g.path('cycle')}[{c}]"
            outs = []
            for j, tmpl in enumerate(lists[c]):
                k = f"{base_key}[{j}]"
                nm = expand(tmpl, node, index, k)
                try:
                    cat.check(nm, "output", k)
                except ScenarioError as exc:
                    shown = f"'{tmpl}' at node {node} gives '{nm}'" if nm != tmpl else f"at node {node}"
                    raise ScenarioError(f"{shown}: {exc.detail}", key=k) from None
                if nm in outs:
                    raise ScenarioError(f"node {node} would measure '{nm}' twice ({lists[c]})", key=base_key)
                outs.append(nm)
            if isinstance(std_raw, list):
                if len(std_raw) != len(outs):
                    raise ScenarioError(
                        f"{len(std_raw)} stds for the {len(outs)} outputs of node {node} "
                        f"({outs}); give one number or one per output",
                        key=g.path("std"),
                    )
                std = np.array([as_float(x, f"{g.path('std')}[{j}]", positive=True) for j, x in enumerate(std_raw)])
            else:
                std = np.full(len(outs), as_float(std_raw, g.path("std"), positive=True))
            p_index = (index - 1) % len(cycle_periods)
            period = cycle_periods[p_index]
            p_key = f"{pk}[{p_index}]" if isinstance(g.get("period", None), list) else pk
            every = ticks_of(period, grid.delta, p_key)
            o_index = (index - 1) % len(offsets)
            offset = offsets[o_index]
            if offset > grid.steps:
                raise ScenarioError(
                    f"node {node}'s sensor would never sample: its first sample is tick {offset} "
                    f"but the run ends at tick {grid.steps}; valid offsets: 0 .. {grid.steps}",
                    key=g.path("offset"),
                )
            sname = f"{name}_{node}"
            if sname in taken:
                raise ScenarioError(
                    f"sensor name '{sname}' (group '{name}', node {node}) already used by {taken[sname]}",
                    key=g.path("name"),
                )
            taken[sname] = f"{g.key} (node {node})"
            out.append(
                Sensor(
                    name=sname,
                    node=node,
                    outputs=tuple(outs),
                    std=frozen(std),
                    period=period,
                    every=every,
                    offset=offset,
                    key=f"{g.key} (node {node})",
                )
            )
    return tuple(out)
