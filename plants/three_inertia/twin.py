"""Numpy twin of the ``three_inertia`` plant (reconstructed; see ``docs/benchmarks.md``).

State x = [th1, omega1, th2, omega2, th3, omega3] (the paper's w_i are the speeds omega_i;
in the FMU the names w1..w6 belong to the process-noise inputs); three inertias in a free chain joined by two spring-damper shafts:
  J1 dw1/dt = -k1(th1-th2) - d1(w1-w2) + u1
  J2 dw2/dt =  k1(th1-th2) + d1(w1-w2) - k2(th2-th3) - d2(w2-w3) + u2
  J3 dw3/dt =  k2(th2-th3) + d2(w2-w3) + u3
Process noise w_i is added to each state's derivative. The plant is linear: ``matrices`` gives (A, B_u, C),
``linear_system`` a python-control ``StateSpace`` and ``discretize`` the exact ZOH discretization.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import control
import numpy as np

from dcukf.plants.spec import Channel, PlantSpec, Variable

PARAMS = {"J1": 1.0, "J2": 2.0, "J3": 1.0, "k1": 1.0, "k2": 1.0, "d1": 0.05, "d2": 0.05}
CHANNELS = ("h_th12", "h_omega2", "h_th23", "h_th13", "h_omega3")
INVISIBLE = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])  # rigid-body mode, invisible to every sensor


def _p(params: Mapping[str, float] | None) -> dict[str, float]:
    return dict(PARAMS) if params is None else {**PARAMS, **params}


def matrices(params: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time (A (6,6), B_u (6,3), C (5,6)); C stacks the channels in ``CHANNELS`` order."""
    p = _p(params)
    J1, J2, J3, k1, k2, d1, d2 = (p[k] for k in ("J1", "J2", "J3", "k1", "k2", "d1", "d2"))
    A = np.zeros((6, 6))
    A[0, 1] = A[2, 3] = A[4, 5] = 1.0
    A[1] = np.array([-k1, -d1, k1, d1, 0.0, 0.0]) / J1
    A[3] = np.array([k1, d1, -k1 - k2, -d1 - d2, k2, d2]) / J2
    A[5] = np.array([0.0, 0.0, k2, d2, -k2, -d2]) / J3
    Bu = np.zeros((6, 3))
    Bu[1, 0], Bu[3, 1], Bu[5, 2] = 1.0 / J1, 1.0 / J2, 1.0 / J3
    C = np.array(
        [
            [1.0, 0, -1.0, 0, 0, 0],  # th1 - th2
            [0, 0, 0, 1.0, 0, 0],  # omega2
            [0, 0, 1.0, 0, -1.0, 0],  # th2 - th3
            [1.0, 0, 0, 0, -1.0, 0],  # th1 - th3
            [0, 0, 0, 0, 0, 1.0],  # omega3
        ]
    )
    return A, Bu, C


def f(
    x: np.ndarray, u: np.ndarray | None = None, w: np.ndarray | None = None, params: Mapping[str, float] | None = None
) -> np.ndarray:
    """Vector field dx/dt, x (..., 6), u (..., 3) torques [N m] or None, w (..., 6) or None -> (..., 6)."""
    A, Bu, _ = matrices(params)
    dx = np.asarray(x, dtype=np.float64) @ A.T
    if u is not None:
        dx = dx + np.asarray(u) @ Bu.T
    if w is not None:
        dx = dx + w
    return dx


def linear_system(params: Mapping[str, float] | None = None) -> control.StateSpace:
    """python-control ``StateSpace`` with inputs [u1..u3, w1..w6] and outputs ``CHANNELS``."""
    A, Bu, C = matrices(params)
    B = np.hstack([Bu, np.eye(6)])
    return control.ss(
        A,
        B,
        C,
        np.zeros((C.shape[0], B.shape[1])),
        inputs=["u1", "u2", "u3"] + [f"w{i}" for i in range(1, 7)],
        outputs=list(CHANNELS),
        states=[v.name for v in SPEC.states],
    )


def discretize(
    dt: float, sigma_w: Sequence[float] | float = 0.02, params: Mapping[str, float] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ZOH discretization at period ``dt`` [s].

    Returns (A_d = e^{A dt}, Gamma = int_0^dt e^{A tau} dtau, Q_d = Gamma diag(sigma_w^2) Gamma^T) for noise
    held constant over each period; all (6, 6).
    """
    A, _, _ = matrices(params)
    n = A.shape[0]
    # ZOH of dx/dt = A x + I w: the input matrix of the sampled system is Gamma
    sampled = control.c2d(control.ss(A, np.eye(n), np.eye(n), np.zeros((n, n))), dt, method="zoh")
    Ad, Gamma = np.asarray(sampled.A), np.asarray(sampled.B)
    s2 = np.broadcast_to(np.asarray(sigma_w, dtype=np.float64) ** 2, (n,))
    Q = (Gamma * s2) @ Gamma.T
    return Ad, Gamma, 0.5 * (Q + Q.T)


def _row(i: int):
    def h(x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
        return np.asarray(x) @ matrices(params)[2][i]

    return h


SPEC = PlantSpec(
    name="three_inertia",
    description="Three-inertia network with individually undetectable nodes, reconstructed",
    states=(
        Variable("th1", 0.0, "rad", "angle of inertia 1"),
        Variable("omega1", 0.0, "rad/s", "speed of inertia 1"),
        Variable("th2", 0.0, "rad", "angle of inertia 2"),
        Variable("omega2", 0.0, "rad/s", "speed of inertia 2"),
        Variable("th3", 0.0, "rad", "angle of inertia 3"),
        Variable("omega3", 0.0, "rad/s", "speed of inertia 3"),
    ),
    inputs=(
        Variable("u1", 0.0, "N.m", "torque on inertia 1"),
        Variable("u2", 0.0, "N.m", "torque on inertia 2"),
        Variable("u3", 0.0, "N.m", "torque on inertia 3"),
    ),
    params=(
        Variable("J1", 1.0, "kg.m2", "inertia 1", positive=True),
        Variable("J2", 2.0, "kg.m2", "inertia 2", positive=True),
        Variable("J3", 1.0, "kg.m2", "inertia 3", positive=True),
        Variable("k1", 1.0, "N.m/rad", "shaft stiffness 1-2"),
        Variable("k2", 1.0, "N.m/rad", "shaft stiffness 2-3"),
        Variable("d1", 0.05, "N.m.s/rad", "shaft damping 1-2"),
        Variable("d2", 0.05, "N.m.s/rad", "shaft damping 2-3"),
    ),
    channels=(
        Channel("h_th12", _row(0), "rad", "th1 - th2"),
        Channel("h_omega2", _row(1), "rad/s", "omega2"),
        Channel("h_th23", _row(2), "rad", "th2 - th3"),
        Channel("h_th13", _row(3), "rad", "th1 - th3"),
        Channel("h_omega3", _row(4), "rad/s", "omega3"),
    ),
    f=f,
    source_dir=Path(__file__).parent,
)
