"""The campaign's metrics, registered: what each run's record holds and what the campaign summary reports.

Two registries, each metric one decorated function with a name and a one-line doc:

- ``RUN_METRICS``: ``@run_metric(name)`` functions ``f(batch: EstimatorBatch) -> per-run values`` (an
  array (B, ...) or any sequence of B values; None: the metric does not apply to this estimator). The
  campaign reduction (``engines.batch_records``, in the worker) stores ``values[b]`` as ``record.data[estimator]
  [name]`` of run b, so a run's record file holds every registered metric. A run metric declares whether it
  reads every tick's estimates and covariances (``states``: the result store then keeps x (B, T, L, n) and
  P (B, T, L, n, n) of that estimator) and whether it is a per-tick value (``per_tick``) that
  ``cosim.campaign.tick_metrics.TickMetrics`` computes tick by tick as the run goes, so that the memory of a
  run does not grow with its length by its states (``docs/architecture.md``, "Memory").
- ``SUMMARY_METRICS``: ``@summary_metric(name)`` functions ``f(runs: EstimatorRecords) -> value`` over one
  estimator's finished records; ``CampaignResult.summary()`` reports each under its name, in registration
  order (what ``dcukf run`` prints and writes to ``summary.json``). A summary metric may also have a
  one-pass form (``Fold``, registered with ``summary_fold``): the campaign then folds each batch of records
  into it as they arrive instead of reading every record again at the end (``cosim.campaign.summary``).

The numerical definitions are the pure functions of :mod:`cosim.campaign.accuracy`, ``observability``,
``consistency``, ``communication`` and ``uncertainty``; this module only says which of them make up a record
and a summary.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from typing import Any

import numpy as np

from dcukf.cosim.campaign import accuracy
from dcukf.cosim.campaign import consistency
from dcukf.cosim.campaign import observability
from dcukf import quotient
from dcukf.cosim.config.schema import Scenario
from dcukf.declare import Registry


@dataclass(frozen=True)
class Fold:
    """The one-pass form of a summary metric: ``add(state, runs: EstimatorRecords) -> state`` folds a chunk
    of runs in (``state`` is None before the first chunk), ``finish(state) -> value`` (``state`` None: no
    run). The value must not depend on how the runs are split into chunks nor on their order."""

    add: Callable[[Any, Any], Any]
    finish: Callable[[Any], Any]

    def compute(self, runs: Any) -> Any:
        """The value over ``runs`` taken as one chunk."""
        return self.finish(self.add(None, runs))


@dataclass(frozen=True)
class Metric:
    """A registered metric: ``name``, one-line ``doc``, the function computing it and, for a summary metric
    that has one, its one-pass form ``fold``."""

    name: str
    doc: str
    compute: Callable[[Any], Any]
    fold: Fold | None = None
    #: run metrics: None, or computed on one tick at a time: 'tick' (each tick on its own) or 'usable' (NaN for
    #: a run whose covariances were not all finite and unflagged, or whose value failed at any usable tick)
    per_tick: str | None = None
    #: run metrics: whether it reads the whole run's x and P (bool, or a test f(scenario, estimator name))
    states: bool | Callable[[Scenario, str], bool] = True

    def needs_states(self, scenario: Scenario, name: str) -> bool:
        """Whether this run metric reads every tick's estimates and covariances of estimator ``name``."""
        return self.states(scenario, name) if callable(self.states) else bool(self.states)


RUN_METRICS: Registry[Metric] = Registry("run metric")
SUMMARY_METRICS: Registry[Metric] = Registry("summary metric")


def _register(registry: Registry[Metric], name: str, doc: str, replace: bool, **how: Any):
    def deco(fn: Callable) -> Callable:
        text = doc or (fn.__doc__ or "").strip().split("\n")[0]
        registry.add(name, Metric(name, text, fn, **how), replace=replace)
        return fn

    return deco


def run_metric(
    name: str,
    doc: str = "",
    *,
    replace: bool = False,
    per_tick: str | None = None,
    states: bool | Callable[[Scenario, str], bool] = True,
):
    """Register ``f(batch: EstimatorBatch) -> per-run values`` as the record metric ``name``.

    ``per_tick``: the values are (B, T), one per tick, and the function gives the same value for a tick when
    the batch holds that tick alone: 'tick', or 'usable' (the whole run's value is NaN when its covariances
    were not finite and unflagged at every tick, or the value failed at a usable tick). ``states``: whether it
    reads ``batch.store['x']`` / ``['P']`` over the whole run (True for a metric that does not say)."""
    if per_tick not in (None, "tick", "usable"):
        raise ValueError(f"run metric '{name}': per_tick = {per_tick!r}; valid: None, 'tick', 'usable'")
    return _register(RUN_METRICS, name, doc, replace, per_tick=per_tick, states=states)


