"""Errors raised by the co-simulation layer.

``ScenarioError`` is a bad scenario (file, key path, what was wrong, what is valid); nothing runs.
``CosimError`` is a failure while running (an FMU call, a tick, a run).
"""

from __future__ import annotations

from pathlib import Path

from dcukf.errors import DcukfError


def file_label(file: str | Path) -> str:
    """How a message names a scenario file: a built-in scenario by its name (``built-in scenario
    'wac_multirate'``), never by the folder dcukf happens to be installed in (site-packages, a checkout); any
    other file by its path as given."""
    p = Path(file)
    if p.suffix == ".toml":
        from dcukf.cosim.config.files import SCENARIO_DIR

        try:
            if SCENARIO_DIR is not None and p.resolve().parent == SCENARIO_DIR.resolve():
                return f"built-in scenario '{p.stem}'"
        except OSError:
            pass
    return str(file)


class ScenarioError(DcukfError, ValueError):
    """An invalid scenario. ``str(err)`` reads ``<file>: <key path>: <detail>``.

    ``file`` is the scenario file (None when the check ran outside a file, e.g. a direct call to
    ``cosim.grid``), ``key`` the dotted key path (``sensors[2].outputs[0]``), ``detail`` what was wrong and
    what is valid.
    """

    def __init__(self, detail: str, *, file: str | Path | None = None, key: str | None = None):
        self.detail = detail
        self.file = None if file is None else str(file)
        self.key = key
        super().__init__(self._compose())

    def _compose(self) -> str:
        parts = [p for p in (None if self.file is None else file_label(self.file), self.key) if p]
        return ": ".join([*parts, self.detail])

    def at(self, file: str | Path | None = None, key: str | None = None) -> "ScenarioError":
        """A copy that names ``file`` (if not named yet) and ``key`` (if not named yet)."""
        return ScenarioError(self.detail, file=self.file or file, key=self.key or key)


class CosimError(DcukfError, RuntimeError):
    """A failure while co-simulating; the message names the FMU, call, tick or run concerned."""


class ScenarioWarning(UserWarning):
    """A suspicious but runnable scenario (an outage after the end, no process noise, ...): one line, naming
    the file and the key like ``ScenarioError``."""


def warn_scenario(detail: str, *, file: str | Path | None = None, key: str | None = None) -> None:
    """Emit a ``ScenarioWarning`` reading ``<file>: <key>: <detail>``."""
    import warnings

    parts = [str(p) for p in (None if file is None else file_label(file), key) if p]
    warnings.warn(": ".join([*parts, detail]), ScenarioWarning, stacklevel=3)
