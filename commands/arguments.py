"""Argument types of the ``dcukf`` command line (argparse ``type=`` callables: a bad value is one line naming
the flag and exit 2) and the one-line text of an OSError on a path (``path_error``)."""

from __future__ import annotations

import argparse
import errno
import math
import os


def _number(text: str, kind: type, what: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _number(text, int, "an integer >= 1")
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    value = _number(text, int, "an integer >= 0")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text, float, "a number > 0")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text, float, "a number >= 0")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def port(text: str) -> int:
    """A TCP port, 0..65535 (0: any free port)."""
    value = _number(text, int, "a TCP port (0 to 65535; 0: any free one)")
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port (0 to 65535; 0: any free one), got {value}")
    return value


def names_list(text: str) -> list[str]:
    """A comma-separated list of names, none empty (``--estimators a,b``)."""
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated names (e.g. isolated,centralized), got {text!r}")
    return names


_HINTS = {
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EEXIST: "a file of that name is in the way of a folder",
    errno.ENOENT: "a folder on the way does not exist and cannot be created there",
    errno.EACCES: "no permission",
    errno.EPERM: "not permitted",
    errno.EROFS: "a read-only file system",
    errno.EISDIR: "it is a folder, not a file",
    errno.ENOSPC: "the disk is full",
}


def path_error(exc: OSError) -> str:
    """``<path>: <what the system said> (<what it means>)`` for an OSError on a path."""
    where = exc.filename if exc.filename is not None else ""
    what = exc.strerror or str(exc)
    hint = _HINTS.get(exc.errno or 0)
    if exc.errno == errno.ENOSPC and where:
        from dcukf.cosim.campaign.diskspace import free_bytes
        from dcukf.cosim.campaign.memory import human_bytes

        hint = f"the disk is full: {human_bytes(free_bytes(os.path.dirname(str(where)) or '.'))} free"
    return f"{where}: {what}" + (f" ({hint})" if hint else "") if where else what
