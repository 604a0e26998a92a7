"""``report.md``: the run, the B1 table in the layout of the paper's Table 2 beside the paper's numbers, the B2
table and Gramian floor, one sentence per checked claim with its criterion, and notes. Text only: every number
comes from the reduction, the claims, the run context or ``paper.toml``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.studies.reproduce.claims import Claim
from dcukf.studies.reproduce.criteria import MIN_RUNS, TOO_FEW, VERDICTS
from dcukf.studies.reproduce.paper import table2_rows
from dcukf.studies.reproduce.reduce import Reduction
from dcukf.studies.reproduce.study import B1_SUBSTEPS, B2_SCENARIO, spec
from dcukf.studies.stats import RESAMPLES, EstimatorStats, finite

__all__ = ["render_report", "study_notes"]


def _t(x: float | None) -> str:
    """A table cell: 3 significant digits, or a dash where the number does not exist (NaN)."""
    return f"{x:.3g}" if finite(x) else "—"


def _ci(iv) -> str:
    """ " [lo, hi]" of a 95 % interval, or nothing when it does not exist."""
    return f" [{iv.lower:.3g}, {iv.upper:.3g}]" if finite(iv.lower) and finite(iv.upper) else ""


def _cell(s: EstimatorStats) -> str:
    """RMSE with its 95 % interval and the divergent runs: "0.044 [0.039, 0.05] (0/30 div.)"."""
    v = f"{s.steady_state_rmse:.3g}{_ci(s.rmse_ci)}" if finite(s.steady_state_rmse) else "—"
    return f"{v} ({s.diverged}/{s.runs} div.)"


def _median(s: EstimatorStats) -> str:
    return f"{s.median_run_rmse:.3g}{_ci(s.median_ci)}" if finite(s.median_run_rmse) else "—"


def _div_share(s: EstimatorStats) -> str:
    lo, hi = s.divergence_ci
    return f"{s.diverged}/{s.runs} [{lo:.2g}, {hi:.2g}]"


def _nees_rows(stats: Mapping[str, EstimatorStats]) -> list[str]:
    out = [
        "| estimator | runs used | mean NEES [95 %] | dof | χ² 95 % band of the mean | χ² 95 % band per tick | "
        "ticks below / in / above | runs below / in / above (band of a run's mean) | reading |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in stats.items():
        iv = s.nees_ci
        if not finite(iv.estimate):
            out.append(f"| `{name}` | {s.runs - s.diverged} | — | {s.nees_dof} | — | — | — | — | no converged run |")
            continue
        lo, hi = s.nees_band
        mlo, mhi = s.nees_mean_band
        rlo, rhi = s.nees_run_band
        b, i, a = s.nees_share
        rb, ri, ra = s.nees_runs_share
        out.append(
            f"| `{name}` | {s.runs - s.diverged} | {iv.estimate:.3g}{_ci(iv)} | {s.nees_dof} | "
            f"[{mlo:.4g}, {mhi:.4g}] | [{lo:.3g}, {hi:.3g}] | {b:.0%} / {i:.0%} / {a:.0%} | "
            f"{rb:.0%} / {ri:.0%} / {ra:.0%} [{rlo:.3g}, {rhi:.3g}] | {s.nees_reading} |"
        )
    return out


def _paper_cell(cell: Mapping[str, Any]) -> str:
    """A Table 2 cell of the paper: RMSE [divergent], or "diverges" where it gives no RMSE."""
    v, d = cell.get("rmse"), cell["divergent"]
    return f"{v:g} [{d}]" if v is not None else f"diverges [{d}]"


def _comm(x: float | None) -> str:
    return "—" if x is None else f"{x:.3g}"


def _settings_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out = [
        "| campaign | scenario | estimators | m and the prediction | sigma rule | P0 | Q | horizon | steady-state "
        "window | divergence (threshold) | runs | root seed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        est = (
            "all of the scenario"
            if r["campaign"] in ("b2",) or r["campaign"].startswith(("b1.", "b1c."))
            else ", ".join(r["estimators"])
        )
        out.append(
            f"| `{r['campaign']}` ({r['label']}) | `{r['scenario']}` | {est} | {r['comminution']} | "
            f"{r['sigma_rule']} | {r['P0']} | {r['Q']} | {r['horizon_s']:g} s ({r['ticks']} ticks of "
            f"{r['base_period_s']:g} s) | {r['window']} | {r['divergence']} ({r['threshold']:g}) | "
            f"{r['runs']} | {r['seed']} |"
        )
    return out


def _sentence(c: Claim) -> str:
    return f"**{c.id}** {c.claim}: **{c.verdict}** (ours: {c.ours}; paper: {c.paper})."


def study_notes(red: Reduction, results: Mapping[str, CampaignResult]) -> list[str]:
    """The report's notes: what ran, what is not computed and why, conventions, and every divergence."""
    sc2 = results["b2"].scenario
    all_b2 = [e.name for e in sc2.estimators]
    reduced = [e.name for e in sc2.estimators if e.kind == "subspace"]
    notes = [
        "B1 uses the estimators of the built-in scenarios `wac_single_rate` / `wac_multirate`; B2 every "
        f"estimator of `{B2_SCENARIO}` ({', '.join(all_b2)}).",
        "The Gramian floor is not given for `subspace`: its F and J are in each node's reduced observable "
        "coordinates (r_l x r_l, r_l differs by node), not the full-state (n, n) ones eq. (17) needs."
        if reduced
        else "",
        "Communication counts the scalars a node broadcasts to its neighbours per base tick (symmetric matrices "
        "as n(n+1)/2); `centralized` broadcasts nothing (its sensors' raw samples to the centre are not "
        "counted), hence 0 where the paper prints a dash.",
        "RMSE over time (plots) is sqrt(mean over converged runs of the network-average squared error) per "
        "tick; the steady-state value pools the ticks t > 20 the same way (the paper's reported figure).",
        "The H∞ estimator uses the scenario's theta = 100 (the scenario file explains the choice); the "
        "invisible mode violates its Assumption 2 (H∞ feasibility, which needs V = {0}), so its B2 numbers are "
        "outside the paper's theory.",
        "null in results.json stands for NaN: no converged run to average (every run diverged), or a value "
        "that does not exist for that estimator.",
    ]
    for key, camp in red.campaigns.items():
        if key.split(".")[0] == "s14":  # the 14-bus study has its own notes (subspace14.s14_notes)
            continue
        label = spec(key).label
        for n, s in camp.stats.items():
            if s.diverged:
                d = results[key].scenario.delta
                when = (
                    f"; median first tick with network RMSE above the threshold: {s.divergence_tick_median:g} "
                    f"(t = {s.divergence_tick_median * float(d):.3g} s)"
                    if math.isfinite(s.divergence_tick_median)
                    else ""
                )
                notes.append(
                    f"{label}: `{n}` diverged in {s.diverged}/{s.runs} runs ({s.flagged} with a "
                    f"covariance failure reported by a node){when}."
                )
    return [n for n in notes if n]


