"""The criterion kinds ``claims.toml`` may use: pure functions from measured numbers to a verdict.

A verdict is one of ``HOLDS`` ("holds"), ``FAILS`` ("does not hold"), ``TIE`` ("tie": the 95 % interval of the
compared quantity contains the claim's boundary, 1 for a comparison or the claim's threshold) and
``UNDECIDABLE`` ("not decidable": a number the criterion needs does not exist, e.g. no converged run).

Every function reads ``Operand`` records (one estimator's quantity, divergent runs, runs and nodes, and for a
quantity that varies from run to run its bootstrap statistic and the campaign's resamples), the kind's numbers
and the campaign's prior max_l λmax(Π P0_l Π), and returns an ``Outcome``: the verdict and the numbers it
computed on the way (a ratio with its interval, a factor, orders of magnitude, the smallest estimator or
node), which the "ours" text prints. A comparison of two estimators that both have a value is decided on the
paired bootstrap interval of the ratio of their quantities (the same resampled runs for both: the same truth
and noise); an estimator whose every run diverged has no value (NaN) and counts as +inf (``reduce.order_key``),
which decides a comparison without an interval.

``KINDS`` is the registry (``dcukf.declare.Registry``): kind -> ``Criterion`` (estimator fields, declared
numbers, the quantities it accepts, the function).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dcukf.cosim.campaign import uncertainty
from dcukf.declare import Param, Registry
from dcukf.studies.reproduce.reduce import order_key
from dcukf.studies.stats import NEES_MAJORITY, finite

__all__ = [
    "Operand",
    "Outcome",
    "Criterion",
    "KINDS",
    "SCALAR_QUANTITIES",
    "NODE_QUANTITIES",
    "orders_below",
    "ratio_interval",
    "HOLDS",
    "FAILS",
    "TIE",
    "UNDECIDABLE",
    "TOO_FEW",
    "VERDICTS",
    "MIN_RUNS",
    "RUN_FREE_QUANTITIES",
]

HOLDS, FAILS, TIE, UNDECIDABLE = "holds", "does not hold", "tie", "not decidable"
#: the verdict of a claim on Monte Carlo numbers from fewer than ``MIN_RUNS`` runs (its numbers are printed)
TOO_FEW = "too few runs to decide"
VERDICTS = (HOLDS, FAILS, TIE, UNDECIDABLE, TOO_FEW)
#: fewest runs a verdict on Monte Carlo numbers is given from: R runs have at most C(2R-1, R) distinct bootstrap
#: resamples (R = 3: 10; R = 10: 92378), so below ~10 the BCa endpoints sit on the sample's extremes (a
#: 3-run interval such as "0.0941 [0.0698, 0.0941]") and a verdict on them means nothing
MIN_RUNS = 10
#: quantities that do not vary from run to run here (communication, covariance-only and noise-free figures):
#: decided whatever the number of runs
RUN_FREE_QUANTITIES = (
    "scalars_per_node_per_tick",
    "final_projected_eigenvalue",
    "gramian_floor",
    "gramian_floor_median",
    "error_map_radius",
)

#: per-estimator numbers a scalar criterion may compare (attributes of ``studies.stats.EstimatorStats``)
SCALAR_QUANTITIES = ("steady_state_rmse", "median_run_rmse", "scalars_per_node_per_tick", "final_projected_eigenvalue")
#: per-node numbers (L,) of an estimator
NODE_QUANTITIES = ("gramian_floor", "gramian_floor_median")
#: the consistency quantity: mean NEES against its chi-square band
NEES_QUANTITIES = ("mean_nees",)
#: the per-tick spectral radius of a linear estimator's error map on the quotient (``dcukf check``)
RADIUS_QUANTITIES = ("error_map_radius",)
#: radii closer than this to a bound count as equal to it (a neutral mode's radius is 1 up to rounding)
RADIUS_TOL = 1e-6


@dataclass(frozen=True)
class Operand:
    """One estimator's numbers in one campaign: ``value`` the claim's quantity (float, or (L,) per node; NaN
    when it does not exist), ``diverged`` of ``runs`` runs, the graph ``nodes``; for a quantity that varies
    from run to run ``stat`` (bootstrap statistic idx (K, R) -> (K,)) and ``boot`` (B, R) the campaign's
    resamples; for ``mean_nees`` ``interval`` (its bootstrap interval), ``band`` (the chi-square band of the grand mean) and
    ``share`` (the shares of window ticks below / in / above the per-tick band)."""

    name: str
    value: Any
    diverged: int
    runs: int
    nodes: tuple[int, ...] = ()
    stat: Callable[[np.ndarray], np.ndarray] | None = None
    boot: np.ndarray | None = None
    interval: uncertainty.Interval | None = None
    band: tuple[float, float] | None = None
    share: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Outcome:
    """A verdict (one of ``VERDICTS``) and the numbers computed for it."""

    verdict: str
    derived: dict[str, Any] = field(default_factory=dict)


def _v(ok: bool | None) -> str:
    return UNDECIDABLE if ok is None else (HOLDS if ok else FAILS)


def ratio_interval(a: Operand, b: Operand) -> uncertainty.Interval | None:
    """The paired 95 % BCa interval of x(a) / x(b) over the runs (the campaign's resamples applied to both),
    or None when either has no run-to-run statistic or they do not share the campaign's resamples."""
    if a.stat is None or b.stat is None or a.boot is None or b.boot is not a.boot:
        return None
    sa, sb = a.stat, b.stat

    def stat(idx: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return sa(idx) / sb(idx)

    return uncertainty.bootstrap_interval(stat, a.boot.shape[1], a.boot)


def _against(iv: uncertainty.Interval | None, point: float, bound: float, below: bool) -> str:
    """Verdict of "ratio <= bound" (below) or ">= bound": on the interval when there is one (TIE when it
    contains the bound), else on the point value."""
    if iv is not None and finite(iv.lower) and finite(iv.upper):
        if iv.contains(bound):
            return TIE
        return HOLDS if ((iv.upper < bound) if below else (iv.lower > bound)) else FAILS
    if not math.isfinite(point):
        return UNDECIDABLE
    return HOLDS if ((point <= bound) if below else (point >= bound)) else FAILS


def _combine(verdicts: list[str]) -> str:
    """All must hold: FAILS if one fails, else UNDECIDABLE if one is, else TIE if one ties, else HOLDS."""
    for v in (FAILS, UNDECIDABLE, TIE):
        if v in verdicts:
            return v
    return HOLDS


def _pair(a: Operand, b: Operand, bound: float = 1.0) -> tuple[str, dict[str, Any]]:
    """ "x(a) / x(b) <= bound": an all-divergent side decides at once (+inf); otherwise the ratio's paired
    interval (TIE when it contains ``bound``). Returns the verdict and {ratio, lower, upper}."""
    xa, xb = order_key(a.value), order_key(b.value)
    if math.isinf(xa) and math.isinf(xb):
        return UNDECIDABLE, {"ratio": NAN_, "lower": NAN_, "upper": NAN_}
    if math.isinf(xa) or math.isinf(xb):
        ok = math.isinf(xb)
        return (HOLDS if ok else FAILS), {"ratio": 0.0 if ok else math.inf, "lower": NAN_, "upper": NAN_}
    ratio = xa / xb if xb > 0 else NAN_
    iv = ratio_interval(a, b)
    d = {"ratio": ratio, "lower": iv.lower if iv else NAN_, "upper": iv.upper if iv else NAN_}
    return _against(iv, ratio, bound, below=True), d


NAN_ = float("nan")
Ops = Mapping[str, Any]  # field -> Operand, or tuple of Operand for a list field
Check = Callable[[Ops, Mapping[str, Any], float], Outcome]


@dataclass(frozen=True)
class Criterion:
    """One kind: ``operands`` (field, True when it is a list of estimators), declared numbers ``params``, the
    quantities it accepts (empty: it reads divergent runs only) and the pure ``check``."""

    kind: str
    doc: str
    operands: tuple[tuple[str, bool], ...]
    params: tuple[Param, ...]
    quantities: tuple[str, ...]
    check: Check


KINDS: Registry[Criterion] = Registry("claim criterion kind")


def _register(
    kind: str, doc: str, operands: tuple[tuple[str, bool], ...], params: tuple[Param, ...], quantities: tuple[str, ...]
) -> Callable[[Check], Check]:
    def deco(fn: Check) -> Check:
        KINDS.add(kind, Criterion(kind, doc, operands, params, quantities, fn))
        return fn

    return deco


def orders_below(prior: float, value: float) -> float:
    """log10(prior / value): orders of magnitude ``value`` lies below ``prior``; NaN unless both are > 0."""
    return math.log10(prior / value) if (finite(value) and value > 0 and prior > 0) else float("nan")


# ------------------------------------------------------------------------------------------ comparisons
@_register(
    "smallest",
    "x(a) <= x(e) for every e of among (paired ratio intervals)",
    (("a", False), ("among", True)),
    (),
    SCALAR_QUANTITIES,
)
def smallest(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    a, among = ops["a"], ops["among"]
    best = min(among, key=lambda o: order_key(o.value)).name
    if not finite(a.value):
        return Outcome(UNDECIDABLE, {"best": best, "pairs": {}})
    pairs = {o.name: _pair(a, o) for o in among if o.name != a.name}
    return Outcome(_combine([v for v, _ in pairs.values()]), {"best": best, "pairs": pairs})


@_register(
    "ratio_within",
    "lo <= x(a) / x(b) <= hi (quantities without run-to-run variation)",
    (("a", False), ("b", False)),
    (Param("lo", "number", doc="lower end of the band"), Param("hi", "number", doc="upper end of the band")),
    SCALAR_QUANTITIES,
)
def ratio_within(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    a, b = ops["a"].value, ops["b"].value
    ratio = a / b if b > 0 else float("nan")
    return Outcome(_v(None if not math.isfinite(ratio) else params["lo"] <= ratio <= params["hi"]), {"ratio": ratio})


@_register(
    "less_than",
    "x(a) < x(b): the paired interval of x(a)/x(b) lies below 1",
    (("a", False), ("b", False)),
    (),
    SCALAR_QUANTITIES,
)
def less_than(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    v, d = _pair(ops["a"], ops["b"])
    return Outcome(v, d)


@_register(
    "at_most",
    "x(a) <= x(b): the paired interval of x(a)/x(b) lies below 1",
    (("a", False), ("b", False)),
    (),
    SCALAR_QUANTITIES,
)
def at_most(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    v, d = _pair(ops["a"], ops["b"])
    return Outcome(v, d)


@_register(
    "ratio_at_most",
    "x(a) / x(b) <= threshold, both finite (paired interval)",
    (("a", False), ("b", False)),
    (Param("threshold", "number", doc="largest ratio that holds"),),
    SCALAR_QUANTITIES,
)
def ratio_at_most(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    a, b = ops["a"], ops["b"]
    if not (finite(a.value) and finite(b.value) and b.value > 0):
        return Outcome(UNDECIDABLE, {"factor": NAN_, "lower": NAN_, "upper": NAN_})
    fac = a.value / b.value
    iv = ratio_interval(a, b)
    return Outcome(
        _against(iv, fac, params["threshold"], below=True),
        {"factor": fac, "lower": iv.lower if iv else NAN_, "upper": iv.upper if iv else NAN_},
    )


@_register(
    "factor_below",
    "factor x x(b) <= x(w) for every b of better, w of worse (paired intervals)",
    (("better", True), ("worse", True)),
    (Param("factor", "number", lo=0.0, doc="how many times more accurate"),),
    SCALAR_QUANTITIES,
)
def factor_below(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    worst_better = max(order_key(o.value) for o in ops["better"])
    best_worse = min(order_key(o.value) for o in ops["worse"])
    if not math.isfinite(worst_better):
        return Outcome(UNDECIDABLE, {"worst_better": worst_better, "best_worse": best_worse, "pairs": {}})
    f = params["factor"]
    pairs = {(b.name, w.name): _pair(b, w, 1.0 / f if f > 0 else math.inf) for b in ops["better"] for w in ops["worse"]}
    return Outcome(
        _combine([v for v, _ in pairs.values()]),
        {"worst_better": worst_better, "best_worse": best_worse, "pairs": pairs},
    )


# ---------------------------------------------------------------------------------------- divergence
@_register("none_diverged", "no run of any estimator diverged", (("estimators", True),), (), ())
def none_diverged(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    return Outcome(_v(all(o.diverged == 0 for o in ops["estimators"])))


@_register("all_diverged", "every run of each estimator diverged", (("estimators", True),), (), ())
def all_diverged(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    return Outcome(_v(all(o.diverged == o.runs for o in ops["estimators"])))


# ------------------------------------------------------------------------------ projected covariance
_EIG = ("final_projected_eigenvalue",)


@_register(
    "retains_fraction",
    "x(a) >= fraction x prior",
    (("a", False),),
    (Param("fraction", "number", lo=0.0, doc="fraction of the prior value still held"),),
    _EIG,
)
def retains_fraction(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    k = ops["a"].value
    return Outcome(_v(None if not finite(k) else k >= params["fraction"] * prior))


@_register(
    "contracts_orders",
    "log10(prior / x(e)) >= orders for each estimator",
    (("estimators", True),),
    (Param("orders", "number", doc="orders of magnitude of contraction"),),
    _EIG,
)
def contracts_orders(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    ords = [orders_below(prior, o.value) for o in ops["estimators"]]
    ok = None if not all(math.isfinite(o) for o in ords) else all(o >= params["orders"] for o in ords)
    return Outcome(_v(ok), {"orders": ords})


@_register(
    "misses_contraction",
    "every run of a diverged, or log10(prior / x(a)) < orders",
    (("a", False),),
    (Param("orders", "number", doc="orders of magnitude of the contraction it must miss"),),
    _EIG,
)
def misses_contraction(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    a = ops["a"]
    o = orders_below(prior, a.value)
    if a.diverged == a.runs:
        return Outcome(HOLDS, {"orders": o})
    return Outcome(_v(None if not math.isfinite(o) else o < params["orders"]), {"orders": o})


# ------------------------------------------------------------------------------------------ per node
@_register(
    "floor_above",
    "every node's value > floor, for each estimator",
    (("estimators", True),),
    (Param("floor", "number", doc="the value a node's floor must exceed"),),
    NODE_QUANTITIES,
)
def floor_above(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    vals = [np.asarray(o.value, dtype=np.float64) for o in ops["estimators"]]
    ok = None if not all(np.isfinite(v).all() for v in vals) else all(bool((v > params["floor"]).all()) for v in vals)
    return Outcome(_v(ok))


@_register(
    "argmin_node",
    "the node with the smallest value of a is `node`",
    (("a", False),),
    (Param("node", "integer", doc="the node expected to hold the smallest value"),),
    NODE_QUANTITIES,
)
def argmin_node(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    a = ops["a"]
    v = np.asarray(a.value, dtype=np.float64)
    if not np.isfinite(v).any():
        return Outcome(UNDECIDABLE, {"node": None, "min": float("nan")})
    node = a.nodes[int(np.nanargmin(v))]
    return Outcome(_v(node == params["node"]), {"node": node, "min": float(np.nanmin(v))})


# ----------------------------------------------------------------------------------------------- consistency
SIDES = ("above", "below", "not_above", "not_below", "within")


@_register(
    "nees_side",
    "the mean NEES of a (95 % interval) lies on `side` of the chi-square band of the mean, "
    "or most window ticks lie on that side of the per-tick band",
    (("a", False),),
    (
        Param(
            "side",
            "string",
            doc="above (overconfident), below (conservative), not_above, not_below or within the band",
            choices=SIDES,
        ),
    ),
    NEES_QUANTITIES,
)
def nees_side(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    a = ops["a"]
    iv, band = a.interval, a.band
    if iv is None or band is None or not (finite(iv.lower) and finite(iv.upper) and finite(band[0])):
        return Outcome(UNDECIDABLE, {"place": None})
    lo, hi = band
    place = (
        "above"
        if iv.lower > hi
        else "below"
        if iv.upper < lo
        else "within"
        if (iv.lower >= lo and iv.upper <= hi)
        else "straddles"
    )
    share = a.share
    if share is not None and all(finite(x) for x in share):
        # most ticks on one side of the per-tick band decide, whatever a heavy tail does to the interval
        if share[2] > NEES_MAJORITY:
            place = "above (most ticks)"
        elif share[0] > NEES_MAJORITY:
            place = "below (most ticks)"
    place_side = place.split(" ")[0]
    side = params["side"]
    if side in ("above", "below", "within"):
        verdict = HOLDS if place_side == side else (TIE if place == "straddles" else FAILS)
    else:
        bad = "above" if side == "not_above" else "below"
        straddle_bad = (iv.upper > hi) if bad == "above" else (iv.lower < lo)
        verdict = FAILS if place_side == bad else (TIE if (place == "straddles" and straddle_bad) else HOLDS)
    return Outcome(verdict, {"place": place})


# -------------------------------------------------------------------------------------------- error map
@_register(
    "radius_not_below",
    "the error-map radius on the quotient of each estimator is >= bound",
    (("estimators", True),),
    (Param("bound", "number", doc="the radius bound (1: not asymptotically stable)"),),
    RADIUS_QUANTITIES,
)
def radius_not_below(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    vals = [o.value for o in ops["estimators"]]
    if not all(finite(v) for v in vals):
        return Outcome(UNDECIDABLE)
    return Outcome(_v(all(v >= params["bound"] - RADIUS_TOL for v in vals)))


# ------------------------------------------------------------------ S14: the 14-bus check of Algorithm 2
#: per-cell numbers of the S14 modes (``subspace14.ModeStats``): (C, 3) rows (estimate, lower, upper) of the
#: 95 % interval of each (placement, rank) cell
S14_QUANTITIES = ("ob_rmse", "ob_lam")


def _cell_verdict(lo_iv: float, hi_iv: float, lo: float, hi: float) -> str:
    """An interval [lo_iv, hi_iv] against the band [lo, hi]: inside -> HOLDS, disjoint -> FAILS, else TIE;
    no interval -> UNDECIDABLE."""
    if not (finite(lo_iv) and finite(hi_iv)):
        return UNDECIDABLE
    if lo <= lo_iv and hi_iv <= hi:
        return HOLDS
    if hi_iv < lo or lo_iv > hi:
        return FAILS
    return TIE


def _per_cell(ops: Ops, width: int, decide) -> tuple[list[str], list[tuple]]:
    """(verdicts, cells) over every estimator's (C, width) cell rows: ``decide(row)`` per row, UNDECIDABLE for
    an estimator without a cell; cells (name, *row)."""
    verdicts, cells = [], []
    for o in ops["estimators"]:
        v = np.asarray(o.value, dtype=np.float64).reshape(-1, width)
        if not len(v):
            verdicts.append(UNDECIDABLE)
        for row in v:
            verdicts.append(decide(row))
            cells.append((o.name, *row))
    return verdicts, cells


@_register(
    "band_within",
    "every cell's 95 % interval lies inside [lo, hi] (S14 cells of each estimator)",
    (("estimators", True),),
    (Param("lo", "number", doc="lower edge of the band"), Param("hi", "number", doc="upper edge of the band")),
    S14_QUANTITIES,
)
def band_within(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    lo, hi = float(params["lo"]), float(params["hi"])
    verdicts, cells = _per_cell(ops, 3, lambda row: _cell_verdict(row[1], row[2], lo, hi))
    return Outcome(_combine(verdicts), {"cells": cells, "verdicts": verdicts})


#: per-run numbers of the S14 modes: (C, 2) rows (min over runs, max over runs) of each cell
S14_RUN_QUANTITIES = ("ob_lam_runs",)


@_register(
    "runs_within",
    "every run of every cell lies inside [lo, hi] (S14 cells of each estimator; the paper speaks per run)",
    (("estimators", True),),
    (Param("lo", "number", doc="lower edge of the band"), Param("hi", "number", doc="upper edge of the band")),
    S14_RUN_QUANTITIES,
)
def runs_within(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    lo, hi = float(params["lo"]), float(params["hi"])
    verdicts, cells = _per_cell(
        ops,
        2,
        lambda row: UNDECIDABLE if not (finite(row[0]) and finite(row[1])) else _v(lo <= row[0] and row[1] <= hi),
    )
    if FAILS in verdicts:
        verdict = FAILS
    elif UNDECIDABLE in verdicts:
        verdict = UNDECIDABLE
    else:
        verdict = HOLDS
    return Outcome(verdict, {"cells": cells})


@_register("none_injected", "no run of any estimator is an injection run (S14)", (("estimators", True),), (), ())
def none_injected(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    return Outcome(_v(all(o.diverged == 0 for o in ops["estimators"])))


@_register(
    "injected_at_least",
    "each estimator has at least `count` injection runs (S14)",
    (("estimators", True),),
    (Param("count", "integer", lo=1, doc="injection runs at least"),),
    (),
)
def injected_at_least(ops: Ops, params: Mapping[str, Any], prior: float) -> Outcome:
    return Outcome(_v(all(o.diverged >= int(params["count"]) for o in ops["estimators"])))
