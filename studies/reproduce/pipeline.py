"""``reproduce()``: run the study, reduce it, check the claims, write the plots, results.json and report.md."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

from dcukf.cosim.errors import CosimError
from dcukf.errors import unknown
from dcukf.studies.reproduce import plots
from dcukf.studies.reproduce.claims import Claims, check_claims, load_claims
from dcukf.studies.reproduce.paper import load_paper, table2_rows
from dcukf.studies.reproduce.provenance import run_context
from dcukf.studies.reproduce.reduce import Campaign, reduce_study
from dcukf.studies.reproduce.report import render_report, study_notes
from dcukf.studies.reproduce.results import results_document, write_results
from dcukf.studies.reproduce.settings import settings_rows
from dcukf.studies.reproduce.study import CAMPAIGNS, S14_KEY, S14_SPECS, plans, run_study
from dcukf.studies.reproduce.subspace14 import reduce_s14, s14_json, s14_notes
from dcukf.studies.stats import BOOTSTRAP_KEY, RESAMPLES, Window

__all__ = ["reproduce", "check_estimators"]

LOG_LEVELS = ("full", "estimates", "none")


def check_estimators(claims: Claims, table2: list[str]) -> None:
    """Before anything runs: every estimator a non-optional claim names is in its campaign (the rows of Table 2
    for B1, every estimator of the scenario for B2); CosimError naming the claim, estimator and scenario."""
    from dcukf.cosim.run.resolve import load_scenario

    have = {
        key: (table2 if key.startswith("b1.") else [e.name for e in load_scenario(name).estimators])
        for key, name in CAMPAIGNS.items()
    }
    for spec in claims.specs:
        if spec.optional:
            continue
        for names in spec.operands.values():
            for est in names if isinstance(names, tuple) else (names,):
                if est not in have[spec.campaign]:
                    raise CosimError(
                        f"claims.toml: claim '{spec.id}': campaign '{spec.campaign}' (scenario "
                        f"{CAMPAIGNS[spec.campaign]}): {unknown(est, have[spec.campaign], 'estimator')}"
                    )


def reproduce(
    out: Path,
    quick: bool = False,
    workers: int | None = None,
    log: str = "full",
    echo: Callable[[str], None] | None = None,
    runs: int | None = None,
    resume: bool = False,
) -> Path:
    """Run the paper's two studies on our reconstructed benchmarks and write ``report.md``, ``results.json``
    and the PNG plots into ``out``; returns the path of ``report.md``.

    ``quick``: the reduced plan ``QUICK`` (3 runs each, B2 over 10 s) instead of ``FULL`` (30 runs x 100 steps
    per B1 regime, 20 runs x 60 s for B2, and B2's supplementary campaigns: P0 = 0.01 I over 60 s, P0 = I over
    300 s). ``runs``: every campaign gets that many runs (>= 2) instead. ``workers``: local worker processes
    (None: the machine's cores). ``log``: MCAP log level of the paper's campaigns (``full``, ``estimates``,
    ``none``; the supplementary B2 campaigns write none). ``resume``: keep the run records an earlier
    reproduction left in ``out`` for the same campaigns and run only the missing runs. ``echo``: progress lines
    (default: printed to stderr).
    """
    if log not in LOG_LEVELS:
        raise CosimError(f"reproduce: log level '{log}' is not valid; valid: {', '.join(LOG_LEVELS)}")
    if workers is not None and workers < 1:
        raise CosimError(f"reproduce: workers must be >= 1, got {workers}")
    echo = echo or (lambda s: print(s, file=sys.stderr))
    paper = load_paper()
    full, quick_plan = plans(paper, runs)
    plan = quick_plan if quick else full
    claims = load_claims(paper, plan=plan.template_numbers())  # the criterion texts of the plan that runs
    rows = table2_rows(paper)
    check_estimators(claims, [n for n, _ in rows])
    window = paper["b2"]["gramian_floor"]["window"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_study(plan, out / "campaigns", workers, log, window, echo, resume=resume)
    run_wall = time.perf_counter() - t0

    red = reduce_study(results, [n for n, _ in rows], paper["b2"]["quotient_rmse"]["values"], plan)
    t1 = time.perf_counter()
    cap = int(round(plan.error_map_cap_s / float(results["b2"].scenario.delta)))
    radii = error_maps(results["b2"], echo, cap)
    for r in radii:
        if r.name in red.b2:
            red.b2[r.name].error_map_radius = r.per_tick
    radius_wall = time.perf_counter() - t1
    s14 = reduce_s14(results, [s.key for s in S14_SPECS], RESAMPLES, BOOTSTRAP_KEY)
    for s in S14_SPECS:
        if s.key in results:
            sc = results[s.key].scenario
            after, T = sc.metrics.steady_after, sc.grid.ticks
            red.campaigns[s.key] = Campaign(
                {}, float("nan"), Window(after + 1, T - 1, "paper", f"t > {after} (ticks {after + 1}..{T - 1})")
            )
    red.campaigns[S14_KEY] = Campaign(dict(s14.modes), float("nan"))
    checked = check_claims(
        claims, red.campaigns, {k: (plan.s14_runs if k == S14_KEY else plan.runs(k)) for k in red.campaigns}
    )

    names = ["b1_rmse.png", "b2_three_inertia.png"]
    plots.plot_b1(out / "b1_rmse.png", red.b1, rows)
    delta = float(results["b2"].scenario.delta)
    plots.plot_b2(out / "b2_three_inertia.png", red.b2, delta, red.prior)
    if plots.plot_gramian(out / "b2_gramian_floor.png", red.b2, window):
        names.append("b2_gramian_floor.png")
    if plots.plot_b2_settings(out / "b2_settings.png", red, delta):
        names.append("b2_settings.png")

    notes = study_notes(red, results) + s14_notes(s14, paper)
    wall = time.perf_counter() - t0
    ctx = {
        **run_context(plan, results, workers, log, wall, run_wall),
        "notes": notes,
        "settings": settings_rows(results, plan, red),
        "radii": radii,
        "radius_wall_s": radius_wall,
        "radius_cap": cap,
        "s14": s14,
        "s14_json": s14_json(s14),
    }
    write_results(out / "results.json", results_document(ctx, plan, results, red, paper, claims.criteria(), checked))
    report = out / "report.md"
    report.write_text(render_report(ctx, red, checked, paper, claims.ordering, names))
    echo(f"reproduce: report in {report} ({wall:.1f} s)")
    return report


def error_maps(result, echo: Callable[[str], None], cap: int | None = None) -> list:
    """The per-tick quotient spectral radius of every estimator of the campaign's scenario when its model is
    linear (``check.error_map_radii``, capped at tick ``cap``, default the end of the campaign's horizon), else
    []."""
    from dcukf.cosim.run.assembly import assemble
    from dcukf.studies.detectability import error_map_radii

    sc = result.scenario
    if sc.model.kind != "linear":
        return []
    setup = assemble(sc)
    try:
        t0 = time.perf_counter()
        radii = error_map_radii(setup, at_tick=sc.grid.ticks - 1 if cap is None else cap)
    finally:
        setup.close()
    echo(f"reproduce: error maps on the quotient of {sc.name} in {time.perf_counter() - t0:.1f} s")
    return radii
