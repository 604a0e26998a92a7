"""Wall time of the full ``dcukf reproduce`` with 1 and 2 workers, with full MCAP logging and with logging off,
and (``--profile``) where the time of one B2 batch goes.

Run: ``.venv/bin/python benchmarks/reproduce.py [--quick] [--workers 1 2] [--log full none] [--profile]``.
Target (issue 5): the whole reproduction in at most 60 s with 2 workers including full MCAP logs; (issue 12)
logging at most 25 % of a full-log campaign's wall time: share = (wall with full logs − wall without) / wall
with full logs, per worker count (the load average is printed: the machine is shared).
Each case writes into a fresh temporary folder; the figures printed are measured by this run.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import tempfile
import time
from pathlib import Path

# keep this folder off the import path (benchmarks/cosim.py would shadow the cosim package)
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from dcukf.studies.reproduce import B2_SCENARIO, FULL, QUICK, reproduce  # noqa: E402

TARGET_S = 60.0


def _bytes(folder: Path, pattern: str) -> int:
    return sum(p.stat().st_size for p in folder.rglob(pattern))


def case(workers: int, log: str, quick: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="dcukf-reproduce-") as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        reproduce(out, quick=quick, workers=workers, log=log, echo=lambda s: None)
        wall = time.perf_counter() - t0
        doc = json.loads((out / "results.json").read_text())
        mcap = _bytes(out, "*.mcap")
        n_logs = len(list(out.rglob("*.mcap")))
    return {
        "workers": workers,
        "log": log,
        "wall": wall,
        "campaigns": doc["run"]["campaign_wall_s"],
        "mcap_mb": mcap / 1e6,
        "logs": n_logs,
    }


def profile_batch(log: str, runs: int, duration: str) -> None:
    """cProfile of one lockstep batch of B2 (the dominant cost), grouped by where the time is spent."""
    from dcukf.cosim.run.assembly import assemble
    from dcukf.cosim.campaign.engines import batch_records
    from dcukf.cosim.run.master import run_batch
    from dcukf.cosim.run.resolve import load_scenario

    sc = load_scenario(B2_SCENARIO).with_overrides(runs=runs, duration=duration)
    setup = assemble(sc)
    with tempfile.TemporaryDirectory() as tmp:
        prof = cProfile.Profile()
        t0 = time.perf_counter()
        prof.enable()
        res = run_batch(setup, list(range(runs)), log_dir=Path(tmp), log_level=log, keep=("F", "J"))
        t1 = time.perf_counter()
        batch_records(sc, res, 8)
        prof.disable()
        t2 = time.perf_counter()
    tm = getattr(res, "timing", None) or {}
    print(
        f"\nprofile: one B2 batch, {runs} runs x {setup.scenario.grid.ticks} ticks, log {log}, "
        f"{len(setup.estimators)} estimators (cProfile on; its overhead inflates absolute times)"
    )
    print(f"  run_batch {t1 - t0:.2f} s, reduction to records (RMSE, λ, NEES, Gramian) {t2 - t1:.2f} s")
    if tm:
        filt = sum(res.wall.values()) - tm.get("messaging", 0.0)
        print(
            "  master timers: "
            + ", ".join(f"{k} {v:.2f} s" for k, v in tm.items())
            + f"; filters (blocks, per-estimator clocks minus messaging) {filt:.2f} s"
        )
    print("  per estimator (filter wall s): " + ", ".join(f"{k} {v:.2f}" for k, v in res.wall.items()))
    groups = {
        "blocks/ (filters)": "/blocks/",
        "logs/ (MCAP)": "/logs/",
        "cosim/run/log_writer (log messages)": "log_writer.py",
        "cosim/plant_driver + fmpy (FMU stepping)": ("plant_driver.py", "/fmpy/"),
        "cosim/metrics (reduction)": "metrics.py",
        "cosim/ other": "/cosim/",
        "numpy/scipy": ("/numpy/", "/scipy/"),
        "mcap/zstandard/orjson": ("/mcap/", "zstandard", "orjson"),
    }
    totals = dict.fromkeys(groups, 0.0)
    totals["other"] = 0.0
    st = pstats.Stats(prof)
    for (file, _, _), (_, _, tottime, _, _) in st.stats.items():
        for g, keys in groups.items():
            if any(k in file for k in ((keys,) if isinstance(keys, str) else keys)):
                totals[g] += tottime
                break
        else:
            totals["other"] += tottime
    whole = sum(totals.values())
    print("  self time by place (cProfile tottime):")
    for g, v in sorted(totals.items(), key=lambda kv: -kv[1]):
        print(f"    {g:42s} {v:7.2f} s  {v / whole:6.1%}")
    print("  top functions by cumulative time:")
    st.sort_stats("cumulative").print_stats(18)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="time the reduced --quick plan instead of the full one")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--log", nargs="+", choices=("full", "estimates", "none"), default=["full", "none"])
    ap.add_argument("--profile", action="store_true", help="also cProfile one B2 batch (10 runs, full log)")
    args = ap.parse_args()
    plan = QUICK if args.quick else FULL
    print(
        f"dcukf reproduce ({plan.label}: B1 {plan.b1_runs} runs x 2 regimes, B2 {plan.b2_runs} runs x "
        f"{plan.b2_duration_s:g} s) on {os.cpu_count()} CPUs"
    )
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    rows = [case(w, lg, args.quick) for w in args.workers for lg in args.log]
    names = list(rows[0]["campaigns"])
    head = ["workers", "log", "total s"] + [f"{n} s" for n in names] + ["MCAP MB", "logs", "target"]
    print(" | ".join(head))
    for r in rows:
        tgt = ""
        if r["workers"] == 2 and r["log"] == "full" and not args.quick:
            tgt = f"{'met' if r['wall'] <= TARGET_S else 'missed'} (<= {TARGET_S:g} s)"
        print(
            " | ".join(
                [str(r["workers"]), r["log"], f"{r['wall']:.1f}"]
                + [f"{r['campaigns'][n]:.1f}" for n in names]
                + [f"{r['mcap_mb']:.1f}", str(r["logs"]), tgt]
            )
        )
    by = {(r["workers"], r["log"]): r for r in rows}
    for w in args.workers:
        full, none = by.get((w, "full")), by.get((w, "none"))
        if full and none:
            share = (full["wall"] - none["wall"]) / full["wall"]
            print(
                f"{w} worker(s): logging share of the full-log wall time {share:.1%} "
                f"({'met' if share <= 0.25 else 'missed'}: <= 25 %), {full['mcap_mb']:.1f} MB of logs"
            )
    print(f"load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if args.profile:
        profile_batch("full", runs=10, duration=f"{plan.b2_duration_s:g}")


if __name__ == "__main__":
    main()
