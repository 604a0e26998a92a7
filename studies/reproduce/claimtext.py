"""The "ours" text of a checked claim: the measured numbers a criterion kind compared, and what it computed
from them, in one line (one function per kind of ``criteria.KINDS``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from dcukf.studies.reproduce.criteria import Operand, Outcome
from dcukf.studies.stats import finite

__all__ = ["DESCRIBE", "describe"]

Describe = Callable[[Mapping[str, Any], Mapping[str, Any], float, Outcome, Callable[[str], str]], str]
DESCRIBE: dict[str, Describe] = {}


def _g(x: float | None, digits: int = 3) -> str:
    """A measured number to 3 significant digits, or what its absence means."""
    return f"{x:.{digits}g}" if finite(x) else "none (all runs diverged)"


def _div(o: Operand) -> str:
    return f"[{o.diverged}/{o.runs}]"


def _iv(lo: float, hi: float) -> str:
    """ " [lo, hi]" of a 95 % interval, or nothing when it does not exist."""
    return f" [{lo:.3g}, {hi:.3g}]" if finite(lo) and finite(hi) else ""


def _ratio(d: Mapping[str, Any]) -> str:
    """ "ratio r [lo, hi]" of a paired comparison (an all-divergent side: "+inf side")."""
    r = d.get("ratio", float("nan"))
    if r == 0.0 or (isinstance(r, float) and math.isinf(r)):
        return "ratio decided by an all-divergent side"
    return f"ratio {_g(r)}{_iv(d.get('lower', float('nan')), d.get('upper', float('nan')))}"


def _value(o: Operand) -> str:
    """The operand's value with its own 95 % interval when it varies from run to run."""
    text = _g(o.value)
    if o.stat is not None and o.boot is not None and finite(o.value):
        from dcukf.cosim.campaign import uncertainty

        iv = uncertainty.bootstrap_interval(o.stat, o.boot.shape[1], o.boot)
        text += _iv(iv.lower, iv.upper)
    return text


def _kind(name: str) -> Callable[[Describe], Describe]:
    def deco(fn: Describe) -> Describe:
        DESCRIBE[name] = fn
        return fn

    return deco


@_kind("smallest")
def _smallest(ops, params, prior, out, label):
    values = ", ".join(f"{label(o.name)} {_value(o)}" for o in ops["among"])
    pairs = "; ".join(f"{label(ops['a'].name)}/{label(n)} {_ratio(d)}" for n, (_, d) in out.derived["pairs"].items())
    return f"{values}; smallest: {label(out.derived['best'])}" + (f"; {pairs}" if pairs else "")


@_kind("ratio_within")
def _ratio_within(ops, params, prior, out, label):
    return f"{ops['a'].value:.3g} vs {ops['b'].value:.3g} (ratio {out.derived['ratio']:.3g})"


@_kind("less_than")
@_kind("at_most")
def _versus(ops, params, prior, out, label):
    return f"{_value(ops['a'])} vs {_value(ops['b'])}; {_ratio(out.derived)}"


@_kind("ratio_at_most")
def _ratio_at_most(ops, params, prior, out, label):
    d = out.derived
    return (
        f"{_value(ops['a'])} vs {_value(ops['b'])} (factor {_g(d['factor'])}"
        f"{_iv(d.get('lower', float('nan')), d.get('upper', float('nan')))})"
    )


@_kind("factor_below")
def _factor_below(ops, params, prior, out, label):
    worse, better = ops["worse"], ops["better"]
    text = ", ".join(f"{label(o.name)} {_value(o)}" for o in (*worse, *better))
    wb, bw = out.derived["worst_better"], out.derived["best_worse"]
    if math.isfinite(wb) and wb > 0:
        text += f"; factor {bw / wb:.3g}"
    pairs = out.derived.get("pairs", {})
    if pairs:
        text += "; " + ", ".join(f"{label(b)}/{label(w)} {_ratio(d)}" for (b, w), (_, d) in pairs.items())
    if not all(finite(o.value) for o in worse):
        text += " (an all-divergent estimator counts as +inf)"
    return text


def _div_ci(o: Operand) -> str:
    from dcukf.cosim.campaign import uncertainty

    lo, hi = uncertainty.binomial_interval(o.diverged, o.runs)
    return f"{_div(o)} (divergent share 95 % interval [{lo:.2g}, {hi:.2g}])"


