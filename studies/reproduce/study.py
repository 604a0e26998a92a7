"""The study: which campaigns the paper's two numerical studies (section 7) are, with how many runs, and running
them.

- B1 (section 7.1, the ``wac`` reconstruction): ``wac_single_rate`` and ``wac_multirate``, every estimator of
  the scenarios (the rows of Table 2 must be among them), 30 runs x 100 steps.
- B2 (section 7.2, the ``three_inertia`` reconstruction), campaign ``b2``: ``three_inertia_multirate``, every
  estimator of the scenario in one campaign, 20 runs x 60 s, P0 = I (the paper's setting), with the windowed
  Gramian of eq. (17) (window N of the paper).
- Two supplementary B2 campaigns (issue 13, not in the paper), same scenario, seed and runs, so run k sees the
  same truth and noise as run k of ``b2``: ``b2.p0_small`` with P0 = 0.01 I over 60 s, and ``b2.long`` with
  P0 = I over 300 s, whose steady-state RMSE is taken over its last 60 s. They hold the estimators whose 60 s
  verdict the transient decides (``LONG_ESTIMATORS``, ``P0_SMALL_ESTIMATORS``) and write no MCAP log (a 300 s
  full log of every run would be gigabytes; their per-run records are kept).

- Four supplementary B1 campaigns (issue 13, not in the paper): both B1 regimes at m = ``B1_SUBSTEPS`` sub-steps
  per base period, once in each reading of the comminuted prediction (``per_substep``: fresh sigma points and
  the sub-step noise every sub-step, Appendix A; ``per_period``: points carried through the m sub-steps, Q
  once; docs/comminution.md), beside the scenarios' own m = 1, where both readings are the same computation.
  Same seeds and runs as the m = 1 campaigns; no MCAP log.
- S14 (section 5, the 14-bus check of Algorithm 2 after Corollary alg2err, our reconstruction): campaigns
  ``s14.<placement>`` of ``power_grid_14_subspace``, one per sensor placement of ``placements.toml`` (the
  scenario text with its placement block replaced), each with the three diffusion modes of ``subspace``; the
  claims name the pooled campaign ``s14`` (every placement). 20 runs x 10 s (``--quick``: 3 runs x 4 s).

``--runs K`` gives every campaign K runs (the paper's 30 and 20 stay the default).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dcukf.cosim.campaign.engines import CampaignResult, run_campaign
from dcukf.cosim.campaign.progress import OverallProgress
from dcukf.cosim.errors import CosimError

__all__ = [
    "Plan",
    "plans",
    "CampaignSpec",
    "CAMPAIGNS",
    "SPECS",
    "S14_SPECS",
    "B1_SCENARIOS",
    "B2_SCENARIO",
    "B2_KEYS",
    "LONG_ESTIMATORS",
    "P0_SMALL_ESTIMATORS",
    "P0_SMALL",
    "run_study",
    "scenario_for",
    "variant_text",
    "B1_SUBSTEPS",
    "B1C_KEYS",
    "model_variant_text",
]

B1_STEP_S = 0.1  # the base period of the wac scenarios: the paper's 100 steps are 10 s
#: P0 = P0_SMALL * I in campaign b2.p0_small (issue 13: "with P0 = 0.01 I no run diverges")
P0_SMALL = 0.01
#: the estimators of the 300 s campaign: the three that exceed the threshold at 60 s with P0 = I, isolated
#: filtering (what they must beat) and the recommended information mean as the reference
LONG_ESTIMATORS = ("isolated", "state_diffusion", "state_diffusion_ci", "subspace", "info_diffusion_im")
#: the estimators of the P0 = 0.01 I campaign: those with a paper number or a 60 s divergence
P0_SMALL_ESTIMATORS = (
    "isolated",
    "state_diffusion",
    "state_diffusion_ci",
    "subspace",
    "info_diffusion_dm",
    "info_diffusion_im",
)
#: sub-steps per base period of the comminution campaigns b1c.* (issue 13: "the pendulum study at m = 4")
B1_SUBSTEPS = 4


@dataclass(frozen=True)
class CampaignSpec:
    """One campaign of the study: ``key`` (what claims.toml names), the built-in ``scenario``, the ``study``
    (B1/B2), a one-line ``label``, ``p0`` (None: the scenario's initial covariance; a number s: P0 = s I at every
    node), the ``estimators`` (None: all of the scenario's), ``gramian`` (compute eq. (17)), ``logged`` (False:
    no MCAP log whatever the log level), ``substeps`` / ``comminution`` (None: the scenario's; else the
    ``[model]`` keys set to these)."""

    key: str
    scenario: str
    study: str
    label: str
    p0: float | None = None
    estimators: tuple[str, ...] | None = None
    gramian: bool = False
    logged: bool = True
    substeps: int | None = None
    comminution: str | None = None
    placement: str | None = None  # S14: the placement of placements.toml


SPECS: tuple[CampaignSpec, ...] = (
    CampaignSpec("b1.single_rate", "wac_single_rate", "B1", "B1 single-rate"),
    CampaignSpec("b1.multirate", "wac_multirate", "B1", "B1 multi-rate 3:2"),
    CampaignSpec("b2", "three_inertia_multirate", "B2", "B2, P0 = I (the paper's setting)", gramian=True),
    CampaignSpec(
        "b2.p0_small",
        "three_inertia_multirate",
        "B2",
        f"B2, P0 = {P0_SMALL:g} I",
        p0=P0_SMALL,
        estimators=P0_SMALL_ESTIMATORS,
        logged=False,
    ),
    CampaignSpec(
        "b2.long", "three_inertia_multirate", "B2", "B2, P0 = I, long horizon", estimators=LONG_ESTIMATORS, logged=False
    ),
    *(
        CampaignSpec(
            f"b1c.{regime}.{reading}",
            scenario,
            "B1",
            f"B1 {title}, m = {B1_SUBSTEPS}, {reading}",
            substeps=B1_SUBSTEPS,
            comminution=reading,
            logged=False,
        )
        for regime, scenario, title in (
            ("single_rate", "wac_single_rate", "single-rate"),
            ("multirate", "wac_multirate", "multi-rate 3:2"),
        )
        for reading in ("per_substep", "per_period")
    ),
)
#: the 14-bus subspace study: one campaign per placement (placements.toml order), no MCAP log (records only)
S14_SPECS: tuple[CampaignSpec, ...] = tuple(
    CampaignSpec(
        f"s14.{name}",
        "power_grid_14_subspace",
        "S14",
        f"S14 14-bus subspace, placement {name}",
        logged=False,
        placement=name,
    )
    for name in ("mixed", "speed", "no_speed", "pmu_all")
)
#: the claims' name of the S14 campaigns pooled over the placements
S14_KEY = "s14"
_BY_KEY = {s.key: s for s in (*SPECS, *S14_SPECS)}
#: campaign key (as claims.toml names it) -> built-in scenario
CAMPAIGNS: dict[str, str] = {**{s.key: s.scenario for s in SPECS}, S14_KEY: S14_SPECS[0].scenario}
#: (B1 regime, scenario) in report order
B1_SCENARIOS: tuple[tuple[str, str], ...] = tuple(
    (s.key.split(".", 1)[1], s.scenario) for s in SPECS if s.key.startswith("b1.")
)
B2_SCENARIO: str = CAMPAIGNS["b2"]
B2_KEYS: tuple[str, ...] = tuple(s.key for s in SPECS if s.study == "B2")
#: the comminution campaigns: (regime, reading) -> campaign key
B1C_KEYS: dict[tuple[str, str], str] = {tuple(s.key.split(".")[1:]): s.key for s in SPECS if s.key.startswith("b1c.")}


def _b1(key: str) -> bool:
    return key.startswith(("b1.", "b1c."))


@dataclass(frozen=True)
class Plan:
    """Runs and durations of one reproduction (the paper's protocol, or the reduced ``--quick`` one). B2's
    supplementary campaigns: ``b2_long_s`` the long horizon, ``b2_long_window_s`` its steady-state window at
    the end (both s)."""

    label: str
    b1_runs: int
    b1_duration_s: float  # 10 s = 100 steps of 0.1 s
    b2_runs: int
    b2_duration_s: float
    b2_long_s: float = 300.0
    b2_long_window_s: float = 60.0
    b2_p0_small_s: float | None = None  # horizon of b2.p0_small (None: b2_duration_s)
    error_map_cap_s: float = 300.0  # the error maps are taken where they settle, at most at this time
    s14_runs: int = 20
    s14_duration_s: float = 10.0

    def template_numbers(self) -> dict[str, Any]:
        """The plan's numbers as claims.toml templates read them (``{plan.b2_long_s:g}``)."""
        return {
            "label": self.label,
            "b1_runs": self.b1_runs,
            "b1_s": self.b1_duration_s,
            "b2_runs": self.b2_runs,
            "b2_s": self.b2_duration_s,
            "b2_long_s": self.b2_long_s,
            "b2_long_window_s": self.b2_long_window_s,
            "b2_p0_small_s": self.b2_p0_small_s if self.b2_p0_small_s is not None else self.b2_duration_s,
            "s14_runs": self.s14_runs,
            "s14_s": self.s14_duration_s,
            "error_map_cap_s": self.error_map_cap_s,
        }

    def runs(self, key: str) -> int:
        """Runs of campaign ``key``."""
        if key.startswith("s14."):
            return self.s14_runs
        return self.b1_runs if _b1(key) else self.b2_runs

    def duration_s(self, key: str) -> float:
        """Simulated time [s] of campaign ``key``."""
        if key.startswith("s14."):
            return self.s14_duration_s
        if _b1(key):
            return self.b1_duration_s
        if key == "b2.long":
            return self.b2_long_s
        if key == "b2.p0_small" and self.b2_p0_small_s is not None:
            return self.b2_p0_small_s
        return self.b2_duration_s


def plans(paper: Mapping[str, Any], runs: int | None = None) -> tuple[Plan, Plan]:
    """(FULL, QUICK): the paper's protocol (its runs, steps and duration from ``paper.toml``; B2's long horizon
    300 s with its last 60 s as the window; error maps up to 300 s) and the reduced one (3 runs each, B2 over
    10 s, P0 = 0.01 I over 5 s, the long horizon 15 s with its last 5 s, error maps up to 10 s). ``runs``:
    every campaign of both plans gets that many runs instead."""
    p1, p2 = paper["b1"]["protocol"], paper["b2"]["protocol"]
    if runs is not None and (isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 2):
        raise CosimError(f"reproduce: runs must be an integer >= 2 (a bootstrap interval needs two runs), got {runs!r}")
    full = Plan(
        "full",
        b1_runs=runs or p1["runs"],
        b1_duration_s=p1["steps"] * B1_STEP_S,
        b2_runs=runs or p2["runs"],
        b2_duration_s=float(p2["duration_s"]),
        s14_runs=runs or 20,
    )
    quick = Plan(
        "quick",
        b1_runs=runs or 3,
        b1_duration_s=10.0,
        b2_runs=runs or 3,
        b2_duration_s=10.0,
        b2_long_s=15.0,
        b2_long_window_s=5.0,
        b2_p0_small_s=5.0,
        error_map_cap_s=10.0,
        s14_runs=runs or 3,
        s14_duration_s=4.0,
    )
    return full, quick


# ------------------------------------------------------------------------------------------- scenarios
def variant_text(text: str, p0: float, where: str) -> str:
    """The scenario TOML ``text`` with the default initial covariance of ``[estimate]`` set to ``p0`` I.

    The line ``cov = ...`` of the ``[estimate]`` table is replaced (node-specific covariances under
    ``[estimate.nodes]`` are not supported: CosimError). ``where`` names the scenario in messages."""
    lines = text.splitlines(keepends=True)
    table, hits = None, []
    for i, ln in enumerate(lines):
        head = re.match(r"\s*\[([^\]]+)\]", ln)
        if head:
            table = head.group(1).strip()
            continue
        if table == "estimate" and re.match(r"\s*cov\s*=", ln):
            hits.append(i)
        if table == "estimate.nodes" and "cov" in ln:
            raise CosimError(
                f"reproduce: scenario {where}: [estimate.nodes] gives per-node covariances; the P0 "
                f"variant sets one P0 = s I for every node"
            )
    if len(hits) != 1:
        raise CosimError(f"reproduce: scenario {where}: expected one 'cov = ...' line in [estimate], found {len(hits)}")
    i = hits[0]
    lines[i] = f"cov = {p0!r}             # P0 = {p0:g} I: set by dcukf reproduce (campaign b2.p0_small)\n"
    return "".join(lines)


def model_variant_text(text: str, substeps: int, comminution: str, where: str) -> str:
    """The scenario TOML ``text`` with ``[model]`` ``substeps`` and ``comminution`` set (each line replaced, or
    added after ``kind``). ``where`` names the scenario in messages (CosimError without a ``[model]`` table)."""
    lines = text.splitlines(keepends=True)
    table, start = None, None
    found: dict[str, int] = {}
    for i, ln in enumerate(lines):
        head = re.match(r"\s*\[([^\]]+)\]", ln)
        if head:
            table = head.group(1).strip()
            if table == "model":
                start = i
            continue
        if table == "model":
            key = re.match(r"\s*(\w+)\s*=", ln)
            if key and key.group(1) in ("substeps", "comminution", "kind"):
                found[key.group(1)] = i
    if start is None:
        raise CosimError(f"reproduce: scenario {where}: no [model] table to set substeps and comminution in")
    new = {
        "substeps": f"substeps = {int(substeps)}             # set by dcukf reproduce (campaigns b1c.*)\n",
        "comminution": f'comminution = "{comminution}"  # set by dcukf reproduce (campaigns b1c.*)\n',
    }
    after = found.get("kind", start)
    extra = []
    for k, line in new.items():
        if k in found:
            lines[found[k]] = line
        else:
            extra.append(line)
    lines[after + 1 : after + 1] = extra
    return "".join(lines)


def scenario_for(spec: CampaignSpec):
    """The ``Scenario`` of campaign ``spec`` before the plan's overrides: the built-in one, for a P0 variant
    the built-in text with ``[estimate] cov`` replaced (checked: every node's P0 is then ``p0`` I), for a
    comminution variant with ``[model] substeps`` and ``comminution`` set (checked)."""
    from dcukf.cosim.run.resolve import load_scenario, parse_scenario

    sc = load_scenario(spec.scenario)
    if spec.substeps is not None:
        var = parse_scenario(
            model_variant_text(sc.text, spec.substeps, spec.comminution or "per_substep", spec.scenario)
        )
        if (var.model.substeps, var.model.comminution) != (spec.substeps, spec.comminution or "per_substep"):
            raise CosimError(
                f"reproduce: the model variant of {spec.scenario} did not set substeps = "
                f"{spec.substeps}, comminution = {spec.comminution}"
            )
        return var
    if spec.placement is not None:
        from dcukf.studies.reproduce.subspace14 import placement_text

        return parse_scenario(placement_text(sc.text, spec.placement))
    if spec.p0 is None:
        return sc
    var = parse_scenario(variant_text(sc.text, spec.p0, spec.scenario))
    want = spec.p0 * np.eye(var.n)
    for node, g in var.estimates.items():
        if not np.allclose(g.cov, want, rtol=0, atol=1e-15):
            raise CosimError(
                f"reproduce: the P0 variant of {spec.scenario} gives node {node} a P0 other than {spec.p0:g} I"
            )
    return var


# ------------------------------------------------------------------------------------------- running
def _clear_stale(folder: Path) -> None:
    """Remove records and logs a previous reproduction left in our own campaign folder."""
    for sub, pattern in (("records", "run*.npz"), ("logs", "run*.mcap")):
        d = folder / sub
        if d.is_dir():
            for p in d.glob(pattern):
                p.unlink()


def campaign_overrides(spec: CampaignSpec, plan: Plan) -> dict:
    """The ``Scenario.with_overrides`` keywords of campaign ``spec`` under ``plan``."""
    over: dict[str, Any] = {"runs": plan.runs(spec.key), "duration": f"{plan.duration_s(spec.key):g}"}
    if spec.estimators is not None:
        over["estimators"] = list(spec.estimators)
    return over


def _campaign(
    spec: CampaignSpec,
    plan: Plan,
    folder: Path,
    workers: int | None,
    log: str,
    gramian_window: int | None,
    echo: Callable[[str], None],
    resume: bool,
    overall: OverallProgress,
) -> CampaignResult:
    if not resume:
        _clear_stale(folder)
    overrides = campaign_overrides(spec, plan)
    base = scenario_for(spec)
    sc = base.with_overrides(**overrides)
    level = log if spec.logged else "none"
    label = f"{spec.key} ({spec.scenario}, {plan.runs(spec.key)} runs x {plan.duration_s(spec.key):g} s)"
    overall.start(label)
    with overall.inner(spec.key, sc.runs, sc.grid.ticks) as bar:
        res = run_campaign(
            base,
            overrides=overrides,
            out=folder,
            workers=workers,
            log_level=level,
            resume=resume,
            gramian_window=gramian_window if spec.gramian else None,
            progress=bar.ticks,
            on_runs=bar.finished,
        )
    overall.done()
    echo(
        f"reproduce: {label}: {len(res.records)} runs in {res.wall:.1f} s"
        + (f", {len(res.failed)} failed" if res.failed else "")
    )
    return res


def run_study(
    plan: Plan,
    folder: Path,
    workers: int | None,
    log: str,
    gramian_window: int,
    echo: Callable[[str], None],
    resume: bool = False,
    keys: tuple[str, ...] | None = None,
) -> dict[str, CampaignResult]:
    """Run every campaign of the study (``keys``: a subset) into ``folder/<key>/``; campaign key -> result
    (``SPECS`` order).

    Campaign ``b2`` runs every estimator of its scenario and computes the windowed Gramian (``gramian_window``
    = N); the master leaves out the F and J that Gramian needs for ``subspace`` (reduced per-node coordinates)
    and ``centralized``. ``resume``: keep the records an earlier reproduction left in ``folder`` for the same
    scenario text, overrides and seed, and run only the missing runs.
    """
    results: dict[str, CampaignResult] = {}
    chosen = [spec for spec in (*SPECS, *S14_SPECS) if keys is None or spec.key in keys]
    with OverallProgress("reproduce", len(chosen)) as overall:
        for spec in chosen:
            results[spec.key] = _campaign(
                spec, plan, folder / spec.key, workers, log, gramian_window, echo, resume, overall
            )
    return results


def spec(key: str) -> CampaignSpec:
    """The campaign ``key``."""
    return _BY_KEY[key]
