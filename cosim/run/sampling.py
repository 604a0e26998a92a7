"""Multi-rate sampling: the sensors of a scenario as one measurement frame per tick (``blocks.ports.SampleFrame``).

Sensor s samples at ticks n >= offset_s with (n - offset_s) mod every_s = 0; its sample is the plant's outputs
in its columns plus its noise of the tick (``RunStreams.sensor``). A run whose plant failed feeds zeros, never
NaN, to the filters (its estimates are no longer recorded).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dcukf.blocks.ports import SampleFrame, SensorLayout


class Sampling:
    """The sensors ``sensors`` (``assembly.SensorSetup``, in order) over ``ticks`` ticks: the layout, the output
    columns (all sensors, layout order) and the schedule (T, S) bool."""

    def __init__(self, sensors: Sequence, ticks: int):
        self.layout = SensorLayout([s.name for s in sensors], [s.p for s in sensors])
        self.columns = np.array([c for s in sensors for c in s.columns], dtype=np.int64)
        n = np.arange(ticks)[:, None]
        every = np.array([s.spec.every for s in sensors], dtype=np.int64)
        offset = np.array([s.spec.offset for s in sensors], dtype=np.int64)
        self.schedule = (
            (n >= offset) & ((n - offset) % np.maximum(every, 1) == 0)
            if len(sensors)
            else np.zeros((ticks, 0), dtype=bool)
        )

    def frames(self, tick: int, y: np.ndarray, noise: np.ndarray, alive: np.ndarray) -> tuple[SampleFrame, SampleFrame]:
        """(noisy samples, clean outputs) of ``tick`` from the plant outputs y (B, n_outputs), the sensors'
        noise (B, Σp) and the runs still alive (B,) bool."""
        yc = y[:, self.columns]
        Y = np.where(alive[:, None], yc + noise, 0.0)
        smp = self.schedule[tick]
        return SampleFrame(self.layout, Y, smp), SampleFrame(self.layout, yc, smp)
