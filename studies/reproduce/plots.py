"""The PNG plots of the reproduction (matplotlib's object API, no global state): B1 RMSE over time, B2 quotient
RMSE and projected covariance over time, B2 Gramian floor per node."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dcukf.studies.reproduce.reduce import Reduction
from dcukf.studies.stats import EstimatorStats

__all__ = ["plot_b1", "plot_b2", "plot_gramian", "plot_b2_settings"]


def _colour(names: list[str]) -> dict[str, str]:
    """One colour per estimator name, the same in every panel."""
    cycle = [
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
    return {n: cycle[i % len(cycle)] for i, n in enumerate(names)}


def plot_b1(path: Path, b1: Mapping[str, Mapping[str, EstimatorStats]], rows: Sequence[tuple[str, str]]) -> None:
    """Figure B1, one column per regime ((a) single-rate, (b) 3:2), one line per row of Table 2: RMSE over
    converged runs per step (top) and the realized max_l λmax(P_l), median over the runs with a finite
    covariance (bottom; the consistency claims B1-8/9 read it with the NEES)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7.4), constrained_layout=True)
    axes = fig.subplots(2, 2, sharex=True)
    titles = {"single_rate": "(a) single-rate", "multirate": "(b) multi-rate 3:2"}
    col = _colour([n for n, _ in rows])
    for j, (regime, stats) in enumerate(b1.items()):
        ax, axl = axes[0, j], axes[1, j]
        for name, _ in rows:
            s = stats[name]
            y = s.rmse_over_time
            if np.isfinite(y).any():
                ax.semilogy(np.arange(y.size), y, color=col[name], label=f"{name} [{s.diverged}/{s.runs} div.]")
            else:
                ax.plot([], [], color=col[name], label=f"{name} [all {s.runs} diverged]")
            if np.isfinite(s.eig_median).any():
                axl.semilogy(np.arange(s.eig_median.size), s.eig_median, color=col[name], label=name)
        ax.set_title(f"{titles[regime]}: RMSE over converged runs")
        axl.set_title(f"{titles[regime]}: median max_l λmax(P_l)")
        axl.set_xlabel("step (tick, Δ = 0.1 s)")
        for a in (ax, axl):
            a.grid(True, which="both", alpha=0.3)
            a.legend(fontsize=7)
    axes[0, 0].set_ylabel("network-average RMSE")
    axes[1, 0].set_ylabel("largest covariance eigenvalue")
    fig.suptitle("B1 WAC-style benchmark (reconstructed plant)")
    fig.savefig(path, dpi=110)


def plot_b2(path: Path, b2: Mapping[str, EstimatorStats], delta: float, prior: float) -> None:
    """B2: (a) quotient RMSE over converged runs, (b) median max_l λmax(Π P_l Π) over time (delta: s per tick)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2)
    col = _colour(list(b2))
    for name, s in b2.items():
        t = np.arange(s.rmse_over_time.size) * delta
        lab = f"{name} [{s.diverged}/{s.runs} div.]"
        if np.isfinite(s.rmse_over_time).any():
            ax1.semilogy(t, s.rmse_over_time, color=col[name], label=lab)
        else:
            ax1.plot([], [], color=col[name], label=f"{name} [all {s.runs} diverged]")
        if np.isfinite(s.eig_median).any():
            ax2.semilogy(t, s.eig_median, color=col[name], label=name)
    ax2.axhline(prior, color="k", ls=":", lw=1, label="prior max_l λmax(Π P0 Π)")
    ax1.set_title("(a) quotient network-average RMSE (converged runs)")
    ax2.set_title("(b) median over converged runs of max_l λmax(Π P_l Π)")
    for ax in (ax1, ax2):
        ax.set_xlabel("t [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("B2 three-inertia network, multi-rate 3:2 (reconstructed plant)")
    fig.savefig(path, dpi=110)


def plot_gramian(path: Path, b2: Mapping[str, EstimatorStats], window: int) -> bool:
    """B2 Gramian floor per node and estimator (window N); False (no file) when no estimator has a finite one."""
    from matplotlib.figure import Figure

    have = [(n, s) for n, s in b2.items() if s.gramian_floor is not None and np.isfinite(s.gramian_floor).any()]
    if not have:
        return False
    fig = Figure(figsize=(8, 4), constrained_layout=True)
    ax = fig.subplots()
    nodes = have[0][1].nodes
    width = 0.8 / len(have)
    col = _colour(list(b2))
    for i, (name, s) in enumerate(have):
        ax.bar(np.arange(len(nodes)) + i * width, s.gramian_floor, width, color=col[name], label=name)
    ax.set_xticks(np.arange(len(nodes)) + 0.4 - width / 2, [f"node {v}" for v in nodes])
    ax.set_ylabel(f"min over n, runs of λmin(Uᵀ G_n U), N = {window}")
    ax.set_title("B2 projected floor of the windowed collective-detectability Gramian")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    return True


def plot_b2_settings(path: Path, red: Reduction, delta: float) -> bool:
    """B2's supplementary campaigns: quotient RMSE over converged runs per tick, (a) P0 = 0.01 I, (b) the long
    horizon with its steady-state window shaded; False (no file) when neither campaign ran."""
    from matplotlib.figure import Figure

    keys = [k for k in ("b2.p0_small", "b2.long") if k in red.campaigns]
    if not keys:
        return False
    fig = Figure(figsize=(11, 4.2), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(1, len(keys)))
    col = _colour(list(red.b2))
    titles = {"b2.p0_small": "(a) P0 = 0.01 I", "b2.long": "(b) P0 = I, long horizon (window shaded)"}
    for ax, key in zip(axes, keys):
        camp = red.campaigns[key]
        for name, s in camp.stats.items():
            t = np.arange(s.rmse_over_time.size) * delta
            lab = f"{name} [{s.diverged}/{s.runs} div.]"
            if np.isfinite(s.rmse_over_time).any():
                ax.semilogy(t, s.rmse_over_time, color=col.get(name, "k"), label=lab)
            else:
                ax.plot([], [], color=col.get(name, "k"), label=f"{name} [all {s.runs} diverged]")
        if key == "b2.long" and camp.window is not None:
            ax.axvspan(camp.window.first * delta, camp.window.last * delta, color="0.9", zorder=0)
        ax.set_title(titles[key])
        ax.set_xlabel("t [s]")
        ax.set_ylabel("quotient RMSE (converged runs)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("B2 three-inertia network, supplementary settings (reconstructed plant)")
    fig.savefig(path, dpi=110)
    return True
