"""``results.json``: every number of the report, the full time series per estimator, the paper's numbers
(``paper.toml``, with their sources), the criteria and the checked claims. NaN is written as null."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.studies.reproduce.claims import Claim
from dcukf.studies.reproduce.reduce import Reduction
from dcukf.studies.reproduce.study import B1_SCENARIOS, B2_SCENARIO, Plan
from dcukf.studies.stats import RESAMPLES, EstimatorStats

__all__ = ["results_document", "write_results", "jsonable"]

_RUN_KEYS = (
    "date",
    "plan",
    "wall_s",
    "run_wall_s",
    "campaign_wall_s",
    "machine",
    "workers",
    "log",
    "versions",
    "git",
    "seeds",
    "failed",
    "radius_wall_s",
)


def _iv(iv) -> dict:
    return {
        "estimate": iv.estimate,
        "lower": iv.lower,
        "upper": iv.upper,
        "method": iv.method,
        "resamples": iv.resamples,
        "confidence": iv.confidence,
    }


def jsonable(x: object) -> object:
    """Plain JSON values; NaN/inf become null (documented in results.json under 'null')."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    return x


def _stats_json(s: EstimatorStats) -> dict:
    d = {
        "kind": s.kind,
        "runs": s.runs,
        "diverged": s.diverged,
        "steady_state_rmse": s.steady_state_rmse,
        "median_run_steady_state_rmse": s.median_run_rmse,
        "scalars_per_node_per_tick": s.scalars_per_node_per_tick,
        "filter_wall_s": s.filter_wall_s,
        "flagged": s.flagged,
        "divergence_tick_median": s.divergence_tick_median,
        "rmse_over_time": s.rmse_over_time,
        "max_projected_eigenvalue_median": s.eig_median,
        "nodes": s.nodes,
    }
    d.update(
        {
            "steady_state_rmse_interval": _iv(s.rmse_ci),
            "median_run_rmse_interval": _iv(s.median_ci),
            "divergent_share_interval": list(s.divergence_ci),
            "mean_nees": _iv(s.nees_ci),
            "nees_dof": s.nees_dof,
            "nees_band": list(s.nees_band),
            "nees_share_below_in_above": list(s.nees_share),
            "nees_mean_band": list(s.nees_mean_band),
            "nees_run_band": list(s.nees_run_band),
            "nees_runs_below_in_above": list(s.nees_runs_share),
            "nees_reading": s.nees_reading,
            "final_projected_eigenvalue_range": list(s.eig_final_range),
            "projected_eigenvalue_runs": s.eig_runs,
            "error_map_radius_per_tick": s.error_map_radius,
            "run_steady_state_mse": s.run_mse,
        }
    )
    if s.paper_rule_diverged is not None:
        d["diverged_by_the_paper_rule"] = s.paper_rule_diverged
    if s.gramian_floor is not None:
        d["gramian_floor_min_over_runs"] = s.gramian_floor
        d["gramian_floor_median_over_runs"] = s.gramian_floor_median
    return d


def results_document(
    ctx: Mapping[str, Any],
    plan: Plan,
    results: Mapping[str, CampaignResult],
    red: Reduction,
    paper: Mapping[str, Any],
    criteria: Mapping[str, str],
    claims: Sequence[Claim],
) -> dict:
    """The content of results.json (before ``jsonable``)."""
    sc2 = results["b2"].scenario
    return {
        "disclaimer": "Both benchmarks (wac, three_inertia) are RECONSTRUCTIONS of the paper's systems, whose "
        "equations could not be obtained; numbers under 'paper' are the paper's published ones "
        "on its original systems, every other number was measured by this run.",
        "null": "null stands for NaN: e.g. steady_state_rmse of an estimator whose every run diverged "
        "(diverged == runs), or a tick at which no converged run has a value.",
        "run": {k: ctx[k] for k in _RUN_KEYS},
        "plan": plan.__dict__,
        "b1": {
            regime: {
                "scenario": name,
                "scenario_sha256": results[f"b1.{regime}"].scenario.hash,
                "ticks": results[f"b1.{regime}"].scenario.grid.ticks,
                "base_period_s": float(results[f"b1.{regime}"].scenario.delta),
                "estimators": {n: _stats_json(s) for n, s in red.b1[regime].items()},
            }
            for regime, name in B1_SCENARIOS
        },
        "b2": {
            "scenario": B2_SCENARIO,
            "scenario_sha256": sc2.hash,
            "ticks": sc2.grid.ticks,
            "base_period_s": float(sc2.delta),
            "gramian_window": paper["b2"]["gramian_floor"]["window"],
            "prior_max_projected_eigenvalue": red.prior,
            "max_projected_eigenvalue_statistic": "median over the runs with a finite covariance",
            "gramian_not_computed": red.gramian_skipped,
            "estimators": {n: _stats_json(s) for n, s in red.b2.items()},
        },
        "b2_supplementary": {
            key: {
                "scenario": results[key].scenario.name,
                "scenario_sha256": results[key].scenario.hash,
                "ticks": results[key].scenario.grid.ticks,
                "window": red.campaigns[key].window.text,
                "prior_max_projected_eigenvalue": red.campaigns[key].prior,
                "estimators": {n: _stats_json(s) for n, s in red.campaigns[key].stats.items()},
            }
            for key in ("b2.p0_small", "b2.long")
            if key in red.campaigns
        },
        "b1_comminution": {
            key: {
                "scenario": results[key].scenario.name,
                "scenario_sha256": results[key].scenario.hash,
                "substeps": int(results[key].scenario.model.substeps),
                "comminution": results[key].scenario.model.comminution,
                "estimators": {n: _stats_json(s) for n, s in red.campaigns[key].stats.items()},
            }
            for key in red.campaigns
            if key.startswith("b1c.")
        },
        "s14": ctx.get("s14_json"),
        "error_map_radii": [r.__dict__ for r in ctx.get("radii", [])],
        "settings": ctx.get("settings", []),
        "uncertainty": {
            "method": "BCa bootstrap over runs, 95 %",
            "resamples": RESAMPLES,
            "paired": "one resample matrix per campaign, shared by its estimators",
            "divergent_runs": "left out of the RMSE of each resample; divergent share with an exact "
            "Clopper-Pearson 95 % interval",
        },
        "paper": paper,
        "criteria": dict(criteria),
        "claims": [c.__dict__ for c in claims],
    }


def write_results(path: Path, doc: Mapping[str, Any]) -> None:
    """Write ``doc`` as JSON (indent 1); NaN/inf as null, so the file is strict JSON."""
    path.write_text(json.dumps(jsonable(dict(doc)), indent=1, allow_nan=False))
