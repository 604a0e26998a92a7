"""Setting a dotted key in a scenario's raw TOML (``tomlkit``: the scenario's comments and layout are kept, so a
variant file reads like the original with the study's values in it).

Paths: ``a.b.c`` walks tables (inline or not) and creates the missing ones (as inline tables below the top
level); ``NAME[*]`` or ``NAME.*`` walks every table of an array of tables, ``NAME[i]`` the i-th;
``estimators.<name>`` the estimator table of that name. Inside an estimator table, a key other than its own
(``name``, ``kind``, ``options``) is an estimator option: ``estimators.*.fusion_weights`` sets
``options.fusion_weights`` of every estimator. A path through a value that is not a table (or an array of
tables where one is needed) is refused with ``ScenarioError`` naming the key; whether the key is known to the
scenario schema is for the scenario parser to say (the study parses every variant before anything runs).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable
from typing import Any

import tomlkit
from tomlkit.items import AoT, InlineTable
from tomlkit.items import Table as TkTable
from tomlkit.toml_document import TOMLDocument

from dcukf.cosim.errors import ScenarioError

__all__ = ["parse_path", "set_key", "get_key", "apply", "ESTIMATOR_OWN_KEYS", "Step"]

#: the keys of an ``[[estimators]]`` table itself; any other key below one is an estimator option
ESTIMATOR_OWN_KEYS = ("name", "kind", "options")
_STEP = re.compile(r"^(?P<name>[A-Za-z0-9_\-]+)(?:\[(?P<index>\*|\d+)\])?$")

Step = tuple[str, Any]  # (name, None | "*" | int index)


def parse_path(path: str) -> list[Step]:
    """``"estimators[*].options.x"`` -> [("estimators", "*"), ("options", None), ("x", None)]; ``a.*.b`` is the
    same as ``a[*].b``. ScenarioError (key = the path) for an empty part or a character outside
    ``[A-Za-z0-9_-]``."""
    steps: list[Step] = []
    for part in path.split("."):
        if part == "*" and steps and steps[-1][1] is None:
            steps[-1] = (steps[-1][0], "*")
            continue
        m = _STEP.match(part)
        if not m:
            raise ScenarioError(
                f"'{part}' is not a key step (letters, digits, '_', '-', optionally [i] or [*]; "
                f"'*' after an array of tables)",
                key=path,
            )
        idx = m.group("index")
        steps.append((m.group("name"), None if idx is None else ("*" if idx == "*" else int(idx))))
    return steps


def _is_table(x: object) -> bool:
    return isinstance(x, (TkTable, InlineTable, TOMLDocument)) or (isinstance(x, dict) and not isinstance(x, AoT))


def _tables_of(container: Any, name: str, index: Any, path: str, done: str) -> list[Any]:
    """The tables ``container[name]`` selected by ``index`` (an array of tables)."""
    if name not in container:
        raise ScenarioError(f"'{done}' has no array of tables '{name}' to select from", key=path)
    arr = container[name]
    items = list(arr) if isinstance(arr, (AoT, list)) else None
    if items is None or not all(_is_table(t) for t in items):
        raise ScenarioError(f"'{done + name}' is not an array of tables, cannot select [{index}]", key=path)
    if index == "*":
        if not items:
            raise ScenarioError(f"'{done + name}' is empty: [*] selects nothing", key=path)
        return items
    if not 0 <= index < len(items):
        raise ScenarioError(f"index {index} out of range: '{done + name}' has {len(items)} tables", key=path)
    return [items[index]]


def _by_name(container: Any, name: str, path: str) -> list[Any] | None:
    """``estimators.<name>``: the estimator table named ``name`` (None when ``container`` is not the list)."""
    arr = container
    if not isinstance(arr, (AoT, list)):
        return None
    hits = [t for t in arr if _is_table(t) and t.get("name", t.get("kind")) == name]
    if not hits:
        names = [str(t.get("name", t.get("kind"))) for t in arr if _is_table(t)]
        raise ScenarioError(f"no estimator named '{name}'; estimators: {', '.join(names)}", key=path)
    return hits


def set_key(doc: TOMLDocument, path: str, value: Any) -> int:
    """Set ``path`` (dotted, see the module docstring) to ``value`` in ``doc`` in place; returns how many tables
    received it (several through ``[*]``). Missing tables on the way are created."""
    return _set(doc, parse_path(path), 0, value, path, "", top=True, estimator=False)


def _set(t: Any, steps: list[Step], i: int, value: Any, path: str, done: str, *, top: bool, estimator: bool) -> int:
    """Set steps[i:] below table ``t`` (``done``: the path walked so far, for messages; ``estimator``: ``t`` is
    an estimator table, whose foreign keys are options)."""
    name, index = steps[i]
    last = i == len(steps) - 1
    if estimator and name not in ESTIMATOR_OWN_KEYS:
        opts = _child_table(t, "options", path, done, inline=True)
        return _set(opts, steps, i, value, path, done + "options.", top=False, estimator=False)
    if index is not None:
        if last:
            raise ScenarioError("the last step must name a key, not select tables", key=path)
        sel = _tables_of(t, name, index, path, done)
        return sum(
            _set(s, steps, i + 1, value, path, f"{done}{name}[{index}].", top=False, estimator=name == "estimators")
            for s in sel
        )
    if last:
        if name in t and (_is_table(t[name]) or isinstance(t[name], AoT)):
            raise ScenarioError(f"'{done}{name}' is a table; set its keys one by one", key=path)
        t[name] = _item(value)
        return 1
    if name == "estimators" and isinstance(t.get(name), (AoT, list)):  # estimators.<name>.KEY
        est, est_index = steps[i + 1]
        if est_index is not None or i + 1 == len(steps) - 1:
            raise ScenarioError(
                "after 'estimators.<name>' name a key of that estimator, e.g. 'estimators.ekf.options.rule'", key=path
            )
        return sum(
            _set(s, steps, i + 2, value, path, f"{done}{name}.{est}.", top=False, estimator=True)
            for s in _by_name(t[name], est, path)
        )
    child = _child_table(t, name, path, done, inline=not top)
    return _set(child, steps, i + 1, value, path, f"{done}{name}.", top=False, estimator=False)


def _child_table(t: Any, name: str, path: str, done: str, inline: bool) -> Any:
    """``t[name]``, created empty when missing (inline below the top level); ScenarioError if not a table."""
    if name not in t:
        t[name] = tomlkit.inline_table() if inline else tomlkit.table()
    child = t[name]
    if not _is_table(child):
        raise ScenarioError(f"'{done}{name}' is {_what(child)}, not a table: cannot set a key below it", key=path)
    return child


def _what(x: object) -> str:
    if isinstance(x, bool):
        return f"the boolean {x!r}".lower()
    if isinstance(x, (int, float)):
        return f"the number {x!r}"
    if isinstance(x, str):
        return f"the string {str(x)!r}"
    if isinstance(x, (list, AoT)):
        return "an array"
    return f"a {type(x).__name__}"


def _item(value: Any) -> Any:
    """A plain Python value as a tomlkit item (inline tables for dicts)."""
    if isinstance(value, dict):
        t = tomlkit.inline_table()
        for k, v in value.items():
            t[k] = _item(v)
        return t
    return tomlkit.item(value)


def get_key(text: str, path: str) -> list[Any]:
    """The values at ``path`` in TOML ``text`` (read back with ``tomllib``; one per selected table, missing ones
    left out), to check what a variant file holds."""
    return list(_get(tomllib.loads(text), parse_path(path), 0, estimator=False))


def _get(t: Any, steps: list[Step], i: int, estimator: bool) -> Iterable[Any]:
    name, index = steps[i]
    if estimator and name not in ESTIMATOR_OWN_KEYS:
        t = t.get("options", {})
    if index is not None:
        arr = t.get(name, [])
        for s in arr if index == "*" else arr[index : index + 1]:
            yield from _get(s, steps, i + 1, name == "estimators")
        return
    if name not in t:
        return
    if i == len(steps) - 1:
        yield t[name]
    elif name == "estimators" and isinstance(t[name], list):
        for s in t[name]:
            if s.get("name", s.get("kind")) == steps[i + 1][0]:
                yield from _get(s, steps, i + 2, True)
    elif isinstance(t[name], dict):
        yield from _get(t[name], steps, i + 1, False)


def apply(text: str, keys: Iterable[tuple[str, Any]]) -> str:
    """TOML ``text`` with every (dotted key, value) of ``keys`` set in order."""
    doc = tomlkit.parse(text)
    for k, v in keys:
        set_key(doc, k, v)
    return tomlkit.dumps(doc)
