"""The study's PNG plot per scenario (matplotlib's object API, Agg, no global state): quotient RMSE, divergent
runs and mean NEES against the swept value, each estimator with its 95 % intervals as error bars (the NEES
panel also draws each point's chi-square band of a run-averaged NEES as a grey bar and the dof as a line)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dcukf.studies.sweep.runner import PointResult

__all__ = ["plot_scenario"]

_CYCLE = [
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
]


def _errbar(ax, x: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray, **kw) -> None:
    """Error bars from interval ends (NaN ends: the point without a bar; NaN point: nothing)."""
    ok = np.isfinite(y)
    if not ok.any():
        return
    below = np.where(np.isfinite(lo), np.maximum(y - lo, 0.0), 0.0)
    above = np.where(np.isfinite(hi), np.maximum(hi - y, 0.0), 0.0)
    ax.errorbar(x[ok], y[ok], yerr=np.vstack([below[ok], above[ok]]), capsize=3, marker="o", ms=4, **kw)


def _only(ax, prefixes: tuple[str, ...]) -> tuple[list, list]:
    """The legend entries of ``ax`` whose label starts with one of ``prefixes``."""
    hs, ls = ax.get_legend_handles_labels()
    keep = [(h, lab) for h, lab in zip(hs, ls) if lab.startswith(prefixes)]
    return [h for h, _ in keep], [lab for _, lab in keep]


def plot_scenario(
    path: Path,
    scenario: str,
    label: str,
    values: Sequence[object],
    numeric: bool,
    points: Sequence[PointResult],
    names: Sequence[str],
) -> None:
    """Write ``path`` (PNG): three panels (RMSE, divergent runs, NEES) against the swept value ``label``; a
    sweep of names puts the values at equal spacing. Estimators are offset slightly along x so their bars
    do not hide each other."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 10), layout="constrained")
    ax_r, ax_d, ax_n = fig.subplots(3, 1, sharex=True)
    base = np.array([float(v) for v in values]) if numeric else np.arange(len(values), dtype=float)
    span = (base.max() - base.min()) if len(base) > 1 else 1.0
    step = 0.012 * (span or 1.0)
    col = {n: _CYCLE[i % len(_CYCLE)] for i, n in enumerate(names)}
    nan = math.nan
    for j, n in enumerate(names):
        x = base + (j - (len(names) - 1) / 2) * step
        f = [p.figures[n] for p in points]
        g = lambda attr: np.array([getattr(q, attr) if q.na is None else nan for q in f], dtype=float)  # noqa: E731
        _errbar(ax_r, x, g("rmse"), g("rmse_lo"), g("rmse_hi"), color=col[n], label=n)
        _errbar(
            ax_d,
            x,
            np.array([q.diverged if q.na is None else nan for q in f], dtype=float),
            g("div_lo"),
            g("div_hi"),
            color=col[n],
            label=n,
        )
        _errbar(ax_n, x, g("nees"), g("nees_lo"), g("nees_hi"), color=col[n], label=n)
    # the chi-square band of each point (the widest over estimators: fewest converged runs) and the dof
    dofs = {p.figures[n].nees_dof for p in points for n in names if p.figures[n].na is None and p.figures[n].nees_dof}
    for k, p in enumerate(points):
        los = [q.band_lo for q in p.figures.values() if q.na is None and math.isfinite(q.band_lo)]
        his = [q.band_hi for q in p.figures.values() if q.na is None and math.isfinite(q.band_hi)]
        if los and his:
            ax_n.bar(
                base[k],
                max(his) - min(los),
                bottom=min(los),
                width=max(step * (len(names) + 2), 1e-9),
                color="0.85",
                zorder=0,
                label="95 % χ² band" if k == 0 else None,
            )
    for d in sorted(dofs):
        ax_n.axhline(d, color="0.4", ls="--", lw=1, label=f"dof = {d}")
    ax_r.set_ylabel("steady-state quotient RMSE")
    if np.isfinite([p.figures[n].rmse for p in points for n in names if p.figures[n].na is None]).any():
        ax_r.set_yscale("log")
    ax_d.set_ylabel(f"divergent runs (of {max((p.figures[n].runs for p in points for n in names), default=0)})")
    ax_n.set_ylabel("mean NEES")
    if any(np.isfinite(p.figures[n].nees) for p in points for n in names if p.figures[n].na is None):
        ax_n.set_yscale("log")
    ax_n.set_xlabel(label)
    if not numeric:
        ax_n.set_xticks(base, [str(v) for v in values])
    for ax in (ax_r, ax_d, ax_n):
        ax.grid(True, alpha=0.3)
    handles, labels = ax_d.get_legend_handles_labels()  # every estimator that ran somewhere has a count
    fig.legend(handles, labels, loc="outside right upper", fontsize=8, title="estimator")
    ax_n.legend(*_only(ax_n, ("95 % χ² band", "dof")), fontsize=7, loc="best")
    ax_r.set_title(f"{scenario}: 95 % intervals (BCa bootstrap over runs; exact binomial for divergences)")
    fig.savefig(path, dpi=110)
