"""Specs (and numpy twins) of the component FMUs of ``power_grid_14_governor``.

- ``grid``: the ``power_grid_14`` plant (``plants/power_grid``: 5 machines, states delta_i, omega_i, its PMU
  channels and parameters) with one input more, ``Pm_gov`` [p.u.], the governor's change of machine 1's
  mechanical power: d omega_1/dt gains omega_s Pm_gov / M_1 (machine 1's power is Pm1 + Pm_gov).
- ``governor``: a droop governor with a first-order turbine on machine 1 (state Pg [p.u.], input omega
  [rad/s], the machine's speed deviation): T dPg/dt = -Pg - omega / (omega_s R). With R = 0.05 (5 % droop) a
  speed deviation of omega_s R [rad/s] calls for 1 p.u. more power, after the lag T.

Composed, machine 1's speed goes to the governor and its power back to the grid: a feedback system. Neither
component has direct feed-through (the grid's outputs depend on its states, the governor's output is its
state), so there is no algebraic loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from dcukf.plants.power_grid.twin import spec as power_grid_spec
from dcukf.plants.spec import Channel, PlantSpec, Variable

_HERE = Path(__file__).parent
GRID_CASE = "power_grid_14"
OMEGA_S = 2.0 * np.pi * 60.0  # rad/s: the synchronous speed of the IEEE 14-bus case (60 Hz)


def governor_f(
    x: np.ndarray, u: np.ndarray | None = None, w: np.ndarray | None = None, params: Mapping[str, float] | None = None
) -> np.ndarray:
    """dPg/dt of the governor: x (..., 1) = [Pg] [p.u.], u (..., 1) = [omega] [rad/s], w (..., 1)."""
    p = {"T": 0.5, "R": 0.05, "omega_s": OMEGA_S, **(params or {})}
    x = np.asarray(x, dtype=np.float64)
    omega = np.zeros(x.shape[:-1]) if u is None else np.asarray(u, dtype=np.float64)[..., 0]
    dx = ((-x[..., 0] - omega / (p["omega_s"] * p["R"])) / p["T"])[..., None]
    return dx if w is None else dx + w


@lru_cache(maxsize=None)
def grid_spec() -> PlantSpec:
    """``power_grid_14`` with the input ``Pm_gov`` added to machine 1's mechanical power."""
    base = power_grid_spec(GRID_CASE)
    omega_s = float(base.f.case.omega_s)

    def grid_f(x, u=None, w=None, params=None):
        dx = np.array(base.f(x, None, w, params), dtype=np.float64)
        if u is not None:
            M1 = float((params or {}).get("M1", base.default_params()["M1"]))
            dx[..., 1] += omega_s * np.asarray(u, dtype=np.float64)[..., 0] / M1
        return dx

    return replace(
        base,
        name="grid14",
        description=base.description + "; machine 1's mechanical power is Pm1 + the input Pm_gov (the governor's)",
        inputs=(Variable("Pm_gov", 0.0, "", "governor's change of machine 1's mechanical power [p.u.]"),),
        f=grid_f,
        source_dir=_HERE / "grid",
    )


GOVERNOR = PlantSpec(
    name="governor",
    description="Droop governor with a first-order turbine: T dPg/dt = -Pg - omega / (omega_s R) (grid component)",
    states=(Variable("Pg", 0.0, "", "change of mechanical power [p.u.]"),),
    inputs=(Variable("omega", 0.0, "rad/s", "speed deviation of the governed machine"),),
    params=(
        Variable("T", 0.5, "s", "turbine time constant", positive=True),
        Variable("R", 0.05, "", "droop [p.u. speed / p.u. power]", positive=True),
        Variable("omega_s", OMEGA_S, "rad/s", "synchronous speed", positive=True),
    ),
    channels=(
        Channel(
            "h_Pg",
            lambda x, params=None: np.asarray(x, dtype=np.float64)[..., 0],
            "",
            "the governor's change of mechanical power [p.u.]",
            row=(1.0,),
        ),
    ),
    f=governor_f,
    source_dir=_HERE / "governor",
)


def components() -> dict[str, PlantSpec]:
    """The component specs by FMU name: ``grid14`` and ``governor``."""
    grid = grid_spec()
    return {grid.name: grid, GOVERNOR.name: GOVERNOR}
