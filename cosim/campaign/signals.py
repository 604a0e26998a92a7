"""SIGTERM and SIGHUP handled like Ctrl-C: CI cancellation, ``timeout``, ``kill`` and container stops send
SIGTERM, a closed terminal SIGHUP. Inside ``stop_signals_as_interrupt`` (the ``dcukf`` command line) each of
them raises ``KeyboardInterrupt`` in the main thread, so every engine stops its workers, federates and brokers,
keeps its finished runs and finalizes its logs exactly as it does for Ctrl-C; ``exit_code`` is then the
shell's convention for death by that signal (130 SIGINT, 143 SIGTERM, 129 SIGHUP).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from dcukf.cosim.run.interruption import Stopped

__all__ = [
    "STOP_SIGNALS",
    "Stopped",
    "begin_batch",
    "end_batch",
    "exit_code",
    "last_signal",
    "request_stop",
    "stop_requested",
    "stop_signal",
    "stop_signals_as_interrupt",
    "stopped_by",
]

#: the signals that stop a campaign as Ctrl-C does
STOP_SIGNALS: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_received: list[int] = []


def last_signal() -> int | None:
    """The last stop signal received inside ``stop_signals_as_interrupt`` (None: none)."""
    return _received[-1] if _received else None


def exit_code() -> int:
    """128 + the last stop signal received (130 when none was: a KeyboardInterrupt raised otherwise)."""
    return 128 + (last_signal() or signal.SIGINT)


def stopped_by() -> str:
    """What a message adds after "interrupted": nothing for Ctrl-C, `` by SIGTERM`` or `` by SIGHUP``."""
    sig = last_signal()
    return "" if sig in (None, signal.SIGINT) else f" by {signal.Signals(sig).name}"


_batch: dict[str, bool | int | None] = {"deferring": False, "requested": False, "signal": None}


def begin_batch() -> None:
    """A batch's tick loop is about to run in this thread (``batch_stop.TickStop``): a stop signal now only
    asks it to stop at its next tick (``request_stop``)."""
    if threading.current_thread() is threading.main_thread():
        _batch["deferring"], _batch["requested"], _batch["signal"] = True, False, None


def end_batch() -> None:
    """The batch is over: a stop signal raises at once again."""
    _batch["deferring"] = _batch["requested"] = False
    _batch["signal"] = None


def request_stop(signum: int | None = None) -> bool:
    """Ask the running batch of this process to stop at its next tick, for stop signal ``signum`` (None: not
    known). True: a tick loop is running and will stop there (the signal handler returns); False: none is
    running (the handler raises KeyboardInterrupt)."""
    if _batch["deferring"] and threading.current_thread() is threading.main_thread():
        _batch["requested"], _batch["signal"] = True, signum
        return True
    return False


def stop_requested() -> bool:
    """A stop was asked for the running batch."""
    return bool(_batch["requested"])


def stop_signal() -> int | None:
    """The signal the running batch was asked to stop for (``request_stop``; None: not known or not asked)."""
    sig = _batch["signal"]
    return sig if isinstance(sig, int) and not isinstance(sig, bool) else None


def _handler(signum, frame) -> None:
    _received.append(signum)
    if not stop_requested() and request_stop(signum):  # the tick loop stops at its next tick; a second signal: now
        return
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Stopped(signum)


@contextmanager
def stop_signals_as_interrupt() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt (``Stopped`` for the last two) meanwhile; the
    previous handlers are restored at the end; one that was ignored stays ignored. Outside the main thread
    nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    # a signal ignored on the way in stays ignored (``nohup`` ignores SIGHUP)
    old = {s: signal.signal(s, _handler) for s in STOP_SIGNALS if signal.getsignal(s) != signal.SIG_IGN}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)
