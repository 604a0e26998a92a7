"""``study()``: read the study, write and resolve every point's variant, run them, reduce, write the plots,
``results.json`` and ``report.md``."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from dcukf.cosim.campaign.progress import OverallProgress
from dcukf.cosim.errors import CosimError
from dcukf.studies.sweep.definition import StudyDef, read_study
from dcukf.studies.sweep.plots import plot_scenario
from dcukf.studies.sweep.points import build_points
from dcukf.studies.sweep.report import render_report
from dcukf.studies.sweep.runner import run_scenario, scenario_settings
from dcukf.studies.sweep.verdict import rule_text, verdict

__all__ = ["study", "results_document"]


def results_document(sd: StudyDef, ctx: dict[str, Any], scenarios: list[dict[str, Any]]) -> dict[str, Any]:
    """``results.json``: the study's settings and, per scenario and swept value, every estimator's figures and
    the verdicts (strict JSON: a number that does not exist is null)."""
    from dcukf.cosim.campaign.summary import strict_json

    doc = {
        "study": sd.name,
        "file": sd.file,
        "sweep": sd.key,
        "values": list(sd.values),
        "set": {k: v for k, v in sd.fixed},
        "graceful_factor": sd.graceful_factor,
        "verdict_rule": rule_text(sd.graceful_factor, sd.numeric),
        "run": ctx,
        "scenarios": [
            {
                "settings": s["settings"],
                "points": [
                    {
                        "value": p.value,
                        "wall_s": p.wall_s,
                        "failed": {str(k): v for k, v in p.failed.items()},
                        "estimators": {n: f.as_dict() for n, f in p.figures.items()},
                    }
                    for p in s["points"]
                ],
                "verdicts": {
                    n: {
                        "label": v.label,
                        "ratio": v.ratio,
                        "harshest": v.harshest,
                        "diverged": v.diverged,
                        "why": v.why,
                    }
                    for n, v in s["verdicts"].items()
                },
            }
            for s in scenarios
        ],
    }
    return strict_json(doc)


def study(
    name: str | Path,
    scenarios: Sequence[str] | None = None,
    *,
    runs: int | None = None,
    values: Sequence[Any] | None = None,
    quick: bool = False,
    out: str | Path | None = None,
    workers: int | None = None,
    resume: bool = False,
    echo: Callable[[str], None] | None = None,
) -> Path:
    """Run the study ``name`` (a built-in study of ``scenarios/studies/`` or a path to a study TOML file) and
    write ``report.md``, ``results.json`` and one PNG per scenario into ``out`` (default ``studies/<name>``);
    returns the path of ``report.md``.

    ``scenarios``: instead of the study's (built-in names or paths); ``runs`` (>= 2) and ``values`` instead of
    the study's; ``quick``: the study's ``[quick]`` runs and duration (after which ``runs`` still applies);
    ``workers``: local worker processes (None: one per core); ``resume``: keep the runs an earlier study left
    in ``out`` for the same variants and run only the missing ones. Every variant is written and resolved
    before anything runs, so a key the scenarios do not know stops the study at once (ScenarioError naming
    the key and the variant file).
    """
    if workers is not None and workers < 1:
        raise CosimError(f"study: workers must be >= 1, got {workers}")
    echo = echo or (lambda s: print(s, file=sys.stderr))
    sd = read_study(name)
    plan = "full"
    if quick:
        sd, plan = sd.quick(), "quick"
    sd = sd.with_changes(
        runs=runs,
        values=tuple(values) if values is not None else None,
        scenarios=tuple(scenarios) if scenarios else None,
    )
    out = Path(out) if out is not None else Path("studies") / sd.name
    t0 = time.perf_counter()
    all_points = build_points(sd, out, echo)
    done = []
    overall = OverallProgress(f"study {sd.name}", sum(1 for sp in all_points for p in sp.points if p.file is not None))
    with overall:  # closed also when a point fails or Ctrl-C stops the study
        for i, sp in enumerate(all_points):
            points = run_scenario(sp, i, workers, resume, echo, overall)
            verdicts = {n: verdict(points, n, sd.graceful_factor, sd.numeric) for n in sp.estimators}
            plot = f"{sp.name}.png"
            plot_scenario(out / plot, sp.name, sd.label, sd.values, sd.numeric, points, sp.estimators)
            done.append({"settings": scenario_settings(sp), "points": points, "verdicts": verdicts, "plot": plot})
    from dcukf import __version__
    from dcukf.plants.build import checkout_root
    from dcukf.studies.provenance import git_commit

    ctx = {
        "plan": plan,
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "wall_s": time.perf_counter() - t0,
        "version": __version__,
        "git": git_commit(checkout_root()),
        "workers": workers if workers is not None else f"{os.cpu_count()} (default: one per core)",
    }
    (out / "results.json").write_text(json.dumps(results_document(sd, ctx, done), indent=2, allow_nan=False))
    report = out / "report.md"
    report.write_text(render_report(sd, ctx, done), encoding="utf-8")
    echo(f"study {sd.name}: report in {report} ({ctx['wall_s']:.1f} s)")
    return report
