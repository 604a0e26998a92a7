"""Per-tick overhead of the HELICS engine against the embedded master, for N = 4 and N = 64 nodes.

Run: ``.venv/bin/python benchmarks/helics.py [--seconds S] [--federates K]`` (needs ``dcukf[helics]``).
Cases (B = 2 runs in lockstep, log level ``full``, plant ``three_inertia``):

- N = 4: the built-in ``three_inertia_multirate`` with all nine estimators (R = 5 exchange rounds), and with
  ``state_diffusion`` alone (R = 1);
- N = 64: a ring of 64 nodes, each with one sensor (the plant's five outputs in turn, every 2nd tick), with
  ``state_diffusion`` (R = 1).

Each case runs on the embedded master (``run_batch``: loop time ``timing['total']``) and on HELICS
(``run_helics`` on 127.0.0.1: K filter federates in their own processes, loop time ``total - startup``,
startup = until every federate has joined); overhead per tick = (HELICS loop - embedded loop) / ticks.
K: one federate per node for N = 4 and 4 federates (16 nodes each) for N = 64, and K = 1 (every node in one
filter federate: no parallel filter work, so the difference is HELICS's grants, the messages' encoding and
the reports) for both. The load average before and after is printed: other processes on the machine change
the numbers.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# keep this folder off the import path (benchmarks/ is not a package)
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from dcukf.cosim.distributed.launch import run_helics  # noqa: E402
from dcukf.cosim.run.assembly import assemble  # noqa: E402
from dcukf.cosim.run.master import run_batch  # noqa: E402
from dcukf.cosim.run.resolve import load_scenario  # noqa: E402

OUTPUTS = ("h_th12", "h_omega2", "h_th23", "h_th13", "h_omega3")


def ring_scenario(n_nodes: int) -> str:
    """A three-inertia scenario on a ring of ``n_nodes`` nodes, one sensor per node, state diffusion."""
    sensors = "".join(
        f'\n[[sensors]]\nname = "s{i}"\nnode = {i}\noutputs = ["{OUTPUTS[(i - 1) % 5]}"]\nstd = 0.02\nperiod = 0.1\n'
        for i in range(1, n_nodes + 1)
    )
    edges = ", ".join(f"[{i}, {i % n_nodes + 1}]" for i in range(1, n_nodes + 1))
    return f"""name = "ring{n_nodes}"
duration = 10.0
base_period = 0.05
runs = 2
seed = 3
log = "full"

[plant]
builtin = "three_inertia"
parameters = {{ J1 = 1.0, J2 = 2.0, J3 = 1.0, k1 = 1.0, k2 = 1.0, d1 = 0.05, d2 = 0.05 }}
inputs = {{ u1 = 0.0, u2 = 0.0, u3 = 0.0 }}

[plant.noise]
w1 = 0.02
w2 = 0.02
w3 = 0.02
w4 = 0.02
w5 = 0.02
w6 = 0.02

[model]
kind = "linear"

[initial]
mean = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
cov = 1.0

[estimate]
mean = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
cov = 1.0
{sensors}
[network]
nodes = {list(range(1, n_nodes + 1))}
edges = [{edges}]
weights = "metropolis"

[[estimators]]
name = "state_diffusion"
kind = "state_diffusion"

[metrics]
invisible = [[1.0, 0.0, 1.0, 0.0, 1.0, 0.0]]
"""


def case(label: str, scenario: str | Path, overrides: dict, federates: int | None) -> dict:
    sc = load_scenario(scenario).with_overrides(**overrides)
    setup = assemble(sc)
    ticks = sc.grid.ticks
    with tempfile.TemporaryDirectory() as tmp:
        res = run_batch(setup, range(sc.runs), log_dir=Path(tmp), log_level=sc.log)
    embedded = res.timing["total"]
    setup.close()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run = run_helics(scenario, overrides=overrides, out=Path(tmp), federates=federates, timeout=120)
        wall = time.perf_counter() - t0
    tm = run.timing
    loop = tm["total"] - tm["startup"]
    return {
        "case": label,
        "nodes": len(sc.nodes),
        "K": len(run.stats.federates),
        "ticks": ticks,
        "estimators": len(sc.estimators),
        "embedded_ms": 1e3 * embedded / ticks,
        "helics_ms": 1e3 * loop / ticks,
        "overhead_ms": 1e3 * (loop - embedded) / ticks,
        "startup_s": tm["startup"],
        "wall_s": wall,
        "wait_share": tm["wait"] / tm["total"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", default="10", help="simulated seconds per case (default 10: 201 ticks)")
    ap.add_argument("--federates", type=int, default=None, help="filter federates for N = 64 (default 4)")
    args = ap.parse_args()
    common = {"runs": 2, "duration": args.seconds}
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        ring = Path(tmp) / "ring64.toml"
        ring.write_text(ring_scenario(64))
        sd = {**common, "estimators": ["state_diffusion"]}
        rows = [
            case("three_inertia_multirate, 9 estimators", "three_inertia_multirate", common, None),
            case("three_inertia_multirate, state_diffusion", "three_inertia_multirate", sd, None),
            case("three_inertia_multirate, state_diffusion", "three_inertia_multirate", sd, 1),
            case("ring of 64, state_diffusion", ring, common, args.federates or 4),
            case("ring of 64, state_diffusion", ring, common, 1),
        ]
    head = (
        "case",
        "N",
        "K",
        "ticks",
        "embedded ms/tick",
        "HELICS ms/tick",
        "overhead ms/tick",
        "startup s",
        "HELICS wall s",
    )
    print(" | ".join(head))
    for r in rows:
        print(
            " | ".join(
                [
                    r["case"],
                    str(r["nodes"]),
                    str(r["K"]),
                    str(r["ticks"]),
                    f"{r['embedded_ms']:.2f}",
                    f"{r['helics_ms']:.2f}",
                    f"{r['overhead_ms']:.2f}",
                    f"{r['startup_s']:.1f}",
                    f"{r['wall_s']:.1f}",
                ]
            )
        )
    print(
        f"load average after: {os.getloadavg()[0]:.1f}; B = 2 runs, log level full, on {os.cpu_count()} cores; K filter federates in their own processes plus "
        "the plant federate (this process); startup = until every federate had joined."
    )


if __name__ == "__main__":
    main()
