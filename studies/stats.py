"""Monte Carlo statistics of one estimator over a campaign's runs, shared by the applications (the paper's
reproduction, ``dcukf.studies.reproduce``, and the sweep studies, ``dcukf.studies.sweep``): the steady-state
RMSE with its bootstrap interval, divergent runs with their binomial interval, mean NEES against its
chi-square band, communication, RMSE and projected covariance over time, Gramian floor per node
(``EstimatorStats``, from ``estimator_stats``).

Conventions (docs/benchmarks.md, "Uncertainty"):

- every interval is a 95 % BCa bootstrap interval over runs (``uncertainty.bootstrap_interval``), B =
  ``RESAMPLES`` resamples of the campaign's runs drawn once per campaign from their own seed stream
  ``SeedSequence(root seed, spawn_key=(BOOTSTRAP_KEY, campaign index))`` (``campaign_resamples``; the runs'
  streams use spawn_key (run, source)), so two estimators are resampled jointly: a ratio interval is paired;
- a divergent run is left out of the RMSE of every resample it falls in (the RMSE is over converged runs, as
  in the paper); the divergence count has an exact (Clopper-Pearson) interval;
- the projected covariance λmax(Π P Π) is summarized over every run whose covariance stayed finite (no
  covariance failure), divergent by the error or not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dcukf.cosim.campaign import consistency, uncertainty
from dcukf.cosim.campaign.engines import CampaignResult
from dcukf.cosim.errors import CosimError

#: bootstrap resamples per campaign
RESAMPLES = 2000
#: first spawn-key entry of the bootstrap streams (run streams use (run index, source), run index < 10**6)
BOOTSTRAP_KEY = 2**31 - 1
NAN = float("nan")
NO_INTERVAL = uncertainty.Interval(NAN, NAN, NAN, "BCa", 0)


def finite(x: float | None) -> bool:
    """A number that exists: not None, not NaN, not infinite."""
    return x is not None and math.isfinite(x)


@dataclass(frozen=True)
class Window:
    """The steady-state window of a campaign: ticks ``first``..``last`` (inclusive) and how a run is judged
    divergent (``rule``: "paper" = the error criterion after ``metrics.steady_after`` over the whole run, or a
    reported covariance failure; "window" = a non-finite or above-threshold network RMSE inside the window, or a
    covariance failure), with a text for the report."""

    first: int
    last: int
    rule: str
    text: str


@dataclass
class EstimatorStats:
    """Reduced figures of one estimator in one campaign (R runs, T ticks, L nodes)."""

    name: str
    kind: str
    runs: int
    diverged: int
    steady_state_rmse: float  # over converged runs and the window ticks; NaN if all diverged
    median_run_rmse: float  # median over converged runs of each run's window RMSE
    scalars_per_node_per_tick: float
    rmse_over_time: np.ndarray  # (T,) sqrt(mean over converged runs of rmse^2); NaN if all diverged
    eig_median: np.ndarray  # (T,) median over runs with a finite covariance of max_l λmax(Π P_l Π)
    filter_wall_s: float
    flagged: int = 0  # runs in which a node reported a covariance failure
    divergence_tick_median: float = float("nan")  # median over diverged runs of the first tick whose network
    #                                               RMSE exceeds the divergence threshold or is non-finite
    gramian_floor: np.ndarray | None = None  # (L,) min over runs without a covariance failure; None if not
    #                                              computed
    gramian_floor_median: np.ndarray | None = None
    nodes: list[int] = field(default_factory=list)
    # --- Monte Carlo uncertainty
    run_mse: np.ndarray | None = None  # (R,) each run's mean squared network error over the window
    converged: np.ndarray | None = None  # (R,) bool
    boot: np.ndarray | None = None  # (B, R) the campaign's resamples (shared by its estimators)
    rmse_ci: uncertainty.Interval = NO_INTERVAL
    median_ci: uncertainty.Interval = NO_INTERVAL
    divergence_ci: tuple[float, float] = (NAN, NAN)  # exact 95 % interval of the divergent share
    paper_rule_diverged: int | None = None  # b2.long: runs divergent by the paper's rule (whole run)
    # --- consistency
    nees_dof: int = 0
    nees_ci: uncertainty.Interval = NO_INTERVAL  # mean NEES over converged runs, window ticks and nodes
    nees_band: tuple[float, float] = (NAN, NAN)  # per-tick 95 % band of the run-averaged NEES (R_c runs)
    nees_share: tuple[float, float, float] = (NAN, NAN, NAN)  # shares of window ticks below / in / above
    nees_mean_band: tuple[float, float] = (NAN, NAN)  # 95 % band of the grand mean (R_c T N samples)
    nees_run_band: tuple[float, float] = (NAN, NAN)  # 95 % band of one run's mean (T N samples)
    nees_runs_share: tuple[float, float, float] = (NAN, NAN, NAN)  # shares of used runs whose mean lies
    #                                                                 below / in / above nees_run_band
    nees_reading: str = "no converged run"  # ``nees_reading`` of the numbers above
    eig_final_range: tuple[float, float] = (NAN, NAN)  # min, max over runs of λ at the last tick
    eig_runs: int = 0  # runs with a finite covariance throughout
    error_map_radius: float = float("nan")  # per-tick spectral radius of the error map on the quotient

    @property
    def final_projected_eigenvalue(self) -> float:
        """``eig_median`` at the last tick (NaN when no run has a finite covariance there)."""
        e = self.eig_median
        return float(e[-1]) if e.size and np.isfinite(e[-1]) else float("nan")

    def statistic(self, quantity: str):
        """The bootstrap statistic of ``quantity`` (idx (K, R) -> (K,)), or None for a quantity without
        run-to-run variation here (communication, covariances, Gramian floors)."""
        if self.run_mse is None or self.converged is None:
            return None
        if quantity == "steady_state_rmse":
            return uncertainty.pooled_rmse(self.run_mse, self.converged)
        if quantity == "median_run_rmse":
            return _median_rmse(self.run_mse, self.converged)
        return None


def _median_rmse(mse: np.ndarray, conv: np.ndarray):
    """Statistic idx -> median over the converged runs of idx of sqrt(mse) (NaN without one)."""
    r = np.where(conv, np.sqrt(np.where(conv, mse, 0.0)), np.nan)

    def stat(idx: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            v = r[idx]
            out = np.full(v.shape[0], np.nan)
            ok = np.isfinite(v).any(axis=-1)
            if ok.any():
                out[ok] = np.nanmedian(v[ok], axis=-1)
            return out

    return stat


def campaign_resamples(runs: int, seed: int, index: int | None = None) -> np.ndarray:
    """The (RESAMPLES, runs) bootstrap resamples of a campaign with root ``seed``, drawn from
    ``SeedSequence(seed, spawn_key=(BOOTSTRAP_KEY, index))`` (``index`` None: ``(BOOTSTRAP_KEY,)``)."""
    key = (BOOTSTRAP_KEY,) if index is None else (BOOTSTRAP_KEY, index)
    return uncertainty.bootstrap_indices(runs, RESAMPLES, np.random.SeedSequence(seed, spawn_key=key))


def _first_bad(x: np.ndarray, threshold: float) -> np.ndarray:
    """(R, T) -> bool mask of non-finite or above-threshold entries."""
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(x) | (x > threshold)


def estimator_stats(
    result: CampaignResult, name: str, window: Window | None = None, boot: np.ndarray | None = None
) -> EstimatorStats:
    """The reduced figures of estimator ``name`` over the finished runs of ``result`` (``window``: default the
    paper's, t > steady_after; ``boot``: the campaign's resamples, default drawn here)."""
    sc = result.scenario
    recs = [r for r in result.records if name in r.data]
    if not recs:
        raise CosimError(
            f"campaign '{sc.name}' finished no run of estimator '{name}' (failed runs: {dict(result.failed)})"
        )
    summ = result.summary()[name]
    thr = sc.metrics.diverge_threshold
    T = sc.grid.ticks
    w = window or Window(sc.metrics.steady_after + 1, T - 1, "paper", "")
    rmse = np.stack([r.data[name]["rmse"] for r in recs])  # (R, T)
    flagged = np.array([bool(r.data[name]["flagged"]) for r in recs])
    paper_div = np.array([bool(r.data[name]["diverged"]) for r in recs])
    if w.rule == "window":
        div = flagged | _first_bad(rmse[:, w.first : w.last + 1], thr).any(axis=1)
    else:
        div = paper_div
    lam = np.stack([r.data[name]["max_proj_eig"] for r in recs])  # (R, T)
    nees = np.stack([r.data[name]["nees"] for r in recs])  # (R, T)
    R = len(recs)
    conv = ~div
    if boot is None or boot.shape[1] != R:  # not every run of the campaign has this estimator
        boot = campaign_resamples(R, sc.seed)
    win = slice(w.first, w.last + 1)
    with np.errstate(invalid="ignore", over="ignore"):
        run_mse = np.where(conv, np.mean(rmse[:, win] ** 2, axis=1), np.nan)
    if conv.any():
        rmse_t = np.sqrt(np.mean(rmse[conv] ** 2, axis=0))
        med = float(np.median(np.sqrt(run_mse[conv])))
        ss = float(np.sqrt(np.mean(run_mse[conv])))
    else:
        rmse_t, med, ss = np.full(T, np.nan), NAN, NAN
    # covariance: every run whose covariance stayed finite (no failure), whatever its error did
    usable = ~flagged & np.isfinite(lam).all(axis=1)
    eig = np.full(T, np.nan)
    if usable.any():
        eig = np.median(lam[usable], axis=0)
    st = EstimatorStats(
        name=name,
        kind=summ["kind"],
        runs=R,
        diverged=int(div.sum()),
        steady_state_rmse=ss,
        median_run_rmse=med,
        scalars_per_node_per_tick=summ["scalars_per_node_per_tick"],
        rmse_over_time=rmse_t,
        eig_median=eig,
        filter_wall_s=summ["wall_s"],
        nodes=list(recs[0].nodes[name]),
        flagged=int(flagged.sum()),
        run_mse=run_mse,
        converged=conv,
        boot=boot,
        eig_runs=int(usable.sum()),
    )
    if w.rule == "window":
        st.paper_rule_diverged = int(paper_div.sum())
    if usable.any():
        st.eig_final_range = (float(lam[usable, -1].min()), float(lam[usable, -1].max()))
    st.divergence_ci = uncertainty.binomial_interval(st.diverged, R)
    if conv.sum() >= 2:
        st.rmse_ci = uncertainty.bootstrap_interval(st.statistic("steady_state_rmse"), R, boot)
        st.median_ci = uncertainty.bootstrap_interval(st.statistic("median_run_rmse"), R, boot)
    _consistency(st, sc, nees[:, win], conv & usable, boot)
    if div.any():
        bad = _first_bad(rmse[div], thr)
        first = [int(np.argmax(b)) for b in bad if b.any()]
        if first:
            st.divergence_tick_median = float(np.median(first))
    if any(name in r.gramian_floor for r in recs):
        L = len(st.nodes)
        G = np.stack([r.gramian_floor.get(name, np.full(L, np.nan)) for r in recs])  # (R, L)
        Gc = G[usable & np.isfinite(G).all(axis=1)]  # realized F, J of every run without a covariance failure
        if len(Gc):
            st.gramian_floor = Gc.min(axis=0)
            st.gramian_floor_median = np.median(Gc, axis=0)
        else:
            st.gramian_floor = np.full(G.shape[1], np.nan)
            st.gramian_floor_median = np.full(G.shape[1], np.nan)
    return st


def _shares(v: np.ndarray, lo: float, hi: float) -> tuple[float, float, float]:
    return float(np.mean(v < lo)), float(np.mean((v >= lo) & (v <= hi))), float(np.mean(v > hi))


def _consistency(st: EstimatorStats, sc, nees: np.ndarray, used: np.ndarray, boot: np.ndarray) -> None:
    """Mean NEES over the used runs and window ticks (network average over nodes, on the quotient coordinates:
    dof m = n - dim V), its bootstrap interval and the band of that grand mean (R_used T N samples); the
    per-tick chi-square band of an R_used-run average with the shares of window ticks below, inside and above
    it; each run's mean against the band of one run's mean (T N samples); and the reading (``nees_reading``)."""
    V = sc.metrics.invisible
    st.nees_dof = sc.n - (0 if V is None else int(np.linalg.matrix_rank(np.atleast_2d(V))))
    ok = used & np.isfinite(nees).all(axis=1)
    if ok.sum() < 2:
        return
    per_run = np.where(ok, np.mean(np.where(np.isfinite(nees), nees, 0.0), axis=1), np.nan)
    st.nees_ci = uncertainty.bootstrap_interval(uncertainty.pooled_mean(per_run, ok), len(per_run), boot)
    band = consistency.average_nees(nees[ok], st.nees_dof)
    st.nees_band = (band.lower, band.upper)
    st.nees_share = _shares(band.mean, band.lower, band.upper)
    T, N = nees.shape[1], max(1, len(st.nodes))
    st.nees_mean_band = consistency.mean_band(st.nees_dof, int(ok.sum()) * T * N)
    st.nees_run_band = consistency.mean_band(st.nees_dof, T * N)
    st.nees_runs_share = _shares(per_run[ok], *st.nees_run_band)
    st.nees_reading = nees_reading(st.nees_ci, st.nees_mean_band, st.nees_share)


#: share of window ticks outside the per-tick band (on one side) above which that side decides the reading
NEES_MAJORITY = 0.5


def nees_reading(
    interval: uncertainty.Interval,
    mean_band: tuple[float, float],
    tick_share: tuple[float, float, float],
    majority: float = NEES_MAJORITY,
) -> str:
    """What the NEES says about the filter's covariance, from the grand mean's interval, the band of that mean
    and the shares (below, in, above) of window ticks against the per-tick band:

    - more than ``majority`` of the ticks above the per-tick band: "overconfident", whatever the interval of
      the mean does (a heavy tail of a few runs widens that interval until it reaches any band); below:
      "conservative";
    - otherwise the interval of the mean against the band of the mean: above "overconfident", below
      "conservative", overlapping it "consistent";
    - unless fewer than half of the ticks lie in the per-tick band: "inconsistent (ticks on both sides)".
    """
    below, inside, above = tick_share
    if not (math.isfinite(interval.estimate) and all(math.isfinite(x) for x in tick_share)):
        return "no converged run"
    if above > majority:
        return "overconfident"
    if below > majority:
        return "conservative"
    if inside < 0.5:
        return "inconsistent (ticks on both sides of the band)"
    lo, hi = mean_band
    iv_lo = interval.lower if math.isfinite(interval.lower) else interval.estimate
    iv_hi = interval.upper if math.isfinite(interval.upper) else interval.estimate
    if iv_lo > hi:
        return "overconfident"
    if iv_hi < lo:
        return "conservative"
    return "consistent"
