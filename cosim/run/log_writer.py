"""The log writer: an observer of the tick loop that hands every signal of a lockstep batch to one MCAP log
per run (``logs.writer.RunLog``), encoding the B runs of a tick at once (``logs.protowire.BatchEncoder``).

Levels (``parse_level``): ``full`` (truth, an SSP plant's connections, sensors, estimates, diagnostics, network,
events), ``estimates`` (the same without diagnostics), ``none`` (no file), and ``full/K`` /
``estimates/K``: the same at every K-th tick only (ticks 0, K, 2K, ...; events always). Topics and fields:
``docs/log-format.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.assembly import RunSetup
from dcukf.cosim.run.observers import EstimatorTick, Observer
from dcukf.logs import messages as M
from dcukf.logs.protospec import Protocol, protocol
from dcukf.logs.protowire import BatchEncoder
from dcukf.logs.writer import RunLog, write_batch
from dcukf.quotient import projector

CONTENTS = ("full", "estimates")


def parse_level(level: str) -> tuple[str, int]:
    """(content, every): ``full`` -> ('full', 1), ``estimates/10`` -> ('estimates', 10); ``none`` -> ('none', 1)."""
    base, _, every = str(level).partition("/")
    if base == "none" and not every:
        return "none", 1
    if base not in CONTENTS or (every and (not every.isdigit() or int(every) < 1)):
        raise CosimError(
            f"log level '{level}' is not valid; valid: full, estimates, none, or full/K, estimates/K "
            "(every K-th tick, K >= 1)"
        )
    return base, int(every) if every else 1


@dataclass(frozen=True)
class LogSelection:
    """What a log level records (``parse_level``): ``content`` (``full``: with diagnostics; ``estimates``:
    without) at every ``every``-th tick. The one rule of the file log and the live view, so both get the same
    channels at the same ticks."""

    content: str
    every: int

    @classmethod
    def of(cls, level: str) -> "LogSelection":
        """The selection of log level ``level`` (``none`` gives ``('none', 1)``: nothing is recorded)."""
        return cls(*parse_level(level))

    @property
    def diagnostics(self) -> bool:
        return self.content == "full"

    def logged(self, tick: int) -> bool:
        """Whether tick ``tick`` is recorded (ticks 0, K, 2K, ...; events are recorded at any tick)."""
        return self.every == 1 or tick % self.every == 0

    def topics(self, setup: RunSetup) -> list[tuple[str, str]]:
        """(topic, kind name) of every channel the logs of ``setup`` get: the truth, an SSP plant's connections,
        the sensors of every node that samples at a recorded tick, per estimator its estimate, diagnostics
        (``full`` only) and network."""
        from dcukf.logs.schemas import DIAGNOSTICS, ESTIMATE, NETWORK, PLANT, SENSOR, TRUTH

        out = [(TRUTH.example, TRUTH.name)]
        if setup.scenario.plant.ssp is not None:  # an SSP system: its connections (/plant/connections)
            out.append((PLANT.example, PLANT.name))
        ticks = range(0, setup.ticks, self.every)
        for node, sensors in setup.sensors_by_node().items():
            if any(s.samples_at(n) for s in sensors for n in ticks):
                out.append((f"/sensors/{node}", SENSOR.name))
        for spec in setup.estimators:
            out.append((f"/estimators/{spec.name}/estimate", ESTIMATE.name))
            if self.diagnostics:
                out.append((f"/estimators/{spec.name}/diagnostics", DIAGNOSTICS.name))
            out.append((f"/estimators/{spec.name}/network", NETWORK.name))
        return out


class SignalEncoder:
    """Encodes a batch's signals into the messages of log format 2, B runs at once: the same bytes for the
    file log and a live view. ``protocol`` holds the messages (state names of the scenario)."""

    def __init__(self, setup: RunSetup):
        sc = setup.scenario
        self.protocol: Protocol = protocol(tuple(sc.plant.state))
        types = self.protocol.messages
        self._enc = {
            k: BatchEncoder(types, types[k]) for k in ("Truth", "Sensor", "Estimate", "Diagnostics", "Network", "Plant")
        }
        self.tns = [sc.grid.t_ns(n) for n in range(sc.grid.ticks)]
        self.t = [float(n * sc.delta) for n in range(sc.grid.ticks)]
        self._node_sensors = setup.sensors_by_node()
        self._links = list(setup.network.directed_links())
        inv = sc.metrics.invisible
        self._Pi = None if inv is None else projector(inv)
        self._U = None if inv is None else M.quotient_basis(self._Pi)
        self._x_true: np.ndarray | None = None

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> list[bytes]:
        """One ``/truth`` message per run; remembers x (B, n) for the estimation errors of this tick."""
        self._x_true = x
        return self._enc["Truth"].encode(*M.truth_batch(tick, self.t[tick], x, w, u), len(x))

    def plant(self, tick: int, connections: Sequence[str], units: Sequence[str], values: np.ndarray) -> list[bytes]:
        """One ``/plant/connections`` message per run: values (B, K) of the connections, their names and units."""
        return self._enc["Plant"].encode(*M.plant_batch(tick, self.t[tick], values, connections, units), len(values))

    def remember_truth(self, x: np.ndarray) -> None:
        """Keep x (B, n) for the errors of a tick whose truth is not encoded."""
        self._x_true = x

    def sensors(
        self, tick: int, samples: Mapping[str, np.ndarray], clean: Mapping[str, np.ndarray], batch: int
    ) -> list[tuple[str, list[bytes]]]:
        """(topic, one message per run) for every node that sampled: every output of the node, NaN where its
        sensor did not sample at this tick."""
        out = []
        for node, sensors in self._node_sensors.items():
            sampled = [s.name for s in sensors if s.name in samples]
            if not sampled:
                continue
            outputs = [o for s in sensors for o in s.outputs]
            gap = {s.name: np.full((batch, s.p), np.nan) for s in sensors if s.name not in samples}
            y = np.concatenate([samples[s.name] if s.name in samples else gap[s.name] for s in sensors], axis=1)
            yc = np.concatenate([clean[s.name] if s.name in clean else gap[s.name] for s in sensors], axis=1)
            out.append(
                (
                    f"/sensors/{node}",
                    self._enc["Sensor"].encode(*M.sensor_batch(tick, self.t[tick], y, yc, sampled, outputs), batch),
                )
            )
        return out

    def estimate(self, tick: int, step: EstimatorTick) -> list[bytes]:
        """One ``/estimators/<name>/estimate`` message per run, with σ, the ±3σ band, the error against this
        tick's truth (on the quotient when ``metrics.invisible`` is set) and the NEES."""
        x, P = step.x, step.P
        truth = None if self._x_true is None else self._x_true[:, None, :]
        derived = M.estimate_fields(x, P, truth, self._Pi, self._U)
        div = step.diverged | step.exceeded  # either way the node diverged
        return self._enc["Estimate"].encode(
            *M.estimate_batch(tick, self.t[tick], step.nodes, x, P, div, derived), len(x)
        )

    def diagnostics(self, tick: int, step: EstimatorTick) -> list[bytes] | None:
        """One diagnostics message per run, or None when no node reported any."""
        if not any(step.diagnostics):
            return None
        B = len(step.x)
        return self._enc["Diagnostics"].encode(
            *M.diagnostics_batch(tick, self.t[tick], step.nodes, step.diagnostics, B), B
        )

    def network(self, tick: int, step: EstimatorTick) -> list[bytes]:
        """One network message per run: scalars per node; per directed link the messages delivered / lost,
        in flight and dropped, the age of the delivered message (NaN: none), and on a time-varying graph
        whether the link's edge is up."""
        B = len(step.x)
        c = step.counter
        K = len(self._links)

        def rows(name: str) -> np.ndarray | None:
            table = getattr(c, name, None)
            if table is None:
                return None
            return np.stack([table[lk] for lk in self._links], axis=1) if K else np.zeros((B, 0))

        delivered, lost = rows("delivered"), rows("lost")
        age = rows("age")
        if age is not None:
            age = np.where(age >= 0, age, np.nan).astype(np.float64)
        up = None if step.links_up is None else np.ascontiguousarray(step.links_up.T)  # (B, n_links)
        return self._enc["Network"].encode(
            *M.network_batch(
                tick,
                self.t[tick],
                step.nodes,
                step.scalars,
                self._links,
                delivered,
                lost,
                age,
                rows("in_flight"),
                rows("dropped"),
                up,
            ),
            B,
        )


