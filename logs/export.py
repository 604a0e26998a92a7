"""Logs as tidy tables: one column per scalar component (``x.x1``, ``P[1,1]``, ``node1.x.x1``), to CSV or NPZ.

Column names follow the log's fields: a state vector (``x``, ``sigma``, ``error``, ``lower``, ``upper``) by its
fields, the state names (``x.th1``, as the message path ``.x.th1`` of the log); another field ``<field>`` for a
scalar, ``<field>[i]``, ``<field>[i,j]`` for components; per-node fields get ``node<id>.`` in front (node ids
from the message's ``nodes``), per-link fields ``link<a>-><b>.``. When a pattern matches several topics, rows
are joined on ``tick`` (outer join, NaN / empty where a topic has no message at that tick) and every column is
prefixed with the topic without its leading slash and a colon, e.g. ``estimators/isolated/estimate:node1.x.x1``.
The CSV header adds the unit of a column where the log records one (``t [s]``, ``node1.x.th1 [rad]``; metadata
``units``, ``logs.units``); NPZ keys are the bare names.
"""

from __future__ import annotations

import csv
import io
import os
import sys
from fnmatch import fnmatchcase
from itertools import product
from pathlib import Path
from typing import BinaryIO, TextIO

import numpy as np

from .errors import LogError
from .outfiles import check_target, is_stdout, prepare_target, write_error
from .protospec import field_names
from .reader import LOG_TIME, LogData, read
from .units import log_units, with_unit

_SKIP = ("nodes", "links")
#: the fields whose last axis is the state vector (protobuf message ``State``): named by the state names
STATE_FIELDS = frozenset({"x", "sigma", "error", "lower", "upper"})