def _comminution_rows(w, red: Reduction, paper: Mapping[str, Any], ctx: Mapping[str, Any]) -> None:
    """The B1 rows at m = 1 (the scenarios) and at m = B1_SUBSTEPS in both readings (campaigns b1c.*)."""
    com = red.b1_comminution
    if not com:
        return
    b1 = red.b1
    m = B1_SUBSTEPS
    w(f"### B1 with the comminuted prediction: m = 1 and m = {m} sub-steps per base period")
    w("")
    w(
        f"Supplementary (issue 13, not in the paper): the same runs (seeds, truth, noise) with the prediction "
        f"split into m = {m} RK4 sub-steps of Δ/m, in both readings of Appendix A (docs/comminution.md): "
        f"`per_substep` draws fresh sigma points, integrates one sub-step, recombines and adds Q_s = Q/m, {m} times "
        f"per base period (the paper's stage summary); `per_period` carries the points through all {m} sub-steps "
        f"and adds Q once. At m = 1 the two are the same computation. Steady-state RMSE over ticks "
        f"t > {ctx['steady_after']} [95 %] (divergent runs)."
    )
    w("")
    w(
        f"| method | single-rate m = 1 | m = {m} per_substep | m = {m} per_period | multi-rate m = 1 | "
        f"m = {m} per_substep | m = {m} per_period |"
    )
    w("|---|---|---|---|---|---|---|")
    for name, label in table2_rows(paper):
        cells = []
        for regime in ("single_rate", "multirate"):
            cells.append(_cell(b1[regime][name]) if regime in b1 and name in b1[regime] else "—")
            for reading in ("per_substep", "per_period"):
                st = com.get((regime, reading), {}).get(name)
                cells.append(_cell(st) if st is not None else "not run")
        w(f"| `{name}` | " + " | ".join(cells) + " |")
    w("")


