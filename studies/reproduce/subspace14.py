"""The paper's third check (section 5, after Corollary alg2err): Algorithm 2 on a 14-bus network with its
diffusion step disabled, as stated (full-coordinate diffusion) and restricted to the commonly observable
coordinates (the paper's future work), on OUR reconstruction: the IEEE 14-bus swing-equation plant of
``power_grid_14`` with the sensor placements of ``placements.toml`` (the paper gives none).

- ``placements()``: the placement table; ``placement_text(base, name)``: the scenario text with its placement
  block replaced (and the placement's ``plant_noise`` lines, if any, added to ``[plant.noise]``).
- ``reduce_s14(results, plan)``: per placement, local rank and mode (estimator ``subspace_<mode>``) a ``Cell``
  over the runs: the observable-subspace error band (each run's RMSE of U_l^T (x̂_l - x) over the steady window,
  pooled over the nodes of that rank: min-max over runs and the 95 % BCa interval of the pooled RMSE),
  λmax(P^ob) (each run's max over ticks and those nodes: min-max and the BCa interval of the mean), the
  injection runs (observable-coordinate error above ``metrics.diverge_threshold`` after the steady start, at a
  node of that rank) with their exact binomial interval, and the runs with a covariance failure. The claims of
  campaign ``s14`` read the pooled per-mode ``ModeStats`` (one operand per mode).
- The corollary's quantities (issue 22), per cell and run: span-compatibility of every listened-to pair
  (span U_l ⊆ span U_j for each neighbour j of l; ``span_compatible``), κ₂ = p̄₂ / p̲₂ from the run's reduced
  covariances (p̲₂ = 1 / max_t λmax(P^ob), p̄₂ = 1 / min_t λmin(P^ob), worst node of the cell), the contraction
  estimate ρ̂ (``subspace_metrics.window_contraction``, worst node) and κ₂ ρ̂; the hypotheses of part (ii) hold in
  a run when every node of the cell is span-compatible and κ₂ ρ̂ < 1 there.
- ``render_s14(...)``: the report section; ``s14_notes``: the closing note's 14-bus line.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dcukf.cosim.campaign import uncertainty
from dcukf.cosim.campaign.subspace_metrics import observable_bases
from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.cosim.errors import CosimError
from dcukf.errors import unknown
from dcukf.studies.reproduce.data import read_toml

__all__ = [
    "MODES",
    "S14_SCENARIO",
    "placements",
    "placement_text",
    "Cell",
    "ModeStats",
    "S14",
    "reduce_s14",
    "corollary_reading",
    "render_s14",
    "s14_notes",
]

S14_SCENARIO = "power_grid_14_subspace"
#: diffusion mode -> the scenario's estimator
MODES = {"none": "subspace_none", "full": "subspace_full", "common": "subspace_common"}
_OPEN = re.compile(r"^# <placement [a-z_0-9]+>\n", re.M)
_CLOSE = "# </placement>\n"
_NOISE = re.compile(r"^\[plant\.noise\][^\n]*\n", re.M)
#: spawn-key offset of the S14 bootstrap streams (after the SPECS campaign indices)
_BOOT_INDEX = 100


def placements(path=None) -> dict[str, dict[str, str]]:
    """name -> {label, sensors[, plant_noise]} of ``placements.toml`` (checked: each a table of strings, the
    optional ``plant_noise`` holding ``w<i> = std`` lines added to the scenario's ``[plant.noise]``)."""
    f = read_toml(path, "placements.toml")
    table = f.data.get("placements")
    if not isinstance(table, Mapping) or not table:
        raise CosimError(f"{f.name}: needs a [placements.<name>] table per placement")
    out = {}
    for name, p in table.items():
        if (
            not isinstance(p, Mapping)
            or not {"label", "sensors"} <= set(p) <= {"label", "sensors", "plant_noise"}
            or not all(isinstance(v, str) for v in p.values())
        ):
            raise CosimError(
                f"{f.name}: placements.{name} must hold the strings 'label' and 'sensors' (and "
                f"optionally 'plant_noise'), got keys {sorted(p) if isinstance(p, Mapping) else p!r}"
            )
        out[name] = {"label": p["label"], "sensors": p["sensors"].lstrip("\n")}
        if "plant_noise" in p:
            out[name]["plant_noise"] = p["plant_noise"].strip("\n") + "\n"
    return out


def placement_text(base: str, name: str, table: Mapping[str, Mapping[str, str]] | None = None) -> str:
    """The scenario TOML ``base`` with the block between its placement markers replaced by placement
    ``name``'s sensor groups (CosimError when the markers are not there once, or the name is unknown)."""
    table = placements() if table is None else table
    if name not in table:
        raise CosimError(f"reproduce: {unknown(name, list(table), 'placement')}")
    opens = list(_OPEN.finditer(base))
    if len(opens) != 1 or base.count(_CLOSE) != 1 or base.index(_CLOSE) < opens[0].end():
        raise CosimError(
            f"reproduce: scenario {S14_SCENARIO}: expected one '# <placement ...>' ... '{_CLOSE.strip()}' block"
        )
    a, b = opens[0].start(), base.index(_CLOSE) + len(_CLOSE)
    text = base[:a] + f"# <placement {name}>\n" + table[name]["sensors"] + _CLOSE + base[b:]
    extra = table[name].get("plant_noise")
    if extra:
        head = list(_NOISE.finditer(text))
        if len(head) != 1:
            raise CosimError(
                f"reproduce: scenario {S14_SCENARIO}: placement {name} adds plant noise but the "
                f"scenario has {len(head)} '[plant.noise]' tables (expected one)"
            )
        text = text[: head[0].end()] + f"# placement {name}:\n" + extra + text[head[0].end() :]
    return text


# ---------------------------------------------------------------------------------------------- reduce
#: largest sine of a principal angle between span U_l and span U_j that still counts as span U_l ⊆ span U_j. The
#: bases are only determined to about the relative size of the smallest retained singular value of the
#: observability matrix (1e-6 on power_grid_14): measured sines on the S14 placements are <= 1.3e-6 between
#: equal spans (no_speed) and 1.0 between different ones (mixed, rank 9 listening to rank 8)
SPAN_TOL = 1e-4
#: a runaway run of a diffusing cell: its RMSE of z above this many times the upper edge of the band of the same
#: placement and rank without diffusion (below the injection threshold). Such runs amplify rounding
#: (docs/benchmarks.md, S14: a last-bits change moved the `speed` cells from 58.2 to 46.1), so they are counted
#: apart, not in the band and its interval.
RUNAWAY = 10.0


def span_compatible(U_l: np.ndarray, U_j: np.ndarray, tol: float = SPAN_TOL) -> bool:
    """span U_l ⊆ span U_j for orthonormal bases U_l (n, r_l), U_j (n, r_j): ||(I - U_j U_jᵀ) U_l||_2 <= tol
    (Corollary alg2err (ii): node l listens only to neighbours observing at least its directions)."""
    if U_l.shape[1] == 0:
        return True
    if U_j.shape[1] < U_l.shape[1]:
        return False
    return bool(np.linalg.norm(U_l - U_j @ (U_j.T @ U_l), 2) <= tol)


def listened_pairs(scenario, Us: Sequence[np.ndarray]) -> dict[int, tuple[int, int]]:
    """Per node l: (span-compatible neighbours, neighbours l listens to) over the scenario's graph (every graph
    neighbour has c_jl > 0 under the scenario's combination weights)."""
    graph = scenario.network.graph
    nodes = list(graph.nodes)
    out = {}
    for i, v in enumerate(nodes):
        nb = [graph.index(j) for j in graph.neighbours(v) if j != v]
        out[int(v)] = (sum(span_compatible(Us[i], Us[k]) for k in nb), len(nb))
    return out


@dataclass
class Cell:
    """One (placement, rank, mode): ``nodes`` of that rank; per run (R,): ``rmse`` (pooled over the nodes),
    ``lam`` (max over ticks and nodes of λmax(P^ob)), ``injected`` (bool), ``flagged`` (a covariance failure);
    ``rmse_ci`` / ``lam_ci`` 95 % BCa intervals (pooled RMSE, mean λ) over the usable runs; ``injection_ci``
    the exact 95 % interval of the injected share."""

    placement: str
    rank: int
    mode: str
    nodes: list[int]
    rmse: np.ndarray
    lam: np.ndarray
    injected: np.ndarray
    flagged: np.ndarray
    rmse_ci: uncertainty.Interval
    lam_ci: uncertainty.Interval
    injection_ci: tuple[float, float]
    compatible: tuple[int, int] = (0, 0)  # (span-compatible, listened-to) pairs of the cell's nodes
    kappa: np.ndarray | None = None  # (R,) κ₂ = p̄₂ / p̲₂, worst node
    rho: np.ndarray | None = None  # (R,) contraction estimate ρ̂, worst node
    kappa_rho: np.ndarray | None = None  # (R,) max over the cell's nodes of κ₂ ρ̂
    runaway: np.ndarray | None = None  # (R,) bool: a runaway run (RUNAWAY), out of the band

    @property
    def hypotheses(self) -> np.ndarray:
        """(R,) bool: both hypotheses of Corollary alg2err (ii) hold in the run (every listened-to pair of the
        cell's nodes span-compatible, κ₂ ρ̂ < 1 at each of them)."""
        ok = self.compatible[0] == self.compatible[1]
        kr = self.kappa_rho if self.kappa_rho is not None else np.full(self.runs, np.nan)
        return ok & (kr < 1.0)

    @property
    def runs(self) -> int:
        return int(self.rmse.shape[0])

    @property
    def usable(self) -> np.ndarray:
        """Runs counted in the error band: finite, no covariance failure, not an injection run, not a runaway."""
        grow = self.runaway if self.runaway is not None else np.zeros(self.runs, bool)
        return np.isfinite(self.rmse) & ~self.flagged & ~self.injected & ~grow


@dataclass
class ModeStats:
    """One mode pooled over the placements, as the claims of campaign ``s14`` read it: ``diverged`` holds the
    injection runs (a run of one placement counts once), ``runs`` all runs; ``ob_rmse`` / ``ob_lam`` (C, 3) the
    (estimate, lower, upper) of each cell's interval."""

    name: str
    runs: int
    diverged: int
    ob_rmse: np.ndarray
    ob_lam: np.ndarray
    cells: list[str] = field(default_factory=list)
    ob_lam_runs: np.ndarray | None = None  # (C, 2) min and max over each cell's runs of max_t λmax(P^ob)
    nodes: list[int] = field(default_factory=list)
    kind: str = "subspace"

    def statistic(self, quantity: str):
        return None


@dataclass
class S14:
    """The reduced study: ``cells`` in (placement, rank descending, mode) order, ``ranks`` placement ->
    node -> r_l, ``modes`` mode estimator -> ``ModeStats``, ``threshold`` of the injection test, ``window``
    text, ``labels`` placement -> label, ``runs``/``duration_s`` per placement."""

    cells: list[Cell]
    ranks: dict[str, dict[int, int]]
    modes: dict[str, ModeStats]
    threshold: float
    window: str
    labels: dict[str, str]
    runs: dict[str, int]
    duration_s: dict[str, float]


def _ci(stat, R: int, boot: np.ndarray, ok: np.ndarray) -> uncertainty.Interval:
    if ok.sum() < 2:
        return uncertainty.Interval(float("nan"), float("nan"), float("nan"), "BCa", 0)
    return uncertainty.bootstrap_interval(stat, R, boot)


def reduce_s14(results: Mapping[str, CampaignResult], keys: Sequence[str], resamples: int, boot_key: int) -> S14:
    """Reduce the S14 campaigns ``keys`` ("s14.<placement>") of ``results`` (see the module docstring).
    ``resamples``, ``boot_key``: the study's bootstrap size and stream key (``stats.RESAMPLES``,
    ``stats.BOOTSTRAP_KEY``)."""
    table = placements()
    cells: list[Cell] = []
    ranks: dict[str, dict[int, int]] = {}
    pooled: dict[str, dict[str, Any]] = {
        m: {"runs": 0, "inj": 0, "rmse": [], "lam": [], "cells": [], "lam_runs": []} for m in MODES
    }
    thr, window, runs, dur = float("nan"), "", {}, {}
    top: dict[int, float] = {}  # rank -> upper edge of the local band (mode none) of a placement
    for ki, key in enumerate(keys):
        if key not in results:
            continue
        place = key.split(".", 1)[1]
        res = results[key]
        sc = res.scenario
        thr = float(sc.metrics.diverge_threshold)
        window = f"t > {sc.metrics.steady_after} (ticks {sc.metrics.steady_after + 1}..{sc.grid.ticks - 1})"
        runs[place], dur[place] = len(res.records), float(sc.grid.ticks - 1) * float(sc.delta)
        recs = sorted(res.records, key=lambda r: r.run)
        R = len(recs)
        if R == 0:
            raise CosimError(f"reproduce: campaign '{key}' finished no run (failed: {dict(res.failed)})")
        boot = uncertainty.bootstrap_indices(
            max(R, 1), resamples, np.random.SeedSequence(sc.seed, spawn_key=(boot_key, _BOOT_INDEX + ki))
        )
        for mode, est in MODES.items():
            if est not in recs[0].data:
                raise CosimError(f"reproduce: scenario {S14_SCENARIO} lacks the estimator '{est}' (mode {mode})")
            d = {
                k: np.stack([r.data[est][k] for r in recs])
                for k in ("ob_rank", "ob_rmse", "ob_peak", "ob_lam", "ob_lam_min", "ob_rho")
            }
            flagged = np.array([bool(r.data[est]["flagged"]) for r in recs])
            nodes = list(recs[0].nodes[est])
            pairs = listened_pairs(sc, observable_bases(sc, est))
            with np.errstate(divide="ignore", invalid="ignore"):
                kap = d["ob_lam"] / d["ob_lam_min"]  # (R, L) κ₂ = p̄₂ / p̲₂ per node
            kr_all = kap * d["ob_rho"]
            rk = d["ob_rank"][0]
            if mode == "none":
                top = {}
            ranks[place] = {int(v): int(r) for v, r in zip(nodes, rk)}
            inj_run = (d["ob_peak"] > thr).any(axis=1)
            pooled[mode]["runs"] += R
            pooled[mode]["inj"] += int(inj_run.sum())
            for r in sorted(set(rk.tolist()), reverse=True):
                sel = rk == r
                mse = np.mean(d["ob_rmse"][:, sel] ** 2, axis=1)
                rmse = np.sqrt(mse)
                lam = np.max(d["ob_lam"][:, sel], axis=1)
                injected = (d["ob_peak"][:, sel] > thr).any(axis=1)
                if mode == "none":
                    base = rmse[np.isfinite(rmse) & ~flagged & ~injected]
                    top[r] = float(base.max()) if base.size else np.inf
                with np.errstate(invalid="ignore"):
                    runaway = (rmse > RUNAWAY * top[r]) & ~injected if mode != "none" else np.zeros(R, bool)
                ok = np.isfinite(mse) & ~flagged & ~injected & ~runaway
                lam_ok = np.isfinite(lam) & ~flagged
                cell = Cell(
                    place,
                    int(r),
                    mode,
                    [v for v, s in zip(nodes, sel) if s],
                    rmse,
                    lam,
                    injected,
                    flagged,
                    _ci(uncertainty.pooled_rmse(np.where(ok, mse, 0.0), ok), R, boot, ok),
                    _ci(uncertainty.pooled_mean(np.where(lam_ok, lam, 0.0), lam_ok), R, boot, lam_ok),
                    uncertainty.binomial_interval(int(injected.sum()), R),
                    (
                        sum(pairs[v][0] for v, s_ in zip(nodes, sel) if s_),
                        sum(pairs[v][1] for v, s_ in zip(nodes, sel) if s_),
                    ),
                    np.max(kap[:, sel], axis=1),
                    np.max(d["ob_rho"][:, sel], axis=1),
                    np.max(kr_all[:, sel], axis=1),
                    runaway,
                )
                cells.append(cell)
                pooled[mode]["cells"].append(f"{place} r={r}")
                pooled[mode]["rmse"].append((cell.rmse_ci.estimate, cell.rmse_ci.lower, cell.rmse_ci.upper))
                pooled[mode]["lam"].append((cell.lam_ci.estimate, cell.lam_ci.lower, cell.lam_ci.upper))
                lam_runs = lam[lam_ok]  # every run without a covariance failure, injection runs included
                pooled[mode]["lam_runs"].append((lam_runs.min(), lam_runs.max()) if lam_runs.size else (np.nan, np.nan))
    modes = {
        est: ModeStats(
            est,
            p["runs"],
            p["inj"],
            np.array(p["rmse"], dtype=np.float64).reshape(-1, 3),
            np.array(p["lam"], dtype=np.float64).reshape(-1, 3),
            p["cells"],
            np.array(p["lam_runs"], dtype=np.float64).reshape(-1, 2),
        )
        for (mode, est), p in zip(MODES.items(), pooled.values())
    }
    cells.sort(key=lambda c: (list(runs).index(c.placement), -c.rank, list(MODES).index(c.mode)))
    return S14(cells, ranks, modes, thr, window, {p: table[p]["label"] for p in runs}, runs, dur)


def corollary_reading(cell: Cell, local: Cell | None) -> str:
    """What Corollary alg2err says about a diffusing ``cell`` (mode full or common) and what ran, beside the
    same placement and rank without diffusion (``local``, mode none; its band is the local band): regime (a)
    when both hypotheses of (ii) hold in every run (the verdict: every usable run's RMSE within the upper edge of
    the local band, and no injection run), (b) when span-compatibility fails (part (iii): the bound may fail;
    the injection runs are counted), (c) when the spans are compatible but κ₂ρ̂ >= 1 in some run ((ii) is silent)."""
    if cell.mode == "none":
        return "no diffusion: part (i)"
    inj = int(cell.injected.sum())
    away = int(cell.runaway.sum()) if cell.runaway is not None else 0
    if away:
        return _reading(cell, local, inj) + (
            f"; {away}/{cell.runs} runaway runs (RMSE > {RUNAWAY:g} x the local "
            f"band; out of the band: they amplify rounding)"
        )
    return _reading(cell, local, inj)


def _reading(cell: Cell, local: Cell | None, inj: int) -> str:
    if cell.compatible[0] != cell.compatible[1]:
        return f"(b) spans incompatible: (iii), bound may fail; injection runs {inj}/{cell.runs}"
    if not cell.hypotheses.all():
        return (
            f"(c) spans compatible, κ₂ρ̂ >= 1 in {cell.runs - int(cell.hypotheses.sum())}/{cell.runs} runs: (ii) silent"
        )
    if local is None or not local.usable.any():
        return "(a) both hypotheses hold; no local band to compare"
    top = float(np.max(local.rmse[local.usable]))
    mine = cell.rmse[np.isfinite(cell.rmse)]
    worst = float(mine.max()) if mine.size else float("nan")
    ok = inj == 0 and mine.size == cell.runs and worst <= top and not (cell.runaway is not None and cell.runaway.any())
    return (
        f"(a) both hypotheses hold: bound {'holds' if ok else 'FAILS'} (max RMSE {worst:.3g} vs local band "
        f"upper edge {top:.3g}; injection runs {inj}/{cell.runs})"
    )


# ---------------------------------------------------------------------------------------------- report
def _g(x: float) -> str:
    return f"{x:.3g}" if np.isfinite(x) else "-"


def _band(v: np.ndarray, ok: np.ndarray) -> str:
    v = v[ok & np.isfinite(v)]
    return f"{v.min():.3g}-{v.max():.3g}" if v.size else "-"


def _iv(iv: uncertainty.Interval) -> str:
    return f"{_g(iv.estimate)} [{_g(iv.lower)}, {_g(iv.upper)}]" if np.isfinite(iv.estimate) else "-"


def render_s14(s14: S14, paper: Mapping[str, Any], claims: Sequence[Any]) -> list[str]:
    """The report section of the 14-bus study (markdown lines)."""
    p = paper["s14"]
    L: list[str] = []
    w = L.append
    w("## S14: the 14-bus check of Algorithm 2 (Corollary alg2err; reconstructed)")
    w("")
    w(
        '> **Our reconstruction.** The paper checks Algorithm 2 "on a 14-bus test network" without giving the '
        "network, its sensors or its settings. We run the subspace filter on the IEEE 14-bus swing-equation plant of "
        "`power_grid_14` (itself reconstructed from ANDES data, docs/benchmarks.md) with the sensor placements of "
        "`studies/reproduce/placements.toml`, which are ours. Mode `none` disables Step 5 (`diffuse = "
        '"none"`), `full` is Algorithm 2 as stated, `common` diffuses only the coordinates observable at both ends '
        "of a link (the paper's future work; our definition, docs/benchmarks.md)."
    )
    w("")
    w(
        f"Observable-subspace error z = U_l^T (x̂_l - x) (rad and rad/s mixed, as the paper's z̃^ob), steady window "
        f"{s14.window}; per run its RMSE over the window, pooled over the nodes of that rank; λmax(P^ob) is each "
        f"run's maximum over ticks and those nodes. Injection run: ||z|| > {s14.threshold:g} at a node of that rank "
        f"after the steady start. Runaway run (diffusing modes): RMSE above {RUNAWAY:g} x the upper edge of the band "
        f"of the same placement and rank without diffusion, no injection; such runs amplify rounding (a last-bits "
        f"change moved them before) and are counted apart, not as a cell of the band. Band: min-max over the runs "
        f"without a covariance failure, injection or runaway; intervals "
        f"95 % BCa over runs (pooled RMSE, mean λ), exact binomial for the injection share."
    )
    w("")
    w("| placement | runs x s | local ranks (node: r) |")
    w("|---|---|---|")
    for place, rk in s14.ranks.items():
        w(
            f"| {place}: {s14.labels[place]} | {s14.runs[place]} x {s14.duration_s[place]:g} | "
            + ", ".join(f"{v}: {r}" for v, r in rk.items())
            + " |"
        )
    w("")
    w(
        "| placement | rank | nodes | mode | error band (rad) | RMSE [95 %] | λmax(P^ob) range | mean λmax(P^ob) "
        "[95 %] | injection runs [95 %] | covariance failures | runaway runs (out of the band) |"
    )
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for c in s14.cells:
        inj = int(c.injected.sum())
        lam_ok = np.isfinite(c.lam) & ~c.flagged
        w(
            f"| {c.placement} | {c.rank} | {', '.join(map(str, c.nodes))} | {c.mode} | {_band(c.rmse, c.usable)} | "
            f"{_iv(c.rmse_ci)} | {_band(c.lam, lam_ok)} | {_iv(c.lam_ci)} | {inj}/{c.runs} "
            f"[{c.injection_ci[0]:.2g}, {c.injection_ci[1]:.2g}] | {int(c.flagged.sum())} | "
            f"{int(c.runaway.sum()) if c.runaway is not None else 0} |"
        )
    w("")
    w(
        "The hypotheses of Corollary alg2err (ii), per cell and run: span-compatibility of the pairs the cell's "
        "nodes listen to (span U_l ⊆ span U_j, principal-angle sine <= 1e-4), κ₂ = p̄₂/p̲₂ from each run's reduced "
        "covariances (p̲₂ = 1/max_t λmax(P^ob), p̄₂ = 1/min_t λmin(P^ob); worst node of the cell), ρ̂ the effective "
        "per-tick contraction of the noise-free reduced error over the steady window in the metric of P^ob (the "
        "error map ∏ P_n (P⁻_n)⁻¹ UᵀFU with P⁻_n rebuilt from the logged P^ob and the linearized reduced model: an "
        "estimate of ρ_loc⁽²⁾, not the paper's sufficient-condition constant, and above 1 where the logged "
        "covariances do not follow the linearized recursion), and the runs in which both hypotheses hold. Ranges "
        "are min-max over runs."
    )
    w("")
    w(
        "| placement | rank | mode | span-compatible pairs | κ₂ range | 1 - ρ̂ range | κ₂ρ̂ range | runs with (ii)'s "
        "hypotheses | injection runs | corollary reading |"
    )
    w("|---|---|---|---|---|---|---|---|---|---|")
    local = {(c.placement, c.rank): c for c in s14.cells if c.mode == "none"}
    for c in s14.cells:
        if c.kappa is None:
            continue
        ok = np.isfinite(c.kappa_rho)
        w(
            f"| {c.placement} | {c.rank} | {c.mode} | {c.compatible[0]}/{c.compatible[1]} | {_band(c.kappa, ok)} | "
            f"{_band(1.0 - c.rho, ok)} | {_band(c.kappa_rho, ok)} | {int(c.hypotheses.sum())}/{c.runs} | "
            f"{int(c.injected.sum())}/{c.runs} | {corollary_reading(c, local.get((c.placement, c.rank)))} |"
        )
    w("")
    w("| mode | paper | ours (all placements and ranks) |")
    w("|---|---|---|")
    for mode, est in MODES.items():
        m = s14.modes.get(est)
        if m is None:
            continue
        cells = [c for c in s14.cells if c.mode == mode]
        ok_r = np.concatenate([c.rmse[c.usable] for c in cells]) if cells else np.zeros(0)
        lam = np.concatenate([c.lam[np.isfinite(c.lam) & ~c.flagged] for c in cells]) if cells else np.zeros(0)
        ours = (
            (f"error band {ok_r.min():.3g}-{ok_r.max():.3g} rad, " if ok_r.size else "no usable run, ")
            + (f"λmax(P^ob) {lam.min():.3g}-{lam.max():.3g}, " if lam.size else "")
            + f"injection runs {m.diverged}/{m.runs}"
        )
        w(f"| {mode} | {p['paper'][mode]} | {ours} |")
    w("")
    mine = [c for c in claims if getattr(c, "study", "") == "S14"]
    if mine:
        w("Verdicts (criteria in the claims section): " + "; ".join(f"{c.id} {c.verdict}" for c in mine) + ".")
        w("")
    return L


def s14_notes(s14: S14, paper: Mapping[str, Any]) -> list[str]:
    """The closing note's line(s) on the 14-bus figures beside the paper's."""
    p = paper["s14"]
    out = []
    for mode, est in MODES.items():
        cells = [c for c in s14.cells if c.mode == mode]
        m = s14.modes.get(est)
        if not cells or m is None:
            continue
        r = np.concatenate([c.rmse[c.usable] for c in cells])
        lam = np.concatenate([c.lam[np.isfinite(c.lam) & ~c.flagged] for c in cells])
        out.append(
            f"14-bus subspace check, mode {mode} (ours, reconstructed placements): error band "
            + (f"{r.min():.3g}-{r.max():.3g} rad" if r.size else "none")
            + (f", λmax(P^ob) {lam.min():.3g}-{lam.max():.3g}" if lam.size else "")
            + f", {m.diverged}/{m.runs} injection runs; paper: {p['paper'][mode]}."
        )
    return out


def s14_json(s14: S14) -> dict[str, Any]:
    """results.json ``s14``: ranks, the window, the injection threshold and every cell's per-run numbers with
    their intervals (NaN as null by the writer)."""
    local = {(c.placement, c.rank): c for c in s14.cells if c.mode == "none"}
    return {
        "reconstruction": "placements and prior are ours (the paper gives none): studies/reproduce/"
        "placements.toml, scenario power_grid_14_subspace",
        "window": s14.window,
        "injection_threshold": s14.threshold,
        "ranks": s14.ranks,
        "runs": s14.runs,
        "duration_s": s14.duration_s,
        "cells": [
            {
                "placement": c.placement,
                "rank": c.rank,
                "mode": c.mode,
                "nodes": c.nodes,
                "rmse_per_run": c.rmse,
                "lambda_max_per_run": c.lam,
                "injected_per_run": c.injected,
                "flagged_per_run": c.flagged,
                "rmse_ci": c.rmse_ci._asdict(),
                "lambda_ci": c.lam_ci._asdict(),
                "injection_ci": list(c.injection_ci),
                "span_compatible_pairs": list(c.compatible),
                "kappa2_per_run": c.kappa,
                "rho_hat_per_run": c.rho,
                "kappa2_rho_per_run": c.kappa_rho,
                "corollary_ii_hypotheses_per_run": c.hypotheses,
                "runaway_per_run": c.runaway,
                "corollary_reading": corollary_reading(c, local.get((c.placement, c.rank))),
            }
            for c in s14.cells
        ],
        "modes": {m.name: {"runs": m.runs, "injection_runs": m.diverged} for m in s14.modes.values()},
    }
