"""Reading the study's data files (``paper.toml``, ``claims.toml``: package data beside this module) and filling
their text templates.

A template is ``str.format`` text whose fields are dotted key paths into a namespace of nested mappings
(``{paper.b2.gramian_floor.node}``, ``{threshold:g}``); a list value prints joined by ", ", or with the spec
``and`` as "a, b and c". Every problem is a ``CosimError`` naming the file, the place in it and what is valid.
"""

from __future__ import annotations

import importlib.resources
import string
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dcukf.cosim.errors import CosimError
from dcukf.errors import unknown

__all__ = ["DataFile", "read_toml", "fill", "lookup"]


class DataFile:
    """One TOML data file: its parsed content (``data``) and the name messages give it (``name``)."""

    def __init__(self, data: dict[str, Any], name: str):
        self.data = data
        self.name = name


def read_toml(path: str | Path | None, default: str) -> DataFile:
    """Parse ``path``, or the package file ``default`` of this package when ``path`` is None."""
    if path is None:
        res = importlib.resources.files(__package__) / default
        name = f"dcukf/studies/reproduce/{default}"
        try:
            text = res.read_text(encoding="utf-8")
        except OSError as e:
            raise CosimError(f"reproduce: cannot read the package data file {name}: {e}") from None
    else:
        name = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as e:
            raise CosimError(f"reproduce: cannot read {name}: {e.strerror or e}") from None
    try:
        return DataFile(tomllib.loads(text), name)
    except tomllib.TOMLDecodeError as e:
        raise CosimError(f"{name}: not valid TOML: {e}") from None


def lookup(namespace: Mapping[str, Any], dotted: str, where: str) -> Any:
    """The value at the dotted key path ``dotted`` of ``namespace``; CosimError (``where`` first) naming the
    first missing key and the keys valid at that level."""
    node: Any = namespace
    done: list[str] = []
    for key in dotted.split("."):
        if not isinstance(node, Mapping) or key not in node:
            valid = list(node) if isinstance(node, Mapping) else []
            at = ".".join(done) or "the top level"
            raise CosimError(f"{where}: '{dotted}': {unknown(key, valid, f'key under {at}')}")
        node = node[key]
        done.append(key)
    return node


class _Formatter(string.Formatter):
    def __init__(self, where: str):
        super().__init__()
        self.where = where

    def get_field(self, field_name: str, args: Any, kwargs: Any) -> tuple[Any, str]:
        return lookup(kwargs, field_name, self.where), field_name

    def format_field(self, value: Any, format_spec: str) -> str:
        if isinstance(value, (list, tuple)):
            items = [str(v) for v in value]
            if format_spec == "and" and len(items) > 1:
                return ", ".join(items[:-1]) + " and " + items[-1]
            if format_spec not in ("", "and"):
                raise CosimError(f"{self.where}: a list prints with no format spec or ':and', got ':{format_spec}'")
            return ", ".join(items)
        try:
            return format(value, format_spec)
        except (ValueError, TypeError) as e:
            raise CosimError(f"{self.where}: format spec ':{format_spec}' does not fit {value!r}: {e}") from None


def fill(template: str, namespace: Mapping[str, Any], where: str) -> str:
    """``template`` with every field replaced from ``namespace`` (see the module docstring)."""
    if not isinstance(template, str):
        raise CosimError(f"{where}: expected a string, got {type(template).__name__} {template!r}")
    try:
        return _Formatter(where).vformat(template, (), namespace)
    except (ValueError, IndexError) as e:  # unbalanced braces, positional fields
        raise CosimError(f"{where}: not a valid template ({e}): {template!r}") from None
