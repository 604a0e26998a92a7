"""Drive B Co-Simulation FMU instances (FMI 2.0 or 3.0) in lockstep on the base grid, one instance per run.

Time is an integer tick count times the exact base period Δ (a ``Fraction``); every ``doStep`` starts at
float(n Δ) computed from integers, so strict FMUs never see an accumulated-float communication point.
The instances come from the one FMI layer (``dcukf.plants.fmi``: preallocated value-reference buffers, the C
functions called directly). A failing instance (status discard/error/fatal, or non-finite values) stops that
run only; the failure names the FMU, the call, the tick and what the FMU logged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from dcukf.cosim.errors import CosimError
from dcukf.plants.errors import FmiCallError
from dcukf.plants.fmi import FmuInstance, open_fmu


@dataclass(frozen=True)
class PlantFailure:
    """An FMU instance that failed: ``run`` index in the batch, the FMI ``call`` and the ``tick``."""

    run: int
    tick: int
    call: str
    detail: str

    def message(self, fmu: str) -> str:
        return f"FMU '{fmu}', run {self.run}: {self.call} failed at tick {self.tick}: {self.detail}"


def short_call(call: str) -> str:
    """fmi2DoStep -> doStep, fmi3GetFloat64 -> getFloat64 (the FMU's name tells the FMI version)."""
    name = call[4:] if call.startswith(("fmi2", "fmi3")) else call
    return name[:1].lower() + name[1:]


class FmuPlant:
    """B instances of one Co-Simulation FMU stepped in lockstep.

    Parameters
    ----------
    path: the .fmu file.  batch: B.  step: the base period Δ [s] (exact).
    states: names of the variables forming the true state x (n,).
    initial: names of the variables that receive x0 before initialization (default: ``states``).
    noise: names of the inputs that receive process noise (n_w,), possibly empty.
    inputs: known constant inputs {name: value}.  outputs: names of the sensor output variables (n_y,).
    parameters: {name: value} set on every instance before initialization.
    """

    def __init__(
        self,
        path: str | Path,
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
        self.path = Path(path)
        self.batch = int(batch)
        self.step_size = Fraction(step)
        self.state_names = tuple(states)
        self.noise_names = tuple(noise)
        self.output_names = tuple(outputs)
        self.inputs = dict(inputs or {})
        self.parameters = dict(parameters or {})
        self._initial_names = tuple(initial) if initial is not None else self.state_names
        self._file = open_fmu(self.path)
        self._instances: list[FmuInstance] = []
        try:
            refs = self._file.refs  # every name is checked here; the start values are set by name at reset
            refs(self._initial_names, "initial-state variable(s)")
            refs(list(self.inputs), "input(s)")
            refs(list(self.parameters), "parameter(s)")
            self._noise = refs(self.noise_names, "noise input(s)")
            refs(self.state_names, "state variable(s)")
            self._read = refs(self.state_names + self.output_names, "state and output variable(s)")
            for b in range(self.batch):
                self._instances.append(self._file.instantiate("cs", f"run{b}"))
        except BaseException:
            self.close()
            raise
        self._vals = np.full((self.batch, self._read.n), np.nan)
        self._refs: dict[tuple[str, ...], object] = {}
        self.failed = np.zeros(self.batch, dtype=bool)
        self.failures: list[PlantFailure] = []
        self.x = np.full((self.batch, len(self.state_names)), np.nan)
        self.y = np.full((self.batch, len(self.output_names)), np.nan)
        # one FMU has no connections (an SSP system's, ``cosim.core.coupling.SystemPlant``, has)
        self.connection_names: tuple[str, ...] = ()
        self.connection_units: tuple[str, ...] = ()
        self.connection_values = np.zeros((self.batch, 0))

    @property
    def name(self) -> str:
        return self.path.name

    def _fail(self, b: int, tick: int, call: str, detail: str) -> None:
        if not self.failed[b]:
            self.failed[b] = True
            self.failures.append(PlantFailure(b, tick, call, detail))
        self._vals[b] = np.nan

    def _publish(self, tick: int) -> None:
        """Check the values read at ``tick`` (a non-finite one stops its run) and copy them into x and y."""
        vals = self._vals
        bad = ~np.isfinite(vals).all(axis=1) & ~self.failed
        get = "getFloat64" if self._file.catalogue.major == 3 else "getReal"
        for b in np.flatnonzero(bad):
            names = [n for n, v in zip(self._read.names, vals[b]) if not np.isfinite(v)]
            self._fail(b, tick, get, f"non-finite values of {names}")
        vals[self.failed] = np.nan
        ns = len(self.state_names)
        self.x[:] = vals[:, :ns]
        self.y[:] = vals[:, ns:]

    def reset(self, x0: np.ndarray) -> None:
        """(Re)initialize every instance at t = 0 with true initial states x0 (B, n) and read tick 0."""
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (self.batch, len(self.state_names)):
            raise CosimError(f"initial states have shape {x0.shape}, expected {(self.batch, len(self.state_names))}")
        self.failed[:] = False
        self.failures.clear()
        fixed = {**self.parameters, **self.inputs, **dict.fromkeys(self.noise_names, 0.0)}
        for b, inst in enumerate(self._instances):
            try:
                inst.initialize(0.0, {**fixed, **dict(zip(self._initial_names, x0[b].tolist()))})
                inst.get_reals(self._read, out=self._vals[b])
            except FmiCallError as exc:
                self._fail(b, 0, "initialization", exc.reason)
        self._publish(0)

    def set_values(self, tick: int, values: Mapping[str, float]) -> None:
        """Set known inputs or tunable parameters {name: value} on every live run's instance at ``tick`` (before
        its step from tickΔ; a timed scenario event). A failing instance stops its run."""
        refs = self._refs.get(tuple(values))
        if refs is None:
            refs = self._refs[tuple(values)] = self._file.refs(tuple(values), "event variable(s)")
        vals = np.array(list(values.values()), dtype=np.float64)
        set_ = "setFloat64" if self._file.catalogue.major == 3 else "setReal"
        for b, inst in enumerate(self._instances):
            if self.failed[b]:
                continue
            try:
                inst.set_reals(refs, vals)
            except FmiCallError as exc:
                self._fail(b, tick, set_, exc.reason)

    def step(self, tick: int, w: np.ndarray | None) -> None:
        """Advance every live run from (tick-1)Δ to tickΔ with noise inputs w (B, n_w) held over the period."""
        t0 = float((tick - 1) * self.step_size)
        h = float(self.step_size)
        noise, read, vals, failed = self._noise, self._read, self._vals, self.failed
        for b, inst in enumerate(self._instances):
            if failed[b]:
                continue
            try:
                if noise.n:
                    inst.set_reals(noise, w[b])
                inst.do_step(t0, h)
                inst.get_reals(read, out=vals[b])
            except FmiCallError as exc:
                self._fail(b, tick, short_call(exc.call), exc.reason)
        self._publish(tick)

    def close(self) -> None:
        """Free every instance (each frees its own library handle), then remove the extracted files; idempotent."""
        self._instances = []
        self._file.close()

    def __enter__(self) -> "FmuPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