def render_report(
    ctx: Mapping[str, Any],
    red: Reduction,
    claims: Sequence[Claim],
    paper: Mapping[str, Any],
    ordering: str,
    plots: Sequence[str],
) -> str:
    """The text of ``report.md``. ``ctx``: the run context (``provenance.run_context`` plus ``notes``);
    ``ordering``: the comparison rule of claims.toml, printed after the verdicts."""
    b1, b2, prior = red.b1, red.b2, red.prior
    rows = paper["b1"]["table2"]["rows"]
    P1p, P2 = paper["b1"]["protocol"], paper["b2"]
    L: list[str] = []
    w = L.append
    w("# Reproduction of the paper's numerical studies (section 7) on reconstructed benchmarks")
    w("")
    w(
        "> **Both benchmarks are reconstructions.** The paper's two systems (the nonlinear example of the WAC-UKF "
        "paper and the three-inertia testbed) could not be obtained as equations; `wac` (a damped pendulum) and "
        "`three_inertia` (a free chain of three inertias) are reconstructions that satisfy every fact the paper "
        "states (docs/benchmarks.md). Our numbers are measured on these reconstructions and are not expected to "
        "equal the paper's, which were obtained on the original systems. Columns labelled *paper* are the "
        "published numbers, typed in from the paper; every other number was computed by the run that wrote this "
        "report."
    )
    w("")
    if ctx["plan"] != "full":
        w(
            f"> **This is the reduced `--quick` reproduction** ({ctx['b1_runs']} runs per B1 regime, "
            f"{ctx['b2_runs']} runs of {ctx['b2_duration_s']:g} s for B2): its numbers are not comparable with "
            f"the paper's protocol ({P1p['runs']} runs x {P1p['steps']} steps, {P2['protocol']['runs']} runs x "
            f"{P2['protocol']['duration_s']:g} s); run `dcukf reproduce` without `--quick`."
        )
        w("")
    w("## Settings")
    w("")
    w(
        "Every campaign of this report, as it ran (read from the scenarios; `dcukf reproduce --runs K` gives every "
        "campaign K runs). The supplementary B2 campaigns (`b2.p0_small`, `b2.long`) are not the paper's: they "
        "use the same scenario, root seed and runs as `b2`, so run k sees the same truth and noise in all three."
    )
    w("")
    for line in _settings_table(ctx["settings"]):
        w(line)
    w("")
    w(
        f"Uncertainty: every RMSE, median and mean NEES carries a 95 % BCa bootstrap interval over runs "
        f"({RESAMPLES} resamples of each campaign's runs, drawn once per campaign from their own seed stream and "
        "shared by its estimators, so a ratio of two estimators is resampled on the same runs: paired). Divergent "
        "runs are left out of the RMSE of every resample they fall in; their count has an exact (Clopper-Pearson) "
        "95 % interval on the divergent share. A comparison claim is decided on the paired interval of the ratio: "
        "**holds** / **does not hold** when the interval lies on one side of the claim's boundary, **tie** when it "
        "contains it."
    )
    w("")
    w("## Run")
    w("")
    w(
        f"- date (UTC): {ctx['date']}; mode: {ctx['plan']}; wall time: {ctx['wall_s']:.1f} s in total "
        + "("
        + ", ".join(f"{k} {v:.1f} s" for k, v in ctx["campaign_wall_s"].items())
        + ")"
    )
    w(
        f"- machine: {ctx['machine']['cpu_count']} CPUs (os.cpu_count()), {ctx['machine']['platform']}, "
        f"Python {ctx['machine']['python']}; workers: {ctx['workers']}; MCAP log level: {ctx['log']}"
    )
    w("- versions: " + ", ".join(f"{k} {v}" for k, v in ctx["versions"].items()) + f"; git {ctx['git']}")
    w(
        "- seeds: "
        + "; ".join(f"{n}: root seed {s['seed']}, runs 0..{s['runs'] - 1}" for n, s in ctx["seeds"].items())
        + ". Run k draws every random number from SeedSequence(root, spawn_key=(k, source)), so every estimator "
        "of a run sees the same truth, initial state and noise."
    )
    if ctx["failed"]:
        w("- **failed runs** (not in any figure): " + "; ".join(f"{n}: {f}" for n, f in ctx["failed"].items()))
    w(
        f"- outputs: `results.json`, {', '.join(f'`{p}`' for p in plots)}; per-run records and MCAP logs under "
        "`campaigns/<scenario>/`"
    )
    w("")
    # ----------------------------------------------------------------------------------------- B1
    w("## B1: WAC-style stochastic nonlinear benchmark (reconstructed), layout of Table 2")
    w("")
    w(
        f"Steady-state network-average RMSE over ticks t > {ctx['steady_after']} over converged runs with its 95 % "
        "interval, divergent runs of all runs in parentheses (— : every run diverged), and scalars broadcast per "
        "node per step (single-rate / multi-rate). A run diverges if its error exceeds 1e3 after step 20, turns "
        "non-finite or a filter reports a covariance failure."
    )
    w("")
    w(
        "| method | single-rate (ours) | single-rate (paper) | multi-rate 3:2 (ours) | multi-rate 3:2 (paper) "
        "| comm (ours) | comm (paper) |"
    )
    w("|---|---|---|---|---|---|---|")
    for name, label in table2_rows(paper):
        s, m = b1["single_rate"][name], b1["multirate"][name]
        comm = (
            f"{s.scalars_per_node_per_tick:.3g}"
            if s.scalars_per_node_per_tick == m.scalars_per_node_per_tick
            else f"{s.scalars_per_node_per_tick:.3g} / {m.scalars_per_node_per_tick:.3g}"
        )
        row = rows[name]
        w(
            f"| {label} (`{name}`) | {_cell(s)} | {_paper_cell(row['single_rate'])} | {_cell(m)} "
            f"| {_paper_cell(row['multirate'])} | {comm} | {_comm(row.get('comm'))} |"
        )
    w("")
    w(
        "Median over converged runs of the per-run steady-state RMSE (the pooled RMS above is dominated by "
        "outlier runs; the paper quotes such medians for the centralized filter):"
    )
    w("")
    w("| method | single-rate | multi-rate 3:2 | divergent share [95 %], single / multi |")
    w("|---|---|---|---|")
    for name, _ in table2_rows(paper):
        sr, mr = b1["single_rate"][name], b1["multirate"][name]
        w(f"| `{name}` | {_median(sr)} | {_median(mr)} | {_div_share(sr)} / {_div_share(mr)} |")
    w("")
    for regime, title in (("single_rate", "single-rate"), ("multirate", "multi-rate 3:2")):
        w(
            f"Consistency, {title}: the mean NEES over converged runs, ticks t > {ctx['steady_after']} and nodes "
            "(network average, dof = n) with its 95 % interval over runs, and the χ² 95 % band of that grand mean "
            "(R·T·N samples of n dof, independence assumed: the narrowest band a consistent filter's mean is held "
            "to); the per-tick χ² band of a run average (R samples: one node's NEES averaged over the runs) with "
            "the shares of window ticks below, in and above it; each run's mean against the band of one run's mean "
            '(T·N samples). Reading (docs/benchmarks.md, "NEES readings"): overconfident (conservative) when '
            "most ticks lie above (below) the per-tick band, whatever the interval of the mean does; otherwise "
            "the interval of the mean against the band of the mean."
        )
        w("")
        for line in _nees_rows(b1[regime]):
            w(line)
        w("")
    _comminution_rows(w, red, paper, ctx)
    w("![B1 RMSE over time](b1_rmse.png)")
    w("")
    w(
        "Figure B1: network-average RMSE over converged runs (top) and the realized largest covariance eigenvalue "
        "max_l λmax(P_l), median over the runs with a finite covariance (bottom), per step, log scale: (a) "
        "single-rate, (b) 3:2."
    )
    w("")
    # ----------------------------------------------------------------------------------------- B2
    w("## B2: three-inertia network, multi-rate 3:2 (reconstructed)")
    w("")
    w(
        f"Quotient quantities (errors and covariances projected with Π = I - v vᵀ/|v|² onto the complement of the "
        f"invisible rigid-body mode v = [1,0,1,0,1,0]). Steady state over t > {ctx['steady_after']} ticks. "
        f"λ: the median over the runs with a finite covariance of max_l λmax(Π P_l Π) (median, not mean: robust to "
        f"single runs); "
        f"prior value {prior:.3g} (max_l λmax(Π P0_l Π) of the scenario's P0)."
    )
    w("")
    radii = {r.name: r for r in ctx.get("radii", [])}
    w(
        "| estimator | kind | quotient RMSE [95 %] (div.) (ours) | paper | median per-run RMSE [95 %] | λ tick 0 | "
        "λ final (runs' range) | error-map radius per tick | scalars/node/tick |"
    )
    w("|---|---|---|---|---|---|---|---|---|")
    for name, s in b2.items():
        fin = s.eig_median[np.isfinite(s.eig_median)]
        pq = P2["quotient_rmse"]["values"].get(name)
        lo, hi = s.eig_final_range
        lam = f"{_t(s.eig_median[-1])} ({_t(lo)}..{_t(hi)}, {s.eig_runs} runs)" if fin.size else "—"
        rad = f"{radii[name].per_tick:.6f}" if name in radii else "—"
        w(
            f"| `{name}` | {s.kind} | {_cell(s)} | {'' if pq is None else pq} | {_median(s)} "
            f"| {_t(s.eig_median[0])} | {lam} | {rad} | {s.scalars_per_node_per_tick:.3g} |"
        )
    w("")
    w(
        "λ: median over the runs whose covariance stayed finite (divergent by the error or not: on this linear "
        "plant the covariance does not depend on the error, so the runs agree, as the range shows)."
    )
    w("")
    pc = P2["projected_covariance"]
    w(
        f"Paper (Figure 3 text): projected covariance contracts from {pc['from']:g} to {pc['to']:g} under "
        "information diffusion. `subspace` and `hinf` have no published numbers."
    )
    w("")
    w("![B2 quotient RMSE and projected covariance](b2_three_inertia.png)")
    w("")
    gf = P2["gramian_floor"]
    w(f"### Gramian floor (N = {gf['window']})")
    w("")
    w(
        "Projected eigenvalue floor min over n ≥ N of λmin(Uᵀ G_n U) of the windowed one-hop collective-"
        "detectability Gramian of eq. (17), evaluated on each run's realized F and J (J = Hᵀ(R + Σ)⁻¹H of "
        "the node's own updates, summed over its neighbourhood), per node: minimum over the runs without a covariance "
        "failure, divergent by the error or not "
        "(median in brackets). Units: those of J (1/state²). Computed for every per-node estimator whose "
        "diagnostics give full-state F and J; the paper's figure is for information diffusion. On this linear "
        "plant F = A_d and J = HᵀR⁻¹H do not depend on the estimate, so the estimators agree up to rounding."
    )
    w("")
    have = [(n, s) for n, s in b2.items() if s.gramian_floor is not None]
    if have:
        nodes = have[0][1].nodes
        w("| estimator | " + " | ".join(f"node {v}" for v in nodes) + " |")
        w("|---|" + "---|" * len(nodes))
        for n, s in have:
            w(
                f"| `{n}` | "
                + " | ".join(
                    f"{_t(a)} ({_t(b)})" if finite(a) else "— (no run)"
                    for a, b in zip(s.gramian_floor, s.gramian_floor_median)
                )
                + " |"
            )
    w("")
    skipped = red.gramian_skipped
    w("Not computed: " + (", ".join(f"`{n}` ({skipped[n]})" for n in skipped) or "—") + ".")
    w("")
    w(
        f"Paper: network-wide floor {gf['value']:g}, attained at node {gf['node']}. The paper does not state the "
        "scaling of its J, so only the sign and the location of the floor are compared."
    )
    w("")
    if "b2_gramian_floor.png" in plots:
        w("![B2 Gramian floor](b2_gramian_floor.png)")
        w("")
    _supplementary(w, red, {**ctx, "plots": tuple(plots)})
    if ctx.get("s14") is not None:
        from dcukf.studies.reproduce.subspace14 import render_s14

        for line in render_s14(ctx["s14"], paper, claims):
            w(line)
    # ----------------------------------------------------------------------------------------- claims
    w("## Which of the paper's claims hold on our reconstructed systems")
    w("")
    w(
        "Each verdict is computed from the numbers above with the criterion listed under it: 'tie' means the 95 % "
        "interval of the compared quantity contains the claim's boundary (the runs do not decide it); 'not "
        "decidable' means a number the criterion needs does not exist (e.g. no converged run). Claims B2-1p, "
        "B2-1l, B2-8 and B2-9 check the paper's statements on the supplementary settings."
    )
    w("")
    for c in claims:
        w(f"- {_sentence(c)}  ")
        w(f"  criterion: {c.criterion}")
    w("")
    counts = {v: sum(c.verdict == v for c in claims) for v in VERDICTS}
    w(
        f"{counts['holds']} of {len(claims)} claims hold on our reconstructions, {counts['does not hold']} do not "
        f"hold, {counts['tie']} are ties and {counts['not decidable']} are not decidable"
        + (
            f"; {counts[TOO_FEW]} rest on Monte Carlo numbers from fewer than {MIN_RUNS} runs: too few runs to "
            f"decide (their numbers are shown)"
            if counts[TOO_FEW]
            else ""
        )
        + f". {ordering}"
    )
    w("")
    w("| claim | verdict |")
    w("|---|---|")
    for c in claims:
        w(f"| {c.id} | {c.verdict} |")
    w("")
    w("## Notes")
    w("")
    for note in ctx["notes"]:
        w(f"- {note}")
    w("")
    return "\n".join(L)