def summary_metric(name: str, doc: str = "", *, replace: bool = False):
    """Register ``f(runs: EstimatorRecords) -> value`` as the summary metric ``name``."""
    return _register(SUMMARY_METRICS, name, doc, replace)


def summary_fold(
    name: str, doc: str, add: Callable[[Any, Any], Any], finish: Callable[[Any], Any], *, replace: bool = False
) -> Metric:
    """Register the summary metric ``name`` by its one-pass form (``Fold(add, finish)``); its ``compute``
    is the fold over all runs at once, so both give the same value."""
    fold = Fold(add, finish)
    return SUMMARY_METRICS.add(name, Metric(name, doc, fold.compute, fold), replace=replace)


# ------------------------------------------------------------------------------------------------ per run
class BatchContext:
    """What every estimator of one batch shares: the scenario, the ``BatchResult`` and the quotient
    projector Π onto V^⊥ (identity without a declared invisible subspace) with an orthonormal basis U
    (n, m) of its range."""

    def __init__(
        self, scenario: Scenario, result, gramian_window: int | None = None, ticked: Mapping[str, Any] | None = None
    ):
        self.scenario = scenario
        self.result = result
        self.gramian_window = gramian_window
        self.ticked = dict(ticked or {})
        self.Pi = quotient.projector(scenario.metrics.invisible, n=scenario.n)
        w, vecs = np.linalg.eigh(self.Pi)
        self.U = vecs[:, w > 0.5]


class EstimatorBatch:
    """One estimator's results over the B runs of a batch, and the quantities several metrics share
    (computed once, on first use): ``err`` (B, T, L, n) quotient errors Π(x̂ - x), ``flagged`` (B,) a node
    reported a covariance failure, ``diverged`` (B,) error criterion or flagged, ``rmse`` (B, T),
    ``usable`` indices of the runs with finite P and no flag."""

    def __init__(self, ctx: BatchContext, name: str):
        self.ctx = ctx
        self.name = name
        self.store = ctx.result.estimates[name]
        self.nodes = ctx.result.nodes[name]
        self.scenario = ctx.scenario
        self.batch = len(ctx.result.runs)
        #: the per-tick metrics computed as the run went (``TickMetrics``), when the store has no x and P
        self.ticked = None if "x" in self.store else ctx.ticked[name]

    @cached_property
    def present(self) -> np.ndarray | None:
        """(T, L) bool membership of the nodes on a time-varying graph (None: every node at every tick)."""
        p = getattr(self.ctx.result, "present", {}).get(self.name)
        return None if p is None or p.all() else p

    @cached_property
    def err(self) -> np.ndarray:
        e = accuracy.project_errors(self.store["x"] - self.ctx.result.x_true[:, :, None, :], self.ctx.Pi)
        if self.present is not None:  # an absent node's error counts nowhere (zero, and left out of the RMSE)
            e = np.where(self.present[None, :, :, None], e, 0.0)
        return e

    @cached_property
    def flagged(self) -> np.ndarray:
        return self.store["diverged"].any(axis=(1, 2))

    @cached_property
    def diverged(self) -> np.ndarray:
        if self.ticked is not None:
            return self.ticked.diverged | self.flagged
        m = self.scenario.metrics
        return accuracy.divergence(self.err, after=m.steady_after, threshold=m.diverge_threshold) | self.flagged

    @cached_property
    def rmse(self) -> np.ndarray:
        if self.ticked is not None:
            return self.ticked.values["rmse"]
        if self.present is not None:
            return accuracy.member_rmse(self.err, self.present)
        return accuracy.network_rmse(self.err)

    @cached_property
    def usable(self) -> np.ndarray:
        finite = self.ticked.finite if self.ticked is not None else np.isfinite(self.store["P"]).all(axis=(1, 2, 3, 4))
        return np.flatnonzero(finite & ~self.flagged)


@run_metric("rmse", per_tick="tick", states=False)
def _rmse(b: EstimatorBatch) -> np.ndarray:
    """(T,) network-average RMSE per tick (on the quotient when metrics.invisible is declared)."""
    return b.rmse


@run_metric("diverged", states=False)
def _diverged(b: EstimatorBatch) -> np.ndarray:
    """bool: the error exceeded metrics.diverge_threshold after steady_after, or a node reported a failure."""
    return b.diverged


@run_metric("flagged", states=False)
def _flagged(b: EstimatorBatch) -> np.ndarray:
    """bool: a node reported a covariance failure (not positive definite) during the run."""
    return b.flagged


