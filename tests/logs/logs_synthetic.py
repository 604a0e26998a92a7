"""Synthetic but realistically laid-out run logs for the log tests (4 nodes, n = 6, the 3:2 sampling regime).

The numbers are not a filter run: truth follows a damped linear oscillator chain driven by noise, estimates
are truth plus an error drawn from a covariance that decays to a steady state, diagnostics and network
counts have the shapes the master writes. Everything written is returned, so tests can compare exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from dcukf.logs import messages as M
from dcukf.logs.writer import RunLog

NODES = (1, 2, 3, 4)
N_STATE = 6
DT = Fraction(1, 100)


PLANT_CONNECTIONS = ("shaft1.twist -> meter.in", "inertia1.omega -> gain.u")  # as an SSP plant's
PLANT_UNITS = ("rad", "rad/s")


def tick_ns(n: int) -> int:
    """Log time of tick n in integer nanoseconds (n * DT exactly)."""
    return int(n * DT * 1_000_000_000)


# node -> (sampling period in ticks, output names, rows of C)
SENSORS = {
    1: (2, ("h_th12",), [[1, 0, -1, 0, 0, 0]]),
    2: (3, ("h_omega2",), [[0, 0, 0, 1, 0, 0]]),
    3: (2, ("h_th23",), [[0, 0, 1, 0, -1, 0]]),
    4: (3, ("h_th13", "h_omega3"), [[1, 0, 0, 0, -1, 0], [0, 0, 0, 0, 0, 1]]),
}
LINKS = ((1, 2), (2, 1), (2, 3), (3, 2), (3, 4), (4, 3), (4, 1), (1, 4))
STATES = "th1,omega1,th2,omega2,th3,omega3"
UNITS = "th1=rad,omega1=rad/s,th2=rad,omega2=rad/s,th3=rad,omega3=rad/s"  # as the three-inertia FMU declares
SCENARIO_TOML = b'name = "synthetic"\n[plant]\nname = "three_inertia"\n'

Tweak = Callable[[str, int, dict[str, Any]], dict[str, Any]]


def _system() -> np.ndarray:
    A = np.eye(N_STATE)
    for i in range(0, N_STATE, 2):
        A[i, i + 1] = 0.01
        A[i + 1, i] = -0.02
        A[i + 1, i + 1] = 0.995
    return A


def write_run(
    path: Path,
    *,
    ticks: int = 120,
    seed: int = 0,
    estimators: tuple[str, ...] = ("isolated", "info_diffusion"),
    tweak: Tweak | None = None,
    chunk_size: int = 1 << 20,
    background: bool = True,
    fail_at: int | None = None,
    exc: BaseException | None = None,
    diverge: tuple[str, int, int] | None = None,
    scenario_toml: bytes = SCENARIO_TOML,
    bias: Any = None,
) -> dict[str, list[dict[str, Any]]]:
    """Write a synthetic run; returns topic -> list of the messages written. ``tweak(topic, tick, msg)`` may
    alter a message before it is written; ``fail_at``: raise ``exc`` inside the ``with`` body at that tick;
    ``diverge=(estimator, node, tick)`` sets that node's divergence flag from that tick on. An estimator named
    ``centralized`` has the single node 0 holding every sensor. ``scenario_toml``: the attached scenario file;
    ``bias`` (n,): a constant added to every estimate (an error along an invisible direction, say)."""
    rng = np.random.default_rng(seed)
    A = _system()
    L = np.linalg.cholesky(np.diag([1e-6, 1e-4] * 3))
    x = rng.standard_normal(N_STATE) * 0.1
    P_inf = np.diag([0.02, 0.05, 0.03, 0.04, 0.02, 0.06])
    written: dict[str, list[dict[str, Any]]] = {}
    meta = {
        "scenario": "synthetic",
        "seed": str(seed),
        "run": "0",
        "version.dcukf": "0.1.0",
        "version.numpy": np.__version__,
        "fmu.three_inertia.sha256": "ab" * 32,
        "states": STATES,
        "base_period": str(DT),
        "units": UNITS,
    }

    def put(log: RunLog, topic: str, t_ns: int, n: int, msg: dict[str, Any]) -> None:
        if tweak is not None:
            msg = tweak(topic, n, msg)
        written.setdefault(topic, []).append(msg)
        log.write(topic, t_ns, msg)

    with RunLog(
        path, metadata=meta, attachments={"synthetic.toml": scenario_toml}, chunk_size=chunk_size, background=background
    ) as log:
        for n in range(ticks):
            if fail_at is not None and n == fail_at:
                raise exc if exc is not None else RuntimeError("synthetic failure")
            t_ns, t = tick_ns(n), float(n * DT)
            w = L @ rng.standard_normal(N_STATE)
            put(log, "/truth", t_ns, n, M.truth(n, t, x.copy(), w, None))
            put(log, "/plant/connections", t_ns, n, M.plant(n, t, [x[0] - x[2], -x[1]], PLANT_CONNECTIONS, PLANT_UNITS))
            sampled = {}
            for node, (period, outputs, C) in SENSORS.items():
                if n % period == 0:
                    C = np.asarray(C, dtype=float)
                    clean = C @ x
                    y = clean + 0.01 * rng.standard_normal(len(outputs))
                    sampled[node] = (C, y)
                    put(log, f"/sensors/{node}", t_ns, n, M.sensor(n, t, y, clean, [f"s{node}"], outputs))
            decay = np.exp(-n / 40.0)
            for e_i, name in enumerate(estimators):
                nodes = (0,) if name == "centralized" else NODES
                P = np.stack([P_inf * (1 + 0.1 * k + e_i) * (1 + 20 * decay) for k in range(len(nodes))])
                Lp = np.linalg.cholesky(P)
                xhat = x + np.einsum("kij,kj->ki", Lp, rng.standard_normal((len(nodes), N_STATE)))
                if bias is not None:
                    xhat = xhat + np.asarray(bias, dtype=float)
                div = np.zeros(len(nodes), dtype=bool)
                if diverge is not None and diverge[0] == name and n >= diverge[2]:
                    div[nodes.index(diverge[1])] = True
                put(log, f"/estimators/{name}/estimate", t_ns, n, M.estimate(n, t, nodes, xhat, P, div, truth=x))
                if nodes == (0,) and sampled:  # the centre stacks every sensor that sampled
                    stacked = {
                        0: (
                            np.vstack([c for c, _ in sampled.values()]),
                            np.concatenate([y for _, y in sampled.values()]),
                        )
                    }
                else:
                    stacked = sampled
                per_node = []
                for k, node in enumerate(nodes):
                    d: dict[str, Any] = {"F": A}
                    if node in stacked:
                        C, y = stacked[node]
                        S = C @ P[k] @ C.T + 1e-4 * np.eye(len(y))
                        inn = np.linalg.cholesky(S) @ rng.standard_normal(len(y))
                        d.update(
                            H=C,
                            J=C.T @ np.linalg.solve(1e-4 * np.eye(len(y)), C),
                            innovation=inn,
                            S=S,
                            nis=float(inn @ np.linalg.solve(S, inn)),
                            sensors=[f"s{node}"],
                        )
                    per_node.append(d)
                put(log, f"/estimators/{name}/diagnostics", t_ns, n, M.diagnostics(n, t, nodes, per_node))
                lost = (rng.random(len(LINKS)) < 0.1).astype(int)
                put(
                    log,
                    f"/estimators/{name}/network",
                    t_ns,
                    n,
                    M.network(n, t, nodes, [27] * len(nodes), LINKS, 1 - lost, lost),
                )
            if n == ticks // 2:
                put(log, "/events", t_ns, n, {"t": t, "tick": n, "text": "halfway", "kind": "info"})
            x = A @ x + w
    return written
