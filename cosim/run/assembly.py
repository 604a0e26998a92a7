"""Turn a validated ``Scenario`` into the pieces the master runs: the truth FMU, the filter's process and
sensor models, the link model and one node-block factory per estimator (``RunSetup``)."""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata as md
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from dcukf.blocks.estimators import build_estimator, build_group
from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.sensors import SensorModel, SharedOutputs
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.core.links import LinkState, NetworkLinks
from dcukf.cosim.core.topology import Topology
from dcukf.cosim.run.resolve import model_f, model_h
from dcukf.cosim.run.threads import blas_limited
from dcukf.cosim.run.wiring import link_model_for, node_configs_for, switching_rule, topology_for
from dcukf.cosim.config.schema import Scenario, Sensor
from dcukf.logs.units import UNITS_KEY, format_units

_VERSIONED = ("dcukf", "fmpy", "numpy", "scipy", "control", "mcap", "orjson", "zstandard")


def versions() -> dict[str, str]:
    """Installed versions of dcukf and its main dependencies."""
    out = {}
    for name in _VERSIONED:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def truth_fmu(scenario: Scenario) -> Path:
    """The Co-Simulation FMU of the truth: a built-in plant (built on first use) or the scenario's file; for an
    SSP system its ``.ssp`` / ``.ssd`` file (the run's provenance names it and its hash)."""
    plant = scenario.plant
    if plant.ssp is not None:
        return Path(plant.ssp)
    if plant.builtin is not None:
        from dcukf.plants.build import build_fmu

        return build_fmu(plant.builtin, fmi_version=plant.fmi_version)
    return Path(plant.fmu)


def variable_units(fmu_path: Path, names) -> dict[str, str]:
    """name -> unit of the FMU variables ``names`` that declare a unit (its modelDescription.xml); empty for an
    SSP system (``.ssp`` / ``.ssd``: its components' units are not collected yet)."""
    from dcukf.plants.fmi import read_catalogue

    if fmu_path.suffix.lower() in (".ssp", ".ssd"):
        return {}
    variables = read_catalogue(fmu_path).variables
    return {n: variables[n].unit for n in names if n in variables and variables[n].unit}


def scenario_units(scenario: Scenario) -> dict[str, str]:
    """The units of ``scenario``'s states (its truth FMU's declarations; see ``RunSetup.units``)."""
    return variable_units(truth_fmu(scenario), scenario.plant.state)


def system_plant(scenario: Scenario, batch: int, outputs: tuple[str, ...]):
    """The truth of an SSP-system plant: B runs of its components coupled as ``[plant]`` says
    (``cosim.core.coupling``)."""
    from dcukf.cosim.core.coupling import SystemPlant, plan_coupling
    from dcukf.plants.ssp import read_system

    pl = scenario.plant
    system = read_system(pl.ssp)
    plan = plan_coupling(system, pl.coupling, pl.order, dict(pl.steps))
    return SystemPlant(
        system,
        plan,
        batch,
        scenario.delta,
        states=pl.state,
        initial=pl.initial_state,
        noise=pl.noise_names,
        inputs=dict(pl.inputs),
        outputs=outputs,
        parameters=dict(pl.parameters),
    )


def process_model(scenario: Scenario, fmu_path: Path) -> ProcessModel:
    """The filter's process model over one base period Δ: the registered kind ``scenario.model.kind``
    (``blocks.models.registry``) built from the scenario's model section."""
    from dcukf.blocks.models.registry import ModelInputs, build_process_model

    m, plant = scenario.model, scenario.plant
    f = None
    if m.get("f") is not None:  # a python vector field: tried once at the initial estimate
        f = model_f(m)
        _check_python_f(scenario, f, dict(m.parameters))
    inputs = ModelInputs(
        dt=float(scenario.delta),
        Q=m.Q,
        substeps=m.substeps,
        parameters=m.parameters,
        state_names=plant.state,
        input_names=tuple(plant.inputs),
        plant=plant.spec,
        values=m.values,
        f=f,
        fmu=fmu_path,
        name=m.get("f", ""),
        comminution=m.comminution,
    )
    return build_process_model(m.kind, inputs)


def _probe_point(scenario: Scenario) -> tuple[np.ndarray, np.ndarray | None]:
    """The default initial estimate (1, n) and the known inputs (1, n_u) or None: where f and h are tried."""
    x = np.asarray(scenario.estimates[0].mean, dtype=np.float64)[None, :]
    u = np.array([list(scenario.plant.inputs.values())], dtype=np.float64) if scenario.plant.inputs else None
    return x, u


