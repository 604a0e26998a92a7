"""Errors raised by the plant layer."""

from __future__ import annotations

from collections.abc import Sequence

from dcukf.errors import DcukfError

_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class PlantError(DcukfError):
    """A plant, FMU build or FMU description problem; the message names the plant, file or variable."""


class FmiCallError(PlantError):
    """An FMI call that failed on one FMU instance.

    ``fmu`` is the FMU's file name, ``instance`` the instance name, ``call`` the FMI function (e.g.
    ``fmi2DoStep``), ``status`` the returned fmi2Status / fmi3Status (None when the call returned NULL),
    ``messages`` what the FMU logged since the previous error of this instance. ``reason`` is the message
    without the FMU and instance names: "fmi2DoStep returned status 3 (error): <what the FMU logged>".
    """

    def __init__(
        self, fmu: str, instance: str, call: str, status: int | None, messages: Sequence[str] = (), detail: str = ""
    ):
        self.fmu, self.instance, self.call, self.status = fmu, instance, call, status
        self.messages = tuple(messages)
        if status is None:
            what = f"{call} failed (it returned NULL)"
        else:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else "not a valid status"
            what = f"{call} returned status {status} ({label})"
        if detail:
            what += f" {detail}"
        logged = " | ".join(" ".join(m.split()) for m in self.messages[-3:])
        self.reason = f"{what}: {logged}" if logged else f"{what}; the FMU logged nothing"
        super().__init__(f"FMU '{fmu}', instance '{instance}': {self.reason}")
