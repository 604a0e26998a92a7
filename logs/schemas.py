"""The channel kinds of a dcukf run log, which topic uses which kind, and the schema of each.

Log format 2 (written now) encodes the six signal kinds in protobuf (the messages of ``logs.protospec``, one
FileDescriptorSet per log because the state vector's fields are the scenario's state names) and ``/events`` in
JSON with the JSON Schema below. Format 1 (read only) was JSON for every kind. A topic is matched to a kind by
its name (``kind_for_topic``). Each kind also tells the reader and the exporters how to interpret its fields:
which axis is the node axis (``per_node``), which fields are per directed link (``per_link``) and which are
n x n matrices stored flattened row-major (``square``). The human-readable contract is ``docs/log-format.md``;
keep both in step.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import orjson

from .errors import LogError

DRAFT = "https://json-schema.org/draft/2020-12/schema"
SCHEMA_ENCODING = "jsonschema"  # the /events schema
MESSAGE_ENCODING = "json"  # the /events messages (and every message of format 1)
PROTO_ENCODING = "protobuf"  # schema and message encoding of the signal kinds in format 2

_TICK = {"type": "integer", "minimum": 0, "description": "base tick n (t = n * base period)"}
_T = {"type": "number", "description": "simulated time n * base period, s (log time is the same in integer ns)"}


@dataclass(frozen=True)
class Kind:
    """One channel kind: schema ``name`` (MCAP schema name, and the protobuf message's full name), topic
    ``pattern`` (regex), its ``message`` (protobuf message of format 2, None for a JSON kind), the JSON
    ``schema`` of a JSON kind, the ``required`` fields of a message, and how to interpret fields (see module
    docstring)."""

    name: str
    pattern: str
    example: str
    message: str | None = None
    required: tuple[str, ...] = ()
    schema: dict[str, Any] | None = None
    per_node: frozenset[str] = field(default_factory=frozenset)
    per_link: frozenset[str] = field(default_factory=frozenset)
    square: frozenset[str] = field(default_factory=frozenset)
    all_per_node: bool = False  # every field except tick, t, nodes is per node
    not_per_node: frozenset[str] = field(default_factory=frozenset)

    def is_per_node(self, name: str) -> bool:
        """True when axis 1 of field ``name`` (after the message axis) is the node axis."""
        if self.all_per_node:
            return name not in ("tick", "t", "nodes") and name not in self.not_per_node
        return name in self.per_node

    def schema_bytes(self) -> bytes:
        """The JSON Schema as UTF-8 bytes (what the MCAP Schema record of a JSON kind holds)."""
        if self.schema is None:
            raise LogError(f"{self.name} is a protobuf kind; its schema is the log's FileDescriptorSet")
        return _schema_bytes(self.name)


TRUTH = Kind(name="dcukf.Truth", pattern=r"/truth", example="/truth", message="Truth", required=("tick", "t", "x", "w"))

SENSOR = Kind(
    name="dcukf.Sensor",
    pattern=r"/sensors/(?P<node>[^/]+)",
    example="/sensors/1",
    message="Sensor",
    required=("tick", "t", "y", "y_clean", "sensors"),
)

ESTIMATE = Kind(
    name="dcukf.Estimate",
    pattern=r"/estimators/(?P<estimator>[^/]+)/estimate",
    example="/estimators/isolated/estimate",
    message="Estimate",
    required=("tick", "t", "nodes"),
    all_per_node=True,
    square=frozenset({"P"}),
)

DIAGNOSTICS = Kind(
    name="dcukf.Diagnostics",
    pattern=r"/estimators/(?P<estimator>[^/]+)/diagnostics",
    example="/estimators/isolated/diagnostics",
    message="Diagnostics",
    required=("tick", "t", "nodes"),
    all_per_node=True,
)

NETWORK = Kind(
    name="dcukf.Network",
    pattern=r"/estimators/(?P<estimator>[^/]+)/network",
    example="/estimators/isolated/network",
    message="Network",
    required=("tick", "t", "nodes", "links"),
    per_node=frozenset({"scalars"}),
    per_link=frozenset({"delivered", "lost", "age", "in_flight", "dropped", "up"}),
)

PLANT = Kind(
    name="dcukf.Plant",
    pattern=r"/plant/(?P<part>[^/]+)",
    example="/plant/connections",
    message="Plant",
    required=("tick", "t", "value", "connections", "units"),
)

EVENTS = Kind(
    name="dcukf.Event",
    pattern=r"/events",
    example="/events",
    required=("t", "text"),
    schema={
        "$schema": DRAFT,
        "title": "dcukf.Event",
        "description": "A free-form event: divergence, error, interruption, ... Extra fields are allowed.",
        "type": "object",
        "properties": {
            "t": _T,
            "tick": _TICK,
            "text": {"type": "string", "description": "human-readable description"},
            "kind": {"type": "string", "description": "e.g. divergence, error, interruption, scenario, info"},
            "estimator": {"type": "string", "description": "estimator concerned, if any"},
            "node": {"type": "integer", "description": "node concerned, if any"},
            "run": {"type": "integer", "description": "run index, if any"},
            "variable": {"type": "string", "description": "FMU variable a timed scenario event changes, if any"},
            "value": {"type": "number", "description": "that variable's value from this tick on"},
            "event": {"type": "string", "description": "the scenario event's key, e.g. events[0]"},
        },
        "required": ["t", "text"],
        "additionalProperties": True,
    },
)

#: fields that log format 2 added to a kind (``logs.diff`` does not count them missing in a format-1 log)
NEW_IN_FORMAT_2: dict[str, frozenset[str]] = {
    ESTIMATE.name: frozenset({"sigma", "error", "lower", "upper", "nees"}),
    NETWORK.name: frozenset({"total_scalars", "age", "in_flight", "dropped"}),
}

#: fields added to format 2 after logs of it were written (``logs.diff`` does not count them missing in a log of
#: any format; listed as not compared): the network's per-link age / in_flight / dropped (delayed links)
ADDED_TO_FORMAT_2: dict[str, frozenset[str]] = {
    NETWORK.name: frozenset({"age", "in_flight", "dropped"}),
}

KINDS: tuple[Kind, ...] = (TRUTH, SENSOR, ESTIMATE, DIAGNOSTICS, NETWORK, PLANT, EVENTS)
_COMPILED = tuple((re.compile(k.pattern + r"\Z"), k) for k in KINDS)
_BY_NAME = {k.name: k for k in KINDS}


def kind_for_topic(topic: str) -> Kind:
    """The channel kind of ``topic``; raises LogError naming the valid topic patterns when none matches."""
    for regex, kind in _COMPILED:
        if regex.match(topic):
            return kind
    valid = ", ".join(k.example.replace("1", "<node>").replace("isolated", "<estimator>") for k in KINDS)
    raise LogError(f"topic {topic!r} is not a dcukf log topic; valid topics: {valid}")


def kind_by_name(schema_name: str) -> Kind | None:
    """The kind whose MCAP schema name is ``schema_name`` (None for a foreign schema)."""
    return _BY_NAME.get(schema_name)


def topic_parts(topic: str) -> dict[str, str]:
    """Named parts of a topic: {'node': ...} for sensors, {'estimator': ...} for estimator topics."""
    for regex, _ in _COMPILED:
        m = regex.match(topic)
        if m:
            return m.groupdict()
    return {}


@lru_cache(maxsize=None)
def _schema_bytes(name: str) -> bytes:
    return orjson.dumps(_BY_NAME[name].schema, option=orjson.OPT_SORT_KEYS)
