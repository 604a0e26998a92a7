"""Co-simulation throughput: ticks per second for ``three_inertia_multirate`` with every estimator, at B = 1
and B = 20 runs in lockstep, with full logging and with logging off, and MCAP messages written per second.

Run: ``.venv/bin/python benchmarks/cosim.py [--seconds S] [--batches 1 20] [--levels none full]`` (S: simulated
seconds per case, default 10). Targets (issue 4): FMU stepping, scheduling and messaging together at most a
quarter of the total at B = 20; (issue 12) full logging writes at least 100,000 messages per second at B = 20.

msgs/s is MCAP messages written / wall time spent in the observers' logging calls (the master's ``logging``
timer: encoding, framing, and waiting for the compression thread when it falls behind). Next to it, msgs/s
of the log writer's own CPU time in the loop's thread (``time.thread_time``: encoding and framing; the zstd
compression runs in the writer's helper thread and is not in it), which a loaded machine does not inflate.
The load average before and after each case is printed: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# this file is named like the package it measures: keep its own folder off the import path
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from dcukf.cosim.run import log_writer  # noqa: E402
from dcukf.cosim.run.assembly import assemble  # noqa: E402
from dcukf.cosim.run.master import run_batch  # noqa: E402
from dcukf.cosim.run.resolve import load_scenario  # noqa: E402
from dcukf.logs.reader import read  # noqa: E402

_CPU = {"thread": 0.0}


def _timed(method):
    def wrapper(self, *args, **kwargs):
        t0 = time.thread_time()
        try:
            return method(self, *args, **kwargs)
        finally:
            _CPU["thread"] += time.thread_time() - t0

    return wrapper


for _hook in ("truth", "sensors", "estimator", "event", "close"):  # the log writer's CPU time in this thread
    setattr(log_writer.LogWriter, _hook, _timed(getattr(log_writer.LogWriter, _hook)))


def case(setup, batch: int, level: str) -> dict[str, float]:
    _CPU["thread"] = 0.0
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_batch(setup, list(range(batch)), log_dir=Path(tmp), log_level=level)
        wall = time.perf_counter() - t0
        messages = sum(sum(c.message_count for c in read(p).channels.values()) for p in res.logs) if res.logs else 0
        size = sum(p.stat().st_size for p in res.logs) / len(res.logs) if res.logs else 0
    tm = res.timing
    filters = sum(res.wall.values()) - tm["messaging"]
    other = tm["total"] - tm["plant"] - tm["logging"] - filters - tm["messaging"]
    return {
        "B": batch,
        "log": level,
        "ticks": setup.scenario.grid.ticks,
        "wall": wall,
        "ticks_per_s": setup.scenario.grid.ticks / tm["total"],
        "plant": tm["plant"],
        "messaging": tm["messaging"],
        "filters": filters,
        "logging": tm["logging"],
        "other": other,
        "total": tm["total"],
        "messages": messages,
        "msgs_per_s": messages / tm["logging"] if tm["logging"] > 0 else float("nan"),
        "writer_cpu": _CPU["thread"],
        "bytes_per_run": size,
        "load": (load0, os.getloadavg()[0]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", default="10", help="simulated seconds per case")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 20])
    ap.add_argument("--levels", nargs="+", default=["none", "full"])
    args = ap.parse_args()
    setup = assemble(load_scenario("three_inertia_multirate").with_overrides(duration=args.seconds))
    print(
        f"three_inertia_multirate, {setup.scenario.grid.ticks} ticks, {len(setup.estimators)} estimators "
        f"({', '.join(e.name for e in setup.estimators)}); {os.cpu_count()} CPUs"
    )
    rows = [case(setup, b, level) for b in args.batches for level in args.levels]
    head = (
        "B",
        "log",
        "ticks/s",
        "plant s",
        "sched+msg s",
        "filters s",
        "logging s",
        "total s",
        "FMU+sched+msg share",
        "messages",
        "msgs/s (logging time)",
        "msgs/s (writer CPU)",
        "MB/run",
        "load before/after",
    )
    print(" | ".join(head))
    for r in rows:
        infra = r["plant"] + r["messaging"] + r["other"]
        compute = r["total"] - r["logging"]
        print(
            " | ".join(
                [
                    str(r["B"]),
                    r["log"],
                    f"{r['ticks_per_s']:.1f}",
                    f"{r['plant']:.3f}",
                    f"{r['messaging'] + r['other']:.3f}",
                    f"{r['filters']:.3f}",
                    f"{r['logging']:.3f}",
                    f"{r['total']:.3f}",
                    f"{infra / compute:.1%} of non-logging time",
                    str(r["messages"]),
                    f"{r['msgs_per_s']:.0f}" if r["messages"] else "-",
                    f"{r['messages'] / r['writer_cpu']:.0f}" if r["messages"] and r["writer_cpu"] else "-",
                    f"{r['bytes_per_run'] / 1e6:.2f}",
                    f"{r['load'][0]:.1f}/{r['load'][1]:.1f}",
                ]
            )
        )
    print(
        "sched+msg = message delivery/accounting outside the blocks plus the rest of the master loop "
        "(sampling, noise, storing results); msgs/s = MCAP messages written / time spent in logging calls."
    )
    setup.close()


if __name__ == "__main__":
    main()
