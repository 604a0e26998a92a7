"""Any FMI 2.0 / 3.0 Model Exchange FMU as a process model: RK4 on its derivatives, m sub-steps per period.

Each sigma point is pushed through ``setContinuousStates`` / ``getDerivatives`` (FMI 3:
``getContinuousStateDerivatives``). The continuous states and their derivatives are read from the model
description (``ModelStructure/Derivatives``, each derivative's ``derivative`` attribute naming its state);
the filter's state order may be given by name and is mapped onto the FMU's order. Known inputs are set by
value reference before each evaluation, parameters once before initialization; every other input keeps its
start value (the noise inputs w_i of the built-in plants start at 0, which is what the filter's noise-free
model needs: process noise enters through Q).

The model is treated as a smooth, time-invariant vector field: events are not handled and the FMU time is
set to the RK4 stage time within the period. The FMU is opened and run through the one FMI layer
(``dcukf.plants.fmi``), which loops over the points calling the C functions directly (the cost per sigma
point is printed by ``benchmarks/filters.py``); its errors (a failing call, an FMU that does not open) are
PlantErrors, the ones of this model's configuration BlockErrors.

``outputs(X, names, u)`` evaluates any Real (FMI 2) / Float64 (FMI 3) variables, typically the FMU's outputs,
at given continuous states the same way (set the states, read the variables): the measurement function h of a
sensor on a Model Exchange FMU.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import ProcessModel, check_Q, rk4
from dcukf.blocks.models.comminution import check_comminution
from dcukf.plants.errors import PlantError
from dcukf.plants.fmi import Refs, open_fmu


def check_stepping(who: str, dt: float, m: int, comminution: str) -> None:
    """Refuse, naming ``who``, a base period ``dt`` [s] that is not positive and finite, sub-steps ``m`` that are
    not an integer >= 1, or an unknown comminution reading."""
    check_comminution(comminution, who)
    if not (isinstance(m, (int, np.integer)) and m >= 1):
        raise BlockError(f"{who}: sub-steps m = {m!r} must be an integer >= 1")
    if not (dt > 0 and np.isfinite(dt)):
        raise BlockError(f"{who}: base period dt = {dt!r} must be a positive finite number [s]")


class FMUModel(ProcessModel):
    """A Model Exchange FMU integrated by RK4 over each base period ``dt`` [s] with ``m`` sub-steps.

    path: the .fmu file; Q: (n, n) per base period; states: state names in the filter's order (default: the
    FMU's continuous-state order); inputs: names of the known inputs u (n_u, in order);
    params: start values to set before initialization (name -> value); comminution: ``"per_substep"`` or
    ``"per_period"`` (:mod:`blocks.models.comminution`).
    """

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
        who = f"FMU model '{path}'"
        check_stepping(who, dt, m, comminution)
        self._file = None
        try:
            self._file = open_fmu(path)
            self._setup(who, Q, states, inputs, dict(params or {}))
            self._inst = self._file.instantiate("me", instance_name)
            self._inst.initialize(0.0, self._params)
        except PlantError as exc:
            self.close()
            raise BlockError(f"{who}: {exc}") from None
        except BaseException:
            self.close()
            raise
        self.dt, self.m = float(dt), int(m)
        self.comminution = comminution
        self.path = path
        self._t = 0.0
        self.evaluations = 0

    def _setup(
        self, who: str, Q, states: Sequence[str] | None, inputs: Sequence[str], params: dict[str, float]
    ) -> None:
        """Check the configuration against the FMU's catalogue and prepare the value references."""
        cat = self._catalogue = self._file.catalogue
        if cat.model_exchange is None:
            raise BlockError(
                f"{who}: not a Model Exchange FMU (the filter needs getDerivatives); "
                f"it offers {'Co-Simulation' if cat.co_simulation else 'no known interface'}"
            )
        if not cat.derivatives:
            raise BlockError(f"{who}: the model description lists no continuous-state derivatives")
        nameless = [d.name for d in cat.derivatives if d.state is None]
        if nameless:
            raise BlockError(f"{who}: derivative '{nameless[0]}' names no state (derivative attribute)")
        fmu_states = cat.states
        self.fmu_state_names = fmu_states
        names = tuple(states) if states is not None else fmu_states
        if sorted(names) != sorted(fmu_states):
            raise BlockError(f"{who}: states {list(names)} do not match the FMU's continuous states {list(fmu_states)}")
        # filter order -> FMU order: x_fmu = x[..., perm]; back: dx = dx_fmu[..., inv]
        self._perm = np.array([names.index(s) for s in fmu_states])
        self._inv = np.argsort(self._perm)
        valid_inputs = cat.names("input")
        for nm in inputs:
            if nm not in valid_inputs:
                raise BlockError(f"{who}: '{nm}' is not an input of the FMU; valid: {list(valid_inputs)}")
        self._u_refs = self._file.refs(inputs, "input")
        for nm in params:
            if nm not in cat.variables:
                raise BlockError(f"{who}: parameter '{nm}' is not a variable of the FMU")
        self._params = params
        self._out_refs: dict[tuple[str, ...], Refs] = {}
        self.n = len(fmu_states)
        self.n_u = self._u_refs.n
        self.Q = check_Q(Q, self.n, who)
        self.state_names = names
        self.name = cat.model_name

    def _inputs(self, u, lead: tuple[int, ...]) -> np.ndarray | None:
        if u is None or not self.n_u:
            return None
        return np.broadcast_to(np.asarray(u, dtype=np.float64), lead + (self.n_u,)).reshape(-1, self.n_u)

    def derivatives(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """dx/dt at states X (..., n) (filter order), inputs u broadcastable to (..., n_u) or None -> (..., n)."""
        X = np.asarray(X, dtype=np.float64)
        lead = X.shape[:-1]
        Xf = X.reshape(-1, self.n)[:, self._perm]
        self._inst.set_time(self._t)
        dx = self._inst.derivatives(Xf, self._inputs(u, lead), inputs=self._u_refs)
        self.evaluations += Xf.shape[0]
        return dx[:, self._inv].reshape(lead + (self.n,))

    def check_outputs(self, names: Sequence[str]) -> tuple[str, ...]:
        """Validate variable names for ``outputs``: each must be a Real / Float64 variable of the FMU."""
        names = tuple(names)
        real = self._catalogue.real_names()
        bad = [nm for nm in names if nm not in real]
        if bad or not names:
            raise BlockError(
                f"FMU model '{self.path}': {bad or 'no names'} are not Real/Float64 variables of the "
                f"FMU; valid: {sorted(real)}"
            )
        return names

    def outputs(self, X: np.ndarray, names: Sequence[str], u: np.ndarray | None = None) -> np.ndarray:
        """Variables ``names`` (p,) at continuous states X (..., n) (filter order) -> (..., p).

        u: known inputs broadcastable to (..., n_u), or None to keep the inputs' current values. Each point is
        set with ``setContinuousStates`` and the variables read with ``getReal`` / ``getFloat64``.
        """
        names = tuple(names)
        refs = self._out_refs.get(names)
        if refs is None:
            refs = self._out_refs[names] = self._file.refs(self.check_outputs(names), "output")
        X = np.asarray(X, dtype=np.float64)
        if X.shape[-1] != self.n:
            raise BlockError(f"FMU model '{self.path}': states have {X.shape[-1]} entries, the model has n = {self.n}")
        lead = X.shape[:-1]
        Xf = X.reshape(-1, self.n)[:, self._perm]
        y = self._inst.outputs(Xf, refs, self._inputs(u, lead), inputs=self._u_refs)
        self.evaluations += Xf.shape[0]
        return y.reshape(lead + (refs.n,))

    def _rk4(self, X: np.ndarray, u: np.ndarray | None, m: int) -> np.ndarray:
        """m RK4 sub-steps of dt/m from X (..., n)."""
        u = self._check_u(u)
        if u is not None and self.n_u == 0:
            u = None
        h = self.dt / self.m
        stage = {"k": 0}

        def f(x, uu):  # RK4 stages at 0, h/2, h/2, h within each sub-step (time-invariant models)
            self._t = (0.0, 0.5 * h, 0.5 * h, h)[stage["k"] % 4]
            stage["k"] += 1
            return self.derivatives(x, uu)

        return rk4(
            f, np.asarray(X, dtype=np.float64), u, self.dt if m == self.m else h, m
        )  # inner step dt/m either way

    def propagate(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        return self._rk4(X, u, self.m)

    def step(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """One RK4 sub-step of dt/m."""
        return self._rk4(X, u, 1)

    def close(self) -> None:
        """Free the FMU instance and remove the FMU's extracted files; idempotent."""
        file, self._file = getattr(self, "_file", None), None
        if file is not None:
            file.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
