"""Running a study's points (``cosim.campaign.run_campaign`` on each variant file) and reducing each to its
figures per estimator, with the Monte Carlo statistics the reproduction uses too (``studies.stats.estimator_stats``: the
steady-state quotient RMSE with its 95 % BCa bootstrap interval over runs, divergent runs with their exact
binomial interval, mean NEES with its bootstrap interval and the chi-square band).

The bootstrap resamples of a scenario are drawn once, from ``SeedSequence(seed, spawn_key=(BOOTSTRAP_KEY,
scenario index))``, and shared by every point and estimator of it: every point runs the same seed, so run k sees
the same truth and noise at every swept value and two points are resampled jointly (paired).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dcukf.cosim.campaign.engines import CampaignResult, run_campaign
from dcukf.cosim.campaign.progress import OverallProgress, RunProgress
from dcukf.studies.stats import campaign_resamples, estimator_stats
from dcukf.studies.sweep.points import Point, ScenarioPoints

__all__ = ["Figures", "PointResult", "run_point", "reduce_point", "scenario_settings"]

NAN = float("nan")


@dataclass(frozen=True)
class Figures:
    """One estimator at one point. ``na``: why the estimator does not take this value (then every number is
    NaN). RMSE: steady-state quotient RMSE over the converged runs and its 95 % interval (``rmse_method``: BCa or
    percentile); ``diverged`` of ``runs`` with the exact 95 % interval of the count (``div_lo``, ``div_hi``, in
    runs); mean NEES over converged runs, window ticks and nodes with its 95 % bootstrap interval, ``nees_dof``
    its expected value for a consistent filter, ``band_lo``/``band_hi`` the two-sided 95 % chi-square band of a
    run-averaged NEES per tick, ``in_band`` the share of window ticks whose run average lies in it;
    ``rmse_start`` the RMSE at tick 0 over the same converged runs (the prior's error, which convergence is
    measured against)."""

    name: str
    na: str | None = None
    runs: int = 0
    diverged: int = 0
    div_lo: float = NAN
    div_hi: float = NAN
    rmse: float = NAN
    rmse_lo: float = NAN
    rmse_hi: float = NAN
    rmse_method: str = ""
    nees: float = NAN
    nees_lo: float = NAN
    nees_hi: float = NAN
    nees_dof: int = 0
    band_lo: float = NAN
    band_hi: float = NAN
    in_band: float = NAN
    rmse_start: float = NAN

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class PointResult:
    """A point's figures: estimator -> ``Figures`` (every estimator of the scenario, n/a ones included), wall
    time [s] and the failed runs (run -> reason)."""

    value: Any
    index: int
    figures: dict[str, Figures]
    wall_s: float
    failed: dict[int, str]


def run_point(
    point: Point, workers: int | None, resume: bool, label: str, overall: OverallProgress | None = None
) -> CampaignResult:
    """Run the campaign of ``point``'s variant file into its folder (``resume``: keep the runs an earlier study
    left there for the same variant and run only the missing ones; otherwise they are deleted first). No MCAP
    log is written (the per-run records are kept; rerun the variant with ``dcukf run`` for logs)."""
    sc = quiet_load(point.file)
    if overall is not None:
        overall.start(label)
    inner = (
        overall.inner(label, sc.runs, sc.grid.ticks)
        if overall is not None
        else RunProgress(label, sc.runs, sc.grid.ticks, leave=False)
    )
    with inner as bar:
        res = run_campaign(
            sc,
            out=point.folder,
            workers=workers,
            log_level="none",
            resume=resume,
            force=not resume,
            progress=bar.ticks,
            on_runs=bar.finished,
        )
    if overall is not None:
        overall.done()
    return res


def quiet_load(path) -> Any:
    """``load_scenario(path)`` without its ScenarioWarnings (``points.build_points`` showed them already)."""
    import warnings

    from dcukf.cosim.errors import ScenarioWarning
    from dcukf.cosim.run.resolve import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        return load_scenario(path)


def _f(x: float) -> float:
    return float(x) if x is not None and math.isfinite(x) else NAN


def reduce_point(result: CampaignResult, point: Point, names: tuple[str, ...], boot: np.ndarray) -> PointResult:
    """The figures of every estimator of the scenario (``names``) at ``point`` (``boot``: the scenario's shared
    resamples (B, R))."""
    figs: dict[str, Figures] = {}
    for n in names:
        if n in point.na or result is None:
            figs[n] = Figures(n, na=point.na.get(n, "not run"))
            continue
        if not any(n in r.data for r in result.records):
            figs[n] = Figures(n, na=f"no run finished (failed runs: {dict(result.failed)})")
            continue
        st = estimator_stats(result, n, None, boot)
        lo, hi = st.divergence_ci
        figs[n] = Figures(
            n,
            runs=st.runs,
            diverged=st.diverged,
            div_lo=_f(lo) * st.runs,
            div_hi=_f(hi) * st.runs,
            rmse=_f(st.steady_state_rmse),
            rmse_lo=_f(st.rmse_ci.lower),
            rmse_hi=_f(st.rmse_ci.upper),
            rmse_method=st.rmse_ci.method if math.isfinite(st.rmse_ci.lower) else "",
            nees=_f(st.nees_ci.estimate),
            nees_lo=_f(st.nees_ci.lower),
            nees_hi=_f(st.nees_ci.upper),
            nees_dof=int(st.nees_dof),
            band_lo=_f(st.nees_band[0]),
            band_hi=_f(st.nees_band[1]),
            in_band=_f(st.nees_share[1]),
            rmse_start=_f(st.rmse_over_time[0]) if len(st.rmse_over_time) else NAN,
        )
    wall = result.wall if result is not None else 0.0
    failed = dict(result.failed) if result is not None else {}
    return PointResult(point.value, point.index, figs, wall, failed)


def scenario_boot(seed: int, runs: int, index: int) -> np.ndarray:
    """The resamples (RESAMPLES, runs) every point of scenario number ``index`` shares."""
    return campaign_resamples(runs, seed, index)


def scenario_settings(sp: ScenarioPoints) -> dict[str, Any]:
    """What the report's settings table prints of one scenario, read from its first runnable variant."""
    first = next(p for p in sp.points if p.file is not None)
    sc = quiet_load(first.file)
    return {
        "scenario": sp.name,
        "source": sp.source,
        "runs": sc.runs,
        "seed": sc.seed,
        "base_period_s": float(sc.delta),
        "ticks": sc.grid.ticks,
        "horizon_s": float(sc.grid.ticks - 1) * float(sc.delta),
        "steady_after": sc.metrics.steady_after,
        "diverge_threshold": float(sc.metrics.diverge_threshold),
        "estimators": list(sp.estimators),
        "kinds": {e.name: e.kind for e in sc.estimators},
    }


def run_scenario(
    sp: ScenarioPoints,
    index: int,
    workers: int | None,
    resume: bool,
    echo: Callable[[str], None],
    overall: OverallProgress | None = None,
) -> list[PointResult]:
    """Run and reduce every point of one scenario, in value order (``overall``: the study's progress over its
    points)."""
    settings = scenario_settings(sp)
    boot = scenario_boot(settings["seed"], settings["runs"], index)
    out = []
    for p in sp.points:
        if p.file is None:
            out.append(reduce_point(None, p, sp.estimators, boot))
            echo(f"study: {sp.name} value {p.value!r}: no estimator takes it, nothing to run")
            continue
        res = run_point(p, workers, resume, f"{sp.name} = {p.value!r}", overall)
        b = boot if len(res.records) == settings["runs"] else None
        out.append(reduce_point(res, p, sp.estimators, b))
        echo(
            f"study: {sp.name} value {p.value!r}: {len(res.records)} runs in {res.wall:.1f} s"
            + (f", {len(res.failed)} failed" if res.failed else "")
        )
    return out