def _check_python_f(scenario: Scenario, f: Callable, params: Mapping[str, float]) -> None:
    """Call the python model's f once at the initial estimate so a wrong signature or shape fails here."""
    x, u = _probe_point(scenario)
    key, n = "model.f", scenario.n
    try:
        dx = np.asarray(f(x, u, None, params), dtype=np.float64)
    except Exception as exc:
        raise ScenarioError(
            f"'{scenario.model.get('f')}' failed when called as f(x (1, {n}), u, None, params) at the "
            f"initial estimate: {type(exc).__name__}: {exc}",
            key=key,
        ) from None
    if dx.shape != (1, n):
        raise ScenarioError(
            f"'{scenario.model.get('f')}' returned shape {dx.shape} for x of shape (1, {n}); f(x, u, w, "
            f"params) must return dx/dt with the shape of x (..., n)",
            key=key,
        )
    if not np.all(np.isfinite(dx)):
        raise ScenarioError(
            f"'{scenario.model.get('f')}' returned non-finite values {dx[0].tolist()} at the initial estimate", key=key
        )


def _python_h(scenario: Scenario, sensor: Sensor) -> Callable[[np.ndarray], np.ndarray]:
    """The python model's h restricted to the sensor's outputs, (..., n) -> (..., p); checked once."""
    m = scenario.model
    h, params, outs = model_h(m), dict(m.parameters), sensor.outputs

    def hs(x: np.ndarray) -> np.ndarray:
        vals = h(x, params)
        lead = np.shape(x)[:-1]
        return np.stack([np.broadcast_to(np.asarray(vals[o], dtype=np.float64), lead) for o in outs], axis=-1)

    x, _ = _probe_point(scenario)
    try:
        vals = h(x, params)
    except Exception as exc:
        raise ScenarioError(
            f"'{m.get('h')}' failed when called as h(x (1, {scenario.n}), params) at the initial "
            f"estimate: {type(exc).__name__}: {exc}",
            key="model.h",
        ) from None
    if not isinstance(vals, Mapping):
        raise ScenarioError(
            f"'{m.get('h')}' returned {type(vals).__name__}; h(x, params) must return a mapping "
            f"{{output name: array (...,)}}",
            key="model.h",
        )
    missing = [o for o in outs if o not in vals]
    if missing:
        raise ScenarioError(
            f"'{m.get('h')}' gives no value for {missing} (sensor '{sensor.name}' measures "
            f"{list(outs)}); it returned {sorted(map(str, vals))}",
            key="model.h",
        )
    try:
        y = hs(x)
    except ValueError as exc:
        raise ScenarioError(
            f"'{m.get('h')}': the values for {list(outs)} do not have the leading shape (1,) of x "
            f"(1, {scenario.n}): {exc}",
            key="model.h",
        ) from None
    if not np.all(np.isfinite(y)):
        raise ScenarioError(
            f"'{m.get('h')}' returned non-finite values {y[0].tolist()} for {list(outs)} at the initial estimate",
            key="model.h",
        )
    return hs


def _python_family(scenario: Scenario, outputs: Sequence[str]) -> dict:
    """The python model's h as one family: every sensor of the model reads columns of one vectorized function
    (``blocks.sensors.SharedOutputs``, all outputs h returns, in name order), so a node group evaluates it once
    for all the nodes of a signature group instead of once per sensor. h declares it is vectorized by its
    contract (``h(x (..., n), params) -> {name: (...,)}``) and by returning, at two points, an array with that
    leading shape for every output; otherwise (or with names that are not strings) {}: h is called per sensor.
    """
    m = scenario.model
    h, params = model_h(m), dict(m.parameters)
    x = np.repeat(_probe_point(scenario)[0], 2, axis=0)
    try:
        vals = h(x, params)
        names = tuple(sorted(vals))
        if not all(isinstance(k, str) and np.shape(vals[k]) == (2,) for k in names):
            return {}
    except Exception:  # _python_h reports a failing h at one point; a plain h here
        return {}

    def every(x: np.ndarray, names=names) -> np.ndarray:
        vals = h(x, params)
        return np.stack([np.asarray(vals[k], dtype=np.float64) for k in names], axis=-1)

    key = ("python model h", m.get("h"), str(m.base_dir), tuple(sorted(params.items())))
    return {"shared": SharedOutputs(key, every, len(names)), "columns": tuple(names.index(o) for o in outputs)}


