"""The paper's published numbers (``paper.toml``), read and checked against the layout the study uses.

``load_paper()`` returns the file's content as nested dicts (the keys of ``paper.toml``: ``b1.protocol``,
``b1.table2.rows.<estimator>``, ``b1.factor_of_centralized``, ``b2.protocol``, ``b2.quotient_rmse``,
``b2.projected_covariance``, ``b2.gramian_floor``), every table with its ``source`` in the paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dcukf.cosim.errors import CosimError
from dcukf.errors import unknown
from dcukf.studies.reproduce.data import lookup, read_toml

__all__ = ["load_paper", "table2_rows"]

#: dotted table -> {key: expected type} of every table paper.toml must hold (each also needs ``source``)
_TABLES: dict[str, dict[str, type | tuple[type, ...]]] = {
    "b1.protocol": {"runs": int, "steps": int},
    "b1.table2": {"rows": dict},
    "b1.factor_of_centralized": {"value": (int, float)},
    "b2.protocol": {"runs": int, "duration_s": (int, float)},
    "b2.quotient_rmse": {"values": dict},
    "b2.projected_covariance": {"from": (int, float), "to": (int, float)},
    "b2.gramian_floor": {"value": (int, float), "node": int, "window": int},
    "s14": {"band": dict, "lambda_none": (int, float), "injection": dict, "paper": dict},
}
_ROW_KEYS = {"label", "single_rate", "multirate", "comm"}
_RATE_KEYS = {"rmse", "divergent"}


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_type(name: str, key: str, v: object, want: type | tuple[type, ...]) -> None:
    wants = want if isinstance(want, tuple) else (want,)
    ok = isinstance(v, wants) and not isinstance(v, bool) and (not isinstance(v, float) or math.isfinite(v))
    if not ok:
        words = " or ".join({int: "an integer", float: "a number", dict: "a table", str: "a string"}[w] for w in wants)
        raise CosimError(f"{name}: '{key}' must be {words}, got {type(v).__name__} {v!r}")


def _check(data: Mapping[str, Any], name: str) -> None:
    for table, keys in _TABLES.items():
        t = lookup(data, table, name)
        if not isinstance(t, Mapping):
            raise CosimError(f"{name}: '{table}' must be a table, got {type(t).__name__}")
        for key, want in {"source": str, **keys}.items():
            if key not in t:
                raise CosimError(f"{name}: table '{table}' lacks '{key}'")
            _check_type(name, f"{table}.{key}", t[key], want)
    rows = data["b1"]["table2"]["rows"]
    if not rows:
        raise CosimError(f"{name}: 'b1.table2.rows' holds no row of Table 2")
    for est, row in rows.items():
        where = f"b1.table2.rows.{est}"
        if not isinstance(row, Mapping):
            raise CosimError(f"{name}: '{where}' must be a table")
        extra = set(row) - _ROW_KEYS
        if extra:
            raise CosimError(f"{name}: '{where}': {unknown(sorted(extra)[0], sorted(_ROW_KEYS), 'key')}")
        _check_type(name, f"{where}.label", row.get("label"), str)
        for rate in ("single_rate", "multirate"):
            r = row.get(rate)
            if not isinstance(r, Mapping) or "divergent" not in r or set(r) - _RATE_KEYS:
                raise CosimError(
                    f"{name}: '{where}.{rate}' must be a table with 'divergent' (runs) and, when the "
                    f"paper gives one, 'rmse'; got {r!r}"
                )
            _check_type(name, f"{where}.{rate}.divergent", r["divergent"], int)
            if "rmse" in r:
                _check_type(name, f"{where}.{rate}.rmse", r["rmse"], (int, float))
        if "comm" in row:
            _check_type(name, f"{where}.comm", row["comm"], (int, float))
    for est, v in data["b2"]["quotient_rmse"]["values"].items():
        if not _is_number(v):
            raise CosimError(f"{name}: 'b2.quotient_rmse.values.{est}' must be a number, got {v!r}")


def load_paper(path: str | Path | None = None) -> dict[str, Any]:
    """The content of ``paper.toml`` (the packaged file when ``path`` is None), checked: CosimError naming the
    file and key of anything missing or of the wrong type."""
    f = read_toml(path, "paper.toml")
    _check(f.data, f.name)
    return f.data


def table2_rows(paper: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """(estimator name in our wac scenarios, the paper's row label) of every row of Table 2, in its order."""
    return tuple((est, row["label"]) for est, row in paper["b1"]["table2"]["rows"].items())
