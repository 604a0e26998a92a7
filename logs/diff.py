"""``diff(a, b)``: compare two run logs signal by signal (behind ``dcukf diff`` and the golden traces).

Messages of a topic are compared in file order (message k of A with message k of B), every field
component-wise. Two numbers agree when ``|a - b| <= atol + rtol * |b|`` (numpy.isclose with B as reference),
or both are NaN (null in the file: absent diagnostics, non-finite values). Integers and booleans follow the
same rule (so they must be equal when atol < 1); strings must be equal. Metadata and attachments (versions,
hashes, scenario text) are never compared: only message fields are. Structural differences (a topic or
field in one log only, different message counts, different component shapes) always count as differences,
except the fields log format 2 added (``schemas.NEW_IN_FORMAT_2``) when the log lacking them is in format 1:
they are listed as not compared. A format-1 and a format-2 log of the same run therefore agree. Fields added
to format 2 later (``schemas.ADDED_TO_FORMAT_2``) missing in either log are likewise listed as not compared.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

import numpy as np

from .reader import LOG_TIME, LogData, read
from .schemas import ADDED_TO_FORMAT_2, NEW_IN_FORMAT_2

DEFAULT_RTOL = 1e-9
DEFAULT_ATOL = 1e-12


@dataclass(frozen=True)
class Difference:
    """One disagreement: where (topic, field, message index, tick, t, node, component) and both values."""

    topic: str
    field: str
    kind: str  # "value", "shape", "count", "missing-topic", "missing-field"
    message: int | None = None
    tick: int | None = None
    t: float | None = None
    node: int | None = None
    component: tuple[int, ...] = ()
    a: Any = None
    b: Any = None
    deviation: float = float("nan")  # |a - b| (inf when one side is NaN)
    note: str = ""

    @property
    def label(self) -> str:
        """``node3 x[2]``-style name of the compared component."""
        comp = f"[{','.join(map(str, self.component))}]" if self.component else ""
        return (f"node{self.node} " if self.node is not None else "") + f"{self.field}{comp}"

    def to_dict(self) -> dict[str, Any]:
        """The difference as plain data (``--json``): where, both values, the deviation, the note."""
        return {
            "topic": self.topic,
            "field": self.field,
            "kind": self.kind,
            "label": self.label,
            "message": self.message,
            "tick": self.tick,
            "t": self.t,
            "node": self.node,
            "component": list(self.component),
            "a": _plain(self.a),
            "b": _plain(self.b),
            "deviation": self.deviation,
            "note": self.note,
            "text": self.describe(),
        }

    def describe(self) -> str:
        where = f"{self.topic} {self.label}"
        if self.kind != "value":
            return f"{where}: {self.note}"
        at = f"tick {self.tick}" if self.tick is not None else f"message {self.message}"
        if self.t is not None:
            at += f" (t={self.t:.9g} s)"
        return f"{where} at {at}: A={_fmt(self.a)} B={_fmt(self.b)} (|A-B|={self.deviation:.3g})"


@dataclass
class TopicDiff:
    """Comparison of one topic: values compared, values outside tolerance, structural notes, the first
    difference (earliest message) and the largest absolute deviation over all compared values."""

    topic: str
    compared: int = 0
    differing: int = 0
    structural: list[Difference] = field(default_factory=list)
    first: Difference | None = None
    largest: Difference | None = None
    skipped: list[str] = field(default_factory=list)  # fields a format-1 log cannot have (not compared)

    @property
    def ok(self) -> bool:
        return self.differing == 0 and not self.structural


@dataclass
class DiffReport:
    """Result of ``diff``: ``ok`` when every compared topic agrees; ``first`` is the earliest difference
    (smallest tick / log time over all topics); ``topics`` holds the per-topic results."""

    a: Path
    b: Path
    rtol: float
    atol: float
    topics: dict[str, TopicDiff]
    first: Difference | None

    @property
    def ok(self) -> bool:
        return all(t.ok for t in self.topics.values())

    def to_dict(self) -> dict[str, Any]:
        """The report as plain data (``dcukf diff --json``; non-finite floats are left for
        ``strict_json`` to null)."""
        return {
            "a": str(self.a),
            "b": str(self.b),
            "rtol": self.rtol,
            "atol": self.atol,
            "ok": self.ok,
            "first": None if self.first is None else self.first.to_dict(),
            "topics": {
                name: {
                    "ok": t.ok,
                    "compared": t.compared,
                    "differing": t.differing,
                    "structural": [d.to_dict() for d in t.structural],
                    "first": None if t.first is None else t.first.to_dict(),
                    "largest": None if t.largest is None else t.largest.to_dict(),
                    "not_compared": list(t.skipped),
                }
                for name, t in self.topics.items()
            },
        }

    def format(self) -> str:
        """Human-readable report for the CLI."""
        lines = [f"A: {self.a}", f"B: {self.b}", f"tolerance: |A-B| <= {self.atol:g} + {self.rtol:g} * |B|"]
        n_bad = sum(not t.ok for t in self.topics.values())
        if self.ok:
            lines.append(f"OK: {len(self.topics)} topic(s) agree within tolerance")
        else:
            lines.append(f"DIFFERENT: {n_bad} of {len(self.topics)} topic(s) differ")
            if self.first is not None:
                lines.append(f"first difference: {self.first.describe()}")
        width = max([len(t) for t in self.topics] + [5])
        for name, t in self.topics.items():
            if t.largest is None:
                largest = "nothing compared"
            elif t.largest.deviation == 0:
                largest = "max |A-B| 0"
            else:
                at = f" at tick {t.largest.tick}" if t.largest.tick is not None else ""
                largest = f"max |A-B| {t.largest.deviation:.3g} ({t.largest.label}{at})"
            skipped = (
                f" (not in the format-1 log or added to format 2 later, not compared: {', '.join(t.skipped)})"
                if t.skipped
                else ""
            )
            if t.ok:
                lines.append(f"  {name:<{width}}  ok  {t.compared} values, {largest}{skipped}")
                continue
            lines.append(
                f"  {name:<{width}}  DIFFERENT  {t.differing} of {t.compared} values outside tolerance, {largest}"
            )
            for s in t.structural:
                lines.append(f"      {s.describe()}")
            if t.first is not None and t.first.kind == "value":
                lines.append(f"      first: {t.first.describe()}")
        return "\n".join(lines)


def _plain(value: Any) -> Any:
    """A compared value as JSON-ready data (numpy scalars and arrays made plain)."""
    return value.tolist() if hasattr(value, "tolist") else value


def diff(
    a: str | os.PathLike[str] | LogData,
    b: str | os.PathLike[str] | LogData,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    topics: list[str] | None = None,
) -> DiffReport:
    """Compare log ``a`` against reference ``b`` (paths or LogData). ``topics``: exact names or glob
    patterns to compare (default: every topic of either log)."""
    da = a if isinstance(a, LogData) else read(a)
    db = b if isinstance(b, LogData) else read(b)
    names = list(dict.fromkeys(list(da.topics) + list(db.topics)))
    if topics is not None:
        names = [n for n in names if any(fnmatchcase(n, p) for p in topics)]
        for p in topics:
            if not any(fnmatchcase(n, p) for n in names):
                names.append(p)  # a requested topic found in neither log is reported as missing
    results: dict[str, TopicDiff] = {}
    for name in names:
        results[name] = _diff_topic(name, da, db, rtol, atol)
    firsts = [t.first for t in results.values() if t.first is not None]
    values = [d for d in firsts if d.kind == "value"]
    first = min(values, key=_order) if values else (firsts[0] if firsts else None)
    return DiffReport(a=da.path, b=db.path, rtol=rtol, atol=atol, topics=results, first=first)


def _order(d: Difference) -> float:
    """Earliest first: by tick when known, else by message index."""
    return float(d.tick if d.tick is not None else (d.message if d.message is not None else -1))


def _diff_topic(name: str, da: LogData, db: LogData, rtol: float, atol: float) -> TopicDiff:
    result = TopicDiff(name)
    if name not in da.topics or name not in db.topics:
        which = "A" if name not in da.topics else "B"
        result.structural.append(Difference(name, "", "missing-topic", note=f"topic missing in {which}"))
        result.first = result.structural[0]
        return result
    fa, fb = da.topics[name], db.topics[name]
    ma, mb = len(fa.get(LOG_TIME, ())), len(fb.get(LOG_TIME, ()))
    m = min(ma, mb)
    if ma != mb:
        result.structural.append(
            Difference(name, "", "count", message=m, note=f"{ma} messages in A, {mb} in B (first {m} compared)")
        )
    ticks = fb.get("tick") if "tick" in fb else fa.get("tick")
    times = fb.get("t") if "t" in fb else fa.get("t")
    nodes = fb.get("nodes")
    kind = db.kind(name) or da.kind(name)
    per_field_first: list[Difference] = []
    formats = (da.metadata.get("log_format", "1"), db.metadata.get("log_format", "1"))
    newer = NEW_IN_FORMAT_2.get(kind.name, frozenset()) if kind is not None else frozenset()
    later = ADDED_TO_FORMAT_2.get(kind.name, frozenset()) if kind is not None else frozenset()
    for fname in dict.fromkeys(list(fa) + list(fb)):
        if fname not in fa or fname not in fb:
            which = "A" if fname not in fa else "B"
            if fname in newer and formats[0 if which == "A" else 1] == "1" and formats[1 if which == "A" else 0] != "1":
                result.skipped.append(fname)
                continue
            if fname in later:  # a log written before the field existed
                result.skipped.append(fname)
                continue
            result.structural.append(Difference(name, fname, "missing-field", note=f"field missing in {which}"))
            continue
        A, B = fa[fname][:m], fb[fname][:m]
        ctx = _Context(name, fname, ticks, times, nodes, kind is not None and kind.is_per_node(fname))
        if A.dtype == object or B.dtype == object:
            bad_index = [i for i in range(m) if A[i] != B[i]]
            result.compared += m
            result.differing += len(bad_index)
            if bad_index:
                i = bad_index[0]
                per_field_first.append(ctx.difference(i, (), A[i], B[i], float("inf")))
            continue
        if A.shape[1:] != B.shape[1:]:
            result.structural.append(
                Difference(name, fname, "shape", note=f"component shape {A.shape[1:]} in A, {B.shape[1:]} in B")
            )
            continue
        a = A.astype(np.float64).reshape(m, -1)
        b = B.astype(np.float64).reshape(m, -1)
        both_nan = np.isnan(a) & np.isnan(b)
        with np.errstate(invalid="ignore"):
            dev = np.abs(a - b)
            close = (a == b) | both_nan | (dev <= atol + rtol * np.abs(b))
        dev = np.where(both_nan, 0.0, np.where(np.isnan(dev), np.inf, dev))
        result.compared += a.size
        bad = ~close
        n_bad = int(bad.sum())
        result.differing += n_bad
        shape = A.shape[1:]
        if a.size:
            k = int(np.argmax(dev))
            i, j = divmod(k, a.shape[1])
            cand = ctx.difference(
                i,
                np.unravel_index(j, shape) if shape else (),
                A[i].flat[j] if shape else A[i],
                B[i].flat[j] if shape else B[i],
                float(dev[i, j]),
            )
            if result.largest is None or cand.deviation > result.largest.deviation:
                result.largest = cand
        if n_bad:
            i = int(np.argmax(bad.any(axis=1)))
            j = int(np.argmax(bad[i]))
            per_field_first.append(
                ctx.difference(
                    i,
                    np.unravel_index(j, shape) if shape else (),
                    A[i].flat[j] if shape else A[i],
                    B[i].flat[j] if shape else B[i],
                    float(dev[i, j]),
                )
            )
    if per_field_first:
        result.first = min(per_field_first, key=lambda d: d.message)
    elif result.structural:
        result.first = result.structural[0]
    return result


@dataclass
class _Context:
    topic: str
    field: str
    ticks: np.ndarray | None
    times: np.ndarray | None
    nodes: np.ndarray | None
    per_node: bool

    def difference(self, i: int, component: tuple, a: Any, b: Any, deviation: float) -> Difference:
        component = tuple(int(c) for c in component)
        node = None
        if (
            self.per_node
            and component
            and self.nodes is not None
            and self.nodes.ndim == 2
            and component[0] < self.nodes.shape[1]
        ):
            node = int(self.nodes[i, component[0]])
            component = component[1:]
        tick = int(self.ticks[i]) if self.ticks is not None and self.ticks.dtype.kind in "iu" else None
        t = float(self.times[i]) if self.times is not None and self.times.dtype.kind == "f" else None
        return Difference(
            self.topic,
            self.field,
            "value",
            message=i,
            tick=tick,
            t=t,
            node=node,
            component=component,
            a=_py(a),
            b=_py(b),
            deviation=deviation,
        )


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _fmt(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)
