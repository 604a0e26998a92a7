"""An SSP system of Model Exchange FMUs as one process model: its derivatives evaluated in the topological
order of the connections, RK4 over each base period as :class:`dcukf.blocks.models.fmu.FMUModel`.

At every evaluation, for all points at once: each component's inputs start from their start values (and the
known inputs u); the connections are then evaluated in an order that reads a direct-feed-through output only
after every input it depends on is set (``dcukf.plants.ssp.connection_order``: acyclic, or the system was
refused); each component's outputs come from one sweep of its instance over the points (set states, set
inputs, read), and finally each component with states returns its derivatives from one more sweep. The
result is the composed system's exact vector field (no coupling error): the co-simulated truth's is not.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import check_Q
from dcukf.blocks.models.fmu import FMUModel, check_stepping
from dcukf.plants.errors import PlantError
from dcukf.plants.fmi import open_fmu
from dcukf.plants.ssp import System, connection_order, read_system


class SystemModel(FMUModel):
    """The SSP system at ``path`` (every component a Model Exchange FMU) integrated by RK4 over ``dt`` [s] with
    ``m`` sub-steps. states: ``component.variable`` names, every component's continuous states once (default:
    ``System.states``); inputs: the known inputs u (``component.variable``, free inputs); params:
    ``component.variable`` values over the SSD's bindings."""

    def __init__(
        self,
        path: str | Path,
        dt: float,
        Q,
        m: int = 1,
        states: Sequence[str] | None = None,
        inputs: Sequence[str] = (),
        params: Mapping[str, float] | None = None,
        instance_name: str = "dcukf_filter_model",
        comminution: str = "per_substep",
    ):
        path = Path(path)
        who = f"system model '{path.name}'"
        check_stepping(who, dt, m, comminution)
        self._files = {}
        self._file = None
        try:
            self.system = read_system(path)
            self._setup_system(who, Q, states, inputs, dict(params or {}), instance_name)
        except PlantError as exc:
            self.close()
            raise BlockError(f"{who}: {exc}") from None
        except BaseException:
            self.close()
            raise
        self.dt, self.m, self.comminution, self.path = float(dt), int(m), comminution, path
        self._t = 0.0
        self.evaluations = 0

    def _setup_system(self, who, Q, states, inputs, params, instance_name) -> None:
        system: System = self.system
        comps = system.components
        for c in comps:
            if c.catalogue.model_exchange is None:
                raise BlockError(f"{who}: component '{c.name}' ({c.source}) has no Model Exchange interface")
        names = tuple(states) if states is not None else system.states
        if sorted(names) != sorted(system.states):
            raise BlockError(
                f"{who}: states {list(names)} must be every component's continuous states once: {list(system.states)}"
            )
        self.state_names, self.n = names, len(names)
        self.Q = check_Q(Q, self.n, who)
        self.name = system.name
        start: dict[str, dict[str, float]] = {c.name: dict(c.parameters) for c in comps}
        for nm, v in params.items():
            comp, var = system.variable(nm)
            start[comp.name][var] = float(v)
        driven = {k.end for k in system.connections}
        self._inst, self._cols, self._in_names, self._in_refs, self._u0 = {}, {}, {}, {}, {}
        for c in comps:
            key = str(c.fmu)
            if key not in self._files:
                self._files[key] = open_fmu(c.fmu)
            f = self._files[key]
            inst = f.instantiate("me", f"{instance_name}.{c.name}")
            inst.initialize(0.0, start[c.name])
            self._inst[c.name] = inst
            # this component's states in the FMU's order, as columns of the filter's state
            self._cols[c.name] = np.array([names.index(f"{c.name}.{s}") for s in c.catalogue.states], dtype=int)
            ins = tuple(n for n, v in c.catalogue.variables.items() if v.causality == "input" and v.real)
            self._in_names[c.name] = ins
            self._in_refs[c.name] = f.refs(ins, f"input of component '{c.name}'")
            self._u0[c.name] = np.array(
                [float(start[c.name].get(i, c.catalogue.variables[i].start or 0.0)) for i in ins]
            )
        self._known = []
        for j, nm in enumerate(inputs):
            comp, var = system.variable(nm)
            if (comp.name, var) in driven or var not in self._in_names[comp.name]:
                raise BlockError(
                    f"{who}: known input '{nm}' is not a free input of the system (a connection "
                    f"drives it, or it is not an input)"
                )
            self._known.append((j, comp.name, self._in_names[comp.name].index(var)))
        self.n_u = len(inputs)
        self._order = connection_order(system)
        self._out_refs = {}
        self._catalogue = None

    # --- evaluation -----------------------------------------------------------------------------------
    def _flat_inputs(self, u, lead: tuple[int, ...]) -> np.ndarray | None:
        """Known inputs u broadcast to ``lead`` + (n_u,) and flattened to (points, n_u); None without any."""
        if u is None or not self.n_u:
            return None
        return np.broadcast_to(np.asarray(u, dtype=np.float64), lead + (self.n_u,)).reshape(-1, self.n_u)

    def _inputs_at(self, Xf: np.ndarray, u: np.ndarray | None) -> dict[str, np.ndarray]:
        """Every component's input values (points, n_in) at the points Xf (points, n), connections evaluated."""
        points = Xf.shape[0]
        U = {c: np.broadcast_to(u0, (points, u0.size)).copy() for c, u0 in self._u0.items()}
        if u is not None:  # (points, n_u), from _flat_inputs
            for j, comp, col in self._known:
                U[comp][:, col] = u[:, j]
        for k in self._order:
            comp, var = k.start
            y = self._component_outputs(comp, Xf, U[comp], var)
            end_comp, end_var = k.end
            U[end_comp][:, self._in_names[end_comp].index(end_var)] = k.factor * y + k.offset
        return U

    def _component_outputs(self, comp: str, Xf: np.ndarray, U: np.ndarray, var: str) -> np.ndarray:
        refs = self._out_refs.get((comp, var))
        if refs is None:
            f = self._files[str(self.system.component(comp).fmu)]
            refs = self._out_refs[(comp, var)] = f.refs([var], f"output of component '{comp}'")
        Xc = np.ascontiguousarray(Xf[:, self._cols[comp]])
        return self._inst[comp].outputs(Xc, refs, U, inputs=self._in_refs[comp])[:, 0]

    def derivatives(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """dx/dt of the composed system at X (..., n) (filter order), known inputs u (..., n_u) or None."""
        X = np.asarray(X, dtype=np.float64)
        lead = X.shape[:-1]
        Xf = X.reshape(-1, self.n)
        U = self._inputs_at(Xf, self._flat_inputs(u, lead))
        dx = np.empty_like(Xf)
        for comp, cols in self._cols.items():
            if cols.size:
                inst = self._inst[comp]
                inst.set_time(self._t)
                dx[:, cols] = inst.derivatives(np.ascontiguousarray(Xf[:, cols]), U[comp], inputs=self._in_refs[comp])
        self.evaluations += Xf.shape[0]
        return dx.reshape(lead + (self.n,))

    def check_outputs(self, names: Sequence[str]) -> tuple[str, ...]:
        """Validate ``component.variable`` output names for ``outputs``."""
        names = tuple(names)
        for nm in names:
            comp, var = self.system.variable(nm)
            if comp.catalogue.variables[var].causality != "output":
                raise BlockError(f"system model '{self.path.name}': '{nm}' is not an output of its component")
        if not names:
            raise BlockError(f"system model '{self.path.name}': no output names")
        return names

    def outputs(self, X: np.ndarray, names: Sequence[str], u: np.ndarray | None = None) -> np.ndarray:
        """Outputs ``names`` (``component.variable``, p) of the composed system at X (..., n) -> (..., p)."""
        names = self.check_outputs(names)
        X = np.asarray(X, dtype=np.float64)
        lead = X.shape[:-1]
        Xf = X.reshape(-1, self.n)
        U = self._inputs_at(Xf, self._flat_inputs(u, lead))
        cols = []
        for nm in names:
            comp, _, var = nm.partition(".")
            cols.append(self._component_outputs(comp, Xf, U[comp], var))
        self.evaluations += Xf.shape[0]
        return np.stack(cols, axis=-1).reshape(lead + (len(names),))

    def close(self) -> None:
        """Free every component instance and file; idempotent."""
        files, self._files = getattr(self, "_files", {}), {}
        for f in files.values():
            f.close()
