"""Stopping a running batch at a tick boundary, so that its logs are always finalized as interrupted.

A stop signal raised at an arbitrary point of a batch may land between the opening of its logs and the tick
loop that finalizes them (a damaged log was seen so under ``kill -- -PGID``). So while a batch is between the
building of its observers and the end of its tick loop, a stop signal (in this process: ``signals``, in a
local worker: ``processes``) only asks for the stop (``signals.request_stop``), and the batch's ``TickStop`` observer
raises KeyboardInterrupt at the next tick, inside the loop; a second signal raises at once.

On Dask a batch runs in a thread of a worker, where no signal reaches it: the campaign sets a named
``distributed.Event`` and each batch checks it (``DaskStop``): before it starts (a batch that never started
leaves no log) and at most every ``POLL_S`` seconds of its tick loop (``BatchStopped``). The cluster's
processes are started with the stop signals blocked (``cluster``), so that a signal to the whole process group
(``timeout``, ``kill -- -PGID``, a terminal) reaches only the campaign, which stops them in order.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from dcukf.cosim.campaign.signals import begin_batch, end_batch, stop_requested, stop_signal
from dcukf.cosim.run.interruption import interrupt_for
from dcukf.cosim.run.observers import Observer

#: seconds between two looks at the Dask stop event from a running batch
POLL_S = 0.5


class TickStop(Observer):
    """Raises KeyboardInterrupt (``Stopped`` for SIGTERM and SIGHUP) at the first tick after ``request_stop``; from its creation to ``close`` a stop
    signal is deferred to that tick. In the main thread only (a batch on a Dask thread sees no signal)."""

    def __init__(self):
        self._active = threading.current_thread() is threading.main_thread()
        if self._active:
            begin_batch()

    def truth(self, tick, x, w, u) -> None:
        if self._active and stop_requested():
            raise interrupt_for(stop_signal(), f" at tick {tick}")

    def close(self) -> None:
        if self._active:
            end_batch()


def _is_set(name: str) -> bool:
    from distributed import Event

    try:
        return bool(Event(name).is_set())
    except Exception:  # no scheduler any more: the campaign is gone, stop
        return True


class BatchStopped(Exception):
    """A Dask batch stopped by its campaign: an Exception, not a KeyboardInterrupt, which would end the Dask
    worker itself (the tick loop finalizes its logs as interrupted either way)."""


class DaskStopObserver(Observer):
    """Raises ``BatchStopped`` at the first tick after the campaign's stop event ``name`` was set."""

    def __init__(self, name: str):
        self.name = name
        self._next = time.monotonic() + POLL_S

    def truth(self, tick, x, w, u) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + POLL_S
            if _is_set(self.name):
                raise BatchStopped(f"the Dask campaign was stopped (event {self.name})")


@dataclass(frozen=True)
class DaskStop:
    """The ``observers`` argument of ``engines.run_batch_task`` on Dask (picklable): refuses to start once the
    stop event ``name`` is set, else returns the batch's ``DaskStopObserver``."""

    name: str

    def __call__(self, setup, runs) -> list[Observer]:
        if _is_set(self.name):
            raise BatchStopped(f"the Dask campaign was stopped before runs {list(runs)} started")
        return [DaskStopObserver(self.name)]
