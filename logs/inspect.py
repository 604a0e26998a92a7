"""``summary(path)``: what a run log holds, as text (behind ``dcukf inspect``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .errors import LogError
from .reader import read, scan_messages
from .schemas import TRUTH
from .units import UNITS_KEY, log_units, with_unit
from .writer import METADATA_NAME, STATUS_NAME

_SCENARIO_SUFFIXES = (".toml",)
_SHOWN_ELSEWHERE = ("scenario", "seed", "run", "scenario_text", "log_format", UNITS_KEY)


def summary(path: str | os.PathLike[str], *, scenario: bool = False) -> str:
    """Scenario name, seed, run index, status, versions, FMU hashes, other metadata, attachments, time span,
    ticks and per channel the topic, schema, message count and rate; damage if any; with ``scenario`` the
    embedded scenario text at the end."""
    path = Path(path)
    data = read(path, topics=[TRUTH.example], recover=True)
    channels, loss, attachments = data.channels, data.loss, data.attachments
    metadata = {METADATA_NAME: data.metadata, **data.other_metadata}
    if data.status:
        metadata[STATUS_NAME] = data.status
    meta = data.metadata
    status = metadata.get(STATUS_NAME)
    lines = [f"{path}"]
    lines.append(
        f"  scenario: {meta.get('scenario', '?')}   seed: {meta.get('seed', '?')}   "
        f"run: {meta.get('run', '?')}   log format: {meta.get('log_format', '?')}"
    )
    if status is None:
        lines.append("  status: not finalized (no dcukf.status record: the writer did not finish)")
    else:
        detail = f" ({status['detail']})" if status.get("detail") else ""
        lines.append(f"  status: {status.get('status', '?')}{detail}, {status.get('messages', '?')} messages")
    versions = {k[len("version.") :]: v for k, v in meta.items() if k.startswith("version.")}
    if versions:
        lines.append("  versions: " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())))
    fmus = {k: v for k, v in meta.items() if k.startswith("fmu.")}
    if fmus:
        lines.append("  FMUs:")
        lines.extend(f"    {k[len('fmu.') :]}: {v}" for k, v in sorted(fmus.items()))
    units = log_units(meta)
    if units:
        lines.append("  units: " + ", ".join(with_unit(k, v) for k, v in units.items()))
    others = {k: v for k, v in meta.items() if k not in _SHOWN_ELSEWHERE and not k.startswith(("version.", "fmu."))}
    for key, value in sorted(others.items()):
        shown = value if len(value) <= 100 and "\n" not in value else value.splitlines()[0][:97] + "..."
        lines.append(f"  {key}: {shown}")
    for name, extra in metadata.items():
        if name not in (METADATA_NAME, STATUS_NAME):
            lines.append(f"  metadata record {name!r}: {len(extra)} key(s)")
    if attachments:
        lines.append("  attachments: " + ", ".join(f"{n} ({len(d)} bytes)" for n, d in attachments.items()))
    counted = [c for c in channels.values() if c.message_count]
    if counted:
        t0 = min(c.first_ns for c in counted) * 1e-9
        t1 = max(c.last_ns for c in counted) * 1e-9
        lines.append(f"  time span: {t0:.9g} s .. {t1:.9g} s ({t1 - t0:.9g} s)")
    truth = data.topics.get(TRUTH.example, {}).get("tick")
    if truth is not None and len(truth):
        lines.append(f"  ticks: {int(truth[0])} .. {int(truth[-1])} ({len(truth)} truth messages)")
    lines.append(f"  channels: {len(channels)}, messages: {sum(c.message_count for c in channels.values())}")
    width = max([len(c.topic) for c in channels.values()] + [5])
    swidth = max([len(c.schema) for c in channels.values()] + [6])
    lines.append(f"    {'topic':<{width}}  {'schema':<{swidth}}  {'messages':>9}  {'rate [Hz]':>10}")
    for c in channels.values():
        rate = f"{c.rate_hz:.6g}" if c.message_count > 1 else "-"
        lines.append(f"    {c.topic:<{width}}  {c.schema:<{swidth}}  {c.message_count:>9}  {rate:>10}")
    if loss is not None:
        lines.extend("  " + line for line in loss.describe().splitlines())
    if scenario:
        lines.append("")
        lines.append(scenario_text_from(meta, attachments, path))
    return "\n".join(lines)


def summary_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """What ``summary`` shows, as plain data (``dcukf inspect --json``): path, metadata record ``dcukf`` with
    its units parsed (``units``: name -> unit), the status record, the other metadata records, attachments
    (name -> bytes), time span, truth ticks, and per channel the topic, schema, message count, first / last log
    time and rate; ``damage`` the loss report of a damaged log (None when intact)."""
    path = Path(path)
    data = read(path, topics=[TRUTH.example], recover=True)
    counted = [c for c in data.channels.values() if c.message_count]
    truth = data.topics.get(TRUTH.example, {}).get("tick")
    return {
        "path": str(path),
        "metadata": dict(data.metadata),
        "units": log_units(data.metadata),
        "status": dict(data.status) if data.status else None,
        "other_metadata": {k: dict(v) for k, v in data.other_metadata.items()},
        "attachments": {n: len(d) for n, d in data.attachments.items()},
        "time_span_s": (
            [min(c.first_ns for c in counted) * 1e-9, max(c.last_ns for c in counted) * 1e-9] if counted else None
        ),
        "ticks": ([int(truth[0]), int(truth[-1]), len(truth)] if truth is not None and len(truth) else None),
        "channels": [
            {
                "topic": c.topic,
                "schema": c.schema,
                "messages": c.message_count,
                "first_ns": c.first_ns if c.message_count else None,
                "last_ns": c.last_ns if c.message_count else None,
                "rate_hz": c.rate_hz if c.message_count > 1 else None,
            }
            for c in data.channels.values()
        ],
        "damage": None if data.loss is None else data.loss.describe(),
    }


def scenario_text(path: str | os.PathLike[str]) -> str:
    """The scenario file embedded in the log (the attached .toml, else the ``scenario_text`` metadata)."""
    channels, raw, loss, metadata, attachments = scan_messages(Path(path), topics=[])
    return scenario_text_from(metadata.get(METADATA_NAME, {}), attachments, Path(path))


def scenario_text_from(meta: dict[str, str], attachments: dict[str, bytes], path: Path) -> str:
    """The embedded scenario text under a comment line saying where it came from; LogError if there is none."""
    found = embedded_scenario(meta, attachments)
    if found is None:
        raise LogError(f"{path}: no scenario embedded (no .toml attachment and no 'scenario_text' metadata key)")
    source, text = found
    return f"# {source}\n{text}"


def embedded_scenario(meta: dict[str, str], attachments: dict[str, bytes]) -> tuple[str, str] | None:
    """(where it came from, text) of the scenario file embedded in a log: the first .toml attachment
    (``attachment NAME``), else the ``scenario_text`` metadata key (``metadata scenario_text``); None if neither."""
    for name, data in attachments.items():
        if name.lower().endswith(_SCENARIO_SUFFIXES):
            return f"attachment {name}", data.decode("utf-8", errors="replace")
    if "scenario_text" in meta:
        return "metadata scenario_text", meta["scenario_text"]
    return None
