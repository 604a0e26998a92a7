"""``dcukf run``: load a scenario, run its campaign, write ``summary.json`` and print the summary table.

Exit codes: 0 the campaign finished (runs whose filters diverged included: divergence is a result, counted in
the summary; ``fail_on_divergence`` makes it 1); 1 runs failed or their plant FMU failed, or the disk filled up
(``cosim.campaign.diskspace``: the finished runs kept, ``--resume`` finishes); 2 a bad scenario or
argument (``dcukf.commands.cli``); 130 interrupted (Ctrl-C), 143 stopped by SIGTERM, 129 by SIGHUP, each
with a partial summary.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from dcukf.cosim.campaign.diskspace import disk_full_error, is_disk_full
from dcukf.cosim.campaign.engines import CampaignDiskFull, CampaignInterrupted, CampaignResult, run_campaign
from dcukf.cosim.campaign.signals import exit_code, stopped_by
from dcukf.cosim.campaign.summary import strict_json
from dcukf.cosim.run.resolve import load_scenario

EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130


def format_summary(result: CampaignResult) -> str:
    """The per-estimator summary as a text table."""
    rows = [
        (
            "estimator",
            "kind",
            f"RMSE (t>{result.scenario.metrics.steady_after})",
            "diverged",
            "scalars/node/tick",
            "filter s",
        )
    ]
    for name, s in result.summary().items():
        rmse = "-" if s["steady_state_rmse"] != s["steady_state_rmse"] else f"{s['steady_state_rmse']:.4g}"
        rows.append(
            (
                name,
                s["kind"],
                rmse,
                f"{s['diverged']}/{s['runs']}",
                f"{s['scalars_per_node_per_tick']:.4g}",
                f"{s['wall_s']:.2f}",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


#: the built-in scenarios whose state-only and subspace filters cross the divergence threshold in the transient
#: of their prior P0 = I (docs/studies.md, docs/benchmarks.md "Reproducing the paper": campaigns b2.p0_small and
#: b2.long rerun them with P0 = 0.01 I and over 300 s)
P0_TRANSIENT_SCENARIOS = ("three_inertia_multirate", "three_inertia_single_rate")

DASH_MEANING = (
    "'-' in the RMSE column: no steady-state RMSE, because the estimator diverged in every run (its "
    "error passed metrics.diverge_threshold after metrics.steady_after ticks, became non-finite, or its "
    "covariance stopped being positive definite) or because no tick lies after metrics.steady_after"
)


def divergence_notes(result: CampaignResult) -> list[str]:
    """The lines ``dcukf run`` prints about divergence: how many (run, estimator) pairs diverged, what a '-'
    means, and for a built-in three-inertia scenario whose estimators diverged in every run where the
    reproduction shows that this is the P0 = I transient."""
    summary = result.summary()
    diverged = sum(int(s["diverged"]) for s in summary.values())
    lines = []
    every = [n for n, s in summary.items() if s["runs"] and s["diverged"] == s["runs"]]
    if diverged:
        m = result.scenario.metrics
        lines.append(
            f"note: {diverged} (run, estimator) pairs diverged (error above {m.diverge_threshold:g} after "
            f"step {m.steady_after}, non-finite, or a covariance failure); they are left out of the RMSE"
            + (f" ('-': {', '.join(every)} diverged in every run)" if every else "")
        )
    if any(s["steady_state_rmse"] != s["steady_state_rmse"] for s in summary.values()):
        lines.append(f"note: {DASH_MEANING}")
    if every and _builtin(result.scenario) and result.scenario.name in P0_TRANSIENT_SCENARIOS:
        lines.append(
            f"note: on {result.scenario.name} this is the transient of the prior P0 = I, not a filter "
            f"that cannot converge: `dcukf check {result.scenario.name}` shows their error maps contract "
            f"(spectral radius below 1), and `dcukf reproduce` reruns them on three_inertia_multirate with "
            f"P0 = 0.01 I and over 300 s "
            f"(report.md, 'B2 beyond the paper's setting: P0 and the horizon'; docs/benchmarks.md, "
            f"'Reproducing the paper')"
        )
    return lines


def _builtin(scenario) -> bool:
    """Whether ``scenario`` is one of dcukf's built-in scenario files (not a user's copy of one)."""
    from dcukf.cosim.config.files import SCENARIO_DIR

    path = getattr(scenario, "path", None)
    return path is not None and SCENARIO_DIR is not None and Path(path).resolve().parent == SCENARIO_DIR.resolve()


def log_sizes(result: CampaignResult) -> tuple[int, int]:
    """(number of MCAP logs, their total bytes) of the finished runs."""
    paths = list(result.logs.values())
    return len(paths), sum(p.stat().st_size for p in paths)


def summary_doc(result: CampaignResult) -> dict:
    """The document of ``summary.json`` (and of ``dcukf run --json``): the campaign's identity, finished /
    failed / retried runs, events and the per-estimator summary. ``interrupted``: Ctrl-C (or SIGTERM / SIGHUP)
    stopped the campaign after ``finished_runs``; ``stopped``: why it stopped early otherwise (a full disk),
    ``unfinished_logs_removed`` the runs whose logs could not be finished."""
    sc = result.scenario
    n_logs, size = log_sizes(result)
    doc = {
        "scenario": sc.name,
        "scenario_sha256": sc.hash,
        "seed": sc.seed,
        "runs": sc.runs,
        "finished_runs": len(result.records),
        "interrupted": result.interrupted,
        "ticks": sc.grid.ticks,
        "base_period": str(sc.delta),
        "wall_s": result.wall,
        "failed_runs": {str(k): v for k, v in sorted(result.failed.items())},
        "retried_runs": {str(k): v for k, v in sorted(result.retried.items())},
        "plant_failed_runs": result.plant_failed,
        "events": {str(k): v for k, v in result.events.items()},
        "log_level": str(sc.log),
        "log_files": n_logs,
        "log_bytes": size,
        "log_bytes_per_run": size / n_logs if n_logs else 0,
        "stopped": result.stopped,
        "unfinished_logs_removed": list(result.unfinished_logs_removed),
        "estimators": result.summary(),
    }
    return doc


def write_summary(result: CampaignResult, path: Path) -> None:
    """``summary.json``: ``summary_doc`` as strict JSON (a value that does not exist, e.g. the RMSE of an
    estimator that diverged in every run, is null), replaced atomically (a temporary file, then a rename)."""
    text = json.dumps(strict_json(summary_doc(result)), indent=2, allow_nan=False)
    tmp = path.with_name(path.name + ".tmp")
    try:  # replaced atomically: a full disk leaves the previous summary (or none), never a truncated one
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _runs_text(runs: list[int]) -> str:
    return str(runs) if len(runs) <= 12 else f"{runs[:10]} and {len(runs) - 10} more"


def run_command(
    scenario: str,
    *,
    runs: int | None = None,
    seed: int | None = None,
    out: str | None = None,
    estimators: list[str] | None = None,
    log: str | None = None,
    workers: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    force: bool = False,
    duration: str | None = None,
    batch: int | None = None,
    fail_on_divergence: bool = False,
    engine: str | None = None,
    federates: int | None = None,
    broker: str | None = None,
    timeout: float | None = None,
    live: int | None = None,
    live_wait: float = 0.0,
    helics_flags: list[str] | None = None,
    as_json: bool = False,
) -> int:
    """Run a campaign from the command line; returns the exit code (module docstring). ``live``: serve the
    running batch to Foxglove on that port (the campaign then runs in this process). ``helics_flags``: the
    HELICS-only options given without ``--engine helics`` (refused unless the scenario's engine is HELICS).
    ``as_json``: standard output gets the summary document (``summary_doc``, as in summary.json) instead of the
    table; every other line goes to standard error."""
    from contextlib import nullcontext

    from dcukf.cosim.campaign.progress import RunProgress

    try:
        sc = load_scenario(scenario)
        overrides = {
            k: v
            for k, v in dict(runs=runs, seed=seed, estimators=estimators, duration=duration, log=log).items()
            if v is not None
        }
        sc = sc.with_overrides(**overrides)
        if helics_flags and (engine or sc.engine.kind) != "helics":
            from dcukf.cosim.errors import CosimError

            them = "them" if len(helics_flags) > 1 else "it"
            raise CosimError(
                f'{", ".join(helics_flags)}: only with --engine helics (or [engine] kind = "helics" '
                f"in the scenario); drop {them}, or add --engine helics"
            )
        out_dir = Path(out) if out else Path("runs") / sc.name
        server = None
        if live is not None:
            from dcukf.cosim.errors import CosimError
            from dcukf.cosim.run.live import LiveServer

            if dask is not None or (workers or 1) > 1:
                raise CosimError("--live runs the campaign in this process: leave out --workers and --dask")
            workers = 1
            server = LiveServer(
                port=live,
                wait=live_wait,
                announce=lambda url: print(
                    f"live view on {url}: in Foxglove, Open connection → Foxglove WebSocket → {url}", file=sys.stderr
                ),
            )
        with (
            RunProgress(f"{sc.name} ({sc.runs} runs)", sc.runs, sc.grid.ticks) as bar,
            server if server is not None else nullcontext(),
        ):
            try:
                if (engine or sc.engine.kind) == "helics":  # federates in separate processes (cosim.distributed)
                    from dcukf.commands.helics import run_helics_campaign

                    result = run_helics_campaign(
                        scenario,
                        overrides=overrides,
                        out=out_dir,
                        federates=federates,
                        broker=broker,
                        timeout=timeout,
                        progress=bar.ticks,
                    )
                else:
                    result = run_campaign(
                        scenario,
                        overrides=overrides,
                        out=out_dir,
                        workers=workers,
                        dask=dask,
                        batch=batch,
                        resume=resume,
                        force=force,
                        progress=bar.ticks,
                        observers=None if server is None else server.observers,
                        on_runs=bar.finished,
                    )
            except CampaignInterrupted as stop:
                result = stop.result
    except CampaignDiskFull as full:
        try:
            write_summary(full.result, out_dir / "summary.json")
            where = f"; partial summary in {out_dir / 'summary.json'}"
        except OSError as exc:
            where = f"; the partial summary could not be written either ({exc.strerror or exc})"
        print(f"dcukf: error: {full}{where}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:  # before the campaign started: nothing ran, nothing to keep
        print(f"interrupted{stopped_by()}", file=sys.stderr)
        return exit_code()
    try:
        write_summary(result, out_dir / "summary.json")
    except OSError as exc:
        if not is_disk_full(exc):
            raise
        raise disk_full_error(
            out_dir,
            f"the summary could not be written to {out_dir / 'summary.json'}; the "
            f"{len(result.records)} finished runs are kept: free space and rerun with "
            f"--resume",
        ) from None
    if result.interrupted:
        print(
            f"interrupted{stopped_by()}: {len(result.records)} of {sc.runs} runs finished; their records and logs "
            f"are kept in {out_dir}, partial summary in {out_dir / 'summary.json'}; rerun with --resume to finish",
            file=sys.stderr,
        )
        return exit_code()
    if as_json:
        from dcukf.commands.json_output import emit

        emit(summary_doc(result))
    else:
        print(format_summary(result))
    n_logs, size = log_sizes(result)
    logs = "no logs (log level none)"
    if n_logs:
        from dcukf.commands.layout import write_layout

        layout = write_layout(result.scenario, out_dir / "layout.json")
        logs = (
            f"logs in {result.log_dir} ({n_logs} files, {size / 1e6:.1f} MB, {size / n_logs / 1e6:.2f} MB per "
            f"run at log level {result.scenario.log}), Foxglove layout {layout}"
        )
    print(
        f"{'' if as_json else chr(10)}{len(result.records)} runs in {result.wall:.1f} s; {logs}, summary in "
        f"{out_dir / 'summary.json'}",
        file=sys.stderr if as_json else sys.stdout,
    )
    if result.retried:
        retried = sorted(result.retried)
        print(
            f"note: a worker process died; runs {_runs_text(retried)} were rerun (listed under retried_runs in "
            f"summary.json)",
            file=sys.stderr,
        )
    for k, why in sorted(result.failed.items()):
        print(f"run {k} failed: {why}", file=sys.stderr)
    events = result.events
    for k in result.plant_failed:
        why = [e for e in events.get(k, []) if e.startswith("FMU ")]
        print(f"run {k} stopped: {why[0] if why else 'the plant FMU failed'} (its log is kept)", file=sys.stderr)
    for line in divergence_notes(result):
        print(line, file=sys.stderr)
    diverged = sum(int(s["diverged"]) for s in result.summary().values())
    if result.failed or result.plant_failed:
        return EXIT_FAILED
    if fail_on_divergence and diverged:
        return EXIT_FAILED
    return EXIT_OK
