"""``report.md`` of a study: the settings at the top, then per scenario its plot and three tables (rows: swept
value, columns: estimators) of quotient RMSE, divergent runs and mean NEES with their 95 % intervals, and the
automatic verdict per estimator with the rule that decides it. Every number comes from the runs that wrote it."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import tomlkit

from dcukf.studies.sweep.definition import StudyDef
from dcukf.studies.sweep.runner import Figures, PointResult
from dcukf.studies.sweep.verdict import Verdict, rule_text

__all__ = ["render_report"]


def _g(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}" if math.isfinite(x) else "–"


def _v(value: Any) -> str:
    return tomlkit.item(value).as_string()


def _rmse(f: Figures) -> str:
    if f.na is not None:
        return "n/a"
    if not math.isfinite(f.rmse):
        return f"– (all {f.runs} diverged)" if f.runs and f.diverged == f.runs else "–"
    return f"{_g(f.rmse)} [{_g(f.rmse_lo)}, {_g(f.rmse_hi)}]"


def _div(f: Figures) -> str:
    if f.na is not None:
        return "n/a"
    return f"{f.diverged}/{f.runs} [{_g(f.div_lo, 3)}, {_g(f.div_hi, 3)}]"


def _nees(f: Figures) -> str:
    if f.na is not None:
        return "n/a"
    if not math.isfinite(f.nees):
        return "–"
    return (
        f"{_g(f.nees)} [{_g(f.nees_lo)}, {_g(f.nees_hi)}] (band [{_g(f.band_lo, 3)}, {_g(f.band_hi, 3)}], "
        f"{f.in_band:.0%} in)"
    )


def _table(points: Sequence[PointResult], names: Sequence[str], cell) -> list[str]:
    lines = ["| value | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for p in points:
        lines.append(f"| {_v(p.value)} | " + " | ".join(cell(p.figures[n]) for n in names) + " |")
    return lines


def render_report(study: StudyDef, ctx: Mapping[str, Any], scenarios: Sequence[Mapping[str, Any]]) -> str:
    """The markdown report. ``ctx``: plan ("full"/"quick"), date, wall_s, version, git, workers; ``scenarios``:
    per scenario {"settings": scenario_settings(...), "points": [PointResult], "verdicts": {name: Verdict},
    "plot": file name}."""
    L = [f"# Study `{study.name}`", ""]
    if study.description:
        L += [study.description, ""]
    L += [
        "## Settings",
        "",
        "| setting | value |",
        "|---|---|",
        f"| study file | `{study.file}` ({ctx['plan']} plan) |",
        f"| swept key | `{study.key}` |",
        f"| values | {', '.join(_v(v) for v in study.values)} |",
        "| keys set at every point | " + (", ".join(f"`{k} = {_v(v)}`" for k, v in study.fixed) or "none") + " |",
    ]
    for s in scenarios:
        st = s["settings"]
        L.append(
            f"| {st['scenario']} | {st['runs']} runs, root seed {st['seed']}, horizon {st['horizon_s']:g} s "
            f"({st['ticks']} ticks of {st['base_period_s']:g} s), steady-state window t > {st['steady_after']} "
            f"ticks, divergence: error above {st['diverge_threshold']:g} after tick {st['steady_after']}, "
            f"non-finite, or a covariance failure |"
        )
    L += [
        f"| dcukf | {ctx['version']}, commit {ctx['git']} |",
        f"| ran | {ctx['date']} UTC, {ctx['wall_s']:.1f} s wall, workers {ctx['workers']} |",
        "",
        "Every point is an ordinary scenario file (`<scenario>/<value>/scenario.toml` beside this report, rerun "
        "with `dcukf run`). Every point runs the same root seed, so run k sees the same truth and noise at every "
        "swept value. Intervals are 95 %: BCa bootstrap over runs (2000 resamples shared by all points of a "
        "scenario, so neighbouring values are compared on the same runs) for the RMSE and mean NEES, exact "
        "(Clopper-Pearson) for the number of divergent runs. RMSE is over the converged runs and the "
        "steady-state window, in the quotient coordinates (modulo the invisible subspace). NEES: mean over "
        "converged runs, window ticks and nodes; a consistent filter gives the dof; the band is the two-sided "
        "95 % chi-square interval of the per-tick run average, with the share of window ticks inside it. "
        "n/a: the estimator does not take that value and was left out of that point.",
        "",
        "## Verdict rule",
        "",
        rule_text(study.graceful_factor, study.numeric),
        "",
    ]
    for s in scenarios:
        st, points, verdicts = s["settings"], s["points"], s["verdicts"]
        names = st["estimators"]
        L += [
            f"## {st['scenario']}",
            "",
            f"![{st['scenario']}]({s['plot']})",
            "",
            "### Steady-state quotient RMSE [95 % interval]",
            "",
            *_table(points, names, _rmse),
            "",
            f"### Divergent runs of {st['runs']} [95 % interval of the count]",
            "",
            *_table(points, names, _div),
            "",
            "### Mean NEES [95 % interval] (per-tick chi-square band, share of window ticks in it)",
            "",
            f"dof = {', '.join(sorted({str(p.figures[n].nees_dof) for p in points for n in names if p.figures[n].na is None}))}",
            "",
            *_table(points, names, _nees),
            "",
        ]
        na: dict[tuple[str, str], list[str]] = {}
        for p in points:
            for n in names:
                if p.figures[n].na is not None:
                    na.setdefault((n, p.figures[n].na), []).append(_v(p.value))
        if na:
            L += ["n/a because:", ""] + [f"- {n} at {', '.join(vs)}: {why}" for (n, why), vs in na.items()] + [""]
        failed = {p.value: p.failed for p in points if p.failed}
        if failed:
            L += ["Failed runs (left out):", ""] + [f"- {_v(v)}: {f}" for v, f in failed.items()] + [""]
        L += ["### Verdict", "", "| estimator | verdict | RMSE harshest / nominal | why |", "|---|---|---|---|"]
        for n in names:
            vd: Verdict = verdicts[n]
            L.append(f"| {n} | {vd.label} | {_g(vd.ratio, 3)} | {vd.why} |")
        L.append("")
    return "\n".join(L)
