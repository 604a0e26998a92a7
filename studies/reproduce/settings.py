"""The settings of every campaign of the study, read from the scenarios that ran (the table at the top of
report.md and ``settings`` of results.json): m and how the prediction reads it, the sigma rule with alpha,
beta, kappa, P0, Q and how it was derived, horizon, steady-state window, runs, root seed."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.studies.reproduce.reduce import Reduction
from dcukf.studies.reproduce.study import S14_SPECS, SPECS, Plan

__all__ = ["settings_rows", "comminution_reading", "sigma_rule_text", "p0_text"]


def comminution_reading(model, estimator_kinds=()) -> str:
    """How the filter's prediction uses m (``scenario.model``): the model kind's sub-step and the reading
    (``model.comminution``, docs/comminution.md); with ``subspace`` among ``estimator_kinds``, how it reads m
    in its reduced coordinates."""
    text = _reading(model)
    if "subspace" in estimator_kinds and model.substeps > 1:
        per = getattr(model, "comminution", "per_substep") == "per_substep"
        text += (
            "; subspace: the same in its reduced coordinates (fresh reduced sigma points every sub-step, "
            "U^T Q_s U added)"
            if per
            else "; subspace: reduced points carried through the period, U^T Q U once"
        )
    return text


def _reading(model) -> str:
    m = model.substeps
    reading = getattr(model, "comminution", "per_substep")
    step = "the exact ZOH transition" if model.kind == "linear" else "RK4"
    if m == 1:
        return (
            f"m = 1: one {step} step of Δ per prediction (both readings are the same computation)"
            if model.kind != "linear"
            else "m = 1: the exact ZOH transition over one base period"
        )
    if reading == "per_period":
        if model.kind == "linear":
            return f"m = {m}, per_period: the exact ZOH transition over Δ (m not used), Q once"
        return (
            f"m = {m}, per_period: sigma points drawn once per base period and integrated by {m} RK4 "
            f"sub-steps of Δ/m, recombined once, Q once"
        )
    split = "Q_s solving Σ A_s^i Q_s A_s^iᵀ = Q" if model.kind == "linear" else "Q_s = Q/m"
    return (
        f"m = {m}, per_substep: fresh sigma points every sub-step, one {step} sub-step of Δ/m, recombined, "
        f"{split} added (Appendix A)"
    )


def sigma_rule_text(rules: Mapping[str, str], n: int) -> str:
    """The sigma rule(s) of a campaign's estimators, with alpha, beta, kappa at state dimension n."""
    from dcukf.blocks.sigma import get_rule

    parts = []
    for name in sorted(set(rules.values())):
        rule = get_rule(name)
        lay = rule.layout(n)
        if name == "scaled":
            kappa = rule.kappa if rule.kappa is not None else 3 - n
            parts.append(
                f"scaled symmetric, {lay.N} points, α = {rule.alpha:g}, β = {rule.beta:g}, "
                f"κ = {kappa:g} (n + κ = {n + kappa:g})"
            )
        else:
            parts.append(f"{name} ({lay.N} points)")
    users = {}
    for est, r in rules.items():
        users.setdefault(r, []).append(est)
    if len(parts) > 1:
        return "; ".join(f"{p} for {', '.join(users[r])}" for p, r in zip(parts, sorted(users)))
    return parts[0] if parts else "—"


def p0_text(scenario) -> str:
    """P0 of the scenario's nodes: "s I" when every node has the same multiple of the identity."""
    covs = [g.cov for g in scenario.estimates.values()]
    c0 = covs[0]
    s = float(c0[0, 0])
    if all(np.allclose(c, s * np.eye(c.shape[0]), rtol=0, atol=1e-15) for c in covs):
        return f"{s:g} I" if s != 1 else "I"
    return "per node (see the scenario)"


def settings_rows(results: Mapping[str, CampaignResult], plan: Plan, red: Reduction) -> list[dict[str, Any]]:
    """One row per campaign that ran (``SPECS`` order): every setting the report's table prints."""
    out = []
    for spec in (*SPECS, *S14_SPECS):
        if spec.key not in results:
            continue
        sc = results[spec.key].scenario
        camp = red.campaigns[spec.key]
        rules = {e.name: str(e.options.get("rule", "scaled")) for e in sc.estimators}
        Q = np.asarray(sc.model.Q)
        out.append(
            {
                "campaign": spec.key,
                "label": spec.label,
                "scenario": spec.scenario,
                "estimators": [e.name for e in sc.estimators],
                "model": sc.model.kind,
                "substeps": int(sc.model.substeps),
                "comminution": comminution_reading(sc.model, {e.kind for e in sc.estimators}),
                "sigma_rule": sigma_rule_text(rules, sc.n),
                "P0": p0_text(sc),
                "Q": f"λ in [{np.linalg.eigvalsh(Q)[0]:.3g}, {np.linalg.eigvalsh(Q)[-1]:.3g}], {sc.model.Q_source}",
                "base_period_s": float(sc.delta),
                "horizon_s": float(sc.grid.ticks - 1) * float(sc.delta),
                "ticks": sc.grid.ticks,
                "window": camp.window.text if camp.window else "",
                "divergence": (
                    "S14: an injection run is an observable-subspace error ||U_l^T (x̂_l - x)|| above the "
                    "threshold after step "
                    f"{sc.metrics.steady_after}"
                    if spec.study == "S14"
                    else "error above the threshold after step "
                    f"{sc.metrics.steady_after} (whole run), non-finite, or a covariance failure"
                    if camp.window is None or camp.window.rule == "paper"
                    else "network RMSE above the threshold or non-finite inside the window, or a covariance failure"
                ),
                "threshold": float(sc.metrics.diverge_threshold),
                "runs": sc.runs,
                "seed": sc.seed,
                "logged": spec.logged,
            }
        )
    return out
