"""The random streams of a batch of runs (``docs/architecture.md``, "Seeding").

Run k draws everything from ``SeedSequence(seed, spawn_key=(k, source))``: one stream per source, so a run's
numbers do not depend on the batch it is in. ``RunStreams`` holds a batch's streams and hands out its noise
tick by tick, drawing it in chunks of ``chunk`` ticks: numpy's ``Generator`` gives the same numbers drawn in
chunks as drawn all at once (``tests/cosim/run/test_loop_parts.py``), so the memory of the noise does not grow
with the run length.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# Indices of the per-run random sources.
SOURCE_X0, SOURCE_PROCESS, SOURCE_SENSOR, SOURCE_LINKS = 0, 1, 10, 100
SOURCE_TOPOLOGY = 200  # the edge draws of a random time-varying graph (cosim.core.topology)

#: ticks of noise drawn at once per stream
CHUNK = 256


def run_streams(seed: int, run: int, source: int) -> np.random.Generator:
    """The random stream of ``source`` in run ``run`` under root ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run, source)))


class _Chunked:
    """One noise source of a batch, (B, width) per tick, scaled by ``std`` (width,), drawn ``chunk`` ticks at a
    time from each run's stream (several streams side by side: a column block each)."""

    def __init__(
        self, streams: Sequence[Sequence[np.random.Generator]], std: Sequence[np.ndarray], ticks: int, chunk: int
    ):
        self.streams, self.std = streams, [np.asarray(s, dtype=np.float64) for s in std]
        self.width = sum(s.size for s in self.std)
        self.ticks, self.chunk = ticks, max(1, int(chunk))
        self.start = -1
        self.block = np.zeros((len(streams), 0, self.width))

    def at(self, tick: int) -> np.ndarray:
        """(B, width) noise of ``tick``; ticks are asked for in order (the current chunk may be asked again)."""
        if not 0 <= tick < self.ticks:
            raise IndexError(f"tick {tick} outside the run's {self.ticks} ticks")
        if tick < self.start:
            raise ValueError(f"noise is drawn in tick order: tick {tick} asked after tick {self.start}")
        while not self.start <= tick < self.start + self.block.shape[1]:
            self._next()
        return self.block[:, tick - self.start]

    def _next(self) -> None:
        start = 0 if self.start < 0 else self.start + self.block.shape[1]
        C = min(self.chunk, self.ticks - start)
        block = np.zeros((len(self.streams), C, self.width))
        for b, gens in enumerate(self.streams):
            o = 0
            for g, s in zip(gens, self.std):
                block[b, :, o : o + s.size] = g.standard_normal((C, s.size)) * s
                o += s.size
        self.start, self.block = start, block


class RunStreams:
    """The streams of one batch: ``x0`` (B, n) the true initial states, ``process(tick)`` (B, n_w) the process
    noise held over [tΔ, (t+1)Δ), ``sensor(tick)`` (B, Σp) every sensor's noise side by side (sensor order),
    ``links`` and ``topology`` one Generator per run for the link model and a random time-varying graph."""

    def __init__(
        self,
        seed: int,
        runs: Sequence[int],
        ticks: int,
        *,
        x0_mean: np.ndarray,
        x0_chol: np.ndarray,
        process_std: np.ndarray,
        sensor_std: Sequence[np.ndarray],
        chunk: int = CHUNK,
    ):
        runs = list(runs)
        n = len(x0_mean)
        self.x0 = np.empty((len(runs), n))
        for b, k in enumerate(runs):
            self.x0[b] = x0_mean + x0_chol @ run_streams(seed, k, SOURCE_X0).standard_normal(n)
        process_std = np.asarray(process_std, dtype=np.float64)
        self._process = _Chunked([[run_streams(seed, k, SOURCE_PROCESS)] for k in runs], [process_std], ticks, chunk)
        self._sensor = _Chunked(
            [[run_streams(seed, k, SOURCE_SENSOR + i) for i in range(len(sensor_std))] for k in runs],
            sensor_std,
            ticks,
            chunk,
        )
        self.links = [run_streams(seed, k, SOURCE_LINKS) for k in runs]
        self.topology = [run_streams(seed, k, SOURCE_TOPOLOGY) for k in runs]

    def process(self, tick: int) -> np.ndarray:
        """(B, n_w) process noise of ``tick`` (zeros (B, 0) without noise inputs)."""
        return self._process.at(tick)

    def sensor(self, tick: int) -> np.ndarray:
        """(B, Σp) the sensors' noise of ``tick``, in sensor order."""
        return self._sensor.at(tick)
