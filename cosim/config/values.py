"""Reading TOML values with clear errors: every reader takes the value and its key path and raises a
``ScenarioError`` naming the key, what was wrong and what is valid. ``Table`` checks a table's keys on
construction (with a closest-name suggestion) and hands out sub-tables with their key paths."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from dcukf.cosim.errors import ScenarioError
from dcukf.errors import did_you_mean

_MISSING = object()
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")


def type_name(v: object) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, dict):
        return "table"
    if isinstance(v, list):
        return "array"
    return {int: "integer", float: "float", str: "string"}.get(type(v), type(v).__name__)


def as_int(v: object, key: str, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ScenarioError(f"expected an integer, got {type_name(v)} {v!r}", key=key)
    if lo is not None and v < lo:
        raise ScenarioError(f"must be >= {lo}, got {v}", key=key)
    if hi is not None and v > hi:
        raise ScenarioError(f"must be <= {hi:,}, got {v:,}", key=key)
    return int(v)


def as_name(v: object, key: str) -> str:
    """An identifier-like name (letters, digits, '_', '-', '.'; starting with a letter or digit; no path
    separators), safe as a folder name: the scenario name is the default output folder."""
    s = as_str(v, key)
    if not _NAME.fullmatch(s) or s in (".", ".."):
        raise ScenarioError(
            f"{s!r} is not a valid name: use letters, digits, '_', '-' and '.', starting with a "
            f"letter or digit, at most 100 characters (it names the output folder runs/<name>)",
            key=key,
        )
    return s


def as_float(v: object, key: str, *, lo: float | None = None, positive: bool = False, hi: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"expected a number, got {type_name(v)} {v!r}", key=key)
    x = float(v)
    if not np.isfinite(x):
        raise ScenarioError(f"expected a finite number, got {v!r}", key=key)
    if positive and x <= 0:
        raise ScenarioError(f"must be > 0, got {v!r}", key=key)
    if lo is not None and x < lo:
        raise ScenarioError(f"must be >= {lo}, got {v!r}", key=key)
    if hi is not None and x > hi:
        raise ScenarioError(f"must be <= {hi}, got {v!r}", key=key)
    return x


def as_str(v: object, key: str) -> str:
    if not isinstance(v, str):
        raise ScenarioError(f"expected a string, got {type_name(v)} {v!r}", key=key)
    return v


def as_bool(v: object, key: str) -> bool:
    if not isinstance(v, bool):
        raise ScenarioError(f"expected true or false, got {type_name(v)} {v!r}", key=key)
    return v


def as_choice(v: object, key: str, valid: Sequence[str]) -> str:
    s = as_str(v, key)
    if s not in valid:
        raise ScenarioError(f"'{s}' is not valid{did_you_mean(s, valid) or ';'} valid: {', '.join(valid)}", key=key)
    return s


def as_list(v: object, key: str) -> list:
    if not isinstance(v, list):
        raise ScenarioError(f"expected an array, got {type_name(v)} {v!r}", key=key)
    return v


def str_list(v: object, key: str, *, nonempty: bool = True) -> list[str]:
    items = as_list(v, key)
    if nonempty and not items:
        raise ScenarioError("expected a non-empty array of strings", key=key)
    out = [as_str(x, f"{key}[{i}]") for i, x in enumerate(items)]
    dup = sorted({s for s in out if out.count(s) > 1})
    if dup:
        raise ScenarioError(f"names listed more than once: {dup}", key=key)
    return out


def as_vector(v: object, key: str, n: int) -> np.ndarray:
    items = as_list(v, key)
    if len(items) != n:
        raise ScenarioError(f"expected {n} numbers (the state dimension), got {len(items)}", key=key)
    return np.array([as_float(x, f"{key}[{i}]") for i, x in enumerate(items)])


def as_matrix(v: object, key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    rows = as_list(v, key)
    r, c = shape
    if r is not None and len(rows) != r:
        raise ScenarioError(f"expected {r} rows, got {len(rows)}", key=key)
    out = []
    for i, row in enumerate(rows):
        row = as_list(row, f"{key}[{i}]")
        if c is not None and len(row) != c:
            raise ScenarioError(f"expected {c} columns, got {len(row)}", key=f"{key}[{i}]")
        out.append([as_float(x, f"{key}[{i}][{j}]") for j, x in enumerate(row)])
    if out and len({len(row) for row in out}) != 1:
        raise ScenarioError("rows of different lengths", key=key)
    return np.array(out, dtype=np.float64).reshape(len(out), -1 if out else 0)


def as_cov(v: object, key: str, n: int, *, definite: bool) -> np.ndarray:
    """A covariance written as a scalar s (s I), a list of n variances (diagonal) or an n x n matrix."""
    if isinstance(v, list) and v and all(isinstance(r, list) for r in v):
        P = as_matrix(v, key, (n, n))
        if not np.allclose(P, P.T, rtol=1e-12, atol=1e-14):
            raise ScenarioError("covariance matrix is not symmetric", key=key)
        P = 0.5 * (P + P.T)
    elif isinstance(v, list):
        d = as_vector(v, key, n)
        P = np.diag(d)
    elif isinstance(v, (int, float)) and not isinstance(v, bool):
        P = as_float(v, key) * np.eye(n)
    else:
        raise ScenarioError(
            f"expected a covariance: a number s (s I), an array of {n} variances or an "
            f"{n}x{n} matrix; got {type_name(v)} {v!r}",
            key=key,
        )
    w = np.linalg.eigvalsh(P) if n else np.zeros(0)
    scale = max(1.0, float(np.abs(P).max())) if n else 1.0
    if definite and (n and w.min() <= 1e-14 * scale):
        raise ScenarioError(f"covariance must be positive definite (smallest eigenvalue {w.min():.3g})", key=key)
    if n and w.min() < -1e-12 * scale:
        raise ScenarioError(f"covariance must be positive semidefinite (smallest eigenvalue {w.min():.3g})", key=key)
    return P


class Table:
    """A TOML table at key path ``key`` whose keys must be among ``allowed`` (checked on construction)."""

    def __init__(self, data: object, key: str, allowed: Sequence[str]):
        if not isinstance(data, dict):
            raise ScenarioError(f"expected a table, got {type_name(data)} {data!r}", key=key or "<top>")
        self.data = data
        self.key = key
        self.allowed = tuple(allowed)
        for k in data:
            if k not in self.allowed:
                raise ScenarioError(
                    f"unknown key '{k}'{did_you_mean(k, self.allowed) or ';'} valid keys here: "
                    f"{', '.join(self.allowed)}",
                    key=self.path(k),
                )

    def path(self, k: str) -> str:
        return f"{self.key}.{k}" if self.key else k

    def has(self, k: str) -> bool:
        return k in self.data

    def get(self, k: str, default: object = _MISSING) -> Any:
        if k in self.data:
            return self.data[k]
        if default is _MISSING:
            raise ScenarioError(f"missing required key '{k}'", key=self.key or k)
        return default

    def sub(self, k: str, allowed: Sequence[str], required: bool = False) -> "Table":
        if k not in self.data:
            if required:
                raise ScenarioError(f"missing required table [{self.path(k)}]", key=self.key or k)
            return Table({}, self.path(k), allowed)
        return Table(self.data[k], self.path(k), allowed)

    def tables(self, k: str, allowed: Sequence[str], required: bool = False) -> list["Table"]:
        """An array of tables ([[k]])."""
        if k not in self.data:
            if required:
                raise ScenarioError(f"missing required array of tables [[{self.path(k)}]]", key=self.key or k)
            return []
        items = as_list(self.data[k], self.path(k))
        return [Table(t, f"{self.path(k)}[{i}]", allowed) for i, t in enumerate(items)]
