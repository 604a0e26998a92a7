"""Units of a run log's variables: the metadata key ``units`` (``name=unit`` entries separated by commas, for
every state and sensor output whose FMU variable declares a unit, e.g. ``th1=rad,omega1=rad/s``), read back as
a dict, and labels that carry them (``th1 [rad]``). A log without the key (older logs) has no units: labels
are then the bare names."""

from __future__ import annotations

from collections.abc import Mapping

UNITS_KEY = "units"  # the metadata key of the dcukf record


def format_units(units: Mapping[str, str]) -> str:
    """The metadata value of ``units`` (name -> unit; empty units are left out)."""
    return ",".join(f"{name}={unit}" for name, unit in units.items() if unit)


def parse_units(value: str | None) -> dict[str, str]:
    """The name -> unit dict of a ``units`` metadata value (empty dict for None or '')."""
    out: dict[str, str] = {}
    for entry in (value or "").split(","):
        name, sep, unit = entry.partition("=")
        if sep and name.strip() and unit.strip():
            out[name.strip()] = unit.strip()
    return out


def log_units(metadata: Mapping[str, str]) -> dict[str, str]:
    """The units recorded in a log's ``dcukf`` metadata record."""
    return parse_units(metadata.get(UNITS_KEY))


def with_unit(label: str, unit: str | None) -> str:
    """``label [unit]``, or ``label`` when there is no unit."""
    return f"{label} [{unit}]" if unit else label