@run_metric("scalars", states=False)
def _scalars(b: EstimatorBatch) -> Sequence[np.ndarray]:
    """(T, L) scalars each node broadcast per tick (the same in every run)."""
    return [b.store["scalars"]] * b.batch


@run_metric("messages", states=False)
def _messages(b: EstimatorBatch) -> np.ndarray:
    """(T, 4) messages per tick summed over the directed links: delivered, lost, in flight, dropped."""
    return b.store["messages"]


@run_metric("message_age", states=False)
def _message_age(b: EstimatorBatch) -> np.ndarray:
    """(T,) mean age (ticks) of the messages delivered per tick over the directed links (NaN: none)."""
    return b.store["age"]


@run_metric("max_proj_eig", per_tick="usable", states=False)
def _max_proj_eig(b: EstimatorBatch) -> np.ndarray:
    """(T,) max over nodes of λmax(Π P Π) (NaN for a flagged run or non-finite P)."""
    lam = np.full(b.rmse.shape, np.nan)
    ok = b.usable
    if ok.size:
        lam[ok] = accuracy.max_projected_eigenvalue(b.store["P"][ok], b.ctx.Pi)
    return lam


@run_metric("nees", per_tick="usable", states=False)
def _nees(b: EstimatorBatch) -> np.ndarray:
    """(T,) network-average NEES on the quotient coordinates Uᵀx (NaN for a flagged run or non-finite P)."""
    nees = np.full(b.rmse.shape, np.nan)
    ok, U = b.usable, b.ctx.U
    if ok.size:
        # NEES on the quotient: coordinates U^T e with covariance U^T P U (U spans the range of Pi)
        eq, Pq = b.err[ok] @ U, np.swapaxes(U, 0, 1) @ b.store["P"][ok] @ U
        try:
            nees[ok] = consistency.nees(eq, Pq).mean(axis=-1)
        except ValueError:  # some run lost definiteness without a flag: go run by run
            for i, k in enumerate(ok):
                try:
                    nees[k] = consistency.nees(eq[i], Pq[i]).mean(axis=-1)
                except ValueError:
                    pass
    return nees


@run_metric("gramian_floor", states=False)
def _gramian_floor(b: EstimatorBatch) -> np.ndarray | None:
    """(L,) projected floor of the windowed collective-detectability Gramian per node (eq. gramian); only
    with a Gramian window, kept F and one block per graph node (not for a centralized estimator)."""
    N, st = b.ctx.gramian_window, b.store
    if not N or "F" not in st or b.nodes != list(b.scenario.network.graph.nodes):
        return None
    return gramian_floors(b.scenario, st, b.ctx.Pi, N)


def gramian_floors(scenario: Scenario, st: dict, Pi: np.ndarray, N: int) -> np.ndarray:
    """(B, L) projected floor of the windowed collective-detectability Gramian per run and node, from the
    realized F and J of the run (eq. gramian). J is NaN where a node made no update (no sample): zero
    information. NaN for a run with a reported filter failure or a non-finite F after tick 0 (its realized
    linearization does not exist)."""
    graph = scenario.network.graph
    nbr = [[graph.index(j) for j in graph.neighbours(v)] for v in graph.nodes]
    if "J" not in st:  # no node made any update in the batch
        st = dict(st, J=np.full(st["F"].shape, np.nan))
    F = np.array(st["F"])  # (B, T, L, n, n)
    F[:, 0] = np.eye(F.shape[-1])  # tick 0 has no prediction (never used)
    J = np.nan_to_num(st["J"], nan=0.0)
    ok = np.isfinite(F).all(axis=(1, 2, 3, 4)) & ~st["diverged"].any(axis=(1, 2))
    out = np.full((F.shape[0], F.shape[2]), np.nan)
    if ok.any():
        Jcol = np.moveaxis(observability.collective_information(J[ok], nbr), 2, 1)
        G = observability.windowed_gramian(np.moveaxis(F[ok], 2, 1), Jcol, N)
        out[ok] = observability.gramian_floor(G, Pi, N)
    return out