def fmu_output_model(scenario: Scenario, fmu_path: Path, model: ProcessModel):
    """The Model Exchange FMU that evaluates the sensors' h on an FMU file, or None when no sensor needs it.

    Model kind ``fmu``: the process model itself. A ``python`` model without ``h`` on a Model Exchange FMU:
    a separate instance (the caller closes it). Built-in plants use their twin's h, linear models C.
    """
    from dcukf.blocks.models.fmu import FMUModel

    m, plant = scenario.model, scenario.plant
    if plant.spec is not None or not plant.model_exchange:
        return None
    if isinstance(model, FMUModel):
        return model
    if m.kind != "python" or m.get("h") is not None:
        return None
    from dcukf.blocks.errors import BlockError

    try:
        return FMUModel(
            fmu_path,
            float(scenario.delta),
            np.zeros((plant.n, plant.n)),
            states=plant.state,
            inputs=tuple(plant.inputs),
            params=dict(m.parameters),
            instance_name="dcukf_sensor_model",
        )
    except BlockError as exc:
        raise ScenarioError(
            f"a python model without h evaluates the sensors through the FMU's Model Exchange "
            f"interface, which failed: {exc}; plant.state must be the FMU's continuous states, "
            f"or give model.h",
            key="model.h",
        ) from None


def sensor_model(scenario: Scenario, sensor: Sensor, fmu=None) -> SensorModel:
    """The filter's model of one sensor: its outputs as functions of the state, and R = diag(std^2).

    ``fmu``: the ``FMUModel`` from ``fmu_output_model`` whose outputs give h when no other h applies.
    """
    m, plant = scenario.model, scenario.plant
    if m.get("C") is not None:  # output rows C (a linear model)
        return SensorModel.linear(sensor.name, np.stack([m.get("C")[o] for o in sensor.outputs]), sensor.R)
    if m.get("h") is not None:  # a python h
        return SensorModel(
            sensor.name, _python_h(scenario, sensor), sensor.R, **_python_family(scenario, sensor.outputs)
        )
    if plant.spec is not None:
        return SensorModel.from_plant(plant.spec, sensor.outputs, sensor.R, name=sensor.name, params=m.parameters)
    if fmu is not None:
        from dcukf.blocks.errors import BlockError

        outs = sensor.outputs
        try:
            fmu.check_outputs(outs)
        except BlockError as exc:
            raise ScenarioError(f"sensor '{sensor.name}': {exc}", key="sensors") from None
        u = _probe_point(scenario)[1]
        u = None if u is None else u[0]
        return SensorModel(sensor.name, lambda x, outs=outs, u=u: fmu.outputs(x, outs, u), sensor.R)
    raise ScenarioError(
        f"sensor '{sensor.name}': the '{m.kind}' model gives no measurement function for "
        f"{plant.label}; give model.h (python) or linear C rows",
        key="sensors",
    )


@dataclass
class EstimatorSetup:
    """One estimator of the scenario: ``build(B)`` makes its node group (``blocks.estimators.group``: every
    node of the estimator, vectorized) for a batch of B runs; ``build_blocks(B)`` its node blocks, one per
    node, stepped through their ports (the HELICS engine's filter federates, ``dcukf check``'s probes). Both
    start from the scenario's initial estimates, or from ``x0`` {node: (B, n)} and ``P0`` {node: (B, n, n)}
    when given (with the key 0 for a centralized estimator)."""

    name: str
    kind: str
    build: Callable[[int], object]
    build_blocks: Callable[[int], list]
    switch_rule: str | None = None  # the weight rule recomputed per tick on a time-varying graph


@dataclass
class NetworkSetup:
    """The links of the scenario (link model and outages), bound per batch."""

    model: NetworkLinks
    topology: Topology | None = None  # a time-varying graph (None: static, every node present)

    @property
    def graph(self):
        return self.model.graph

    def start(self, batch: int, rngs) -> LinkState:
        return self.model.start(rngs)

    def masks(self, state: LinkState, tick: int) -> dict[tuple[int, int], np.ndarray]:
        return state.masks(tick)

    def directed_links(self) -> tuple[tuple[int, int], ...]:
        return self.model.links


