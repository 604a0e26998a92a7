"""Where and how a reproduction ran: date, machine, workers, versions, git commit of the checkout, seeds and
wall times (the "Run" section of report.md and ``run`` of results.json)."""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any

from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.studies.provenance import git_commit
from dcukf.studies.reproduce.study import Plan

__all__ = ["run_context"]


def run_context(
    plan: Plan, results: Mapping[str, CampaignResult], workers: int | None, log: str, wall_s: float, run_wall_s: float
) -> dict[str, Any]:
    """The run's context: plan, wall times (s; ``run_wall_s`` the campaigns alone), machine, workers, MCAP log
    level, package versions, git commit, seeds, steady-state start and failed runs per campaign."""
    from dcukf.cosim.run.assembly import versions
    from dcukf.plants.build import checkout_root

    return {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "plan": plan.label,
        "b1_runs": plan.b1_runs,
        "b2_runs": plan.b2_runs,
        "b2_duration_s": plan.b2_duration_s,
        "b2_long_s": plan.b2_long_s,
        "b2_p0_small_s": plan.duration_s("b2.p0_small"),
        "b2_long_window_s": plan.b2_long_window_s,
        "radius_wall_s": None,
        "b2_ticks": results["b2"].scenario.grid.ticks,
        "wall_s": wall_s,
        "campaign_wall_s": {n: r.wall for n, r in results.items()},
        "run_wall_s": run_wall_s,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "workers": workers if workers is not None else f"{os.cpu_count()} (default: os.cpu_count())",
        "log": log,
        "versions": versions(),
        "git": git_commit(checkout_root()),
        "seeds": {n: {"seed": r.scenario.seed, "runs": r.scenario.runs} for n, r in results.items()},
        "steady_after": results["b2"].scenario.metrics.steady_after,
        "failed": {n: {str(k): v for k, v in r.failed.items()} for n, r in results.items() if r.failed},
    }