def to_table(data: LogData, topic_pattern: str, units: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Columns (name -> 1-D array, one row per message or per tick) of the topics matching ``topic_pattern``
    (an exact topic or a glob such as ``/estimators/*/estimate``). A dict passed as ``units`` receives the unit
    of every column that has one (column name -> unit)."""
    topics = [t for t in data.topics if fnmatchcase(t, topic_pattern)]
    if not topics:
        raise LogError(f"{data.path}: no topic matches {topic_pattern!r}; topics: {', '.join(data.topics)}")
    found: dict[str, str] = {} if units is None else units
    if len(topics) == 1:
        return _topic_columns(data, topics[0], found)
    per_topic: dict[str, dict[str, str]] = {t: {} for t in topics}
    tables = {t: _topic_columns(data, t, per_topic[t]) for t in topics}
    for t, table in tables.items():
        if "tick" not in table:
            raise LogError(
                f"{data.path}: topic {t!r} has no 'tick' field, so it cannot be joined with "
                f"{', '.join(x for x in topics if x != t)}; export it alone"
            )
    ticks = np.unique(np.concatenate([table["tick"] for table in tables.values()]))
    out: dict[str, np.ndarray] = {"tick": ticks}
    for t, table in tables.items():
        rows = np.searchsorted(ticks, table["tick"])
        prefix = t.lstrip("/") + ":"
        for name, col in table.items():
            if name == "tick":
                continue
            out[prefix + name] = _scatter(col, rows, len(ticks))
            if name in per_topic[t]:
                found[prefix + name] = per_topic[t][name]
    return out


def export(
    path: str | os.PathLike[str],
    topic_pattern: str,
    *,
    csv: str | os.PathLike[str] | None = None,
    npz: str | os.PathLike[str] | None = None,
) -> str:
    """Read the log at ``path`` (a damaged one as far as it is readable), build the table of the topics
    matching ``topic_pattern`` and write it to ``csv`` and/or ``npz`` (``-``: standard output, for one of them
    at most; missing folders are created). Returns a report for the CLI: what was written (rows, columns), or
    the column names when no output file is given, and any loss. Bad targets raise LogError before the log is
    read."""
    if csv is not None and npz is not None and is_stdout(csv) and is_stdout(npz):
        raise LogError("--csv - and --npz - both name standard output; write at most one of them to '-'")
    for target, what in ((csv, "CSV file"), (npz, "NPZ file")):
        if target is not None and not is_stdout(target):
            check_target(target, what)
    if npz is not None and is_stdout(npz):
        _binary_stdout()  # refuse a terminal before doing any work
    data = read(path, recover=True)
    if data.loss is not None and not any(len(next(iter(t.values()), ())) for t in data.topics.values()):
        first = data.loss.describe().splitlines()[0]
        raise LogError(f"{first}; no message of it could be read, so there is nothing to export")
    units: dict[str, str] = {}
    table = to_table(data, topic_pattern, units)
    rows = len(next(iter(table.values()))) if table else 0
    if rows == 0:
        claimed = str(data.status.get("messages", ""))
        damaged = (
            (
                f" though the log says it holds {claimed} messages: its data is damaged (dcukf inspect "
                f"{path} shows what could be read)"
            )
            if claimed.isdigit() and int(claimed) > 0
            else ""
        )
        raise LogError(f"{data.path}: no message of {topic_pattern!r} could be read{damaged}; nothing to export")
    lines = [] if data.loss is None else [data.loss.describe()]
    if csv is None and npz is None:
        lines.append(f"{rows} rows, {len(table)} columns (give --csv FILE or --npz FILE to write them):")
        lines.append("  " + ", ".join(table))
    for target, writer in ((csv, lambda tb, tg: write_csv(tb, tg, units)), (npz, write_npz)):
        if target is not None:
            where = writer(table, target)
            lines.append(f"wrote {'standard output' if where is None else where}: {rows} rows, {len(table)} columns")
    return "\n".join(lines)


def write_csv(
    table: dict[str, np.ndarray], path: str | os.PathLike[str], units: dict[str, str] | None = None
) -> Path | None:
    """Write ``table`` as CSV (header row of column names, each followed by `` [unit]`` where ``units`` gives
    one; floats in shortest round-trip form, NaN as ``nan``) to the file ``path`` (missing folders are created)
    or, for ``-``, to standard output. Returns the path (None for standard output)."""
    names = [with_unit(n, (units or {}).get(n)) for n in table]
    columns = [_strings(col) for col in table.values()]
    if is_stdout(path):
        _write_csv_rows(sys.stdout, names, columns)
        sys.stdout.flush()
        return None
    target = prepare_target(path, "CSV file")
    try:
        with open(target, "w", newline="") as f:
            _write_csv_rows(f, names, columns)
    except OSError as exc:
        raise write_error(target, "CSV file", exc) from None
    return target


def write_npz(table: dict[str, np.ndarray], path: str | os.PathLike[str]) -> Path | None:
    """Write ``table`` as a compressed NPZ (one array per column, strings as unicode arrays; loads without
    pickle) to the file ``path`` (missing folders are created) or, for ``-``, as bytes to standard output
    (refused when that is a terminal). Returns the path (None for standard output)."""
    arrays = {n: (c.astype(str) if c.dtype == object else c) for n, c in table.items()}
    if is_stdout(path):
        out = _binary_stdout()
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        out.write(buffer.getvalue())
        out.flush()
        return None
    target = prepare_target(path, "NPZ file")
    try:
        with open(target, "wb") as f:  # a file object: numpy would append .npz to a name without it
            np.savez_compressed(f, **arrays)
    except OSError as exc:
        raise write_error(target, "NPZ file", exc) from None
    return target


def _write_csv_rows(f: TextIO, names: list[str], columns: list[list[str]]) -> None:
    writer = csv.writer(f)
    writer.writerow(names)
    writer.writerows(zip(*columns))


def _binary_stdout() -> BinaryIO:
    """Standard output as a byte stream, refused when it is a terminal (NPZ is binary)."""
    out = getattr(sys.stdout, "buffer", None)
    if out is None:
        raise LogError("--npz -: standard output accepts no bytes here; give a file name")
    if sys.stdout.isatty():
        raise LogError(
            "--npz -: refusing to write binary NPZ data to a terminal; redirect standard output "
            "(dcukf export LOG --topic T --npz - > table.npz) or give a file name"
        )
    return out


# ------------------------------------------------------------------------------------------------ internals
def _topic_columns(data: LogData, topic: str, units: dict[str, str]) -> dict[str, np.ndarray]:
    fields = data.topics[topic]
    kind = data.kind(topic)
    nodes = _constant(fields, "nodes", topic, data)
    links = _constant(fields, "links", topic, data)
    states = [s.strip() for s in data.metadata.get("states", "").split(",") if s.strip()]
    state_fields = field_names(states)
    unit_of = log_units(data.metadata)
    out: dict[str, np.ndarray] = {}

    def components(name: str, arr: np.ndarray, field: str) -> None:
        if field in STATE_FIELDS and arr.ndim == 2 and arr.dtype != object and arr.shape[1] == len(states):
            for i, (state, f) in enumerate(zip(states, state_fields)):
                out[f"{name}.{f}"] = arr[:, i]
                if state in unit_of:
                    units[f"{name}.{f}"] = unit_of[state]
        else:
            _components(out, name, arr)

    for name, arr in fields.items():
        if name in _SKIP:
            continue
        if name == LOG_TIME:
            out[name] = arr
            units[name] = "ns"
            continue
        if (
            kind is not None
            and kind.is_per_node(name)
            and nodes is not None
            and arr.dtype == object
            and all(v is None or (isinstance(v, list) and len(v) == len(nodes)) for v in arr)
        ):
            for k, node in enumerate(nodes):  # e.g. the names of the sensors each node stacked
                out[f"node{int(node)}.{name}"] = np.array(
                    [_text(v[k]) if v is not None else "" for v in arr], dtype=str
                )
        elif (
            kind is not None
            and kind.is_per_node(name)
            and nodes is not None
            and arr.ndim >= 2
            and arr.shape[1] == len(nodes)
        ):
            for k, node in enumerate(nodes):
                components(f"node{int(node)}.{name}", arr[:, k], name)
        elif (
            kind is not None
            and name in kind.per_link
            and links is not None
            and arr.ndim >= 2
            and arr.shape[1] == len(links)
        ):
            for k, (a, b) in enumerate(links):
                _components(out, f"link{int(a)}->{int(b)}.{name}", arr[:, k])
        else:
            components(name, arr, name)
            if name == "t":
                units[name] = "s"
    return out


def _constant(fields: dict[str, np.ndarray], name: str, topic: str, data: LogData) -> np.ndarray | None:
    arr = fields.get(name)
    if arr is None or len(arr) == 0:
        return None
    if arr.dtype == object or not np.all(arr == arr[0]):
        raise LogError(f"{data.path}: field {name!r} of {topic!r} changes between messages; cannot name columns")
    return arr[0]


def _components(out: dict[str, np.ndarray], name: str, arr: np.ndarray) -> None:
    if arr.dtype == object:
        out[name] = np.array([_text(v) for v in arr], dtype=str)
        return
    if arr.ndim == 1:
        out[name] = arr
        return
    for idx in product(*(range(s) for s in arr.shape[1:])):
        out[f"{name}[{','.join(map(str, idx))}]"] = arr[(slice(None),) + idx]


def _text(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, list):
        return ";".join(_text(v) for v in value)
    return str(value)


def _scatter(col: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    if col.dtype.kind in "U":
        out = np.full(n, "", dtype=col.dtype)
    elif col.dtype.kind in "biu":
        out = np.full(n, np.nan)
    else:
        out = np.full(n, np.nan, dtype=col.dtype)
    out[rows] = col
    return out


def _strings(col: np.ndarray) -> list[str]:
    if col.dtype.kind == "f":
        return [repr(v) for v in col.tolist()]
    if col.dtype.kind == "b":
        return ["1" if v else "0" for v in col.tolist()]
    return [str(v) for v in col.tolist()]
