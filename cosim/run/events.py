"""Timed scenario events (``[[events]]``, ``cosim.config.events``) as a manipulator of the tick loop: at tick n,
before the plant steps nΔ -> (n+1)Δ, every event variable whose value changes is set on the truth FMU's
instances (all runs alike), and each event that starts or ends is announced on ``/events``.

The value of a variable over [nΔ, (n+1)Δ) is its value before any event, changed by its events in file order:
'set' replaces it by ``value``, 'step' adds ``value``, 'ramp' moves it linearly from what it was at ``start``
to ``value`` at ``stop`` (held after); a 'set' or 'step' with a ``stop`` lasts until ``stop`` (a pulse). The
filters are not told: their known inputs u stay the scenario's (an event is a disturbance of the truth).
"""

from __future__ import annotations

from collections.abc import Sequence

from dcukf.cosim.config.schema import EventSpec
from dcukf.cosim.run.manipulators import Manipulator


def value_at(events: Sequence[EventSpec], initial: float, tick: int) -> float:
    """The value of one variable held over [tickΔ, (tick+1)Δ) under its ``events`` (file order)."""
    v = initial
    for e in events:
        if tick < e.start:
            continue
        if e.kind == "ramp":
            assert e.stop is not None
            v = v + (e.value - v) * min(1.0, (tick - e.start) / (e.stop - e.start))
        elif e.stop is None or tick < e.stop:
            v = e.value if e.kind == "set" else v + e.value
    return v


class ScenarioEvents(Manipulator):
    """The scenario's ``events`` over a run of ``ticks`` ticks (events past the end never happen)."""

    def __init__(self, events: Sequence[EventSpec], delta: object, ticks: int):
        self.events = [e for e in events if e.start < ticks - 1]
        self.delta = delta
        self.by_variable: dict[str, list[EventSpec]] = {}
        for e in self.events:
            self.by_variable.setdefault(e.variable, []).append(e)
        self.current = {name: evs[0].initial for name, evs in self.by_variable.items()}

    def step_commencing(self, tick: int, plant) -> list[tuple[str, dict]]:
        changed = {}
        for name, evs in self.by_variable.items():
            v = value_at(evs, evs[0].initial, tick)
            if v != self.current[name]:
                changed[name] = self.current[name] = v
        if changed:
            plant.set_values(tick, changed)
        out = []
        for i, e in enumerate(self.events):
            edge = "starts" if tick == e.start else "ends" if tick == e.stop else None
            if edge is None:
                continue
            t = float(self.delta * tick)
            what = {
                "set": f"set to {e.value:g}",
                "step": f"stepped by {e.value:g}",
                "ramp": f"ramped to {e.value:g} by t = {float(self.delta * (e.stop or 0)):g} s",
            }[e.kind]
            if edge == "starts":
                text = f"scenario event {e.key}: {e.variable} {what} at t = {t:g} s"
            else:
                text = (
                    f"scenario event {e.key} {'reaches its value' if e.kind == 'ramp' else 'ends'}: "
                    f"{e.variable} at t = {t:g} s"
                )
            text += f" (now {self.current[e.variable]:g})"
            out.append((text, {"variable": e.variable, "value": self.current[e.variable], "event": e.key}))
        return out
