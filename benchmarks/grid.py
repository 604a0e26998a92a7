"""Power-grid PMU networks: cost per node-step of an estimator's node group on power_grid_14 with many PMU
nodes, with the sensors vectorized over nodes (declared rows and the electrical-power family) and, for
comparison, evaluated node by node (every sensor a plain function, as before issue 19).

Run: ``.venv/bin/python benchmarks/grid.py [--nodes 1000] [--power 0.25] [--plain] [--ticks 10] [--repeats 3]``,
and the NPCC targets: ``.venv/bin/python benchmarks/grid.py --npcc [--duration 60]`` (see below).

- Plant model: power_grid_14's numpy twin (IEEE 14-bus, 5 machines, n = 10), RK4 with 2 sub-steps of 0.01 s
  per base period of 0.02 s, as in ``scenarios/power_grid_14.toml``.
- Network: N PMU nodes on a connected Watts-Strogatz graph (each node joined to its 4 nearest ring neighbours,
  10 % rewired, seed 1; networkx), Metropolis weights. Node v watches machine i = (v - 1) mod 5 + 1: a speed
  PMU (``h_omega<i>``, std 0.02 rad/s) and, for i > 1, an angle PMU (``h_delta<i>_1``, std 0.01 rad); with
  ``--power F`` a fraction F of the nodes (every 1/F-th) also reports the machine's electrical power
  (``h_pe<i>``, std 0.01 p.u.). Every sensor samples every tick.
- Estimator: ``info_diffusion`` with the information mean (``--kind``/``--mean`` to change), B = 1 run,
  diagnostics on; cost per node-step = wall time of predict + update + exchange + estimate + diagnostics over
  ``--ticks`` ticks / (ticks x N x B), best of ``--repeats``, with the process CPU time beside it
  (``group_timing.best_group_tick``, as ``benchmarks/scale.py``); then the CPU time of each stage on a fresh
  group (predict: the twin through RK4, the process model; update: sensor evaluation and CUKF updates, what
  vectorizing the sensors changes; exchange, estimate and diagnostics). BLAS threads as in a campaign's batch
  (``cosim/run/threads.py``: one, unless OMP/OPENBLAS/MKL_NUM_THREADS or DCUKF_BLAS_THREADS say otherwise).

Target (issue 19): N = 1,000, information mean, B = 1: at most 10 us per node-step (850 before the sensors
were vectorized over nodes).

``--npcc``: the issue's NPCC targets on the built-in scenario ``power_grid_npcc`` (48 machines, n = 96, 12 PMU
nodes), ``--duration`` s simulated (default 60), one run (B = 1), ``--log none``, in this process
(``run_campaign(workers=1)``, so one BLAS thread: ``cosim/run/threads.py``): first the information mean
alone (``--estimators info_diffusion``), then all seven estimators. For each campaign: wall and CPU time, the
real-time factor (wall / simulated time) against the target (information mean alone: <= 1, i.e. 60 s for 60 s;
all seven: <= 5, 5 minutes), and per estimator its filter seconds (the summary's ``wall_s``: predict, update,
exchange, estimate of its group) and their real-time factor. A 15-tick campaign first takes the first-call
costs (lazy imports, the swing-equation kernel's load) out of the timings. A short ``--duration`` (2 s) checks the script; the
figures to report are the 60 s ones on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dcukf.blocks.estimators import build_group  # noqa: E402
from dcukf.blocks.models import TwinModel  # noqa: E402
from dcukf.blocks.ports import NodeConfig, SampleFrame, SensorLayout  # noqa: E402
from dcukf.blocks.sensors import SensorModel  # noqa: E402
from dcukf.cosim.run.threads import blas_threads  # noqa: E402
from dcukf.plants.power_grid.twin import load_case, spec as grid_spec  # noqa: E402
from group_timing import best_group_tick, step_group  # noqa: E402
from scale import graph  # noqa: E402

DT = 0.02
TARGET_US = 10.0
#: NPCC targets (issue 19): real-time factor of the whole campaign (wall / simulated time)
NPCC_TARGETS = {"information mean alone": 1.0, "all seven estimators": 5.0}


def pmu_network(N: int, power: float = 0.0, plain: bool = False):
    """(model, sensors, node configs) of N PMU nodes on power_grid_14 (see the module docstring); ``plain``:
    every sensor a plain function of its own (the per-node evaluation)."""
    spec = grid_spec("power_grid_14")
    n, m = spec.n, spec.n // 2
    Q = DT**2 * np.diag(np.tile([0.0, 0.5**2], m)) + 1e-12 * np.eye(n)
    model = TwinModel.from_plant(spec, DT, Q, m=2, comminution="per_period")
    g = graph(N)
    every = int(round(1 / power)) if power > 0 else 0
    sensors, nodes = {}, []
    for v in sorted(g.nodes):
        i = (v - 1) % m + 1
        want = [(f"speed{v}", f"h_omega{i}", 0.02)]
        if i > 1:
            want.append((f"angle{v}", f"h_delta{i}_1", 0.01))
        if every and v % every == 0:
            want.append((f"power{v}", f"h_pe{i}", 0.01))
        for name, out, std in want:
            sm = SensorModel.from_plant(spec, out, std**2, name=name)
            sensors[name] = SensorModel(name, sm.h, sm.R, jac=sm.jac) if plain else sm
        nodes.append(NodeConfig(v, tuple(sorted(set(g.neighbors(v)) | {v})), {}, tuple(w[0] for w in want)))
    return model, sensors, nodes


def _group(N: int, power: float, plain: bool, kind: str, opts: dict, B: int = 1):
    model, sensors, nodes = pmu_network(N, power, plain)
    case = load_case("ieee14")
    ids = [c.node for c in nodes]
    x0 = {l: np.tile(case.x0, (B, 1)) for l in ids}
    P0 = {l: np.tile(0.01 * np.eye(model.n), (B, 1, 1)) for l in ids}
    group = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    rng = np.random.default_rng(0)
    truth = case.x0 + 0.05 * rng.standard_normal((B, model.n))
    names = list(sensors)
    Y = np.concatenate(
        [np.reshape(sensors[s].h(truth), (B, -1)) + 0.01 * rng.standard_normal((B, 1)) for s in names], axis=1
    )
    frame = SampleFrame(SensorLayout(names, [1] * len(names)), Y, np.ones(len(names), dtype=bool))
    K = group.neighbour_table()[0].shape[1]
    delivered = np.ones((K, B, len(ids)), dtype=bool)
    return group, frame, delivered


def stage_times(group, frame, delivered, ticks: int) -> dict[str, float]:
    """CPU time [us] per node-step of each stage (predict, update, exchange + estimate + diagnostics) over
    ``ticks`` ticks after tick 0 (the update stage is what the sensors' evaluation costs)."""
    clock = time.process_time
    spent = {"predict": 0.0, "update": 0.0, "exchange": 0.0}
    step_group(group, 0, frame, delivered)
    for k in range(1, ticks + 1):
        t0 = clock()
        group.predict(k, None)
        t1 = clock()
        group.update(k, frame)
        t2 = clock()
        for r in range(group.rounds):
            group.exchange(k, r, delivered)
        group.estimate()
        group.diagnostics()
        t3 = clock()
        spent["predict"] += t1 - t0
        spent["update"] += t2 - t1
        spent["exchange"] += t3 - t2
    per = ticks * len(group.nodes) * group.batch
    return {k: v / per * 1e6 for k, v in spent.items()}


def npcc(duration: float) -> dict:
    """The NPCC targets (module docstring): {campaign label: {wall, cpu, rtf, target, estimators: {name:
    {filter_s, rtf}}}}, printed as they finish."""
    import tempfile
    import warnings

    from dcukf.cosim.campaign.engines import run_campaign

    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="grid_npcc_") as tmp, warnings.catch_warnings():  # first calls
        warnings.simplefilter("ignore")  # (lazy imports, kernel load, first allocations)
        run_campaign(
            "power_grid_npcc",
            overrides={"runs": 1, "duration": "0.3", "log": "none"},
            out=Path(tmp) / "warm",
            workers=1,
            log_level="none",
        )
    for label, only in (("information mean alone", "info_diffusion"), ("all seven estimators", None)):
        over = {"runs": 1, "duration": str(duration), "log": "none", **({"estimators": [only]} if only else {})}
        with tempfile.TemporaryDirectory(prefix="grid_npcc_") as tmp:
            w0, c0 = time.perf_counter(), time.process_time()
            result = run_campaign("power_grid_npcc", overrides=over, out=Path(tmp) / "out", workers=1, log_level="none")
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            summary = result.summary()
        target = NPCC_TARGETS[label]
        rtf = wall / duration
        per = {name: {"filter_s": e["wall_s"], "rtf": e["wall_s"] / duration} for name, e in summary.items()}
        out[label] = {"wall": wall, "cpu": cpu, "rtf": rtf, "target": target, "estimators": per}
        print(
            f"  {label}: {wall:.1f} s wall ({cpu:.1f} s CPU) for {duration:g} s simulated: real-time factor "
            f"{rtf:.2f} (target <= {target:g}: {'met' if rtf <= target else 'NOT met'})"
        )
        for name, e in per.items():
            print(f"{'':>6}{name:<16} filter {e['filter_s']:8.2f} s   real-time factor {e['rtf']:6.2f}")
    return out


