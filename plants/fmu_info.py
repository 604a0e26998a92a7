"""Human-readable summary of any FMU (ours or third-party): FMI version, interfaces, variables, parameters; and of
an SSP system (``.ssp`` / ``.ssd``): its components, connections and parameter values."""

from __future__ import annotations

import os

from dcukf.plants.fmi.catalogue import read_catalogue

_PARAMETER_CAUSALITIES = ("parameter", "structuralParameter", "calculatedParameter")


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]], indent: str = "  ") -> list[str]:
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]

    def line(cells):
        return indent + "  ".join(str(c).ljust(w) for c, w in zip(cells, widths)).rstrip()

    return [line(header), line(tuple("-" * w for w in widths))] + [line(r) for r in rows]


def describe(path: str | os.PathLike) -> str:
    """A multi-line description of the FMU at ``path`` (a .fmu file or an extracted FMU directory).

    Lists the FMI version, model name, interfaces (Co-Simulation / Model Exchange / Scheduled Execution with
    their model identifiers), binary platforms, default experiment, every variable (name, type, causality,
    variability, start, unit, description) and the parameters. Raises PlantError for a missing file or one
    that is not an FMU (from ``plants.fmi.read_catalogue``).
    """
    if str(path).lower().endswith((".ssp", ".ssd")):
        return describe_system(path)
    cat = read_catalogue(path)
    lines = [f"FMU: {cat.path}", f"FMI version: {cat.fmi_version}", f"Model name: {cat.model_name}"]
    if cat.description:
        lines.append(f"Description: {cat.description}")
    if cat.generation_tool:
        lines.append(f"Generation tool: {cat.generation_tool}")
    if cat.token:
        lines.append(f"{'GUID' if cat.major < 3 else 'Instantiation token'}: {cat.token}")
    interfaces = []
    for label, iface in (
        ("Co-Simulation", cat.co_simulation),
        ("Model Exchange", cat.model_exchange),
        ("Scheduled Execution", cat.scheduled_execution),
    ):
        if iface is not None:
            flags = []
            if iface.can_get_and_set_state:
                flags.append("get/set FMU state")
            if iface.can_serialize_state:
                flags.append("serialize FMU state")
            extra = f"; {', '.join(flags)}" if flags else ""
            interfaces.append(f"{label} (modelIdentifier {iface.model_identifier}{extra})")
    lines.append("Interfaces: " + ("; ".join(interfaces) if interfaces else "none declared"))
    if cat.path.is_file():
        lines.append("Platforms: " + (", ".join(cat.platforms) if cat.platforms else "none"))
    lines.append(f"Continuous states: {cat.n_continuous_states}, event indicators: {cat.n_event_indicators}")
    if cat.default_experiment:
        lines.append("Default experiment: " + ", ".join(f"{k} {v}" for k, v in cat.default_experiment.items()))

    variables = list(cat.variables.values())
    rows = [
        (v.name, v.type, v.causality, v.variability, "" if v.start is None else v.start, v.unit, v.description)
        for v in variables
    ]
    lines += ["", f"Variables ({len(rows)}):"]
    lines += _table(("name", "type", "causality", "variability", "start", "unit", "description"), rows)
    params = [
        (v.name, "" if v.start is None else v.start, v.unit, v.variability, v.description)
        for v in variables
        if v.causality in _PARAMETER_CAUSALITIES
    ]
    lines += ["", f"Parameters ({len(params)}):"]
    lines += _table(("name", "start", "unit", "variability", "description"), params) if params else ["  (none)"]
    return "\n".join(lines) + "\n"


def describe_system(path: str | os.PathLike) -> str:
    """A multi-line description of the SSP system at ``path`` (``plants.ssp.read_system``): its components
    (FMU, FMI version, states, direct feed-through), connections (with the factor and offset that apply and
    the unit) and the parameter values bound to each component. Raises PlantError as the reader does."""
    from dcukf.plants.ssp import read_system

    system = read_system(path)
    lines = [
        f"SSP system: {system.path}",
        f"Name: {system.name}",
        f"Default experiment: stop {system.stop_time}" if system.stop_time is not None else "Default experiment: none",
        "",
        f"Components ({len(system.components)}):",
    ]
    rows = [
        (
            c.name,
            c.source,
            c.catalogue.fmi_version,
            ", ".join(c.states) or "-",
            ", ".join(o for o, ins in c.feedthrough.items() if ins) or "-",
        )
        for c in system.components
    ]
    lines += _table(("name", "source", "FMI", "states", "feed-through outputs"), rows)
    rows = [(c.label, f"{c.factor:g}", f"{c.offset:g}", c.unit) for c in system.connections]
    lines += ["", f"Connections ({len(rows)}):"]
    lines += _table(("start -> end", "factor", "offset", "unit"), rows) if rows else ["  (none)"]
    rows = [
        (f"{c.name}.{p}", f"{v:g}", c.catalogue.variables[p].unit)
        for c in system.components
        for p, v in c.parameters.items()
    ]
    lines += ["", f"Parameters ({len(rows)}):"]
    lines += _table(("name", "value", "unit"), rows) if rows else ["  (none)"]
    return "\n".join(lines) + "\n"
