"""Numpy twin of the ``wac`` plant (WAC-style benchmark, reconstructed; see ``docs/benchmarks.md``).

dx1/dt = x2 + w1,  dx2/dt = -a sin(x1) - b x2 + w2, with a = 1, b = 0.2 by default.
Sensors: h1 = x1 sin(x1), h2 = x1 + x2, h3 = x2^2, h4 = x2.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dcukf.plants.spec import Channel, PlantSpec, Variable

PARAMS = {"a": 1.0, "b": 0.2}


def f(
    x: np.ndarray, u: np.ndarray | None = None, w: np.ndarray | None = None, params: Mapping[str, float] = PARAMS
) -> np.ndarray:
    """Vector field dx/dt, x (..., 2) -> (..., 2) [1/s]; ``u`` is unused (the plant has no input)."""
    x = np.asarray(x, dtype=np.float64)
    a = params.get("a", PARAMS["a"])
    b = params.get("b", PARAMS["b"])
    dx = np.empty_like(x)
    dx[..., 0] = x[..., 1]
    dx[..., 1] = -a * np.sin(x[..., 0]) - b * x[..., 1]
    if w is not None:
        dx = dx + w
    return dx


def h1(x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    return x[..., 0] * np.sin(x[..., 0])


def h2(x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    return x[..., 0] + x[..., 1]


def h3(x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    return x[..., 1] ** 2


def h4(x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    return x[..., 1]


SPEC = PlantSpec(
    name="wac",
    description="WAC-style stochastic nonlinear benchmark (damped pendulum), reconstructed",
    states=(Variable("x1", 1.0, "rad", "pendulum angle"), Variable("x2", 0.0, "rad/s", "angular velocity")),
    inputs=(),
    params=(Variable("a", 1.0, "1/s2", "gravity coefficient"), Variable("b", 0.2, "1/s", "damping")),
    channels=(
        Channel("h1", h1, "rad", "x1*sin(x1) (even channel)"),
        Channel("h2", h2, "", "x1 + x2"),
        Channel("h3", h3, "rad2/s2", "x2^2 (quadratic channel)"),
        Channel("h4", h4, "rad/s", "x2"),
    ),
    f=f,
    source_dir=Path(__file__).parent,
)
