"""The automatic verdict per estimator and scenario: does it degrade gracefully over the sweep?

Rule (printed in the report): the nominal point is the first swept value, the harshest the last one for a
numeric sweep (study files list the values from nominal to harshest), and for a sweep of names (e.g. fusion
rules) the value with the largest RMSE. An estimator *degrades gracefully* when its steady-state quotient
RMSE at the harshest point is at most ``factor`` times its nominal RMSE and no run diverged at any point it
took part in. It is *not judged* when it is n/a at the nominal or harshest point, when runs already diverge
at the nominal point (the sweep cannot show a degradation it starts from; the tables still show what the
perturbation does), when it does not work at the nominal point, or when it has no nominal or harshest RMSE.

Working at the nominal point means converged and not overconfident: its steady-state RMSE is at most
``CONVERGED_FRACTION`` of its RMSE at tick 0 (the prior's error: a filter that never learns the state, e.g.
isolated nodes that each see too little, keeps an RMSE near it), and its mean NEES is not above the 95 %
chi-square band of a consistent filter (the lower end of its 95 % interval at most the band's upper edge: an
overconfident covariance, e.g. a mean NEES of hundreds, makes the RMSE ratio meaningless as a sign of health).
A conservative filter (NEES below the band) is judged; the NEES table shows it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from dcukf.studies.sweep.runner import PointResult

__all__ = [
    "Verdict",
    "verdict",
    "nominal_problem",
    "rule_text",
    "GRACEFUL",
    "NOT_GRACEFUL",
    "NOT_JUDGED",
    "CONVERGED_FRACTION",
]

GRACEFUL, NOT_GRACEFUL, NOT_JUDGED = "degrades gracefully", "does not degrade gracefully", "not judged"
#: converged at the nominal point: steady-state RMSE at most this share of the RMSE at tick 0
CONVERGED_FRACTION = 0.5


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
    harsh = "the last swept value (the harshest)" if numeric else "the swept value with the largest RMSE"
    return (
        f"nominal = the first swept value; harshest = {harsh}. An estimator **degrades gracefully** when its "
        f"steady-state quotient RMSE at the harshest value is at most {factor:g} x its nominal RMSE and none "
        f"of its runs diverged at any swept value it took part in; otherwise it **does not degrade "
        f"gracefully**. It is **not judged** when it is n/a at the nominal or harshest value, when some of "
        f"its runs already diverge at the nominal value (there is no nominal to degrade from), when it does not "
        f"work at the nominal value (not converged: steady-state RMSE above {CONVERGED_FRACTION:g} x its RMSE at "
        f"tick 0; or overconfident: mean NEES above the 95 % chi-square band, its interval's lower end above "
        f"the band's upper edge), or when it has no nominal or harshest RMSE."
    )


def nominal_problem(f) -> str | None:
    """Why the estimator with figures ``f`` does not work at the nominal point (module docstring), or None."""
    if math.isfinite(f.rmse) and math.isfinite(f.rmse_start) and f.rmse > CONVERGED_FRACTION * f.rmse_start:
        return (
            f"not converged (steady-state RMSE {f.rmse:.3g} against {f.rmse_start:.3g} at tick 0, above "
            f"{CONVERGED_FRACTION:g} x)"
        )
    low = f.nees_lo if math.isfinite(f.nees_lo) else f.nees
    if math.isfinite(low) and math.isfinite(f.band_hi) and low > f.band_hi:
        return (
            f"overconfident (mean NEES {f.nees:.3g} above the 95 % band [{f.band_lo:.3g}, {f.band_hi:.3g}] of "
            f"{f.nees_dof} degrees of freedom)"
        )
    return None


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
        return Verdict(
            NOT_JUDGED,
            ratio,
            value,
            diverged,
            f"{nominal.diverged} of {nominal.runs} runs diverge already at the nominal value {points[0].value!r}",
        )
    unfit = nominal_problem(nominal)
    if unfit is not None:
        return Verdict(NOT_JUDGED, ratio, value, diverged, f"{unfit} at the nominal value {points[0].value!r}")
    if diverged:
        where = [repr(p.value) for p, f in zip(points, figs) if f.na is None and f.diverged]
        runs = "run" if diverged == 1 else "runs"
        return Verdict(NOT_GRACEFUL, ratio, value, diverged, f"{diverged} divergent {runs} (at {', '.join(where)})")
    if not math.isfinite(ratio):
        return Verdict(NOT_JUDGED, ratio, value, diverged, "no nominal or harshest RMSE")
    if ratio <= factor:
        return Verdict(GRACEFUL, ratio, value, 0, f"RMSE x {ratio:.3g} at {value!r}, no divergence")
    return Verdict(NOT_GRACEFUL, ratio, value, 0, f"RMSE x {ratio:.3g} at {value!r} (> {factor:g})")