@dataclass
class RunSetup:
    """Everything static about a scenario's runs (built once per process, reused by every batch)."""

    scenario: Scenario
    fmu_path: Path
    model: ProcessModel
    sensor_models: dict[str, SensorModel]
    network: NetworkSetup
    estimators: list[EstimatorSetup] = field(default_factory=list)
    extra_models: list = field(default_factory=list, repr=False)  # e.g. an FMU instance evaluating h
    _plants: dict[int, object] = field(default_factory=dict, repr=False)

    def plant(self, batch: int):
        """The truth's B FMU instances, created once per batch size and reused (``FmuPlant.reset``)."""
        from dcukf.cosim.core.plant_driver import FmuPlant

        if batch not in self._plants:
            pl = self.scenario.plant
            if pl.ssp is not None:
                self._plants[batch] = system_plant(self.scenario, batch, self.output_names)
                return self._plants[batch]
            self._plants[batch] = FmuPlant(
                self.fmu_path,
                batch,
                self.scenario.delta,
                states=pl.state,
                initial=pl.initial_state,
                noise=pl.noise_names,
                inputs=dict(pl.inputs),
                outputs=self.output_names,
                parameters=dict(pl.parameters),
            )
        return self._plants[batch]

    def close(self) -> None:
        """Free the cached FMU instances and the filter model's resources."""
        for plant in self._plants.values():
            plant.close()
        self._plants.clear()
        for obj in (self.model, *self.extra_models):
            close = getattr(obj, "close", None)
            if close is not None:
                close()
        self.extra_models.clear()

    @cached_property
    def output_names(self) -> tuple[str, ...]:
        """Every FMU output a sensor reads, first-use order."""
        out: list[str] = []
        for s in self.scenario.sensors:
            out.extend(o for o in s.outputs if o not in out)
        return tuple(out)

    @cached_property
    def sensors(self) -> list["SensorSetup"]:
        cols = {o: i for i, o in enumerate(self.output_names)}
        return [SensorSetup(s, [cols[o] for o in s.outputs]) for s in self.scenario.sensors]

    def sensors_by_node(self) -> dict[int, list["SensorSetup"]]:
        out: dict[int, list[SensorSetup]] = {v: [] for v in self.scenario.nodes}
        for s in self.sensors:
            out[s.node].append(s)
        return {v: ss for v, ss in out.items() if ss}

    @cached_property
    def x0_chol(self) -> np.ndarray:
        """A factor of the true initial-state covariance (``Gaussian.chol``), computed once."""
        return self.scenario.initial.chol

    # --- what the tick loop needs (it reads no scenario key itself) ------------------------------------
    @property
    def ticks(self) -> int:
        """T: the base ticks of a run (tick 0 is the initial state)."""
        return self.scenario.grid.ticks

    @property
    def n(self) -> int:
        """The state dimension."""
        return self.scenario.n

    @property
    def log_level(self) -> str:
        """The scenario's log level (``full``, ``estimates``, ``none``, or ``level/K``)."""
        return self.scenario.log

    @property
    def metrics(self):
        """The scenario's ``[metrics]`` (divergence threshold, steady-state start, invisible subspace)."""
        return self.scenario.metrics

    @property
    def priors(self) -> Mapping[int, object]:
        """Node id -> its initial estimate (``Gaussian``; key 0: the default)."""
        return self.scenario.estimates

    def streams(self, runs, chunk: int | None = None):
        """The random streams of a batch of ``runs`` (``cosim.run.streams.RunStreams``): initial states, process
        and sensor noise drawn ``chunk`` ticks at a time, link and topology generators."""
        from dcukf.cosim.run.streams import CHUNK, RunStreams

        sc = self.scenario
        return RunStreams(
            sc.seed,
            runs,
            self.ticks,
            x0_mean=np.asarray(sc.initial.mean, dtype=np.float64),
            x0_chol=self.x0_chol,
            process_std=sc.plant.noise_std,
            sensor_std=[s.std for s in self.sensors],
            chunk=CHUNK if chunk is None else chunk,
        )

    def scenario_events(self):
        """The scenario's timed ``[[events]]`` as a manipulator (``cosim.run.events.ScenarioEvents``)."""
        from dcukf.cosim.run.events import ScenarioEvents

        return ScenarioEvents(self.scenario.events, self.scenario.delta, self.ticks)

    def manipulators(self, streams, estimators, tables):
        """The manipulators of a batch (``cosim.run.manipulators``): the timed events, and the time-varying
        graph, if any, over the (spec, group) ``estimators`` and their neighbour ``tables`` (name ->
        ``NeighbourTable``)."""
        from dcukf.cosim.run.manipulators import Manipulators

        parts = [self.scenario_events()]
        if self.network.topology is not None:
            from dcukf.cosim.run.topology_schedule import TopologySchedule

            parts.append(
                TopologySchedule(self.network.topology, streams.topology, estimators, tables, self.priors, self.ticks)
            )
        return Manipulators(parts)

    def known_inputs(self, batch: int) -> np.ndarray:
        """Known inputs u (B, n_u), constant over the run (the filter's input port)."""
        u = np.array(list(self.scenario.plant.inputs.values()), dtype=np.float64)
        return np.broadcast_to(u, (batch, u.size)).copy()

    # --- provenance -----------------------------------------------------------------------------------
    @property
    def scenario_filename(self) -> str:
        return self.scenario.path.name if self.scenario.path else f"{self.scenario.name}.toml"

    @cached_property
    def fmu_sha256(self) -> str:
        return sha256_file(self.fmu_path)

    @cached_property
    def units(self) -> dict[str, str]:
        """Unit of every state and sensor output, as the truth FMU's model description declares it (for a
        built-in plant the twin's ``SPEC``, from which its FMU is built); names without a unit are left out."""
        return variable_units(self.fmu_path, (*self.scenario.plant.state, *self.output_names))

    def metadata(self, run: int) -> dict[str, str]:
        """The MCAP metadata record of run ``run`` (all values str)."""
        meta = {
            "scenario": self.scenario.name,
            "scenario_file": self.scenario_filename,
            "scenario_sha256": self.scenario.hash,
            "seed": str(self.scenario.seed),
            "run": str(run),
            "runs": str(self.scenario.runs),
            "base_period": str(self.scenario.delta),
            "ticks": str(self.scenario.grid.ticks),
            "states": ",".join(self.scenario.plant.state),
            "estimators": ",".join(e.name for e in self.estimators),
            # the FMU by file name and content, never by its folder: the same run logs the same bytes anywhere
            f"fmu.{self.fmu_path.name}.sha256": self.fmu_sha256,
            "overrides": repr(dict(self.scenario.overrides)),
        }
        if self.units:
            meta[UNITS_KEY] = format_units(self.units)
        meta.update({f"version.{k}": v for k, v in versions().items()})
        return meta


