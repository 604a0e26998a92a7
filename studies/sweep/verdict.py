"""The automatic verdict per estimator and scenario: does it degrade gracefully over the sweep?

Rule (printed in the report): the nominal point is the first swept value, the harshest the last one for a
numeric sweep (study files list the values from nominal to harshest), and for a sweep of names (e.g. fusion
rules) the value with the largest RMSE. An estimator *degrades gracefully* when its steady-state quotient
RMSE at the harshest point is at most ``factor`` times its nominal RMSE and no run diverged at any point it
took part in. It is *not judged* when it is n/a at the nominal or harshest point, when runs already diverge
at the nominal point (the sweep cannot show a degradation it starts from; the tables still show what the
perturbation does), or when it has no nominal or harshest RMSE.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from dcukf.studies.sweep.runner import PointResult

__all__ = ["Verdict", "verdict", "rule_text", "GRACEFUL", "NOT_GRACEFUL", "NOT_JUDGED"]

GRACEFUL, NOT_GRACEFUL, NOT_JUDGED = "degrades gracefully", "does not degrade gracefully", "not judged"


@dataclass(frozen=True)
class Verdict:
    """``label`` (one of GRACEFUL, NOT_GRACEFUL, NOT_JUDGED), the RMSE ``ratio`` harshest / nominal (NaN when
    undefined), the ``harshest`` value compared, the total ``diverged`` runs over the points the estimator took
    part in, and a one-line ``why``."""

    label: str
    ratio: float
    harshest: object
    diverged: int
    why: str


def rule_text(factor: float, numeric: bool) -> str:
    """The rule as the report prints it."""
    harsh = ("the last swept value (the harshest)" if numeric else
             "the swept value with the largest RMSE")
    return (f"nominal = the first swept value; harshest = {harsh}. An estimator **degrades gracefully** when its "
            f"steady-state quotient RMSE at the harshest value is at most {factor:g} x its nominal RMSE and none "
            f"of its runs diverged at any swept value it took part in; otherwise it **does not degrade "
            f"gracefully**. It is **not judged** when it is n/a at the nominal or harshest value, when some of "
            f"its runs already diverge at the nominal value (there is no nominal to degrade from), or when it has "
            f"no nominal or harshest RMSE.")


def verdict(points: Sequence[PointResult], name: str, factor: float, numeric: bool) -> Verdict:
    """The verdict of estimator ``name`` over ``points`` (value order; ``numeric``: a numeric sweep)."""
    figs = [p.figures[name] for p in points]
    took = [f for f in figs if f.na is None]
    diverged = sum(f.diverged for f in took)
    nominal = figs[0]
    if nominal.na is not None:
        return Verdict(NOT_JUDGED, math.nan, None, diverged, f"n/a at the nominal value {points[0].value!r}")
    if numeric:
        hi = len(points) - 1
    else:
        cand = [(f.rmse, i) for i, f in enumerate(figs) if f.na is None and math.isfinite(f.rmse)]
        hi = max(cand)[1] if cand else len(points) - 1
    harsh = figs[hi]
    value = points[hi].value
    if harsh.na is not None:
        return Verdict(NOT_JUDGED, math.nan, value, diverged, f"n/a at the harshest value {value!r}")
    ratio = harsh.rmse / nominal.rmse if nominal.rmse > 0 else math.nan
    if nominal.diverged:
        return Verdict(NOT_JUDGED, ratio, value, diverged,
                       f"{nominal.diverged} of {nominal.runs} runs diverge already at the nominal value "
                       f"{points[0].value!r}")
    if diverged:
        where = [repr(p.value) for p, f in zip(points, figs) if f.na is None and f.diverged]
        runs = "run" if diverged == 1 else "runs"
        return Verdict(NOT_GRACEFUL, ratio, value, diverged, f"{diverged} divergent {runs} (at {', '.join(where)})")
    if not math.isfinite(ratio):
        return Verdict(NOT_JUDGED, ratio, value, diverged, "no nominal or harshest RMSE")
    if ratio <= factor:
        return Verdict(GRACEFUL, ratio, value, 0, f"RMSE x {ratio:.3g} at {value!r}, no divergence")
    return Verdict(NOT_GRACEFUL, ratio, value, 0, f"RMSE x {ratio:.3g} at {value!r} (> {factor:g})")
