"""Specs (and numpy twins) of the drive's component FMUs: ``inertia`` (states th, omega) and ``shaft`` (no
state, direct feed-through). Composed by ``three_inertia_drive.ssd`` (three inertias, two shafts) they are the
``three_inertia`` plant (``plants/three_inertia/twin.py``): inertia i has J = J_i, shaft j has k = k_j, d = d_j,
and shaft j's flange torques enter inertia j's right and inertia j+1's left torque inputs.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dcukf.plants.errors import PlantError
from dcukf.plants.spec import Channel, PlantSpec, Variable

_HERE = Path(__file__).parent


def inertia_f(
    x: np.ndarray, u: np.ndarray | None = None, w: np.ndarray | None = None, params: Mapping[str, float] | None = None
) -> np.ndarray:
    """dx/dt of one inertia: x (..., 2) = [th, omega], u (..., 3) = [tau_l, tau_r, u] [N m], w (..., 2)."""
    J = float((params or {}).get("J", 1.0))
    x = np.asarray(x, dtype=np.float64)
    torque = np.zeros(x.shape[:-1]) if u is None else np.asarray(u, dtype=np.float64).sum(axis=-1)
    dx = np.stack([x[..., 1], torque / J], axis=-1)
    return dx if w is None else dx + w


def shaft_torques(u: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    """Outputs of one shaft from its inputs u (..., 4) = [th_a, omega_a, th_b, omega_b] -> (..., 3) =
    [tau_a, tau_b, twist] ([N m], [N m], [rad])."""
    p = {"k": 1.0, "d": 0.05, **(params or {})}
    u = np.asarray(u, dtype=np.float64)
    twist = u[..., 0] - u[..., 2]
    tau = p["k"] * twist + p["d"] * (u[..., 1] - u[..., 3])
    return np.stack([-tau, tau, twist], axis=-1)


def _no_state_f(x, u=None, w=None, params=None) -> np.ndarray:
    return np.zeros(np.shape(x)[:-1] + (0,))


def _input_output(name: str):
    def h(x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
        raise PlantError(
            f"shaft output '{name}' depends on the shaft's inputs, not on a state; evaluate it with "
            "dcukf.plants.drive.components.shaft_torques(u, params)"
        )

    return h


INERTIA = PlantSpec(
    name="inertia",
    description="One rigid inertia driven by two flange torques and an external torque (drive component)",
    states=(Variable("th", 0.0, "rad", "angle"), Variable("omega", 0.0, "rad/s", "speed")),
    inputs=(
        Variable("tau_l", 0.0, "N.m", "torque of the shaft on the left flange"),
        Variable("tau_r", 0.0, "N.m", "torque of the shaft on the right flange"),
        Variable("u", 0.0, "N.m", "external torque"),
    ),
    params=(Variable("J", 1.0, "kg.m2", "inertia", positive=True),),
    channels=(),
    f=inertia_f,
    source_dir=_HERE / "inertia",
)

SHAFT = PlantSpec(
    name="shaft",
    description="Massless spring-damper shaft between flanges a and b, no state (drive component)",
    states=(),
    inputs=(
        Variable("th_a", 0.0, "rad", "angle of flange a"),
        Variable("omega_a", 0.0, "rad/s", "speed of flange a"),
        Variable("th_b", 0.0, "rad", "angle of flange b"),
        Variable("omega_b", 0.0, "rad/s", "speed of flange b"),
    ),
    params=(Variable("k", 1.0, "N.m/rad", "stiffness"), Variable("d", 0.05, "N.m.s/rad", "damping")),
    channels=(
        Channel("tau_a", _input_output("tau_a"), "N.m", "torque of the shaft on flange a"),
        Channel("tau_b", _input_output("tau_b"), "N.m", "torque of the shaft on flange b"),
        Channel("twist", _input_output("twist"), "rad", "th_a - th_b"),
    ),
    f=_no_state_f,
    source_dir=_HERE / "shaft",
    feedthrough=True,
)

COMPONENTS: dict[str, PlantSpec] = {INERTIA.name: INERTIA, SHAFT.name: SHAFT}
