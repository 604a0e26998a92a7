"""Read an FMU's model description once into a plain catalogue: the one reader every other part uses.

``read_catalogue(path)`` accepts a .fmu file or an extracted FMU directory (FMI 1.0, 2.0 or 3.0 descriptions
are read; instances need 2.0 or 3.0) and returns a :class:`Catalogue`: FMI version, instantiation token,
interfaces, every variable (name, value reference, type, causality, variability, initial, start, unit,
description), the continuous states with their derivatives, the number of event indicators, the default
experiment and the binary platforms. Problems (missing file, not an FMU, unreadable description) raise
PlantError naming the file.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from dcukf.plants.errors import PlantError

REAL_TYPES = ("Real", "Float64")


@dataclass(frozen=True)
class Variable:
    """One model variable. ``start`` is the text of the XML attribute (None when absent); ``unit`` falls back
    to the declared type's unit ('' when none); ``state`` is True for a continuous state."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    initial: str | None
    start: str | None
    unit: str
    description: str
    state: bool

    @property
    def real(self) -> bool:
        """A Real (FMI 2.0) / Float64 (FMI 3.0) variable: the only kind the instance layer reads and sets."""
        return self.type in REAL_TYPES


@dataclass(frozen=True)
class Derivative:
    """One entry of ModelStructure/Derivatives: the derivative variable and the state it is the derivative of
    (None when its ``derivative`` attribute names no variable)."""

    name: str
    value_reference: int
    state: str | None


@dataclass(frozen=True)
class Interface:
    """One interface of the FMU (Co-Simulation, Model Exchange or Scheduled Execution)."""

    model_identifier: str
    can_get_and_set_state: bool
    can_serialize_state: bool


@dataclass(frozen=True)
class Catalogue:
    """What an FMU's model description declares, read once (see :func:`read_catalogue`)."""

    path: Path
    fmi_version: str
    model_name: str
    token: str
    description: str
    generation_tool: str
    co_simulation: Interface | None
    model_exchange: Interface | None
    scheduled_execution: Interface | None
    variables: Mapping[str, Variable]
    derivatives: tuple[Derivative, ...]
    n_continuous_states: int
    n_event_indicators: int
    default_experiment: Mapping[str, float]
    platforms: tuple[str, ...]

    @property
    def label(self) -> str:
        """The FMU's file (or directory) name, as every message names it."""
        return self.path.name

    @property
    def major(self) -> int:
        """The FMI major version: 1, 2 or 3."""
        return int(self.fmi_version.split(".")[0])

    @property
    def states(self) -> tuple[str, ...]:
        """The continuous states, in the order of ModelStructure/Derivatives (the order of x in
        setContinuousStates / getDerivatives)."""
        return tuple(d.state for d in self.derivatives if d.state is not None)

    def names(self, causality: str) -> tuple[str, ...]:
        """Names of the variables with this causality, in model-description order."""
        return tuple(n for n, v in self.variables.items() if v.causality == causality)

    def real_names(self) -> tuple[str, ...]:
        """Names of the Real / Float64 variables, in model-description order."""
        return tuple(n for n, v in self.variables.items() if v.real)


def _check_file(path: Path) -> None:
    if not path.exists():
        raise PlantError(f"FMU file not found: {path}")
    if path.is_dir():
        if not (path / "modelDescription.xml").is_file():
            raise PlantError(f"'{path}' is a directory without modelDescription.xml, so it is not an extracted FMU")
        return
    if not zipfile.is_zipfile(path):
        raise PlantError(f"'{path}' is not an FMU: an FMU is a zip archive with a modelDescription.xml")
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if "modelDescription.xml" not in names:
        raise PlantError(f"'{path}' is not an FMU: the zip archive has no modelDescription.xml")
    for name in names:  # the entries fmpy refuses to extract (FMI: forward slashes, relative paths)
        if "\\" in name:
            raise PlantError(
                f"'{path}' is not a valid FMU: zip entry {name!r} uses backslashes; FMI requires "
                f"forward slashes (fmpy refuses to extract it)"
            )
        if name.startswith("/") or ":" in name or ".." in name.split("/"):
            raise PlantError(
                f"'{path}' is not a valid FMU: zip entry {name!r} is an absolute path, has a drive "
                f"letter or leaves the archive ('..'); entries must be relative paths inside the "
                f"FMU (fmpy refuses to extract it)"
            )


def _unit(v) -> str:
    if v.unit:
        return v.unit
    declared = v.declaredType
    return (getattr(declared, "unit", None) or "") if declared is not None else ""


def _interface(iface) -> Interface | None:
    if iface is None:
        return None
    return Interface(
        iface.modelIdentifier,
        bool(getattr(iface, "canGetAndSetFMUstate", False)),
        bool(getattr(iface, "canSerializeFMUstate", False)),
    )


def read_catalogue(path: str | os.PathLike) -> Catalogue:
    """The catalogue of the FMU at ``path`` (a .fmu file or an extracted FMU directory).

    Raises PlantError for a missing file, a file that is not an FMU (not a zip archive, no
    modelDescription.xml) or a model description fmpy cannot read.
    """
    import fmpy
    from fmpy import read_model_description

    p = Path(path)
    _check_file(p)
    try:
        md = read_model_description(str(p), validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions / lxml errors for broken descriptions
        raise PlantError(f"cannot read the modelDescription.xml of '{p}': {type(exc).__name__}: {exc}") from None
    derivatives = []
    for d in md.derivatives:
        state = getattr(d.variable, "derivative", None)
        derivatives.append(
            Derivative(d.variable.name, d.variable.valueReference, None if state is None else state.name)
        )
    states = {d.state for d in derivatives}
    variables = {
        v.name: Variable(
            v.name,
            int(v.valueReference),
            v.type or "",
            v.causality or "local",
            v.variability or "continuous",
            v.initial,
            None if v.start is None else str(v.start),
            _unit(v),
            v.description or "",
            v.name in states,
        )
        for v in md.modelVariables
    }
    de = md.defaultExperiment
    experiment = (
        {}
        if de is None
        else {
            key: float(getattr(de, attr))
            for key, attr in (
                ("start", "startTime"),
                ("stop", "stopTime"),
                ("step", "stepSize"),
                ("tolerance", "tolerance"),
            )
            if getattr(de, attr) is not None
        }
    )
    return Catalogue(
        path=p,
        fmi_version=md.fmiVersion,
        model_name=md.modelName or "",
        token=md.guid or "",
        description=md.description or "",
        generation_tool=md.generationTool or "",
        co_simulation=_interface(md.coSimulation),
        model_exchange=_interface(md.modelExchange),
        scheduled_execution=_interface(getattr(md, "scheduledExecution", None)),
        variables=variables,
        derivatives=tuple(derivatives),
        n_continuous_states=int(md.numberOfContinuousStates or 0),
        n_event_indicators=int(md.numberOfEventIndicators or 0),
        default_experiment=experiment,
        platforms=tuple(fmpy.supported_platforms(str(p))),
    )
