"""The scenario schema: frozen dataclasses holding a validated scenario (``docs/scenarios.md``).

Data only: nothing here builds a runtime object or imports filter code. A parsed scenario leaves the few
values that are derived from code (combination weights, the process-noise Q) as None;
``dcukf.cosim.run.resolve`` fills them. Estimator, process-model and link-model kinds and their own keys are
kept as written (kind strings and raw tables): their registries (``blocks.estimators``, ``blocks.models``,
``cosim.core.links``) decide what is valid, and ``resolve`` checks them against those declarations.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from dcukf.cosim.config.engine import EngineSpec
from dcukf.cosim.config.values import as_choice, as_int
from dcukf.errors import unknown
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.grid import Grid, positive_fraction
from dcukf.cosim.errors import ScenarioError, warn_scenario

#: how the prediction uses the m sub-steps (blocks.models.comminution.COMMINUTIONS; the first is the default)
COMMINUTIONS = ("per_substep", "per_period")
LOG_LEVELS = ("full", "estimates", "none")


def as_log_level(v: object, key: str) -> str:
    """A log level: ``full``, ``estimates`` or ``none``, or ``full/K`` / ``estimates/K`` (every K-th tick,
    K >= 1 an integer); see docs/log-format.md ("Log levels")."""
    if isinstance(v, str) and "/" in v:
        base, _, every = v.partition("/")
        as_choice(base, key, LOG_LEVELS[:2])
        if not every.isdigit() or int(every) < 1:
            raise ScenarioError(
                f"'{v}': the part after '/' must be a whole number of ticks >= 1 (e.g. "
                f"'{base}/10' logs every 10th tick)",
                key=key,
            )
        return f"{base}/{int(every)}"
    return as_choice(v, key, LOG_LEVELS)


WEIGHT_RULES = ("metropolis", "uniform", "matrix")
#: Upper bounds that keep a typo from asking for the impossible (the memory a campaign needs is checked on
#: top of these when it starts).
MAX_RUNS = 10_000_000
MAX_TICKS = 100_000_000


def frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Plant:
    """The truth. Exactly one of ``builtin`` (plant name), ``fmu`` (absolute path) and ``ssp`` (absolute path of
    an SSP system: an ``.ssp`` archive or an ``.ssd`` beside its FMUs) is set.

    ``parameters``: values set on the FMU (only those the scenario gives). ``inputs``: known constant inputs
    u. ``noise``: process-noise input -> std (ordered; empty: no process noise). ``state``: the variables
    forming the true state x (n,). ``initial_state``: the variables that receive x0 before initialization (the
    state variables themselves unless the scenario names others, e.g. parameters of an FMU whose states have
    no start value). ``outputs``: every output variable a sensor may read. ``continuous_states``: the FMU's
    continuous states (a built-in plant's states); ``event_indicators``: its count of state-event indicators.
    An SSP system names every variable ``component.variable``; ``coupling`` (``gauss_seidel`` | ``jacobi``),
    ``order`` (the declared Gauss-Seidel order, or None: derived) and ``steps`` ({component: communication step
    as a multiple of the base period}, 1 where not given) say how it is co-simulated (``cosim.core.coupling``).
    """

    builtin: str | None
    fmu: Path | None
    fmi_version: int
    parameters: Mapping[str, float]
    inputs: Mapping[str, float]
    noise: Mapping[str, float]
    state: tuple[str, ...]
    initial_state: tuple[str, ...]
    outputs: tuple[str, ...]
    model_exchange: bool
    continuous_states: tuple[str, ...] = ()
    event_indicators: int = 0
    ssp: Path | None = None
    coupling: str = "gauss_seidel"
    order: tuple[str, ...] | None = None
    steps: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def n(self) -> int:
        return len(self.state)

    @property
    def label(self) -> str:
        if self.ssp is not None:
            return f"SSP system '{self.ssp.name}'"
        return f"built-in plant '{self.builtin}'" if self.builtin else f"FMU '{self.fmu}'"

    @property
    def spec(self):
        """The built-in ``PlantSpec`` (None for an FMU file)."""
        if self.builtin is None:
            return None
        from dcukf.plants.registry import get_plant

        return get_plant(self.builtin)

    @property
    def noise_names(self) -> tuple[str, ...]:
        return tuple(self.noise)

    @property
    def noise_std(self) -> np.ndarray:
        """(n_w,) process-noise std per noise input, ``noise`` order."""
        return np.array(list(self.noise.values()), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class ModelSpec:
    """The filter's process model as the scenario gives it (``[model]``).

    ``kind``: a registered process-model kind (``blocks.models.registry``; checked, with its own keys, by
    ``dcukf.cosim.run.resolve``). The keys every kind shares: ``substeps`` m CUKF sub-steps per base period;
    ``comminution`` how the prediction uses them, ``per_substep`` (fresh sigma points and the sub-step noise
    every sub-step, Appendix A) or ``per_period`` (points carried through all sub-steps, Q once); ``Q`` (n, n)
    the discrete process-noise covariance per base period (given, or derived when the scenario is resolved:
    ``Q_source`` says how; None in a parsed, unresolved scenario); ``parameters`` the parameter values the
    model uses (plant defaults, plant values, model overrides). ``values``: the kind's own keys, as written in
    a parsed scenario, validated by the kind's declaration (every declared key, defaults filled) once
    resolved. ``base_dir``: where python entry points are looked for first.
    """

    kind: str
    substeps: int
    Q: np.ndarray | None
    Q_source: str
    parameters: Mapping[str, float]
    values: Mapping[str, Any] = field(default_factory=dict)
    base_dir: Path | None = None
    comminution: str = COMMINUTIONS[0]

    def get(self, key: str, default: Any = None) -> Any:
        """The kind's own key ``key`` (e.g. a linear model's ``C``), or ``default``."""
        v = self.values.get(key, default)
        return default if v is None else v


@dataclass(frozen=True, eq=False)
class Gaussian:
    """A Gaussian: ``mean`` (n,), ``cov`` (n, n) symmetric (positive semidefinite; zero: deterministic)."""

    mean: np.ndarray
    cov: np.ndarray

    @property
    def chol(self) -> np.ndarray:
        """A factor L with L L^T = cov (Cholesky if definite, else from the eigen-decomposition)."""
        try:
            return np.linalg.cholesky(self.cov)
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(self.cov)
            return V * np.sqrt(np.clip(w, 0.0, None))


@dataclass(frozen=True, eq=False)
class Sensor:
    """One sensor: measures ``outputs`` (p,) of the plant at node ``node`` with noise std ``std`` (p,), every
    ``every`` base ticks from tick ``offset`` (period ``period`` [s] exact). ``key``: where the scenario
    defines it (``sensors[2]``, or ``sensor_groups[0] (node 5)`` for a sensor of a group), for messages."""

    name: str
    node: int
    outputs: tuple[str, ...]
    std: np.ndarray
    period: Fraction
    every: int
    offset: int = 0
    key: str = ""

    @property
    def p(self) -> int:
        return len(self.outputs)

    @property
    def R(self) -> np.ndarray:
        """(p, p) measurement-noise covariance diag(std^2)."""
        return np.diag(self.std**2)

    def samples_at(self, n: int) -> bool:
        """Whether the sensor samples at tick n: n >= offset and (n - offset) mod every == 0."""
        return n >= self.offset and (n - self.offset) % self.every == 0


@dataclass(frozen=True)
class OutageSpec:
    """A scheduled outage as written: ``link`` (a, b) or ``node``, silent for start <= t < stop [s]
    (``stop`` None: until the end)."""

    start: Fraction
    stop: Fraction | None
    link: tuple[int, int] | None = None
    node: int | None = None


EVENT_KINDS = ("set", "step", "ramp")


@dataclass(frozen=True)
class EventSpec:
    """One ``[[events]]`` entry as written (``cosim.config.events``): a timed change of the truth FMU's
    ``variable`` (a known input or a tunable parameter). ``kind`` 'set' (to ``value``), 'step' (by ``value``
    added to what it was) or 'ramp' (linearly from what it was at ``start`` to ``value`` at ``stop``, held
    after); ``start`` and ``stop`` ticks (set / step with a ``stop``: the change lasts until ``stop``, a
    pulse; None: to the end); ``initial`` the variable's value before any event (the scenario's or the FMU's
    start value); ``key`` where it was written (``events[i]``)."""

    variable: str
    kind: str
    start: int
    value: float
    initial: float
    stop: int | None = None
    key: str = ""


@dataclass(frozen=True)
class TopologySpec:
    """``[network.topology]`` as written (``cosim.config.topology``): ``model`` 'static' (default), 'schedule'
    (``schedule``: (start [s], edges) pairs, starts strictly increasing from 0, edges of the graph),
    'bernoulli' (``p``: probability an edge is up per tick) or 'markov' (``p_fail``, ``p_repair`` per tick)."""

    model: str = "static"
    schedule: tuple[tuple[Fraction, tuple[tuple[int, int], ...]], ...] = ()
    p: float | None = None
    p_fail: float | None = None
    p_repair: float | None = None


@dataclass(frozen=True)
class MembershipSpec:
    """One ``[[network.membership]]`` entry: ``node`` is a member for join <= t < leave [s] (``join`` None:
    from the start; ``leave`` None: to the end)."""

    node: int
    join: Fraction | None = None
    leave: Fraction | None = None


@dataclass(frozen=True, eq=False)
class Network:
    """Graph, combination weights and links. ``matrix``: the given weight matrix (rule 'matrix') in
    ``graph.nodes`` order; ``weights`` (L, L), [j, l] = c_{j,l}: the weights of the rule, computed when the
    scenario is resolved (None before). ``links``: the link model's kind (``[network.links] model``) and
    ``link_values`` its other keys as written (checked against the link model's declared parameters when the
    scenario is resolved); ``outages`` apply on top of any link model; ``topology`` / ``membership``: a
    time-varying graph (``cosim.core.topology``). ``origin``: where the graph came from
    (``edges``, a generator with its keys, e.g. ``ring(nodes=12)``, or ``edge list <file> (<k> edges)``)."""

    graph: Graph
    weight_rule: str
    matrix: np.ndarray | None
    weights: np.ndarray | None
    links: str
    link_values: Mapping[str, Any]
    outages: tuple[OutageSpec, ...]
    origin: str = "edges"
    topology: TopologySpec = field(default_factory=TopologySpec)  # [network.topology] (time-varying graphs)
    membership: tuple[MembershipSpec, ...] = ()  # [[network.membership]]

    @property
    def switching(self) -> bool:
        """True when the graph varies in time (a topology model other than static, or a membership entry)."""
        return self.topology.model != "static" or bool(self.membership)


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator run side by side: ``name`` (unique), ``kind`` (a registered estimator kind, checked when
    the scenario is resolved), ``options`` as written, passed to ``blocks.estimators.build_estimator``
    (which fills the defaults); ``resolve`` checks them against the kind's declared options."""

    name: str
    kind: str
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Metrics:
    """``invisible``: basis (n, r) of the collectively invisible subspace V for quotient metrics, or None;
    ``steady_after``: steady-state RMSE over ticks t > steady_after (``steady_given``: set by the scenario;
    otherwise ``default_steady_after(steps)``); ``diverge_threshold``: a run diverges if its error exceeds
    this after ``steady_after`` or becomes non-finite."""

    invisible: np.ndarray | None = None
    steady_after: int = 20
    steady_given: bool = True
    diverge_threshold: float = 1e3


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. ``text`` is the raw TOML and ``hash`` its SHA-256 (hex); ``overrides`` lists what
    ``with_overrides`` changed relative to the text. ``estimates`` holds one initial estimate per node id and
    the key 0 for the default (what ``centralized`` starts from). ``plugins``: python modules imported when
    the scenario is resolved (they register estimator kinds, link models or metrics)."""

    name: str
    description: str
    path: Path | None
    text: str
    hash: str
    plant: Plant
    model: ModelSpec
    initial: Gaussian
    estimates: Mapping[int, Gaussian]
    sensors: tuple[Sensor, ...]
    network: Network
    estimators: tuple[EstimatorSpec, ...]
    grid: Grid
    runs: int
    seed: int
    log: str
    metrics: Metrics
    overrides: Mapping[str, Any] = field(default_factory=dict)
    plugins: tuple[str, ...] = ()
    engine: EngineSpec = field(default_factory=EngineSpec)  # the [engine] table (cosim.config.engine)
    events: tuple[EventSpec, ...] = ()  # the [[events]] entries, in file order (cosim.config.events)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.plant.n

    @property
    def duration(self) -> Fraction:
        return self.grid.duration

    @property
    def delta(self) -> Fraction:
        """The exact base period Δ [s]."""
        return self.grid.delta

    @property
    def nodes(self) -> tuple[int, ...]:
        return self.network.graph.nodes

    def sensors_of(self, node: int) -> tuple[Sensor, ...]:
        return tuple(s for s in self.sensors if s.node == node)

    def initial_estimates(self, batch: int) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """x0 {node: (B, n)} and P0 {node: (B, n, n)} for every node and key 0 (the default estimate)."""
        x0 = {k: np.broadcast_to(g.mean, (batch, self.n)).copy() for k, g in self.estimates.items()}
        P0 = {k: np.broadcast_to(g.cov, (batch, self.n, self.n)).copy() for k, g in self.estimates.items()}
        return x0, P0

    def estimator(self, name: str) -> EstimatorSpec:
        for e in self.estimators:
            if e.name == name:
                return e
        raise ScenarioError(
            unknown(name, [e.name for e in self.estimators], "estimator"), file=self.path, key="estimators"
        )

    def with_overrides(
        self,
        *,
        runs: int | None = None,
        seed: int | None = None,
        estimators: Sequence[str] | None = None,
        duration: object | None = None,
        log: str | None = None,
    ) -> "Scenario":
        """A new scenario with runs, seed, a subset of the estimators (by name, in the given order),
        duration [s] or log level replaced; validated like the file. ``overrides`` records the changes."""
        changes: dict[str, Any] = {}
        done: dict[str, Any] = dict(self.overrides)
        try:
            if runs is not None:
                changes["runs"] = done["runs"] = as_int(runs, "runs", lo=1, hi=MAX_RUNS)
            if seed is not None:
                changes["seed"] = done["seed"] = as_int(seed, "seed", lo=0)
            if log is not None:
                changes["log"] = done["log"] = as_log_level(log, "log")
            if estimators is not None:
                names = list(estimators)
                if not names:
                    raise ScenarioError("select at least one estimator", key="estimators")
                if len(set(names)) != len(names):
                    raise ScenarioError(f"estimator names repeated in {names}", key="estimators")
                changes["estimators"] = tuple(self.estimator(nm) for nm in names)
                done["estimators"] = tuple(names)
            if duration is not None:
                d = positive_fraction(duration, "duration")
                changes["grid"] = grid = Grid.for_duration(self.grid.delta, d)
                check_ticks(grid, "duration")
                if not self.metrics.steady_given:
                    changes["metrics"] = dataclasses.replace(
                        self.metrics, steady_after=default_steady_after(grid.steps)
                    )
                elif self.metrics.steady_after >= grid.steps:
                    warn_scenario(
                        f"the run has {grid.steps} steps, so the steady-state window (ticks > "
                        f"metrics.steady_after = {self.metrics.steady_after}) is empty: steady-state "
                        f"RMSEs will be null",
                        file=self.path or "<overrides>",
                        key="duration",
                    )
                done["duration"] = str(d)
        except ScenarioError as exc:
            raise exc.at(file=self.path or "<overrides>") from None
        return dataclasses.replace(self, **changes, overrides=MappingProxyType(done))


def default_steady_after(steps: int) -> int:
    """The steady-state window when the scenario sets none: ticks after 20, or after the run's
    second-to-last step when it has 20 steps or fewer (so the window is never empty)."""
    return max(0, min(20, steps - 1))


def check_ticks(grid: Grid, key: str) -> None:
    """A run of at most ``MAX_TICKS`` base ticks."""
    if grid.steps > MAX_TICKS:
        raise ScenarioError(
            f"{grid.steps:,} base periods of {grid.delta} s is more than dcukf runs "
            f"({MAX_TICKS:,} ticks at most); shorten the duration or lengthen the base period",
            key=key,
        )
