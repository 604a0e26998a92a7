"""The signal that stopped a tick loop, and the text its logs give for it: Ctrl-C (SIGINT) raises a plain
``KeyboardInterrupt``, SIGTERM and SIGHUP raise ``Stopped`` (``cosim.campaign.signals`` installs the handlers
that raise it; it lives here so that the tick loop, below the campaign, can name the signal)."""

from __future__ import annotations

import signal


class Stopped(KeyboardInterrupt):
    """KeyboardInterrupt raised for SIGTERM or SIGHUP (``signum``)."""

    def __init__(self, signum: int, where: str = ""):
        super().__init__(f"stopped by {signal.Signals(signum).name}{where}")
        self.signum = signum


def interrupt_for(signum: int | None, where: str = "") -> KeyboardInterrupt:
    """The exception a stop signal ``signum`` raises: KeyboardInterrupt for SIGINT (or None: not known),
    ``Stopped`` for any other; ``where`` is added to its text (e.g. `` at tick 12``)."""
    if signum is None or signum == signal.SIGINT:
        return KeyboardInterrupt(f"interrupted{where}")
    return Stopped(signum, where)


def interruption(exc: KeyboardInterrupt) -> str:
    """What stopped the loop that ``exc`` ended, for its logs: "interrupted by the user (Ctrl-C)", or
    "interrupted by SIGTERM" / "interrupted by SIGHUP"."""
    signum = getattr(exc, "signum", None)
    if signum is None or signum == signal.SIGINT:
        return "interrupted by the user (Ctrl-C)"
    return f"interrupted by {signal.Signals(signum).name}"