@_kind("none_diverged")
@_kind("all_diverged")
def _divergent(ops, params, prior, out, label):
    est = ops["estimators"]
    if len(est) == 1:  # the claim names it
        return _div_ci(est[0])
    return ", ".join(f"{label(o.name)} {_div_ci(o)}" for o in est)


@_kind("retains_fraction")
def _retains_fraction(ops, params, prior, out, label):
    a = ops["a"]
    return f"{label(a.name)}: prior {prior:.3g}, final median {_g(a.value)} [{a.diverged}/{a.runs} divergent]"


@_kind("contracts_orders")
def _contracts_orders(ops, params, prior, out, label):
    parts = [
        f"{_g(o.value)} ({label(o.name)}, {_g(k)} orders)" for o, k in zip(ops["estimators"], out.derived["orders"])
    ]
    return f"from {prior:.3g} to " + " and ".join(parts)


@_kind("misses_contraction")
def _misses_contraction(ops, params, prior, out, label):
    a, o = ops["a"], out.derived["orders"]
    return f"{label(a.name)}: {a.diverged}/{a.runs} divergent" + (
        f", final median projected eigenvalue {a.value:.3g} ({o:.3g} orders below the prior)"
        if math.isfinite(o)
        else ", no converged run"
    )


@_kind("floor_above")
def _floor_above(ops, params, prior, out, label):
    return "; ".join(
        f"{label(o.name)}: " + ", ".join(f"node {v} {x:.3g}" for v, x in zip(o.nodes, o.value))
        for o in ops["estimators"]
    )


@_kind("argmin_node")
def _argmin_node(ops, params, prior, out, label):
    node = out.derived["node"]
    return f"node {node} ({out.derived['min']:.3g})" if node is not None else "no finite floor"


def describe(
    kind: str, ops: Mapping[str, Any], params: Mapping[str, Any], prior: float, out: Outcome, labels: Mapping[str, str]
) -> str:
    """The "ours" text of a claim of ``kind`` (``labels``: estimator -> the name to print)."""
    return DESCRIBE[kind](ops, params, prior, out, lambda n: labels.get(n, n))


@_kind("nees_side")
def _nees_side(ops, params, prior, out, label):
    a = ops["a"]
    iv, band = a.interval, a.band
    if iv is None or not finite(iv.estimate):
        return f"{label(a.name)}: no mean NEES (no converged run) [{a.diverged}/{a.runs} divergent]"
    ticks = "" if a.share is None else f", {a.share[2]:.0%} of the ticks above the per-tick band"
    return (
        f"{label(a.name)}: mean NEES {iv.estimate:.3g}{_iv(iv.lower, iv.upper)}, chi-square 95 % band of the "
        f"mean [{band[0]:.4g}, {band[1]:.4g}]{ticks} ({out.derived['place'] or 'no band'})"
    )


@_kind("radius_not_below")
def _radius(ops, params, prior, out, label):
    return (
        ", ".join(
            f"{label(o.name)} {o.value:.6f}" if finite(o.value) else f"{label(o.name)} none" for o in ops["estimators"]
        )
        + " per tick"
    )


@_kind("band_within")
def _band_within(ops, params, prior, out, label):
    cells = out.derived.get("cells", [])
    if not cells:
        return "no cell"
    return "per cell, in the order of the S14 table: " + "; ".join(
        f"{label(name)} {_g(e)}{_iv(lo, hi)}" for name, e, lo, hi in cells
    )


@_kind("runs_within")
def _runs_within(ops, params, prior, out, label):
    cells = out.derived.get("cells", [])
    if not cells:
        return "no cell"
    return "per cell, in the order of the S14 table, min-max over its runs: " + "; ".join(
        f"{label(name)} {_g(mn)}-{_g(mx)}" for name, mn, mx in cells
    )


def _injections(ops, params, prior, out, label):
    from dcukf.cosim.campaign import uncertainty

    parts = []
    for o in ops["estimators"]:
        lo, hi = uncertainty.binomial_interval(o.diverged, o.runs)
        parts.append(f"{label(o.name)} {o.diverged}/{o.runs} injection runs [{lo:.2g}, {hi:.2g}]")
    return ", ".join(parts)


DESCRIBE["none_injected"] = _injections
DESCRIBE["injected_at_least"] = _injections
