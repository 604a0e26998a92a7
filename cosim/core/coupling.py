"""Co-simulate an SSP system (``dcukf.plants.ssp.System``) as the truth, on the exact base grid.

The coupling algorithm
----------------------
Every component c has its own communication step m_c Δ (m_c a positive integer): it steps from (k - m_c)Δ to
kΔ at every tick k that is a multiple of m_c, so its communication points are on the base grid and every
sensor sampling instant that is one of them sees fresh values. Values cross connections (end = factor *
start + offset: unit conversion and linear transformation, ``plants.ssp``) at communication points only and
are held in between (zero-order hold of the inputs).

- **Jacobi**: at tick k every due component steps with the inputs it received at the start of its step;
  then every connection into a component whose next step starts at k is updated. One exchange per tick,
  components independent within a step: the coupling error is first order in Δ.
- **Gauss–Seidel**: the due components step one after another in the declared order (``order``) or the
  derived one (the topological order of the direct-feed-through graph, ties in SSD order); before its step
  each one takes its inputs from the components that already stepped to kΔ (through any direct-feed-through
  components between them, evaluated at the latest values). Also first order, with a smaller constant where
  the order follows the data flow.

An output that depends directly on an input (ModelStructure dependencies) makes the connections through it
algebraic: they are evaluated in topological order within one exchange. A cycle of such dependencies (an
algebraic loop) is refused when the plan is made, the loop named (``component.variable -> ...``); FMUs are not
rolled back to iterate it.

``SystemPlant`` has the interface of :class:`dcukf.cosim.core.plant_driver.FmuPlant` (``reset``, ``step``,
``set_values``, ``x``, ``y``, ``failed``, ``failures``, ``close``), so the master drives a system exactly as one FMU;
besides, ``connection_names``, ``connection_units`` and ``connection_values`` (B, K) give what every
connection carries at the last tick (the log's ``/plant/connections``). Process
noise inputs (``component.variable``) are set before each step of their component, with the value of the
base period ending at that tick. State names, outputs, inputs and parameters are ``component.variable``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from dcukf.cosim.core.plant_driver import PlantFailure, short_call
from dcukf.cosim.errors import CosimError
from dcukf.plants.errors import FmiCallError, PlantError
from dcukf.plants.fmi import FmuFile, FmuInstance, open_fmu
from dcukf.plants.ssp import Connection, System, connection_order

COUPLINGS = ("gauss_seidel", "jacobi")


@dataclass(frozen=True)
class CouplingPlan:
    """How a system is stepped: ``algorithm`` (one of ``COUPLINGS``), ``order`` of the components' steps,
    ``steps`` {component: m_c}, ``connections`` in an order that evaluates every algebraic chain after its
    inputs (topological over direct feed-through)."""

    algorithm: str
    order: tuple[str, ...]
    steps: Mapping[str, int]
    connections: tuple[Connection, ...]


def _variable_graph(system: System) -> dict[tuple[str, str], list[tuple[str, str]]]:
    """Edges between (component, variable): connection start -> end, and input -> output inside a component
    where the output depends directly on the input."""
    edges: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for c in system.connections:
        edges.setdefault(c.start, []).append(c.end)
    for comp in system.components:
        for out, ins in comp.feedthrough.items():
            for i in ins:
                edges.setdefault((comp.name, i), []).append((comp.name, out))
    return edges


def algebraic_loop(system: System) -> list[str] | None:
    """The first algebraic loop of ``system`` as ``["a.y", "b.u", "b.v", "a.u", "a.y"]``, or None."""
    edges = _variable_graph(system)
    state: dict[tuple[str, str], int] = {}  # 1 on the DFS path, 2 done
    path: list[tuple[str, str]] = []

    def visit(v) -> list[tuple[str, str]] | None:
        state[v] = 1
        path.append(v)
        for w in edges.get(v, ()):
            if state.get(w) == 1:
                return path[path.index(w) :] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        path.pop()
        state[v] = 2
        return None

    for v in list(edges):
        if v not in state:
            loop = visit(v)
            if loop:
                return [f"{a}.{b}" for a, b in loop]
    return None


def _derived_order(system: System) -> tuple[str, ...]:
    """Topological order of the component graph whose edges lead into direct-feed-through inputs (a component
    after those whose values its algebraic outputs need), ties in SSD order; other edges do not constrain."""
    names = list(system.component_names)
    comps = {c.name: c for c in system.components}
    before: dict[str, set[str]] = {n: set() for n in names}
    for c in system.connections:
        end = comps[c.end[0]]
        if c.start[0] != c.end[0] and any(c.end[1] in ins for ins in end.feedthrough.values()):
            before[c.end[0]].add(c.start[0])
    out: list[str] = []
    while len(out) < len(names):
        ready = next(n for n in names if n not in out and before[n] <= set(out))
        out.append(ready)
    return tuple(out)


def plan_coupling(
    system: System,
    algorithm: str = "gauss_seidel",
    order: Sequence[str] | None = None,
    steps: Mapping[str, int] | None = None,
) -> CouplingPlan:
    """Check and fix how ``system`` is stepped; CosimError names an algebraic loop, an unknown algorithm or
    component, an order that is not a permutation of the components, or a step that is not a positive integer."""
    label = system.path.name
    if algorithm not in COUPLINGS:
        raise CosimError(f"{label}: coupling '{algorithm}' is not known; valid: {', '.join(COUPLINGS)}")
    loop = algebraic_loop(system)
    if loop:
        raise CosimError(
            f"{label}: algebraic loop (direct feed-through all around): {' -> '.join(loop)}; "
            f"break it with a component whose output does not depend directly on its input"
        )
    names = system.component_names
    if order is not None:
        order = tuple(order)
        if sorted(order) != sorted(names):
            raise CosimError(f"{label}: the coupling order {list(order)} must name every component once: {list(names)}")
    steps = dict(steps or {})
    for nm, m in steps.items():
        if nm not in names:
            raise CosimError(
                f"{label}: a communication step for '{nm}', which is not a component; components: {', '.join(names)}"
            )
        if not isinstance(m, int) or isinstance(m, bool) or m < 1:
            raise CosimError(
                f"{label}: the communication step of '{nm}' is {m!r}; give a positive integer "
                f"multiple of the base period"
            )
    return CouplingPlan(
        algorithm,
        order if order is not None else _derived_order(system),
        {nm: steps.get(nm, 1) for nm in names},
        connection_order(system),
    )


def _split(names: Sequence[str], system: System, what: str) -> list[tuple[str, str]]:
    out = []
    for nm in names:
        try:
            comp, var = system.variable(nm)
        except PlantError as exc:  # names the system, the component and the variable
            raise CosimError(f"{what}: {exc}") from None
        out.append((comp.name, var))
    return out


class SystemPlant:
    """B runs of an SSP system, each component one Co-Simulation instance per run, coupled by ``plan``.

    Parameters as :class:`dcukf.cosim.core.plant_driver.FmuPlant`, every variable named
    ``component.variable``; ``parameters`` override the SSD's bindings.
    """

    def __init__(
        self,
        system: System,
        plan: CouplingPlan,
        batch: int,
        step: Fraction,
        *,
        states: Sequence[str],
        initial: Sequence[str] | None = None,
        noise: Sequence[str] = (),
        inputs: Mapping[str, float] | None = None,
        outputs: Sequence[str] = (),
        parameters: Mapping[str, float] | None = None,
    ):
        self.system, self.plan = system, plan
        self.batch = int(batch)
        self.step_size = Fraction(step)
        self.state_names, self.noise_names, self.output_names = tuple(states), tuple(noise), tuple(outputs)
        self._initial = _split(initial if initial is not None else states, system, "initial state")
        self._start: dict[str, dict[str, float]] = {c.name: dict(c.parameters) for c in system.components}
        for nm, v in {**dict(parameters or {}), **dict(inputs or {})}.items():
            comp, var = _split([nm], system, "parameter or input")[0]
            self._start[comp][var] = float(v)
        self._noise = _split(self.noise_names, system, "noise input")
        for comp, var in self._noise:
            self._start[comp][var] = 0.0
        self._read = _split(self.state_names + self.output_names, system, "state or output")
        self._files: dict[str, FmuFile] = {}
        self._inst: list[dict[str, FmuInstance]] = []
        try:
            for c in system.components:
                key = str(c.fmu)
                if key not in self._files:
                    self._files[key] = open_fmu(c.fmu)
            self._file = {c.name: self._files[str(c.fmu)] for c in system.components}
            ref = {}
            for comp, var in {
                *self._read,
                *self._noise,
                *((c.start) for c in plan.connections),
                *((c.end) for c in plan.connections),
            }:
                ref[(comp, var)] = self._file[comp].refs([var], f"variable of component '{comp}'")
            self._ref = ref
            self._noise_of = {
                c: [(j, ref[(c, v)]) for j, (cc, v) in enumerate(self._noise) if cc == c]
                for c in system.component_names
            }
            self._into = {c: [k for k in plan.connections if k.end[0] == c] for c in system.component_names}
            self._feeds = {k.end: k for k in plan.connections}
            comps = {c.name: c for c in system.components}
            self._ft = {(c, o): ins for c in comps for o, ins in comps[c].feedthrough.items()}
            for b in range(self.batch):
                self._inst.append(
                    {c.name: self._file[c.name].instantiate("cs", f"{c.name}.run{b}") for c in system.components}
                )
        except BaseException:
            self.close()
            raise
        self.failed = np.zeros(self.batch, dtype=bool)
        self.failures: list[PlantFailure] = []
        self.x = np.full((self.batch, len(self.state_names)), np.nan)
        self.y = np.full((self.batch, len(self.output_names)), np.nan)
        self._vals = np.full((self.batch, len(self._read)), np.nan)
        #: every connection in SSD order: its label, the unit of its input, and the value (B, K) it carries
        #: at the last tick read (factor * start + offset: in the input's unit; NaN in a failed run)
        self.connection_names = tuple(c.label for c in system.connections)
        self.connection_units = tuple(c.unit for c in system.connections)
        self.connection_values = np.full((self.batch, len(system.connections)), np.nan)

    @property
    def name(self) -> str:
        return self.system.path.name

    # --- the exchange ----------------------------------------------------------------------------------
    def _copy(self, inst: Mapping[str, FmuInstance], c: Connection) -> None:
        v = inst[c.start[0]].get_reals(self._ref[c.start])[0]
        inst[c.end[0]].set_reals(self._ref[c.end], [c.factor * v + c.offset])

    def _pull(self, inst, c: Connection, done: set[int]) -> None:
        """Update connection ``c`` after the connections its start's direct feed-through depends on."""
        if id(c) in done:
            return
        for i in self._ft.get(c.start, ()):
            up = self._feeds.get((c.start[0], i))
            if up is not None:
                self._pull(inst, up, done)
        self._copy(inst, c)
        done.add(id(c))

    def _exchange(self, inst, tick: int) -> None:
        """Update every connection into a component whose step starts at ``tick`` (algebraic chains in order)."""
        steps = self.plan.steps
        for c in self.plan.connections:
            if tick % steps[c.end[0]] == 0:
                self._copy(inst, c)

    # --- the driver interface -------------------------------------------------------------------------
    def _fail(self, b: int, tick: int, call: str, detail: str) -> None:
        if not self.failed[b]:
            self.failed[b] = True
            self.failures.append(PlantFailure(b, tick, call, detail))

    def _read_all(self, b: int, inst) -> None:
        self._vals[b] = [inst[c].get_reals(self._ref[(c, v)])[0] for c, v in self._read]
        self.connection_values[b] = [
            k.factor * inst[k.start[0]].get_reals(self._ref[k.start])[0] + k.offset for k in self.system.connections
        ]

    def _publish(self, tick: int) -> None:
        vals = self._vals
        bad = ~np.isfinite(vals).all(axis=1) & ~self.failed
        for b in np.flatnonzero(bad):
            names = [f"{c}.{v}" for (c, v), x in zip(self._read, vals[b]) if not np.isfinite(x)]
            self._fail(b, tick, "getReal", f"non-finite values of {names}")
        vals[self.failed] = np.nan
        self.connection_values[self.failed] = np.nan
        ns = len(self.state_names)
        self.x[:] = vals[:, :ns]
        self.y[:] = vals[:, ns:]

    def reset(self, x0: np.ndarray) -> None:
        """(Re)initialize every component of every run at t = 0 with x0 (B, n) on the initial-state variables,
        exchange every connection (algebraic chains in order) and read tick 0."""
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (self.batch, len(self.state_names)):
            raise CosimError(f"initial states have shape {x0.shape}, expected {(self.batch, len(self.state_names))}")
        self.failed[:] = False
        self.failures.clear()
        for b, inst in enumerate(self._inst):
            start = {c: dict(v) for c, v in self._start.items()}
            for (c, v), val in zip(self._initial, x0[b].tolist()):
                start[c][v] = val
            try:
                for c, i in inst.items():
                    i.initialize(0.0, start[c])
                self._exchange(inst, 0)
                self._read_all(b, inst)
            except FmiCallError as exc:
                self._fail(b, 0, "initialization", f"{exc.instance}: {exc.reason}")
                self._vals[b] = np.nan
        self._publish(0)

    def set_values(self, tick: int, values: Mapping[str, float]) -> None:
        """Set known inputs or tunable parameters {``component.variable``: value} on every live run at ``tick``
        (before its step from tickΔ; a timed scenario event). A failing instance stops its run."""
        items = []
        for (comp, var), v in zip(_split(list(values), self.system, "event variable"), values.values()):
            ref = self._ref.get((comp, var))
            if ref is None:
                ref = self._ref[(comp, var)] = self._file[comp].refs([var], f"event variable of component '{comp}'")
            items.append((comp, ref, float(v)))
        for b, inst in enumerate(self._inst):
            if self.failed[b]:
                continue
            try:
                for comp, ref, v in items:
                    inst[comp].set_reals(ref, [v])
            except FmiCallError as exc:
                self._fail(b, tick, "setReal", f"{exc.instance}: {exc.reason}")

    def step(self, tick: int, w: np.ndarray | None) -> None:
        """Advance every live run to tick·Δ: the components due at ``tick`` step (in ``plan.order``), with
        noise inputs w (B, n_w) of the base period ending at ``tick``; then the exchange and the read."""
        h = self.step_size
        steps, gs = self.plan.steps, self.plan.algorithm == "gauss_seidel"
        due = [c for c in self.plan.order if tick % steps[c] == 0]
        for b, inst in enumerate(self._inst):
            if self.failed[b]:
                continue
            call = "doStep"
            try:
                for c in due:
                    m = steps[c]
                    if gs:
                        done: set[int] = set()
                        for k in self._into[c]:
                            self._pull(inst, k, done)
                    for j, ref in self._noise_of[c]:
                        inst[c].set_reals(ref, [w[b, j]])
                    inst[c].do_step(float((tick - m) * h), float(m * h))
                self._exchange(inst, tick)
                self._read_all(b, inst)
            except FmiCallError as exc:
                self._fail(b, tick, short_call(exc.call) if exc.call else call, f"{exc.instance}: {exc.reason}")
                self._vals[b] = np.nan
        self._publish(tick)

    def close(self) -> None:
        """Free every instance and file; idempotent."""
        self._inst = []
        for f in self._files.values():
            f.close()
        self._files = {}

    def __enter__(self) -> "SystemPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
