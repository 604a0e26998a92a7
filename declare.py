"""Declared parameters and registries: the one small vocabulary every pluggable role of dcukf uses.

A role (estimator kinds in ``dcukf.blocks.estimators``, process-model kinds in ``dcukf.blocks.models``, link
models in ``dcukf.cosim.core.links``, campaign metrics in ``dcukf.cosim.campaign``) is a base class or
function type plus a :class:`Registry` (kind -> entry). An entry declares its parameters as :class:`Param`
(name, type, default, one-line doc, valid range or choices); the factories, the scenario validator, the
``dcukf estimators`` listing and the generated tables of ``docs/scenarios.md`` all read these declarations.

This module is a leaf of the root package (like ``dcukf.errors``): it imports only ``dcukf.errors``, and
every layer (blocks, cosim.core, cosim.run, ...) may import it. Errors are :class:`ParamError` with the offending key; each layer re-raises them in its own error family
(``BlockError``, ``ScenarioError``) with its full key path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from dcukf.errors import did_you_mean, unknown


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""The default of a parameter that must be given."""

#: the value types a parameter may declare (a parameter may accept several, e.g. ("string", "matrix"))
TYPES = ("number", "integer", "boolean", "string", "vector", "matrix", "table")


class ParamError(ValueError):
    """A parameter value (or name) that is not valid. ``key``: the parameter name (None: the table itself,
    e.g. a required parameter is missing); ``detail``: what was wrong and what is valid."""

    def __init__(self, detail: str, key: str | None = None):
        self.detail = detail
        self.key = key
        super().__init__(f"{key}: {detail}" if key else detail)


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _type_name(v: object) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "boolean"
    if isinstance(v, str):
        return "string"
    if isinstance(v, Mapping):
        return "table"
    if isinstance(v, (int, np.integer)):
        return "integer"
    if isinstance(v, (float, np.floating)):
        return "float"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "array"
    return type(v).__name__


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    ``type``: one of ``TYPES`` or a tuple of them (the value may be any). ``default``: the value when the
    parameter is not given (``REQUIRED``: it must be given; ``None``: derived by the owner, ``derived``
    says how). ``doc``: one line. Numbers and integers may declare bounds ``lo`` / ``hi`` (strict with
    ``lo_open`` / ``hi_open``; infinities only with ``allow_inf``; NaN never); strings may declare
    ``choices``. ``objects``: Python classes whose instances are accepted as well (not expressible in a
    scenario file, e.g. a ``SigmaRule``), described by ``objects_doc``.
    """

    name: str
    type: str | tuple[str, ...]
    default: Any = REQUIRED
    doc: str = ""
    choices: tuple[str, ...] = ()
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    allow_inf: bool = False
    derived: str = ""
    objects: tuple[type, ...] = ()
    objects_doc: str = ""

    def __post_init__(self) -> None:
        bad = [t for t in self.types if t not in TYPES]
        if bad:
            raise ValueError(f"Param '{self.name}': unknown type {bad[0]!r}; valid: {', '.join(TYPES)}")
        if self.choices and "string" not in self.types:
            raise ValueError(f"Param '{self.name}': choices need the type 'string'")

    @property
    def types(self) -> tuple[str, ...]:
        return (self.type,) if isinstance(self.type, str) else tuple(self.type)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    # ---------------------------------------------------------------------------------------- description
    def _range(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.lo_open else '['}{_fmt(self.lo)}, {_fmt(self.hi)}{')' if self.hi_open else ']'}"
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {_fmt(self.lo)}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {_fmt(self.hi)}")
        return " and ".join(parts)

    def valid(self) -> str:
        """What is valid, in words: "a number > 0 (inf allowed)", "'fixed' or 'ci'", ..."""
        words = []
        for t in self.types:
            if t in ("number", "integer"):
                w = "a number" if t == "number" else "an integer"
                rng = self._range()
                w += f" {rng}" if rng else ""
                if t == "number" and self.allow_inf:
                    w += " (inf allowed)"
                words.append(w)
            elif t == "string":
                words.append(", ".join(f"'{c}'" for c in self.choices) if self.choices else "a string")
            else:
                words.append(
                    {
                        "boolean": "true or false",
                        "vector": "an array of numbers",
                        "matrix": "a matrix (array of rows)",
                        "table": "a table",
                    }[t]
                )
        if self.objects:
            words.append(self.objects_doc or " or ".join(f"a {c.__name__}" for c in self.objects))
        return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]

    def type_text(self) -> str:
        return "/".join(self.types)

    def default_text(self) -> str:
        """The default as documented: ``required``, the value, or how it is derived."""
        if self.required:
            return "required"
        if self.default is None:
            return self.derived or "derived"
        if isinstance(self.default, bool):
            return "true" if self.default else "false"
        if isinstance(self.default, str):
            return f"'{self.default}'"
        return _fmt(self.default)

    # ----------------------------------------------------------------------------------------- validation
    def _problem(self, text: str) -> ParamError:
        return ParamError(f"{text}; valid: {self.valid()}", self.name)

    def validate(self, value: Any) -> Any:
        """The value, checked and normalized (numbers -> float, integers -> int, booleans -> bool, vectors
        and matrices -> float64 arrays). Raises ``ParamError`` (key = the name) saying what is valid."""
        if value is None and self.default is None:
            return None
        if self.objects and isinstance(value, self.objects):
            return value
        types = self.types
        if isinstance(value, (bool, np.bool_)):
            if "boolean" in types:
                return bool(value)
        elif isinstance(value, str):
            if "string" in types:
                if self.choices and value not in self.choices:
                    raise ParamError(
                        f"'{value}' is not valid{did_you_mean(value, self.choices) or ';'} valid: "
                        f"{', '.join(self.choices)}",
                        self.name,
                    )
                return value
        elif _is_number(value):
            if "integer" in types and isinstance(value, (int, np.integer)):
                return int(self._in_range(int(value)))
            if "number" in types:
                x = float(value)
                if math.isnan(x):
                    raise self._problem("got nan")
                if math.isinf(x) and not self.allow_inf:
                    raise self._problem(f"must be finite, got {value!r}")
                return self._in_range(x)
            if "integer" in types:
                raise self._problem(f"expected an integer, got {_type_name(value)} {value!r}")
        elif isinstance(value, Mapping):
            if "table" in types:
                return value
        elif isinstance(value, (list, tuple, np.ndarray)) and ("vector" in types or "matrix" in types):
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise self._problem(f"expected numbers, got {value!r}") from None
            want = [t for t in ("vector", "matrix") if t in types and arr.ndim == (1 if t == "vector" else 2)]
            if not want:
                raise self._problem(f"got an array of {arr.ndim} dimensions")
            if not np.all(np.isfinite(arr)):
                raise self._problem("got non-finite entries")
            return arr
        raise self._problem(f"expected {self.valid()}, got {_type_name(value)} {value!r}")

    def _in_range(self, x: float) -> float:
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            raise self._problem(f"must be {'>' if self.lo_open else '>='} {_fmt(self.lo)}, got {_fmt(x)}")
        if self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi):
            raise self._problem(f"must be {'<' if self.hi_open else '<='} {_fmt(self.hi)}, got {_fmt(x)}")
        return x


def check_params(params: Sequence[Param], given: Mapping[str, Any] | None, what: str) -> dict[str, Any]:
    """Every declared parameter's value: the given ones validated, the others at their defaults (in
    declaration order). ``what`` names the owner in messages ("hinf option", "bernoulli link-model key").
    Raises ``ParamError``: key = the offending name, or None when a required parameter is missing."""
    by_name = {p.name: p for p in params}
    out: dict[str, Any] = {}
    for k, v in (given or {}).items():
        if k not in by_name:
            raise ParamError(unknown(k, list(by_name), what), str(k))
        out[k] = by_name[k].validate(v)
    for p in params:
        if p.name not in out:
            if p.required:
                raise ParamError(f"missing required {what} '{p.name}' ({p.doc}); valid: {p.valid()}")
            out[p.name] = p.default
    return {p.name: out[p.name] for p in params}


def markdown_table(params: Sequence[Param]) -> str:
    """A markdown table of ``params``: name, type, default, valid values, doc (one row each)."""
    rows = ["| option | type | default | valid | meaning |", "|---|---|---|---|---|"]
    for p in params:
        rows.append(f"| `{p.name}` | {p.type_text()} | {p.default_text()} | {p.valid()} | {p.doc} |")
    return "\n".join(rows)


E = TypeVar("E")


class Registry(Generic[E]):
    """Kind -> entry for one role. ``role`` names it in messages ("estimator kind", "link model").

    Registering a kind twice with a different entry is an error (``replace=True`` to override); entries
    are listed in registration order. Entries with a ``params`` attribute take part in
    ``owners_of`` (which kinds declare a parameter of that name).
    """

    def __init__(self, role: str):
        self.role = role
        self._entries: dict[str, E] = {}

    def add(self, kind: str, entry: E, *, replace: bool = False, same: Callable[[E, E], bool] | None = None) -> E:
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"{self.role}: a kind is a non-empty string, got {kind!r}")
        old = self._entries.get(kind)
        if old is not None and not replace and not (same or (lambda a, b: a == b))(old, entry):
            raise ValueError(
                f"{self.role} '{kind}' is registered already (by {old!r}); pass replace=True to "
                f"override it or choose another name"
            )
        self._entries[kind] = entry
        return entry

    def remove(self, kind: str) -> E:
        """Unregister ``kind`` (tests, plugins being reloaded); returns its entry."""
        try:
            return self._entries.pop(kind)
        except KeyError:
            raise ParamError(unknown(kind, self.kinds(), self.role)) from None

    def get(self, kind: str) -> E:
        """The entry of ``kind``; ``ParamError`` naming the valid kinds (with a suggestion) otherwise."""
        try:
            return self._entries[kind]
        except (KeyError, TypeError):
            raise ParamError(unknown(kind, self.kinds(), self.role)) from None

    def kinds(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def owners_of(self, name: str) -> tuple[str, ...]:
        """The kinds declaring a parameter called ``name``."""
        return tuple(k for k, e in self._entries.items() if any(p.name == name for p in getattr(e, "params", ())))

    def __contains__(self, kind: object) -> bool:
        return kind in self._entries

    def __iter__(self) -> Iterator[E]:
        return iter(tuple(self._entries.values()))

    def __len__(self) -> int:
        return len(self._entries)