class LogWriter(Observer):
    """The open logs of one batch (``level``: see ``parse_level``); ``close`` finalizes every file, and
    ``paths`` lists them."""

    def __init__(self, setup: RunSetup, runs: Sequence[int], log_dir: Path, level: str):
        sc = setup.scenario
        self.runs = list(runs)
        self.level = level
        self.selection = LogSelection.of(level)
        self.paths: list[Path] = []
        self._logs: list[RunLog | None] = []
        self.encoder = SignalEncoder(setup)
        log_dir = Path(log_dir)
        attachments = {setup.scenario_filename: sc.text.encode()}
        states = tuple(sc.plant.state)
        for k in self.runs:
            path = log_dir / f"run{k:04d}.mcap"
            self.paths.append(path)
            meta = setup.metadata(k)
            meta["log_level"] = str(level)
            self._logs.append(RunLog(path, metadata=meta, attachments=attachments, states=states))

    def _write(self, topic: str, t_ns: int, data: list[bytes]) -> None:
        write_batch(self._logs, topic, t_ns, data)

    def _logged(self, tick: int) -> bool:
        return self.selection.logged(tick)

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> None:
        if not self._logged(tick):
            self.encoder.remember_truth(x)
            return
        self._write("/truth", self.encoder.tns[tick], self.encoder.truth(tick, x, w, u))

    def plant(self, tick: int, connections: Sequence[str], units: Sequence[str], values: np.ndarray) -> None:
        if self._logged(tick):
            self._write(
                "/plant/connections", self.encoder.tns[tick], self.encoder.plant(tick, connections, units, values)
            )

    def sensors(self, tick: int, samples: Mapping[str, np.ndarray], clean: Mapping[str, np.ndarray]) -> None:
        if not self._logged(tick):
            return
        for topic, data in self.encoder.sensors(tick, samples, clean, len(self._logs)):
            self._write(topic, self.encoder.tns[tick], data)

    def estimator(self, tick: int, step: EstimatorTick) -> None:
        if not self._logged(tick):
            return
        t_ns, name = self.encoder.tns[tick], step.name
        self._write(f"/estimators/{name}/estimate", t_ns, self.encoder.estimate(tick, step))
        if self.selection.diagnostics:
            data = self.encoder.diagnostics(tick, step)
            if data is not None:
                self._write(f"/estimators/{name}/diagnostics", t_ns, data)
        self._write(f"/estimators/{name}/network", t_ns, self.encoder.network(tick, step))

    def event(self, b: int, tick: int, text: str, kind: str, **fields: object) -> None:
        """An ``/events`` entry; a plant failure ('error') also finalizes that run's log now."""
        log = self._logs[b]
        if log is None:
            return
        tns = self.encoder.tns
        log.event(tns[min(tick, len(tns) - 1)], text, kind=kind, tick=tick, **fields)
        if kind == "error":
            log.close("error", text)
            self._logs[b] = None

    def stopped(self, text: str, tick: int) -> None:
        """The batch stopped at ``tick`` (Ctrl-C or an exception): record it and finalize every log."""
        tns = self.encoder.tns
        t_ns = tns[min(tick, len(tns) - 1)] if tns else 0

        def finish(log: RunLog) -> None:
            try:
                log.event(t_ns, text, kind="interruption", tick=tick)
            finally:
                log.close("interrupted", text)

        self._close_each(finish)

    def close(self) -> None:
        self._close_each(lambda log: log.close("complete"))

    def _close_each(self, finish) -> None:
        """``finish(log)`` for every open log, each even when another failed (a full disk fails them all: each
        must still let go of its file and writer thread); the first failure is raised afterwards."""
        first: BaseException | None = None
        for b, log in enumerate(self._logs):
            if log is None:
                continue
            self._logs[b] = None
            try:
                finish(log)
            except BaseException as exc:
                first = first or exc
        if first is not None:
            raise first
