"""The benchmark networks of ../shared/benchmarks.md as test fixtures (plain functions)."""

from __future__ import annotations

import numpy as np

from dcukf.blocks.models import LinearModel, TwinModel
from dcukf.blocks.ports import NodeConfig
from dcukf.blocks.sensors import SensorModel

EDGES = ((1, 2), (1, 3), (2, 3), (3, 4))


def neighbourhoods(edges=EDGES, nodes=(1, 2, 3, 4)) -> dict[int, tuple[int, ...]]:
    nb = {l: {l} for l in nodes}
    for a, b in edges:
        nb[a].add(b)
        nb[b].add(a)
    return {l: tuple(sorted(v)) for l, v in nb.items()}


def configs(sensors: dict[int, tuple[str, ...]], edges=EDGES) -> list[NodeConfig]:
    nb = neighbourhoods(edges, tuple(sensors))
    return [NodeConfig(node=l, neighbours=nb[l], weights={}, sensors=sensors[l]) for l in sensors]


def wac(dt: float = 0.1, m: int = 2, sigma_w=(0.01, 0.1)):
    """The WAC-style benchmark: twin model, sensors h1..h4 at nodes 1..4, straddling priors."""
    from dcukf.plants.wac.twin import SPEC

    Q = dt**2 * np.diag(np.asarray(sigma_w) ** 2)
    model = TwinModel.from_plant(SPEC, dt, Q, m=m)
    sig = {"h1": 0.1, "h2": 0.2, "h3": 0.3, "h4": 0.4}
    sensors = {k: SensorModel.from_plant(SPEC, k, s**2) for k, s in sig.items()}
    nodes = configs({1: ("h1",), 2: ("h2",), 3: ("h3",), 4: ("h4",)})
    priors = {1: [1.0, 1.0], 2: [-1.0, 1.0], 3: [1.0, -1.0], 4: [-1.0, -1.0], 0: [1.0, 0.0]}
    return model, sensors, nodes, priors


def three_inertia(dt: float = 0.05, std: float = 0.02):
    """The three-inertia network: exact linear model, sensors of benchmarks.md."""
    from dcukf.plants.three_inertia.twin import CHANNELS, matrices

    A, Bu, C = matrices()
    model = LinearModel.from_continuous(A, dt, sigma_w=std, B=Bu)
    rows = {"s1": [0], "s2": [1], "s3": [2], "s4": [3, 4]}
    sensors = {k: SensorModel.linear(k, C[r], std**2 * np.eye(len(r))) for k, r in rows.items()}
    nodes = configs({1: ("s1",), 2: ("s2",), 3: ("s3",), 4: ("s4",)})
    return model, sensors, nodes, CHANNELS


def priors(nodes, x, P, B):
    """x0/P0 mappings (node ids and key 0) broadcasting x (n,) or (B, n), P (n, n)."""
    n = np.shape(P)[-1]
    xb = np.broadcast_to(np.asarray(x, dtype=float), (B, n)).copy()
    Pb = np.broadcast_to(np.asarray(P, dtype=float), (B, n, n)).copy()
    ids = [c.node for c in nodes] + [0]
    return {l: xb.copy() for l in ids}, {l: Pb.copy() for l in ids}


def kalman(model, sensors, names, x0, P0, ticks, samples, u=None):
    """Reference linear Kalman filter, one run at a time (plain loops): x (T, B, n), P (T, B, n, n).

    The measurements of the sensors ``names`` that sampled at a tick are stacked into one update.
    """
    A, Bd, Q = model.A_d, model.B_d, model.Q
    B, n = x0.shape
    xs = np.zeros((ticks, B, n))
    Ps = np.zeros((ticks, B, n, n))
    for b in range(B):
        x, P = x0[b].copy(), P0[b].copy()
        for k in range(ticks):
            if k > 0:
                x = A @ x
                if u is not None:
                    x = x + Bd @ u(k)[b]
                P = A @ P @ A.T + Q
            s = samples(k)
            got = [nm for nm in names if nm in s]
            if got:
                C = np.vstack([sensors[nm].jacobian(x) for nm in got])
                R = np.zeros((C.shape[0], C.shape[0]))
                i = 0
                for nm in got:
                    p = sensors[nm].p
                    R[i : i + p, i : i + p] = sensors[nm].R
                    i += p
                y = np.concatenate([s[nm][b] for nm in got])
                S = C @ P @ C.T + R
                K = np.linalg.solve(S, C @ P).T
                x = x + K @ (y - C @ x)
                P = P - K @ S @ K.T
                P = 0.5 * (P + P.T)
            xs[k, b], Ps[k, b] = x, P
    return xs, Ps
