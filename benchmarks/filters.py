"""Cost of the estimators per node-step (predict + update + fusion), beside filterpy's UKF.

Run: ``.venv/bin/python benchmarks/filters.py [--quick]``. Prints one table:

- every estimator on the four-node benchmark graph (Metropolis weights, every sensor sampling every tick),
  for n = 2 (``wac`` twin, RK4, m = 1) and n = 6 (``three_inertia``, exact linear model), at B = 1, 100,
  1000 runs in lockstep, as the master steps it: one vectorized node group per estimator
  (``build_group``); cost per node-step = wall time / (ticks x nodes x B), best of five repeats, and the
  process CPU time beside it (less sensitive to a loaded machine); diagnostics (F, H, Sigma^f, Sigma, J) on
  unless the row says otherwise;
- filterpy's ``UnscentedKalmanFilter`` (same sigma set: Merwe alpha = 1, beta = 0, kappa = 3 - n; same
  process and measurement functions), one predict + update per run, in the same process;
- the Model Exchange FMU process model (``blocks.models.FMUModel``): cost per sigma point per base period
  (m = 1: four derivative evaluations) and per derivative evaluation, FMI 2.0 and 3.0.

A last table compares, at n = 6, each estimator with ``kernel = "auto"`` (compiled where it applies; 1.0x
where it does not) and with its numpy reference. Targets: issue 3, info_diffusion at B = 1000, n = 6 at most 5 us per node-step; issue 11, the same at most
2 us (network sizes: ``benchmarks/scale.py``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dcukf.blocks.estimators import build_group  # noqa: E402
from dcukf.blocks.models import LinearModel, TwinModel  # noqa: E402
from dcukf.blocks.ports import NodeConfig, SampleFrame, SensorLayout  # noqa: E402
from dcukf.blocks.sensors import SensorModel  # noqa: E402
from group_timing import best_group_tick, best_ukf_step  # noqa: E402

EDGES = ((1, 2), (1, 3), (2, 3), (3, 4))


def _nodes(sensor_of: dict[int, tuple[str, ...]]) -> list[NodeConfig]:
    nb = {l: {l} for l in sensor_of}
    for a, b in EDGES:
        nb[a].add(b)
        nb[b].add(a)
    return [NodeConfig(l, tuple(sorted(nb[l])), {}, sensor_of[l]) for l in sensor_of]


def setup(n: int):
    """(model, sensors, nodes, x_prior, name) of the n = 2 or n = 6 benchmark."""
    if n == 2:
        from dcukf.plants.wac.twin import SPEC

        dt = 0.1
        model = TwinModel.from_plant(SPEC, dt, dt**2 * np.diag([0.01**2, 0.1**2]), m=1)
        sig = {"h1": 0.1, "h2": 0.2, "h3": 0.3, "h4": 0.4}
        sensors = {k: SensorModel.from_plant(SPEC, k, s**2) for k, s in sig.items()}
        nodes = _nodes({1: ("h1",), 2: ("h2",), 3: ("h3",), 4: ("h4",)})
        return model, sensors, nodes, np.array([1.0, 0.5]), "wac twin RK4 m=1"
    from dcukf.plants.three_inertia.twin import matrices

    A, Bu, C = matrices()
    model = LinearModel.from_continuous(A, 0.05, sigma_w=0.02, B=Bu)
    rows = {"s1": [0], "s2": [1], "s3": [2], "s4": [3, 4]}
    sensors = {k: SensorModel.linear(k, C[r], 0.02**2 * np.eye(len(r))) for k, r in rows.items()}
    nodes = _nodes({1: ("s1",), 2: ("s2",), 3: ("s3",), 4: ("s4",)})
    return model, sensors, nodes, np.zeros(6), "three_inertia linear"


def time_estimator(kind: str, opts: dict, n: int, B: int, ticks: int, repeats: int = 3) -> tuple[float, float]:
    """Best (wall, CPU) time per node-step [us] over ``repeats`` runs of ``ticks`` ticks (tick 0 excluded)."""
    model, sensors, nodes, x, _ = setup(n)
    ids = [c.node for c in nodes] + [0]
    x0 = {l: np.tile(x, (B, 1)) for l in ids}
    P0 = {l: np.tile(np.eye(n), (B, 1, 1)) for l in ids}
    rng = np.random.default_rng(0)
    names = list(sensors)
    Y = np.concatenate(
        [
            sensors[s].h(np.tile(x, (B, 1))).reshape(B, -1) + 0.01 * rng.standard_normal((B, sensors[s].p))
            for s in names
        ],
        axis=1,
    )
    frame = SampleFrame(SensorLayout(names, [sensors[s].p for s in names]), Y, np.ones(len(names), dtype=bool))

    def make():
        group = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
        ids_t, _ = group.neighbour_table()
        return group, frame, np.ones((ids_t.shape[1], B, len(group.nodes)), dtype=bool)

    return best_group_tick(make, B, ticks, repeats)


def time_filterpy(n: int, steps: int, repeats: int = 3) -> float | None:
    """filterpy UKF: best wall time of one predict + update [us] (one run), same model and sigma set."""
    try:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    except ImportError:
        return None
    model, sensors, nodes, x, _ = setup(n)
    sm = sensors[nodes[0].sensors[0]]
    pts = MerweScaledSigmaPoints(n, alpha=1.0, beta=0.0, kappa=3.0 - n)
    ukf = UnscentedKalmanFilter(
        dim_x=n,
        dim_z=sm.p,
        dt=model.dt,
        hx=lambda s: np.atleast_1d(sm.h(s)),
        fx=lambda s, dt: model.propagate(s),
        points=pts,
    )
    ukf.Q, ukf.R = model.Q, sm.R
    return best_ukf_step(ukf, x, np.atleast_1d(sm.h(x)) + 0.01, steps, repeats)


def time_fmu(name: str, fmi_version: int, B: int = 20, repeats: int = 3) -> tuple[float, float] | None:
    """FMU process model: best cost per sigma point per base period and per derivative evaluation [us]."""
    try:
        from dcukf.plants.build import build_fmu
        from dcukf.blocks.models.fmu import FMUModel

        path = build_fmu(name, fmi_version=fmi_version)
    except Exception as exc:  # no compiler, or plants.build missing
        print(f"  (FMU {name} FMI {fmi_version} unavailable: {exc})")
        return None
    n = 2 if name == "wac" else 6
    fm = FMUModel(path, 0.1, np.eye(n), m=1)
    X = np.random.default_rng(0).standard_normal((B, 2 * n + 1, n))
    fm.propagate(X)
    best = math.inf
    for _ in range(repeats):
        e0 = fm.evaluations
        t0 = time.perf_counter()
        fm.propagate(X)
        el = time.perf_counter() - t0
        best = min(best, el)
    evals = fm.evaluations - e0
    fm.close()
    points = X.shape[0] * X.shape[1]
    return best / points * 1e6, best / evals * 1e6


ROWS = [
    ("isolated", {}),
    ("state_diffusion", {}),
    ("state_diffusion", {"fusion_weights": "ci"}),
    ("subspace", {}),
    ("info_diffusion", {"mean": "information"}),
    ("info_diffusion", {"mean": "diffusion"}),
    ("info_diffusion", {"mean": "information", "diagnostics": False}),
    ("hinf", {"theta": 100.0}),
    ("wac_ukf", {"rounds": 5}),
    ("centralized", {}),
]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer ticks and one repeat (a smoke run)")
    args = ap.parse_args(argv)
    rep = 1 if args.quick else 5
    batches = (1, 100, 1000)

    def ticks_for(B: int) -> int:  # about 10^4 run-ticks per measurement (B = 1: 100 ticks)
        if args.quick:
            return max(3, 1000 // B) if B > 1 else 10
        return max(10, 10000 // B) if B > 1 else 100

    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        "dcukf estimators (vectorized node groups): cost per node-step [us] = wall / (ticks x nodes x B), "
        f"best of {rep}, CPU time in parentheses (load average at start {load:.2f} on {os.cpu_count()} cores)"
    )
    print("four-node graph (edges 1-2 1-3 2-3 3-4), Metropolis weights, every sensor sampling every tick")
    for n in (2, 6):
        _, _, _, _, label = setup(n)
        print(f"\nn = {n} ({label})")
        print(f"  {'estimator':<50}" + "".join(f"{'B=' + str(B):>18}" for B in batches))
        for kind, opts in ROWS:
            desc = kind + ("" if not opts else " " + ",".join(f"{k}={v}" for k, v in opts.items()))
            cells = [time_estimator(kind, opts, n, B, ticks_for(B), rep) for B in batches]
            print(f"  {desc:<50}" + "".join(f"{w:10.2f} ({c:5.2f})" for w, c in cells))
        fp = time_filterpy(n, 200 if not args.quick else 20, rep)
        if fp is None:
            print("  filterpy not installed (pip extra 'bench')")
        else:
            print(f"  {'filterpy UnscentedKalmanFilter predict+update':<50}{fp:12.2f}{'(one run; x B for B runs)':>36}")
    print("\nModel Exchange FMU process model (blocks.models.FMUModel, m = 1, RK4: 4 derivative calls/point)")
    for name in ("wac", "three_inertia"):
        for v in (2, 3):
            r = time_fmu(name, v, repeats=rep)
            if r is not None:
                print(
                    f"  {name:<14} FMI {v}.0: {r[0]:8.2f} us per sigma point per base period, "
                    f"{r[1]:6.2f} us per setContinuousStates + getDerivatives"
                )
    print(
        "\nn = 6, the compiled kernels (blocks.estimators.compiled) against the numpy groups, B = 1 and 100: "
        "CPU us per node-step, numpy / compiled"
    )
    for kind, opts in ROWS:
        desc = kind + ("" if not opts else " " + ",".join(f"{k}={v}" for k, v in opts.items()))
        cells = []
        for B in (1, 100):
            comp = time_estimator(kind, {**opts, "kernel": "auto"}, 6, B, ticks_for(B), rep)[1]
            ref = time_estimator(kind, {**opts, "kernel": "numpy"}, 6, B, ticks_for(B), rep)[1]
            cells.append(f"{comp:8.2f} vs {ref:8.2f} ({ref / comp:4.1f}x)")
        print(f"  {desc:<50}" + "".join(f"{c:>30}" for c in cells))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"\ntargets: info_diffusion (information mean) at B = 1000, n = 6: <= 5 us per node-step (issue 3), "
        f"<= 2 us (issue 11) (load average at end {load:.2f})"
    )


if __name__ == "__main__":
    main()
