"""How the vectorized estimator kernel scales: cost per node-step against the network size N and the state
dimension n, at B = 1 and B = 100 runs, with memory, beside filterpy's UKF per step, in one process.

Run: ``.venv/bin/python benchmarks/scale.py [--quick] [--json out.json] [--plot out.png] [--profile N]``.

- Networks: connected Watts-Strogatz graphs built with networkx (each node joined to its 4 nearest ring
  neighbours, 10 % of the edges rewired, seed 1), Metropolis weights; one scalar linear sensor per node,
  sampling every tick.
- Models: n = 6 is the three-inertia plant's exact linear model (as in ``benchmarks/filters.py``); other n a
  chain of n/2 unit masses joined by unit springs and light dampers (exact ZOH, Delta = 0.05 s), node i
  measuring the position of mass i mod n/2.
- Estimator: ``info_diffusion`` with the information mean (the paper's Algorithm 3), diagnostics on.
- Cost per node-step = wall time of the estimator's group for predict + update + exchange + estimate +
  diagnostics, divided by (ticks x N x B), best of the repeats; memory = the peak of traced numpy/Python
  allocations over one build and a few ticks (tracemalloc), per node and run.
- filterpy: ``UnscentedKalmanFilter`` with the same sigma set (Merwe alpha = 1, beta = 0, kappa = 3 - n), one
  predict + update of one run, same process and measurement functions.
- ``--profile N``: cProfile of a B = 1 run of N nodes; prints the number of Python function calls per tick
  (the same for every N: no Python loop over nodes in the tick path) and the top functions.
  ``--profile-master N``: the same for the whole co-simulation master (``run_batch``) on an N-node
  three-inertia scenario (FMU plant, sensors, links, the estimator, the result store).
- ``--memory N``: the resident memory of campaign runs (``run_campaign``, ``--log none``, each in a fresh
  process) of the N-node three-inertia scenario lasting 5, 30 and 60 s simulated: at the last tick and the
  process's peak, metrics included (issue 19: at most 500 MB for N = 1,000 and flat in the run length).

Targets (issue 19, the compiled kernels of ``blocks.estimators.compiled``): n = 6, B = 1: N = 64 at most 3 us
per node-step, N = 1,000 at most 1.5 us; N = 4, B = 1,000: at most 1.5 us. ``--kernel numpy`` measures the
sweeps with the numpy reference groups (the targets are printed for both). The first run of a state dimension
compiles its kernels (announced on stderr) before anything is timed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dcukf.blocks.estimators import build_group  # noqa: E402
from dcukf.blocks.models import LinearModel  # noqa: E402
from dcukf.blocks.ports import NodeConfig, SampleFrame, SensorLayout  # noqa: E402
from dcukf.blocks.sensors import SensorModel  # noqa: E402
from group_timing import best_group_tick, best_ukf_step, step_group  # noqa: E402

DT = 0.05


def graph(N: int, seed: int = 1):
    """A connected small-world graph of N nodes (networkx), nodes 1..N."""
    import networkx as nx

    if N <= 5:
        g = nx.cycle_graph(N) if N > 2 else nx.path_graph(N)
    else:
        g = nx.connected_watts_strogatz_graph(N, 4, 0.1, seed=seed)
    return nx.relabel_nodes(g, {v: v + 1 for v in g.nodes})


def model_and_rows(n: int):
    """(process model, output matrix rows (m, n)) of the benchmark plant of state dimension n."""
    if n == 6:
        from dcukf.plants.three_inertia.twin import matrices

        A, Bu, C = matrices()
        return LinearModel.from_continuous(A, DT, sigma_w=0.02, B=Bu), C
    if n % 2:
        raise ValueError(f"n = {n}: the chain benchmark needs an even state dimension")
    m = n // 2
    K = np.zeros((m, m))
    for i in range(m - 1):  # springs between neighbouring masses, one to the wall
        K[i, i] += 1.0
        K[i + 1, i + 1] += 1.0
        K[i, i + 1] -= 1.0
        K[i + 1, i] -= 1.0
    K[0, 0] += 1.0
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-K, -0.05 * np.eye(m)]])
    C = np.hstack([np.eye(m), np.zeros((m, m))])
    return LinearModel.from_continuous(A, DT, sigma_w=0.02), C


def network(N: int, n: int):
    """(model, sensors, node configs) of the benchmark network."""
    model, C = model_and_rows(n)
    g = graph(N)
    sensors = {f"s{v}": SensorModel.linear(f"s{v}", C[(v - 1) % C.shape[0]][None], [[0.02**2]]) for v in g.nodes}
    nodes = [NodeConfig(v, tuple(sorted(set(g.neighbors(v)) | {v})), {}, (f"s{v}",)) for v in sorted(g.nodes)]
    return model, sensors, nodes


KERNEL = "auto"  # the node-group implementation measured (--kernel): 'auto' (compiled where it applies), 'numpy'


def _group(N: int, n: int, B: int, kind: str = "info_diffusion", opts=None):
    model, sensors, nodes = network(N, n)
    ids = [c.node for c in nodes]
    rng = np.random.default_rng(0)
    x0 = {l: np.zeros((B, n)) for l in ids}
    P0 = {l: np.tile(np.eye(n), (B, 1, 1)) for l in ids}
    group = build_group(
        kind,
        nodes=nodes,
        model=model,
        sensors=sensors,
        x0=x0,
        P0=P0,
        options=opts if opts is not None else {"mean": "information", "kernel": KERNEL},
    )
    truth = rng.standard_normal((B, n))
    names = list(sensors)
    Y = np.concatenate([sensors[s].h(truth) + 0.02 * rng.standard_normal((B, 1)) for s in names], axis=1)
    ys = SampleFrame(SensorLayout(names, [1] * len(names)), Y, np.ones(len(names), dtype=bool))  # as the master
    ids_t, valid = group.neighbour_table()
    delivered = np.broadcast_to(np.ones((ids_t.shape[1], 1, len(ids)), dtype=bool), (ids_t.shape[1], B, len(ids)))
    return group, ys, delivered


def time_group(N: int, n: int, B: int, ticks: int, repeats: int, kernel: str | None = None) -> tuple[float, float]:
    """Best (wall, CPU) time per node-step [us] of info_diffusion (information mean) over ``repeats`` runs,
    with ``kernel`` (default: ``KERNEL``). The CPU time of the process is less sensitive to other work on the
    machine than the wall time."""
    opts = {"mean": "information", "kernel": kernel or KERNEL}
    return best_group_tick(lambda: _group(N, n, B, opts=opts), B, ticks, repeats)


def memory_group(N: int, n: int, B: int, ticks: int = 3) -> float:
    """Peak traced memory [bytes] of building the group and running a few ticks."""
    tracemalloc.start()
    group, ys, delivered = _group(N, n, B)
    for k in range(ticks):
        step_group(group, k, ys, delivered)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del group
    return float(peak)


def time_filterpy(n: int, steps: int, repeats: int) -> float | None:
    """filterpy UKF: best wall time of one predict + update [us] (one run), same model and sigma set."""
    try:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    except ImportError:
        return None
    model, C = model_and_rows(n)
    c = C[0]
    pts = MerweScaledSigmaPoints(n, alpha=1.0, beta=0.0, kappa=3.0 - n)
    ukf = UnscentedKalmanFilter(
        dim_x=n, dim_z=1, dt=DT, hx=lambda s: np.atleast_1d(c @ s), fx=lambda s, dt: model.propagate(s), points=pts
    )
    ukf.Q, ukf.R = model.Q, np.array([[0.02**2]])
    return best_ukf_step(ukf, np.zeros(n), np.array([0.01]), steps, repeats)


def profile(N: int, ticks: int = 20) -> None:
    """Python function calls per tick of a B = 1, N-node info_diffusion run (cProfile)."""
    import cProfile
    import pstats

    group, ys, delivered = _group(N, 6, 1)
    step_group(group, 0, ys, delivered)
    pr = cProfile.Profile()
    pr.enable()
    for k in range(1, ticks + 1):
        step_group(group, k, ys, delivered)
    pr.disable()
    st = pstats.Stats(pr)
    calls = sum(v[1] for v in st.stats.values())
    print(f"profile: N = {N}, B = 1, {ticks} ticks: {calls / ticks:.0f} Python function calls per tick")
    st.sort_stats("tottime").print_stats(12)


def master_scenario(N: int, duration: float = 1.0) -> str:
    """A three-inertia scenario of N nodes (the benchmark graph, one sensor per node reading one of the
    plant's five outputs, every base tick) with the info_diffusion estimator, as TOML text."""
    g = graph(N)
    outs = ["h_th12", "h_omega2", "h_th23", "h_th13", "h_omega3"]
    lines = [
        f'name = "scale_{N}"',
        f"duration = {duration}",
        "base_period = 0.05",
        "runs = 1",
        "seed = 1",
        'log = "none"',
        "",
        "[plant]",
        'builtin = "three_inertia"',
        "",
        "[plant.noise]",
    ]
    lines += [f"w{i} = 0.02" for i in range(1, 7)]
    lines += [
        "",
        "[model]",
        'kind = "linear"',
        "",
        "[initial]",
        "mean = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
        "cov = 1.0",
        "",
        "[estimate]",
        "mean = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
        "cov = 1.0",
        "",
    ]
    for v in sorted(g.nodes):
        lines += [
            "[[sensors]]",
            f'name = "s{v}"',
            f"node = {v}",
            f'outputs = ["{outs[(v - 1) % 5]}"]',
            "std = 0.02",
            "period = 0.05",
            "",
        ]
    edges = ", ".join(f"[{a}, {b}]" for a, b in sorted(tuple(sorted(e)) for e in g.edges))
    lines += [
        "[network]",
        f"nodes = [{', '.join(str(v) for v in sorted(g.nodes))}]",
        f"edges = [{edges}]",
        'weights = "metropolis"',
        'links = { model = "ideal" }',
        "",
        "[[estimators]]",
        'name = "info_diffusion_im"',
        'kind = "info_diffusion"',
        'options = { mean = "information" }',
        "",
    ]
    return "\n".join(lines)


def profile_master(N: int) -> None:
    """cProfile of the co-simulation master (``run_batch``: FMU plant, sensors, links, the estimator's group,
    the result store) on an N-node three-inertia scenario. A batch also builds its group, draws its noise
    and binds its links once; the calls per tick are the difference between a 2 s and a 1 s run, divided by
    the 20 extra ticks."""
    import cProfile
    import pstats
    import tempfile
    from dcukf.cosim.run.assembly import assemble
    from dcukf.cosim.run.master import run_batch
    from dcukf.cosim.run.resolve import load_scenario

    counts, walls = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for duration in (1.0, 2.0):
            path = Path(tmp) / f"scale_{N}_{duration:g}.toml"
            path.write_text(master_scenario(N, duration))
            setup = assemble(load_scenario(path))
            try:
                run_batch(setup, [0], log_level="none")  # warm-up (FMU instances, caches)
                pr = cProfile.Profile()
                pr.enable()
                res = run_batch(setup, [0], log_level="none")
                pr.disable()
            finally:
                setup.close()
            T = setup.scenario.grid.ticks
            counts[T] = sum(v[1] for v in pstats.Stats(pr).stats.values())
            walls[T] = res.wall["info_diffusion_im"]
            last = pr
    (t1, c1), (t2, c2) = sorted(counts.items())
    print(
        f"master: N = {N}, B = 1: {(c2 - c1) / (t2 - t1):.0f} Python function calls per tick "
        f"({c1} for {t1} ticks, {c2} for {t2} ticks, setup included); the estimator "
        f"{(walls[t2] - walls[t1]) / (t2 - t1) * 1e3:.1f} ms per tick under the profiler"
    )
    pstats.Stats(last).sort_stats("tottime").print_stats(10)


def _rss_mb() -> float:
    """This process's resident memory [MB] (Linux /proc; the peak from getrusage elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1e3
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def _peak_rss_mb() -> float:
    """This process's peak resident memory [MB] (getrusage; kB on Linux)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def memory_one(N: int, duration: float) -> dict[str, float]:
    """One ``--log none`` campaign run (in this process) of the N-node three-inertia scenario lasting
    ``duration`` s: the resident memory [MB] at its last tick and the process's peak (metrics included)."""
    import tempfile
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.cosim.run.observers import Observer

    seen: dict[str, float] = {}
    last = round(duration / DT)

    class Rss(Observer):
        def truth(self, tick, x, w, u):
            if tick == last:
                seen["last_tick"] = _rss_mb()

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"scale_{N}.toml"
        path.write_text(master_scenario(N, duration))
        run_campaign(path, workers=1, log_level="none", observers=lambda setup, runs: [Rss()])
    seen["peak"] = _peak_rss_mb()
    return seen


def memory_run(N: int, durations: tuple[float, ...] = (5.0, 30.0, 60.0)) -> dict[float, dict[str, float]]:
    """Resident memory [MB] of ``--log none`` runs of the N-node three-inertia scenario lasting each of
    ``durations`` [s], each in a fresh process (``memory_one``): at the run's last tick and the peak."""
    import subprocess

    out = {}
    for d in durations:
        code = (
            f"import sys, json; sys.path.insert(0, {str(Path(__file__).parent)!r}); import scale; "
            f"print(json.dumps(scale.memory_one({N}, {d})))"
        )
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        out[d] = json.loads(p.stdout.strip().splitlines()[-1])
        print(
            f"  {d:>5g} s simulated: resident {out[d]['last_tick']:7.0f} MB at the last tick, peak "
            f"{out[d]['peak']:7.0f} MB",
            flush=True,
        )
    return out


def _ticks(N: int, B: int, quick: bool) -> int:
    """About 2 * 10^4 node-run-ticks per measurement (at least 3 ticks, at most 200)."""
    target = 2000 if quick else 20000
    return int(min(200, max(3, target // (N * B))))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer ticks and one repeat (a smoke run)")
    ap.add_argument("--json", type=Path, help="write the measurements to this JSON file")
    ap.add_argument("--plot", type=Path, help="write a log-log plot (png/svg/pdf) of the measurements")
    ap.add_argument("--profile", type=int, metavar="N", help="profile a B = 1 run of N nodes and stop")
    ap.add_argument("--markdown", type=Path, help="print the tables of a --json file as markdown and stop")
    ap.add_argument(
        "--profile-master",
        type=int,
        metavar="N",
        help="profile the co-simulation master on an N-node three-inertia scenario and stop",
    )
    ap.add_argument(
        "--memory",
        type=int,
        metavar="N",
        help="resident memory of an N-node three-inertia run (--log none) at 5, 30, 60 s simulated, and stop",
    )
    ap.add_argument("--sizes", type=int, nargs="*", default=[4, 16, 64, 256, 1024])
    ap.add_argument("--dims", type=int, nargs="*", default=[2, 6, 20, 96])
    ap.add_argument("--dims-nodes", type=int, default=16, help="N of the sweep over n (default 16)")
    ap.add_argument(
        "--kernel",
        choices=("auto", "numpy"),
        default="auto",
        help="node groups of the sweeps: 'auto' (the default: compiled where it applies, n <= 24) or "
        "'numpy' (the reference); the targets are printed for both",
    )
    args = ap.parse_args(argv)
    global KERNEL
    KERNEL = args.kernel
    if args.profile:
        profile(args.profile)
        return {}
    if args.profile_master:
        profile_master(args.profile_master)
        return {}
    if args.memory:
        print(
            f"resident memory, N = {args.memory} three-inertia nodes, info_diffusion (information mean), B = 1, "
            f"--log none (load average {os.getloadavg()[0]:.2f})"
        )
        return {"memory_mb": memory_run(args.memory)}
    if args.markdown:
        print(markdown(json.loads(args.markdown.read_text()), args.dims_nodes))
        return {}
    rep = 1 if args.quick else 3
    load0 = os.getloadavg()[0]
    out: dict = {"load_start": load0, "cores": os.cpu_count(), "N": {}, "n": {}, "filterpy": {}, "targets": {}}
    print(
        f"dcukf node groups: info_diffusion (information mean), cost per node-step [us] = wall / (ticks x N x B), "
        f"best of {rep}; memory = traced peak / (N x B) [kB]; load average at start {load0:.2f} on "
        f"{os.cpu_count()} cores"
    )
    print("\nagainst N (n = 6, three-inertia linear model): wall (CPU) us per node-step, traced memory")
    print(f"  {'N':>6}{'B=1':>18}{'B=100':>18}{'kB/node B=1':>14}{'kB/node-run B=100':>19}")
    for N in args.sizes:
        row = {}
        for B in (1, 100):
            row[f"us_B{B}"], row[f"cpu_B{B}"] = time_group(N, 6, B, _ticks(N, B, args.quick), rep)
            row[f"mem_B{B}"] = memory_group(N, 6, B)
        out["N"][N] = row
        print(
            f"  {N:>6}{row['us_B1']:>10.2f} ({row['cpu_B1']:5.2f}){row['us_B100']:>10.2f} ({row['cpu_B100']:5.2f})"
            f"{row['mem_B1'] / N / 1e3:>14.1f}{row['mem_B100'] / N / 100 / 1e3:>19.2f}"
        )
    fp6 = time_filterpy(6, 50 if args.quick else 300, rep)
    print(
        f"  filterpy UnscentedKalmanFilter n = 6, one predict + update: "
        f"{'not installed' if fp6 is None else f'{fp6:.1f} us'}"
    )
    N = args.dims_nodes
    print(f"\nagainst n (N = {N}; n = 6 three-inertia, others a chain of n/2 masses): wall (CPU) us per node-step")
    print(f"  {'n':>6}{'B=1':>18}{'B=100':>18}{'kB/node B=1':>14}{'kB/node-run B=100':>19}{'filterpy us':>13}")
    for n in args.dims:
        row = {}
        for B in (1, 100):
            ticks = _ticks(N, B, args.quick) if n <= 20 else 2
            row[f"us_B{B}"], row[f"cpu_B{B}"] = time_group(N, n, B, ticks, rep if n <= 20 else 1)
            row[f"mem_B{B}"] = memory_group(N, n, B, ticks=2)
        fp = time_filterpy(n, 20 if args.quick or n > 20 else 200, rep)
        row["filterpy_us"] = fp
        out["n"][n] = row
        print(
            f"  {n:>6}{row['us_B1']:>10.2f} ({row['cpu_B1']:5.2f}){row['us_B100']:>10.2f} ({row['cpu_B100']:6.2f})"
            f"{row['mem_B1'] / N / 1e3:>14.1f}{row['mem_B100'] / N / 100 / 1e3:>19.2f}"
            f"{fp if fp is not None else float('nan'):>13.1f}"
        )
    print("\ntargets (issue 19, n = 6, information mean): wall (CPU) us per node-step, compiled and numpy groups")
    t = out["targets"]
    for kern in ("compiled", "numpy"):
        t[f"N64_B1_{kern}"] = time_group(64, 6, 1, _ticks(64, 1, args.quick), rep, kern)
        t[f"N1000_B1_{kern}"] = time_group(1000, 6, 1, _ticks(1000, 1, args.quick), rep, kern)
        t[f"N4_B1000_{kern}"] = time_group(4, 6, 1000, _ticks(4, 1000, args.quick), rep, kern)
    for key, label, goal in (
        ("N64_B1", "N = 64, B = 1", 3.0),
        ("N1000_B1", "N = 1,000, B = 1", 1.5),
        ("N4_B1000", "N = 4, B = 1,000", 1.5),
    ):
        (w, c), (wn, cn) = t[f"{key}_compiled"], t[f"{key}_numpy"]
        print(
            f"  {label:<18} compiled {w:8.2f} ({c:5.2f}) (target <= {goal:g}: wall {'met' if w <= goal else 'NOT met'}, "
            f"CPU {'met' if c <= goal else 'NOT met'}); numpy {wn:8.2f} ({cn:5.2f})"
        )
    out["filterpy"]["n6"] = fp6
    out["load_end"] = os.getloadavg()[0]
    print(f"(load average at end {out['load_end']:.2f})")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    if args.plot:
        plot(out, args.plot, args.dims_nodes)
    return out


def markdown(out: dict, dims_nodes: int) -> str:
    """The measurements as the markdown tables of docs/benchmarks.md: wall (CPU) us per node-step."""

    def f(x: float) -> str:
        return f"{x:,.0f}" if x >= 100 else (f"{x:.1f}" if x >= 10 else f"{x:.2f}")

    lines = [
        "| N (n = 6) | B = 1 | B = 100 | memory, kB per node (B = 1) | memory, kB per node-run (B = 100) |",
        "|---:|---:|---:|---:|---:|",
    ]
    for k, r in sorted(((int(k), v) for k, v in out["N"].items())):
        lines.append(
            f"| {k:,} | {f(r['us_B1'])} ({f(r['cpu_B1'])}) | {f(r['us_B100'])} ({f(r['cpu_B100'])}) | "
            f"{r['mem_B1'] / k / 1e3:.1f} | {r['mem_B100'] / k / 100 / 1e3:.1f} |"
        )
    if out["filterpy"].get("n6"):
        lines.append(f"| filterpy UKF, one run | {f(out['filterpy']['n6'])} | | | |")
    lines += [
        "",
        f"| n (N = {dims_nodes}) | B = 1 | B = 100 | memory, kB per node (B = 1) | memory, kB per node-run "
        f"(B = 100) | filterpy |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    N = dims_nodes
    for k, r in sorted(((int(k), v) for k, v in out["n"].items())):
        lines.append(
            f"| {k} | {f(r['us_B1'])} ({f(r['cpu_B1'])}) | {f(r['us_B100'])} ({f(r['cpu_B100'])}) | "
            f"{r['mem_B1'] / N / 1e3:,.1f} | {r['mem_B100'] / N / 100 / 1e3:,.1f} | "
            f"{f(r['filterpy_us']) if r['filterpy_us'] else '-'} |"
        )
    t = out["targets"]
    lines += [
        "",
        "targets, wall (CPU): " + "; ".join(f"{k}: {f(t[k][0])} ({f(t[k][1])})" for k in t),
        f"load average {out['load_start']:.1f} at the start, {out['load_end']:.1f} at the end",
    ]
    return "\n".join(lines)


def plot(out: dict, path: Path, dims_nodes: int) -> None:
    """Log-log plot: cost per node-step against N and against n, B = 1 and 100, filterpy beside."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    out = {**out, "N": {int(k): v for k, v in out["N"].items()}, "n": {int(k): v for k, v in out["n"].items()}}
    Ns = sorted(out["N"])
    for B, c in ((1, "C0"), (100, "C1")):
        a.loglog(Ns, [out["N"][k][f"us_B{B}"] for k in Ns], "o-", color=c, label=f"dcukf B = {B}, wall")
        a.loglog(Ns, [out["N"][k][f"cpu_B{B}"] for k in Ns], "o:", color=c, mfc="none", label=f"dcukf B = {B}, CPU")
    if out["filterpy"].get("n6"):
        a.axhline(out["filterpy"]["n6"], color="k", ls="--", label="filterpy UKF (one run)")
    a.set_xlabel("nodes N")
    a.set_ylabel("us per node-step")
    a.set_title("n = 6, info_diffusion")
    a.legend(fontsize=7)
    ns = sorted(out["n"])
    for B, c in ((1, "C0"), (100, "C1")):
        b.loglog(ns, [out["n"][k][f"us_B{B}"] for k in ns], "o-", color=c, label=f"dcukf B = {B}, wall")
        b.loglog(ns, [out["n"][k][f"cpu_B{B}"] for k in ns], "o:", color=c, mfc="none", label=f"dcukf B = {B}, CPU")
    b.loglog(ns, [out["n"][k]["filterpy_us"] for k in ns], "k^--", label="filterpy UKF (one run)")
    b.set_xlabel("state dimension n")
    b.set_title(f"N = {dims_nodes}")
    b.legend(fontsize=7)
    for ax in (a, b):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
