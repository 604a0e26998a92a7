"""What a campaign shows on standard error while it runs. On a terminal: a tqdm bar of run-ticks per campaign,
under an overall bar of the campaigns for ``dcukf reproduce`` and ``dcukf study`` (the campaign named). Not on
a terminal (a pipe, a CI log, a file): one line per finished run, whichever worker ran it, and one line per
campaign started, so that a log shows the campaign moving without carriage-return bars.

``RunProgress`` is given to ``run_campaign`` as ``progress=p.ticks, on_runs=p.finished``; ``OverallProgress``
wraps a sequence of campaigns (``start(name)`` before each, ``done()`` after).
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Sequence
from typing import TextIO

#: the line printed for every finished run off a terminal (for tools and tests that read standard error)
RUN_LINE = re.compile(r".+: run \d+ finished \(\d+/\d+ runs, [\d.]+ s\)")


def _is_tty(file: TextIO) -> bool:
    isatty = getattr(file, "isatty", None)
    return bool(isatty and isatty())


class RunProgress:
    """Progress of one campaign of ``runs`` runs of ``ticks`` ticks, labelled ``desc``. ``tty`` (default: whether
    ``file`` is a terminal) chooses the bar or the lines; ``position`` / ``leave`` place the bar (under an
    overall bar: position 1, not left)."""

    def __init__(
        self,
        desc: str,
        runs: int,
        ticks: int,
        *,
        file: TextIO | None = None,
        tty: bool | None = None,
        position: int = 0,
        leave: bool = True,
    ) -> None:
        self.desc, self.file = desc, file if file is not None else sys.stderr
        self.tty = _is_tty(self.file) if tty is None else tty
        self.t0 = time.perf_counter()
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=runs * ticks, unit="tick", desc=desc, file=self.file, position=position, leave=leave)

    def ticks(self, n: int) -> None:
        """``n`` more run-ticks done (the bar only)."""
        if self.bar is not None:
            self.bar.update(n)

    def finished(self, runs: Sequence[int], done: int, total: int) -> None:
        """Runs ``runs`` finished, ``done`` of the campaign's ``total`` runs now done (the lines only)."""
        if self.tty:
            return
        first = done - len(runs)
        elapsed = time.perf_counter() - self.t0
        for i, k in enumerate(runs):
            print(
                f"{self.desc}: run {k} finished ({first + i + 1}/{total} runs, {elapsed:.1f} s)",
                file=self.file,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> "RunProgress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class OverallProgress:
    """Progress over the ``total`` campaigns of ``what`` (``reproduce``, ``study``): a bar on a terminal whose
    description names the campaign running; otherwise a line as each starts. ``inner(desc, runs, ticks)`` gives
    the ``RunProgress`` of one campaign placed under it."""

    def __init__(self, what: str, total: int, *, file: TextIO | None = None, tty: bool | None = None) -> None:
        self.what, self.total, self.file = what, total, file if file is not None else sys.stderr
        self.tty = _is_tty(self.file) if tty is None else tty
        self.index = 0
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="campaign", desc=what, file=self.file, position=0, leave=True)

    def start(self, name: str) -> None:
        self.index += 1
        if self.bar is not None:
            self.bar.set_description(f"{self.what}: {name}")
        else:
            print(f"{self.what}: campaign {self.index}/{self.total}: {name}", file=self.file, flush=True)

    def inner(self, desc: str, runs: int, ticks: int) -> RunProgress:
        return RunProgress(desc, runs, ticks, file=self.file, tty=self.tty, position=1 if self.tty else 0, leave=False)

    def done(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> "OverallProgress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