@dataclass
class SensorSetup:
    """A scenario sensor and the columns of its outputs in the plant driver's output vector."""

    spec: Sensor
    columns: list[int]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def node(self) -> int:
        return self.spec.node

    @property
    def p(self) -> int:
        return self.spec.p

    @property
    def std(self) -> np.ndarray:
        return self.spec.std

    @property
    def outputs(self) -> tuple[str, ...]:
        return self.spec.outputs

    def samples_at(self, tick: int) -> bool:
        return self.spec.samples_at(tick)


def assemble(scenario: Scenario) -> RunSetup:
    """Build the ``RunSetup`` of ``scenario`` (FMU built or located, models, estimator factories)."""
    fmu_path = truth_fmu(scenario)
    try:  # the models' own checks name the key; the file is the scenario's
        model = process_model(scenario, fmu_path)
        fmu_h = fmu_output_model(scenario, fmu_path, model)
        sensors = {s.name: sensor_model(scenario, s, fmu_h) for s in scenario.sensors}
    except ScenarioError as exc:
        raise exc.at(file=scenario.path or "<scenario>") from None
    setup = RunSetup(
        scenario=scenario,
        fmu_path=fmu_path,
        model=model,
        sensor_models=sensors,
        network=NetworkSetup(link_model_for(scenario), topology_for(scenario) if scenario.network.switching else None),
        extra_models=[fmu_h] if fmu_h is not None and fmu_h is not model else [],
    )
    configs = node_configs_for(scenario)

    for spec in scenario.estimators:

        def build(batch: int, x0=None, P0=None, spec=spec, factory=build_group):
            if x0 is None or P0 is None:
                x0, P0 = scenario.initial_estimates(batch)
            return factory(
                spec.kind, nodes=configs, model=model, sensors=sensors, x0=x0, P0=P0, options=dict(spec.options)
            )

        setup.estimators.append(
            EstimatorSetup(
                spec.name,
                spec.kind,
                build,
                functools.partial(build, factory=build_estimator),
                switching_rule(scenario, spec.options),
            )
        )
    return setup


@blas_limited  # the builds factorize n x n matrices (subspace: SVDs); in the campaign's process too
def check_options(setup: RunSetup) -> None:
    """Build every estimator once for B = 1 so option errors surface before anything runs."""
    for e in setup.estimators:
        try:
            e.build(1)
        except Exception as exc:
            from dcukf.blocks.errors import BlockError

            if isinstance(exc, BlockError):
                raise ScenarioError(
                    f"estimator '{e.name}' ({e.kind}): {exc}", key="estimators", file=setup.scenario.path
                ) from None
            raise
