"""Ctrl-C (and SIGTERM / SIGHUP, ``signals.STOP_SIGNALS``) held back over a section of the main thread: the
campaign engines use it where an interruption would leave things half done (a record written but not counted,
a worker spawned but not known)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from dcukf.cosim.campaign.signals import STOP_SIGNALS


@contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """A stop signal (SIGINT, SIGTERM, SIGHUP) arriving meanwhile is only recorded, then acted on (the
    handler that was installed: KeyboardInterrupt for SIGINT's default) when the section ends. Outside the main
    thread nothing changes (Python runs signal handlers in the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    handlers = {s: signal.signal(s, lambda signum, frame: caught.append(signum)) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        # signal.signal runs a pending handler first, so a signal delivered up to here is recorded
        for s, h in handlers.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)  # None: not set by Python
        for signum in dict.fromkeys(caught):
            handler = handlers[signum]
            if callable(handler):
                handler(signum, None)  # SIGINT's default handler raises KeyboardInterrupt
            elif handler == signal.SIG_DFL:
                if signum == signal.SIGINT:
                    raise KeyboardInterrupt
                signal.raise_signal(signum)  # the default action (SIGTERM, SIGHUP: the process ends)


@contextmanager
def stop_signals_blocked() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP blocked in this thread and deferred meanwhile: a process spawned now (a Dask
    nanny and, through it, its worker) inherits the mask, so only this process sees a signal sent to the whole
    process group, and it stops them in order."""
    with ctrl_c_deferred():
        old = signal.pthread_sigmask(signal.SIG_BLOCK, set(STOP_SIGNALS))
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextmanager
def sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread meanwhile, and Ctrl-C deferred: a process spawned now inherits the
    mask, so the terminal's Ctrl-C never reaches it. The mask alone does not hold Ctrl-C back, since the
    kernel may hand a process-directed SIGINT to another thread (a BLAS worker) and Python would then raise
    KeyboardInterrupt here mid-spawn (the new worker read an empty pipe and printed a traceback). SIGTERM and
    SIGHUP are deferred too but not blocked: the parent stops its workers with SIGTERM."""
    with ctrl_c_deferred():
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a pending SIGINT is recorded now