def _supplementary(w, red: Reduction, ctx: Mapping[str, Any]) -> None:
    """The B2 rows of the supplementary settings, the error-map radii and the B2 consistency table."""
    have = [k for k in ("b2", "b2.p0_small", "b2.long") if k in red.campaigns]
    w("### B2 beyond the paper's setting: P0 and the horizon")
    w("")
    lg = red.campaigns.get("b2.long")
    long_txt = f"over {ctx['b2_long_s']:g} s with the RMSE over {lg.window.text}" if lg is not None else ""
    w(
        "With P0 = I (the paper's setting) the state-only filters and the subspace filter exceed the 1e3 "
        "threshold early; the table shows whether that is a divergence or a transient: the same runs with "
        f"P0 = 0.01 I, and {long_txt} (runs judged divergent inside that window; by the paper's rule, any tick "
        "after step 20, in the last column)."
    )
    w("")
    cols = [(k, red.campaigns[k]) for k in have]
    heads = {
        "b2": f"P0 = I, {ctx['b2_duration_s']:g} s (paper)",
        "b2.p0_small": f"P0 = 0.01 I, {ctx['b2_p0_small_s']:g} s",
        "b2.long": f"P0 = I, {ctx['b2_long_s']:g} s, last {ctx['b2_long_window_s']:g} s",
    }
    w("| estimator | " + " | ".join(heads[k] for k, _ in cols) + " | long: divergent by the paper's rule |")
    w("|---|" + "---|" * (len(cols) + 1))
    names = list(red.b2)
    for name in names:
        cells = [(_cell(c.stats[name]) if name in c.stats else "not run") for _, c in cols]
        lg = red.campaigns.get("b2.long")
        pr = (
            f"{lg.stats[name].paper_rule_diverged}/{lg.stats[name].runs}"
            if lg and name in lg.stats and lg.stats[name].paper_rule_diverged is not None
            else "—"
        )
        w(f"| `{name}` | " + " | ".join(cells) + f" | {pr} |")
    w("")
    if "b2_settings.png" in ctx.get("plots", ()):
        w("![B2 supplementary settings](b2_settings.png)")
        w("")
    radii = ctx.get("radii", [])
    if radii:
        r0 = radii[0]
        w("### The error map on the quotient (linear estimators)")
        w("")
        w(
            f"Per-tick spectral radius of each estimator's error map on the quotient, from `dcukf check`'s "
            f"computation (docs/benchmarks.md): the noise-free map over one hyperperiod of {r0.steps} ticks, with "
            "the covariances of the P0 = I run, every message delivered, at the first checkpoint where it settled "
            f"(changed by < 1e-6 between checkpoints {10 * r0.steps} ticks apart), at most at tick "
            f"{ctx['radius_cap']}. Below 1: the quotient error map is asymptotically stable (the errors forget their "
            f"start); 1: a neutral mode on the quotient. Computed in {ctx.get('radius_wall_s', 0.0):.1f} s."
        )
        w("")
        w("| estimator | per-tick radius | over one hyperperiod | where |")
        w("|---|---|---|---|")
        for r in radii:
            where = f"settled by tick {r.at_tick}" if r.settled else f"still drifting at tick {r.at_tick} (the cap)"
            w(f"| `{r.name}` | {r.per_tick:.6f} | {r.over_steps:.4g} | {where} |")
        w("")
        drift = [r for r in radii if not r.settled and len(r.history) > 1]
        for r in drift:
            pts = r.history
            step = max(1, len(pts) // 8)
            shown = list(pts[::step]) + ([pts[-1]] if (len(pts) - 1) % step else [])
            w(
                f"`{r.name}` did not settle; its radius at the checkpoints (tick: per-tick radius): "
                + ", ".join(f"{t}: {v:.6f}" for t, v in shown)
                + "."
            )
            w("")
    w(f"### B2 consistency (P0 = I, {ctx['b2_duration_s']:g} s)")
    w("")
    w("Mean NEES on the quotient coordinates (dof n - 1 = 5), as for B1.")
    w("")
    for line in _nees_rows(red.b2):
        w(line)
    w("")
