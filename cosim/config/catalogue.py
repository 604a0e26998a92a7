"""Variable catalogues: what a plant (built-in, or any FMU file) exposes by role (outputs, inputs, parameters,
continuous states), so the scenario parser validates every variable name with a suggestion."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dcukf.cosim.config.values import as_float, as_str
from dcukf.errors import unknown
from dcukf.cosim.errors import ScenarioError

#: Co-Simulation parameter of the built-in FMUs beyond the plant parameters (internal RK4 step, s).
BUILTIN_EXTRA_PARAMS = ("max_step",)
_REAL = ("Real", "Float64")


@dataclass
class Var:
    causality: str
    variability: str
    type: str
    start: object
    state: bool = False  # a continuous state (target of a derivative)


@dataclass
class Catalogue:
    """What variables the plant exposes, by role, for validation with suggestions."""

    label: str
    variables: dict[str, Var]
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    parameters: tuple[str, ...]
    states: tuple[str, ...]  # continuous states (FMU) or the spec states (built-in)
    noise: tuple[str, ...]  # valid process-noise inputs
    known_inputs: tuple[str, ...]  # valid known inputs
    model_exchange: bool
    fmi_version: int
    builtin: bool
    positive: tuple[str, ...] = ()  # parameters valid only > 0
    event_indicators: int = 0  # FMU event indicators (state events the 'fmu' model cannot handle)

    def parameter_starts(self) -> dict[str, float]:
        """Start values of the Real parameters (the FMU's defaults)."""
        out = {}
        for nm in self.parameters:
            v = self.variables[nm]
            if v.type in _REAL and v.start is not None:
                try:
                    out[nm] = float(v.start)
                except (TypeError, ValueError):
                    pass
        return out

    def value(self, name: str, v: object, key: str) -> float:
        """The number ``v`` for variable ``name`` (> 0 where the plant declares it positive)."""
        if name in self.positive:
            return as_float(v, key, positive=True)
        return as_float(v, key)

    def check(self, name: object, role: str, key: str) -> str:
        """Validate variable ``name`` for ``role`` (output | noise | input | parameter | state | me_state)."""
        name = as_str(name, key)
        valid = {
            "output": self.outputs,
            "noise": self.noise,
            "input": self.known_inputs,
            "parameter": self.parameters,
            "state": self.states if self.builtin else tuple(self.variables),
            "me_state": self.states,
        }[role]
        need = {
            "output": "an output",
            "noise": "an input",
            "input": "an input",
            "parameter": "a parameter",
            "state": "a Real variable",
            "me_state": "a continuous state",
        }[role]
        why = {
            "output": "sensors read outputs",
            "noise": "process noise enters through inputs",
            "input": "known inputs are inputs",
            "parameter": "only parameters are set as parameters",
            "state": "the state is read as Real values",
            "me_state": "the 'fmu' model propagates the FMU's continuous states",
        }[role]
        if name in valid:
            var = self.variables.get(name)
            if var is not None and not self.builtin and var.type not in _REAL:
                raise ScenarioError(
                    f"{self.label}: variable '{name}' has type {var.type}; dcukf sets and reads "
                    f"Real (FMI 2) / Float64 (FMI 3) variables only",
                    key=key,
                )
            return name
        if name not in self.variables:
            raise ScenarioError(unknown(name, valid, "FMU variable"), key=key)
        var = self.variables[name]
        raise ScenarioError(
            f"{self.label}: '{name}' is not {need} ({why}); it has causality '{var.causality}', "
            f"variability '{var.variability}'{' and is a continuous state' if var.state else ''}; "
            f"valid here: {', '.join(valid) if valid else '(none)'}",
            key=key,
        )


def builtin_catalogue(name: str, fmi_version: int) -> Catalogue:
    from dcukf.plants.registry import builtin_plants

    spec = builtin_plants()[name]
    var: dict[str, Var] = {}
    for v in spec.states:
        var[v.name] = Var("output", "continuous", "Real", v.default, True)
    for c in spec.channels:
        var[c.name] = Var("output", "continuous", "Real", None)
    for p in (*(p.name for p in spec.params), *BUILTIN_EXTRA_PARAMS):
        var[p] = Var("parameter", "tunable", "Real", 0.0)
    for u in (*(u.name for u in spec.inputs), *spec.noise_names):
        var[u] = Var("input", "continuous", "Real", 0.0)
    return Catalogue(
        label=f"built-in plant '{name}'",
        variables=var,
        outputs=spec.channel_names,
        inputs=tuple(u.name for u in spec.inputs) + spec.noise_names,
        parameters=tuple(p.name for p in spec.params) + BUILTIN_EXTRA_PARAMS,
        states=spec.state_names,
        noise=spec.noise_names,
        known_inputs=tuple(u.name for u in spec.inputs),
        model_exchange=True,
        fmi_version=fmi_version,
        builtin=True,
        positive=tuple(p.name for p in spec.params if p.positive) + BUILTIN_EXTRA_PARAMS,
    )


def fmu_catalogue(path: Path, key: str) -> Catalogue:
    """An FMU file's catalogue (``plants.fmi.read_catalogue``); errors for a missing file, a non-FMU, no binary
    for this platform or no Co-Simulation interface name ``key``."""
    import fmpy

    from dcukf.plants.errors import PlantError
    from dcukf.plants.fmi import read_catalogue

    if not path.exists():
        raise ScenarioError(f"FMU file not found: {path} (paths are relative to the scenario file)", key=key)
    try:
        fmu = read_catalogue(path)
    except PlantError as exc:
        raise ScenarioError(str(exc), key=key) from None
    if fmpy.platform not in fmu.platforms:
        has = ", ".join(fmu.platforms) if fmu.platforms else "no binaries"
        hint = " (it carries C sources: compile it with `fmpy compile`)" if "c-code" in fmu.platforms else ""
        raise ScenarioError(
            f"FMU {path.name} has no binary for this platform ({fmpy.platform}); it has: {has}{hint}", key=key
        )
    if fmu.co_simulation is None:
        raise ScenarioError(
            f"FMU {path.name} has no Co-Simulation interface; the plant (the truth) is stepped as a Co-Simulation FMU",
            key=key,
        )
    var = {n: Var(v.causality, v.variability, v.type, v.start, v.state) for n, v in fmu.variables.items()}
    inputs = fmu.names("input")
    return Catalogue(
        label=f"FMU {path.name}",
        variables=var,
        outputs=fmu.names("output"),
        inputs=inputs,
        parameters=fmu.names("parameter"),
        states=fmu.states,
        noise=inputs,
        known_inputs=inputs,
        model_exchange=fmu.model_exchange is not None,
        fmi_version=fmu.major,
        builtin=False,
        event_indicators=fmu.n_event_indicators,
    )


def system_catalogue(system) -> Catalogue:
    """An SSP system's catalogue (``plants.ssp.System``): every component variable as ``component.variable``;
    the inputs no connection drives are its known and noise inputs; the states are the components' continuous
    states (``System.states``); ``model_exchange`` when every component has a Model Exchange interface (the
    ``fmu`` process model is then the composed system, ``blocks.models.system``)."""
    var: dict[str, Var] = {}
    for c in system.components:
        for n, v in c.catalogue.variables.items():  # a bound parameter starts at its bound value
            start = repr(c.parameters[n]) if n in c.parameters else v.start
            var[f"{c.name}.{n}"] = Var(v.causality, v.variability, v.type, start, v.state)
    driven = {f"{c.end[0]}.{c.end[1]}" for c in system.connections}
    inputs = tuple(n for n, v in var.items() if v.causality == "input")
    free = tuple(n for n in inputs if n not in driven)
    return Catalogue(
        label=f"SSP system {system.path.name}",
        variables=var,
        outputs=tuple(n for n, v in var.items() if v.causality == "output"),
        inputs=inputs,
        parameters=tuple(n for n, v in var.items() if v.causality == "parameter"),
        states=system.states,
        noise=free,
        known_inputs=free,
        model_exchange=all(c.catalogue.model_exchange is not None for c in system.components),
        fmi_version=min(c.catalogue.major for c in system.components),
        builtin=False,
    )
