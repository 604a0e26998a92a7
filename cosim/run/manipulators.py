"""Manipulators of the tick loop (libcosim's manipulator idea): unlike an observer, a manipulator may change
what the loop does at a tick: the plant's inputs, which links are up, an estimator's graph (weights, joining
nodes). Every hook is a no-op; the loop calls them in this order per tick n:

1. ``step_commencing(n - 1, plant)`` before the plant steps (n-1)Δ -> nΔ (n > 0): set inputs held over it,
   returning what to announce on ``/events`` at tick n - 1 (every run);
2. ``links_up(n)``: (n_links, B) the directed links whose edge is up, or None (all);
3. per estimator, ``before_update(n, name, group, up)`` after its predict, before its update;
4. per estimator, ``members(n, name)``: (L,) which of its nodes are members at n, or None (all).

``Manipulators`` composes several: links and members are and-ed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class Manipulator:
    """Base of the manipulators: every hook does nothing."""

    def step_commencing(self, tick: int, plant) -> list[tuple[str, dict]]:
        """The plant is about to step tickΔ -> (tick+1)Δ (``cosim.core.plant_driver.FmuPlant``); returns the
        events to announce, (text, fields) each."""
        return []

    def links_up(self, tick: int) -> np.ndarray | None:
        """(n_links, B) bool: the directed links whose edge is up at ``tick`` (None: every link)."""
        return None

    def before_update(self, tick: int, name: str, group, up: np.ndarray | None) -> None:
        """Estimator ``name``'s node group at ``tick``, predicted and not yet updated."""

    def members(self, tick: int, name: str) -> np.ndarray | None:
        """(L,) bool: which of estimator ``name``'s nodes are members at ``tick`` (None: all)."""
        return None


class Manipulators(Manipulator):
    """Several manipulators as one, called in order."""

    def __init__(self, parts: Sequence[Manipulator]):
        self.parts = list(parts)

    def step_commencing(self, tick: int, plant) -> list[tuple[str, dict]]:
        return [ev for m in self.parts for ev in m.step_commencing(tick, plant)]

    def links_up(self, tick: int) -> np.ndarray | None:
        return _all([m.links_up(tick) for m in self.parts])

    def before_update(self, tick: int, name: str, group, up: np.ndarray | None) -> None:
        for m in self.parts:
            m.before_update(tick, name, group, up)

    def members(self, tick: int, name: str) -> np.ndarray | None:
        return _all([m.members(tick, name) for m in self.parts])


def _all(masks: list[np.ndarray | None]) -> np.ndarray | None:
    out = None
    for m in masks:
        if m is not None:
            out = m if out is None else out & m
    return out
