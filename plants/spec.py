"""Declarative description of a built-in plant: what its FMU exposes and what its numpy twin computes."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

VectorField = Callable[[np.ndarray, np.ndarray | None, np.ndarray | None, Mapping[str, float]], np.ndarray]
SensorFunction = Callable[[np.ndarray, Mapping[str, float]], np.ndarray]


@dataclass(frozen=True)
class Variable:
    """A named real variable of a plant (state, input or parameter) with its default value and unit;
    ``positive``: only values > 0 are valid (e.g. an inertia the equations divide by)."""

    name: str
    default: float = 0.0
    unit: str = ""
    description: str = ""
    positive: bool = False


@dataclass(frozen=True, eq=False)
class ChannelFamily:
    """Channels computed together by one vectorized function: ``h(x (..., n), params) -> (..., k)``, output j
    being channel ``names[j]`` (e.g. every machine's electrical power from one evaluation of the network
    equations). A filter evaluates the channels of one family for many sensors in one call."""

    name: str
    h: Callable[[np.ndarray, Mapping[str, float] | None], np.ndarray]
    names: tuple[str, ...]


@dataclass(frozen=True)
class Channel:
    """One scalar sensor output y = h(x): ``h`` maps states (..., n) to values (...,).

    A channel may declare how it is computed, so that a filter evaluates it for many sensors at once:
    ``row`` (n,): it is linear in the state, y = row . x (for every parameter value); ``family``: it is
    output ``family.names.index(name)`` of a vectorized function shared with other channels. ``h`` stays the
    reference (and the only description of a channel that declares neither)."""

    name: str
    h: SensorFunction
    unit: str = ""
    description: str = ""
    row: tuple[float, ...] | None = None
    family: ChannelFamily | None = None


@dataclass(frozen=True)
class PlantSpec:
    """A built-in plant.

    ``f(x, u, w, params)`` is the vector field dx/dt, vectorized over any leading batch shape:
    x (..., n), u (..., n_u) or None (zero), w (..., n) or None (zero) process noise added to dx/dt.
    ``generated_sources``: C files made from data (file name -> text, e.g. a case table), compiled with those
    of ``source_dir`` into the FMU (and part of its source hash); None when the plant has none.
    ``feedthrough``: the sensor outputs depend directly on the inputs u (a component of a system whose outputs
    are algebraic in its inputs, e.g. a shaft's torques); the model description then declares it.
    """

    name: str
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    params: tuple[Variable, ...]
    channels: tuple[Channel, ...]
    f: VectorField
    source_dir: Path
    description: str = ""
    generated_sources: Callable[[], Mapping[str, str]] | None = None
    feedthrough: bool = False

    @property
    def n(self) -> int:
        """State dimension."""
        return len(self.states)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.states)

    @property
    def noise_names(self) -> tuple[str, ...]:
        """Names of the process-noise inputs, one per state: w1..wn."""
        return tuple(f"w{i + 1}" for i in range(self.n))

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)

    def default_params(self) -> dict[str, float]:
        return {p.name: p.default for p in self.params}

    def channel(self, name: str) -> Channel:
        for c in self.channels:
            if c.name == name:
                return c
        raise KeyError(name)

    def h(
        self, names: tuple[str, ...] | list[str], x: np.ndarray, params: Mapping[str, float] | None = None
    ) -> np.ndarray:
        """Stack the named sensor channels: x (..., n) -> y (..., len(names))."""
        p = self.default_params() if params is None else {**self.default_params(), **params}
        return np.stack([self.channel(nm).h(x, p) for nm in names], axis=-1)