def reduce_batch(
    scenario: Scenario, result, gramian_window: int | None = None, ticked: Mapping[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """Every registered run metric of every estimator of a ``BatchResult``: {estimator: {metric: values}}
    with values indexable by the batch position of a run (metrics that do not apply are left out).
    ``ticked``: per estimator whose store kept no x and P, its ``TickMetrics`` entry (the per-tick metrics)."""
    ctx = BatchContext(scenario, result, gramian_window, ticked)
    out: dict[str, dict[str, Any]] = {}
    for name in result.estimates:
        b = EstimatorBatch(ctx, name)
        vals = {}
        for m in RUN_METRICS:
            v = b.ticked.finished(m.name, b.usable) if (b.ticked is not None and m.per_tick) else m.compute(b)
            if v is not None:
                if len(v) != b.batch:
                    raise ValueError(f"run metric '{m.name}' returned {len(v)} values for a batch of {b.batch} runs")
                vals[m.name] = v
        out[name] = vals
    return out


# ------------------------------------------------------------------------------------------------ summary
@dataclass
class EstimatorRecords:
    """One estimator's finished runs: ``records`` (the ``RunRecord`` of every run that has it), the
    ``scenario``; ``data(key)`` stacks a record metric over the runs, (R, ...)."""

    scenario: Scenario
    name: str
    records: list

    def data(self, key: str) -> np.ndarray:
        return np.stack([r.data[self.name][key] for r in self.records])


def _exact(x: float) -> Fraction | float:
    """``x`` as an exact fraction when finite (sums of them do not depend on order or grouping)."""
    return Fraction(x) if np.isfinite(x) else x


def _plus(a, b):
    """Sum of two values from ``_exact``: exact while both are finite, float (NaN or inf) after."""
    if isinstance(a, Fraction) and isinstance(b, Fraction):
        return a + b
    return float(a) + float(b)


def _add_steady(state, e: EstimatorRecords):
    """(sum of squared per-tick RMSE over the steady-state window of the converged runs, tick count)."""
    total, count = state or (Fraction(0), 0)
    after = e.scenario.metrics.steady_after
    for r in e.records:
        d = r.data[e.name]
        if bool(d["diverged"]):
            continue
        tail = np.asarray(d["rmse"], dtype=np.float64)[after + 1 :]
        total = _plus(total, _exact(float(np.dot(tail, tail))))
        count += tail.size
    return total, count


def _finish_steady(state) -> float:
    total, count = state or (Fraction(0), 0)
    return float(np.sqrt(float(total / count))) if count else float("nan")


summary_fold(
    "steady_state_rmse",
    "Steady-state network-average RMSE over the converged runs and ticks t > metrics.steady_after.",
    _add_steady,
    _finish_steady,
)


def _add_count(test: Callable[[Any, str], bool]):
    def add(state, e: EstimatorRecords) -> int:
        return (state or 0) + sum(1 for r in e.records if test(r, e.name))

    return add


summary_fold(
    "diverged",
    "Number of divergent runs.",
    _add_count(lambda r, name: bool(r.data[name]["diverged"])),
    lambda s: int(s or 0),
)
summary_fold("runs", "Number of finished runs.", _add_count(lambda r, name: True), lambda s: int(s or 0))


def _add_diverged_runs(state, e: EstimatorRecords) -> list[int]:
    return (state or []) + [int(r.run) for r in e.records if bool(r.data[e.name]["diverged"])]


summary_fold(
    "diverged_runs", "Indices of the divergent runs (ascending).", _add_diverged_runs, lambda s: sorted(s or [])
)


def _add_scalars(state, e: EstimatorRecords):
    """(sum of the scalars every node sent at every tick of every run, node-ticks)."""
    total, count = state or (Fraction(0), 0)
    for r in e.records:
        c = np.asarray(r.data[e.name]["scalars"], dtype=np.float64)
        if c.ndim != 2 or np.any(c < 0) or not np.all(np.isfinite(c)):
            raise ValueError(
                f"estimator '{e.name}', run {r.run}: scalar counts must be a finite (T, L) array "
                f">= 0, got shape {c.shape}"
            )
        total += Fraction(float(c.sum()))
        count += c.size
    return total, count


summary_fold(
    "scalars_per_node_per_tick",
    "Mean scalars broadcast per node per tick.",
    _add_scalars,
    lambda s: float(s[0] / s[1]) if s and s[1] else float("nan"),
)


def _add_wall(state, e: EstimatorRecords):
    total = state if state is not None else Fraction(0)
    for r in e.records:
        total = _plus(total, _exact(float(r.wall.get(e.name, 0.0))))
    return total


summary_fold(
    "wall_s",
    "Filter wall time [s] (its blocks and message exchange), summed over the runs.",
    _add_wall,
    lambda s: float(s) if s is not None else 0.0,
)


def summarize(scenario: Scenario, name: str, records: Sequence) -> dict[str, Any]:
    """Every registered summary metric of estimator ``name`` over ``records`` (in registration order)."""
    view = EstimatorRecords(scenario, name, list(records))
    return {m.name: m.compute(view) for m in SUMMARY_METRICS}


from dcukf.cosim.campaign import subspace_metrics as _subspace_metrics  # noqa: E402,F401  (registers the ob_* run metrics)
