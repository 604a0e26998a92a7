"""Parsing timed scenario events: ``[[events]]`` (data only; the runtime manipulator is ``cosim.run.events``).

Each entry changes one variable of the truth FMU at a time on the base grid: a known input
(``plant.inputs``; not a process-noise input, which the plant driver sets every step) or a tunable parameter.
Every error names the key, the bad value and what is valid.
"""

from __future__ import annotations

from dcukf.cosim.config.catalogue import Catalogue
from dcukf.cosim.config.schema import EVENT_KINDS, EventSpec, Plant
from dcukf.cosim.config.values import Table, as_choice, as_float, as_str
from dcukf.cosim.core.grid import Grid, to_fraction
from dcukf.cosim.errors import ScenarioError
from dcukf.errors import unknown

EVENT_KEYS = ("variable", "kind", "time", "value", "stop")


def _tick(t: Table, k: str, grid: Grid, *, last: bool) -> int:
    """The tick of time ``t[k]`` [s]: on the base grid, in [0, duration) (``last``: (0, duration])."""
    key = t.path(k)
    time = to_fraction(t.get(k), key)
    n = time / grid.delta
    if n.denominator != 1:
        lo = grid.time(int(n))
        raise ScenarioError(
            f"t = {float(time):g} s is not on the base grid: valid times are multiples of the base "
            f"period {grid.delta} s (= {float(grid.delta):g} s), e.g. {float(lo):g} or "
            f"{float(lo + grid.delta):g}",
            key=key,
        )
    n = int(n)
    ok = 0 < n <= grid.steps if last else 0 <= n < grid.steps
    if not ok:
        raise ScenarioError(
            f"t = {float(time):g} s is outside the run: valid are {'' if last else '0 <= '}t "
            f"{'<=' if last else '<'} {float(grid.duration):g} s (the duration)" + (" and t > 0" if last else ""),
            key=key,
        )
    return n


def _variable(t: Table, cat: Catalogue, plant: Plant) -> tuple[str, float]:
    """(name, value before any event) of the event's variable: a known input or a tunable parameter."""
    key = t.path("variable")
    name = as_str(t.get("variable"), key)
    tunable = tuple(p for p in cat.parameters if cat.variables[p].variability == "tunable")
    valid = (*cat.known_inputs, *tunable)
    if name not in valid:
        if name in cat.noise:
            why = "it is a process-noise input (plant.noise), which the plant driver sets at every step"
        elif name in cat.parameters:
            why = f"it is a parameter of variability '{cat.variables[name].variability}', not tunable during a run"
        elif name in cat.variables:
            why = f"it has causality '{cat.variables[name].causality}'"
        else:
            raise ScenarioError(unknown(name, valid, "input or tunable parameter"), key=key)
        raise ScenarioError(
            f"{cat.label}: events change known inputs or tunable parameters; '{name}' is neither: "
            f"{why}; valid: {', '.join(valid) if valid else '(none)'}",
            key=key,
        )
    cat.check(name, "input" if name in cat.known_inputs else "parameter", key)  # Real variables only
    if name in plant.inputs:
        return name, float(plant.inputs[name])
    if name in plant.parameters:
        return name, float(plant.parameters[name])
    if plant.spec is not None:  # a built-in plant: its declared default
        defaults = {p.name: p.default for p in (*plant.spec.params, *plant.spec.inputs)}
        if name in defaults:
            return name, float(defaults[name])
    start = cat.variables[name].start
    try:
        return name, float(start) if start is not None else 0.0
    except (TypeError, ValueError):
        return name, 0.0


def events_tables(tables: list[Table], cat: Catalogue, plant: Plant, grid: Grid) -> tuple[EventSpec, ...]:
    """Every ``[[events]]`` entry, validated against the plant's catalogue and the base grid."""
    out = []
    for t in tables:
        name, initial = _variable(t, cat, plant)
        kind = as_choice(t.get("kind"), t.path("kind"), EVENT_KINDS)
        start = _tick(t, "time", grid, last=False)
        value = (
            cat.value(name, t.get("value"), t.path("value"))
            if kind != "step"
            else as_float(t.get("value"), t.path("value"))
        )
        stop = _tick(t, "stop", grid, last=True) if t.has("stop") else None
        if kind == "ramp" and stop is None:
            raise ScenarioError("a ramp needs 'stop', the time it reaches 'value' [s]", key=t.key)
        if stop is not None and stop <= start:
            raise ScenarioError(
                f"stop = {float(grid.time(stop)):g} s must be after time = {float(grid.time(start)):g} s",
                key=t.path("stop"),
            )
        out.append(EventSpec(variable=name, kind=kind, start=start, value=value, initial=initial, stop=stop, key=t.key))
    return tuple(out)
