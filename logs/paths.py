"""Foxglove message paths as the layouts of ``logs.layout`` use them: ``/topic.field.sub[3].field``, evaluated on
a decoded message (``evaluate``): a mapping or an object with attributes (a protobuf message), lists or
repeated fields indexed by ``[k]``. The subset of the message-path syntax dcukf writes: field names and
non-negative indices (no slices, filters or modifiers).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from .errors import LogError

_STEP = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def split_path(path: str) -> tuple[str, list[str | int]]:
    """(topic, steps) of ``/topic.a[2].b``: steps are field names (str) and indices (int). The topic ends
    at the first ``.`` after its last ``/``; LogError for anything outside the supported syntax."""
    if not path.startswith("/"):
        raise LogError(f"message path {path!r}: must start with a topic ('/...')")
    slash = path.rfind("/")
    dot = path.find(".", slash)
    if dot < 0:
        return path, []
    topic, rest = path[:dot], path[dot:]
    steps: list[str | int] = []
    pos = 0
    while pos < len(rest):
        m = _STEP.match(rest, pos)
        if m is None:
            raise LogError(f"message path {path!r}: cannot parse {rest[pos:]!r} (supported: .field and [index])")
        steps.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    return topic, steps


def evaluate(message: Any, steps: Sequence[str | int]) -> Any:
    """The value ``steps`` select in ``message``; LogError naming the step that does not resolve."""
    value = message
    for i, step in enumerate(steps):
        try:
            if isinstance(step, int):
                value = value[step]
            elif isinstance(value, Mapping):
                value = value[step]
            else:
                value = getattr(value, step)
        except (KeyError, IndexError, AttributeError, TypeError):
            where = "".join(f"[{s}]" if isinstance(s, int) else f".{s}" for s in steps[: i + 1])
            raise LogError(f"message path step {where!r} does not resolve") from None
    return value


def is_number(value: Any) -> bool:
    """A plottable number: int or float, not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)
