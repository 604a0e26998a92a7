"""Reducing the study's campaigns to the paper's figures with their Monte Carlo uncertainty: per estimator and
campaign the figures of ``dcukf.studies.stats.estimator_stats`` (``EstimatorStats``, in the campaign's
steady-state window, ``window_for``); per campaign the prior projected covariance eigenvalue, the window and
the bootstrap resamples every estimator shares (``Campaign``). The Monte Carlo conventions are those of
``dcukf.studies.stats`` (docs/benchmarks.md, "Uncertainty").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from dcukf import quotient
from dcukf.cosim.campaign import accuracy
from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.cosim.errors import CosimError
from dcukf.studies.reproduce.study import B2_SCENARIO, SPECS, Plan, spec
from dcukf.studies.stats import EstimatorStats, Window, campaign_resamples, estimator_stats, finite

__all__ = ["Campaign", "Reduction", "prior_projected_eigenvalue", "reduce_study", "order_key", "window_for"]


def order_key(x: float | None) -> float:
    """The value in comparisons: an all-divergent estimator (None/NaN) counts as +inf (claims.toml ``ordering``)."""
    return float(x) if finite(x) else math.inf


def window_for(key: str, plan: Plan, result: CampaignResult) -> Window:
    """The window of campaign ``key``: ticks t > steady_after with the paper's divergence rule, except the long
    B2 horizon, whose window is its last ``plan.b2_long_window_s`` seconds with divergence judged there."""
    sc = result.scenario
    T = sc.grid.ticks
    after = sc.metrics.steady_after
    if key == "b2.long":
        k = int(round(plan.b2_long_window_s / float(sc.delta)))
        first = max(after + 1, T - k)
        return Window(first, T - 1, "window", f"the last {plan.b2_long_window_s:g} s (ticks {first}..{T - 1})")
    return Window(after + 1, T - 1, "paper", f"t > {after} (ticks {after + 1}..{T - 1})")


@dataclass
class Campaign:
    """The reduced figures of one campaign: estimator -> stats, the prior max_l λmax(Π P0_l Π), the window
    and the bootstrap resamples (B, R)."""

    stats: dict[str, EstimatorStats]
    prior: float
    window: Window | None = None
    boot: np.ndarray | None = None


@dataclass
class Reduction:
    """The whole study reduced: campaign key (``study.CAMPAIGNS``) -> ``Campaign``, and why the Gramian floor of
    a B2 estimator was not computed (estimator -> reason)."""

    campaigns: dict[str, Campaign]
    gramian_skipped: dict[str, str]

    @property
    def b1(self) -> dict[str, dict[str, EstimatorStats]]:
        """B1 regime (``single_rate``, ``multirate``) -> estimator -> stats."""
        return {k.split(".", 1)[1]: c.stats for k, c in self.campaigns.items() if k.startswith("b1.")}

    @property
    def b1_comminution(self) -> dict[tuple[str, str], dict[str, EstimatorStats]]:
        """(B1 regime, reading) -> estimator -> stats of the comminution campaigns ``b1c.*`` that ran."""
        return {tuple(k.split(".")[1:]): c.stats for k, c in self.campaigns.items() if k.startswith("b1c.")}

    @property
    def b2(self) -> dict[str, EstimatorStats]:
        return self.campaigns["b2"].stats

    @property
    def prior(self) -> float:
        """The B2 prior max_l λmax(Π P0_l Π)."""
        return self.campaigns["b2"].prior


def prior_projected_eigenvalue(result: CampaignResult) -> float:
    """max over nodes of lambda_max(Pi P0_l Pi) of the scenario's initial node covariances."""
    sc = result.scenario
    Pi = quotient.projector(sc.metrics.invisible, n=sc.n)
    P0 = np.stack([sc.estimates[v].cov for v in sc.nodes if v in sc.estimates] or [sc.estimates[0].cov])
    return float(accuracy.max_projected_eigenvalue(P0[None], Pi)[0])


def _gramian_skipped(result: CampaignResult, stats: Mapping[str, EstimatorStats]) -> dict[str, str]:
    reduced = {e.name for e in result.scenario.estimators if e.kind == "subspace"}
    return {
        n: (
            "diagnostics in the reduced observable coordinates, not full-state F, J"
            if n in reduced
            else "a single fusion centre, not per node of the graph"
            if s.nodes == [0]
            else "no F/J diagnostics"
        )
        for n, s in stats.items()
        if s.gramian_floor is None
    }


def reduce_study(
    results: Mapping[str, CampaignResult], table2: Iterable[str], b2_required: Iterable[str], plan: Plan
) -> Reduction:
    """Reduce the campaigns of ``study.run_study`` (campaign key -> result). B1 keeps the estimators ``table2``
    (the rows of Table 2, which each B1 scenario must have); B2 campaigns every estimator they ran; campaign
    ``b2`` must include ``b2_required`` (the estimators the paper gives B2 numbers for)."""
    table2 = list(table2)
    camps: dict[str, Campaign] = {}
    for i, s in enumerate(SPECS):
        if s.key not in results:
            continue
        res = results[s.key]
        have = [e.name for e in res.scenario.estimators]
        if s.study == "B1":
            missing = [n for n in table2 if n not in have]
            if missing:
                raise CosimError(f"reproduce: scenario '{s.scenario}' lacks the estimators {missing} of Table 2")
            names = table2
        else:
            names = have
            if s.key == "b2":
                for n in b2_required:
                    if n not in have:
                        raise CosimError(
                            f"reproduce: scenario '{B2_SCENARIO}' lacks the estimator '{n}' the paper compares"
                        )
        w = window_for(s.key, plan, res)
        R = len(res.records)
        boot = campaign_resamples(max(R, 1), res.scenario.seed, i)
        camps[s.key] = Campaign(
            {n: estimator_stats(res, n, w, boot) for n in names}, prior_projected_eigenvalue(res), w, boot
        )
    return Reduction(camps, _gramian_skipped(results["b2"], camps["b2"].stats))


def campaign_label(key: str) -> str:
    """The report's name of campaign ``key``."""
    return spec(key).label