def main(argv: list[str] | None = None) -> dict:
    """Parse the arguments and run, with the BLAS threads a campaign's batch has (one unless the user chose)."""
    with blas_threads():
        return _main(argv)


def _main(argv: list[str] | None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, nargs="*", default=[1000], help="network sizes N (default 1000)")
    ap.add_argument("--power", type=float, default=0.0, help="fraction of the nodes also reporting P_e")
    ap.add_argument(
        "--plain",
        action="store_true",
        help="also time the per-node evaluation (every sensor a plain function; slow: about 1 ms per node-step)",
    )
    ap.add_argument("--kind", default="info_diffusion")
    ap.add_argument("--mean", default="information", help="info_diffusion's mean option")
    ap.add_argument("--ticks", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--npcc",
        action="store_true",
        help="run the NPCC targets instead (power_grid_npcc, B = 1, "
        "--log none: the information mean alone, then all seven estimators)",
    )
    ap.add_argument(
        "--duration", type=float, default=60.0, help="--npcc: simulated seconds (default 60; 2 to check the script)"
    )
    args = ap.parse_args(argv)
    if args.npcc:
        if not args.duration > 0:
            ap.error(f"--duration must be > 0 s, got {args.duration:g}")
        load0 = os.getloadavg()[0]
        print(
            f"power_grid_npcc (n = 96, 12 PMU nodes), B = 1, --log none, {args.duration:g} s simulated; load "
            f"average at start {load0:.2f} on {os.cpu_count()} cores"
        )
        out = {"load_start": load0, "npcc": npcc(args.duration)}
        out["load_end"] = os.getloadavg()[0]
        print(f"(load average at end {out['load_end']:.2f})")
        return out
    opts = {"mean": args.mean} if args.kind == "info_diffusion" else {}
    load0 = os.getloadavg()[0]
    print(
        f"power_grid_14 PMU networks, {args.kind} {opts or ''}, B = 1, power fraction {args.power:g}: wall (CPU) "
        f"us per node-step, best of {args.repeats} x {args.ticks} ticks; load average at start {load0:.2f} on "
        f"{os.cpu_count()} cores"
    )
    out: dict = {"load_start": load0, "rows": {}}
    for N in args.nodes:
        row = {}
        modes = [("vectorized", False)] + ([("per node", True)] if args.plain else [])
        for label, plain in modes:
            ticks = args.ticks if not plain else max(2, min(args.ticks, 3))
            w, c = best_group_tick(lambda: _group(N, args.power, plain, args.kind, opts), 1, ticks, args.repeats)
            st = stage_times(*_group(N, args.power, plain, args.kind, opts), ticks)
            row[label] = {"wall": w, "cpu": c, **st}
            verdict = ""
            if label == "vectorized" and N == 1000 and args.kind == "info_diffusion" and args.mean == "information":
                verdict = f"  (target <= {TARGET_US:g}: {'met' if w <= TARGET_US else 'NOT met'})"
            print(
                f"  N = {N:>5}  {label:<10} {w:9.2f} ({c:8.2f}){verdict}\n"
                f"{'':>20}CPU by stage: predict {st['predict']:.2f}, update (sensors) {st['update']:.2f}, "
                f"exchange + estimate + diagnostics {st['exchange']:.2f}"
            )
        out["rows"][N] = row
    out["load_end"] = os.getloadavg()[0]
    print(f"(load average at end {out['load_end']:.2f})")
    return out


if __name__ == "__main__":
    main()
