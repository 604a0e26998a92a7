"""The scenario's ``[engine]`` table: which engine ``dcukf run`` uses for it and, for the HELICS engine, the
broker, the federate count, the longest wait and the HELICS filters on the neighbour messages.

```toml
[engine]
kind = "helics"                     # "embedded" (the in-process master, default) or "helics"
broker = "tcp://127.0.0.1:23404"    # join this broker (default: start one on 127.0.0.1)
federates = 2                       # filter federates, each holding a group of nodes (default: one per node)
timeout = 30.0                      # s: the longest wait for any HELICS step before the run stops with an error
filters = [{ kind = "delay", delay = 0.05 }]   # HELICS filters on every neighbour message (see below)
```

Filter kinds (HELICS's own filters, applied by HELICS to every message a node's endpoint sends):
``delay`` (``delay`` [s]), ``random_drop`` (``p``: drop probability), ``random_delay`` (``max`` [s]: a
delay uniform on [0, max]). Times must be whole nanoseconds (HELICS time is integer ns). Data only: nothing
of HELICS is imported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from collections.abc import Mapping
from typing import Any

from dcukf.cosim.config.values import Table, as_choice, as_float, as_int, as_list, as_str, type_name
from dcukf.cosim.core.grid import NS_PER_S, to_fraction
from dcukf.cosim.errors import ScenarioError

ENGINE_KEYS = ("kind", "broker", "federates", "timeout", "filters")
ENGINE_KINDS = ("embedded", "helics")
#: filter kind -> its keys (besides ``kind``) and whether each is a time [s]
FILTER_KEYS: Mapping[str, Mapping[str, bool]] = MappingProxyType(
    {
        "delay": {"delay": True},
        "random_drop": {"p": False},
        "random_delay": {"max": True},
    }
)
DEFAULT_TIMEOUT = 30.0


@dataclass(frozen=True)
class HelicsFilter:
    """One HELICS filter on the neighbour messages: ``kind`` (``FILTER_KEYS``) and its ``values`` (times in
    integer ns under the same key, probabilities as floats)."""

    kind: str
    values: Mapping[str, Any]

    def describe(self) -> str:
        vals = ", ".join(
            f"{k} = {v / NS_PER_S:g} s" if FILTER_KEYS[self.kind][k] else f"{k} = {v:g}" for k, v in self.values.items()
        )
        return f"{self.kind} ({vals})"


@dataclass(frozen=True)
class EngineSpec:
    """The ``[engine]`` table, validated (module docstring). ``broker`` None: start a local broker;
    ``federates`` None: one filter federate per node."""

    kind: str = "embedded"
    broker: str | None = None
    federates: int | None = None
    timeout: float = DEFAULT_TIMEOUT
    filters: tuple[HelicsFilter, ...] = field(default_factory=tuple)


def time_ns(value: object, key: str) -> int:
    """A time [s] from a scenario value as integer nanoseconds, exactly; ScenarioError if not whole ns or < 0."""
    q = to_fraction(value, key) * NS_PER_S
    if q < 0:
        raise ScenarioError(f"must be >= 0, got {value!r}", key=key)
    if q.denominator != 1:
        raise ScenarioError(f"{value!r} s is not a whole number of nanoseconds (HELICS time is integer ns)", key=key)
    return int(q)


def _filter(raw: object, key: str) -> HelicsFilter:
    if not isinstance(raw, dict):
        raise ScenarioError(
            f'expected a table like {{ kind = "delay", delay = 0.05 }}, got {type_name(raw)} {raw!r}', key=key
        )
    kind = as_choice(raw.get("kind", ""), f"{key}.kind", tuple(FILTER_KEYS))
    t = Table(raw, key, ("kind", *FILTER_KEYS[kind]))
    values: dict[str, Any] = {}
    for k, is_time in FILTER_KEYS[kind].items():
        v = t.get(k)
        values[k] = time_ns(v, t.path(k)) if is_time else as_float(v, t.path(k), lo=0.0, hi=1.0)
    return HelicsFilter(kind, MappingProxyType(values))


def engine_table(t: Table) -> EngineSpec:
    """The validated ``[engine]`` table (an empty table: the embedded master)."""
    kind = as_choice(t.get("kind", "embedded"), t.path("kind"), ENGINE_KINDS)
    broker = as_str(t.get("broker"), t.path("broker")) if t.has("broker") else None
    if broker is not None and not broker.strip():
        raise ScenarioError('empty broker address; give e.g. "tcp://127.0.0.1:23404"', key=t.path("broker"))
    federates = as_int(t.get("federates"), t.path("federates"), lo=1) if t.has("federates") else None
    timeout = as_float(t.get("timeout", DEFAULT_TIMEOUT), t.path("timeout"), positive=True)
    filters = tuple(
        _filter(f, f"{t.path('filters')}[{i}]") for i, f in enumerate(as_list(t.get("filters", []), t.path("filters")))
    )
    return EngineSpec(kind=kind, broker=broker, federates=federates, timeout=timeout, filters=filters)
