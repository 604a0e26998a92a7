"""``plot_run(path, out)``: estimation error and ±3σ band per node and state, and the NIS (``dcukf plot``).

One figure per estimator: a column per node, a row per state (error x̂ − x as a line, ±3σ from the
diagonal of P as a shaded band, the share of ticks inside the band written in the panel), and a last row with
the NIS at the update ticks and its two-sided 95% χ² band, for each update the band of its own innovation
dimension (a multi-rate node's dimension changes with the sensors that sampled). Error axes carry the state's
unit where the log records one (metadata ``units``). When the embedded scenario declares a collectively
invisible subspace V (``[metrics] invisible``), the errors are shown modulo V as the campaign's RMSE measures
them: Π(x̂ − x) with bands from Π P Π (``logs.quotient``). Every axis and panel is labelled directly, so no
legend is needed; the title is wrapped to the figure's width. The file format follows the suffix of the output
(``FORMATS``). Rendering uses matplotlib's Agg canvas (no display needed).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from scipy.stats import chi2

from .errors import LogError
from .outfiles import check_target, prepare_target, write_error
from .quotient import log_quotient
from .reader import LogData, read
from .schemas import ESTIMATE, TRUTH, topic_parts
from .units import log_units, with_unit

FORMATS = ("png", "svg", "pdf")  # figure formats, named by the suffix of the output file
_ERR = "#1f4e9a"
_BAND = "#9dbbe8"
_NIS = "#7a3b9c"
_BAD = "#c0392b"
_LABEL_BOX = {"facecolor": "white", "alpha": 0.75, "edgecolor": "none", "pad": 1.0}
_TITLE_SIZE = 10
_NBSP = "\u00a0"  # joins words the title wrapper must not split
_TITLE_WIDTH = 0.96  # share of the figure's width a title line may take


def estimators_in(data: LogData) -> list[str]:
    """Names of the estimators that have an estimate topic in ``data``."""
    return [topic_parts(t)["estimator"] for t in data.topics if data.kind(t) is ESTIMATE]


def figure_format(out: str | os.PathLike[str]) -> str:
    """The figure format named by the suffix of ``out`` (case-insensitive): one of ``FORMATS``; LogError
    naming the file and the valid suffixes otherwise."""
    suffix = Path(out).suffix
    valid = ", ".join("." + f for f in FORMATS)
    if not suffix:
        raise LogError(f"cannot write the plot {out}: no suffix to name the figure format; valid: {valid}")
    if suffix[1:].lower() not in FORMATS:
        raise LogError(f"cannot write the plot {out}: {suffix!r} is not a figure format; valid: {valid}")
    return suffix[1:].lower()


def plot_run(
    path: str | os.PathLike[str], out: str | os.PathLike[str], estimators: Sequence[str] | None = None
) -> list[Path]:
    """Plot the run log at ``path``. With one estimator (or one selected) the figure goes to ``out``;
    with several, one file per estimator named ``<stem>.<estimator><suffix>`` next to ``out``. The suffix of
    ``out`` sets the format (.png, .svg, .pdf); missing folders are created. Returns the files written. A
    damaged log is plotted as far as it could be read (noted in the title)."""
    out = check_target(out, "plot")
    fmt = figure_format(out)
    index = read(path, topics=(), recover=True)  # channels only, nothing decoded
    available = [topic_parts(t)["estimator"] for t, c in index.channels.items() if c.schema == ESTIMATE.name]
    if not available:
        raise LogError(f"{index.path}: no /estimators/<name>/estimate topic to plot")
    chosen = list(available if estimators is None else estimators)
    unknown = [e for e in chosen if e not in available]
    if unknown:
        raise LogError(
            f"{index.path}: no estimator {', '.join(map(repr, unknown))} in the log; estimators: {', '.join(available)}"
        )
    targets = {name: out if len(chosen) == 1 else out.with_name(f"{out.stem}.{name}{out.suffix}") for name in chosen}
    for target in targets.values():
        check_target(target, "plot")
    wanted = [TRUTH.example] + [f"/estimators/{e}/{leaf}" for e in chosen for leaf in ("estimate", "diagnostics")]
    data = read(path, topics=wanted, recover=True)
    if TRUTH.example not in data.topics:
        raise LogError(f"{data.path}: no /truth topic, cannot compute estimation errors")
    written = []
    for name, target in targets.items():
        figure = estimator_figure(data, name)
        target = prepare_target(target, "plot")
        try:
            figure.savefig(target, format=fmt)
        except OSError as exc:
            raise write_error(target, "plot", exc) from None
        written.append(target)
    return written


def estimator_figure(data: LogData, name: str) -> Figure:
    """The figure of one estimator (see module docstring)."""
    truth = data.topics[TRUTH.example]
    est = data.topics[f"/estimators/{name}/estimate"]
    diag = data.topics.get(f"/estimators/{name}/diagnostics", {})
    t_tick, x_true = truth["tick"], truth["x"]
    pos = np.searchsorted(t_tick, est["tick"])
    ok = (pos < len(t_tick)) & (t_tick[np.minimum(pos, len(t_tick) - 1)] == est["tick"])
    if not ok.any():
        raise LogError(f"{data.path}: estimator {name!r} shares no tick with /truth")
    t = est["t"][ok]
    xhat, P = est["x"][ok], est["P"][ok]
    err = xhat - x_true[pos[ok]][:, None, :]
    quotient, unusable = log_quotient(data, err.shape[-1])
    if quotient is not None:  # modulo the invisible subspace, as the campaign's RMSE: Π e and Π P Π
        Pi = quotient.projector
        err = err @ Pi.T
        P = Pi @ P @ Pi
    sigma = np.sqrt(np.where(np.diagonal(P, axis1=-2, axis2=-1) >= 0, np.diagonal(P, axis1=-2, axis2=-1), np.nan))
    diverged = est["diverged"][ok]
    nodes = [int(k) for k in est["nodes"][0]]
    n = err.shape[-1]
    states = _state_names(data, n)
    units = log_units(data.metadata)
    rows, cols = n + 1, len(nodes)
    fig = Figure(figsize=(3.0 * cols + 1.0, 1.45 * rows + 1.1), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)  # attaches itself: measures the title, renders PNG (savefig switches for SVG/PDF)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    meta = data.metadata
    pieces = [
        f"{meta.get('scenario', data.path.name)}, run {meta.get('run', '?')}, seed {meta.get('seed', '?')}: "
        f"estimator {name}."
    ]
    if quotient is not None:
        v = quotient.symbol
        pieces.append(
            f"Lines: error x̂ − x modulo the invisible {quotient.describe(_NBSP)} (projected onto "
            f"{v}⊥, as in the RMSE); bands: ±3σ from ΠPΠ."
        )
    else:
        pieces.append("Lines: error x̂ − x; bands: ±3σ from P." + (f" Not projected: {unusable}." if unusable else ""))
    if data.loss is not None:
        pieces.append("[damaged log, partial data]")
    fig.suptitle(_wrap(fig, pieces, _TITLE_SIZE), fontsize=_TITLE_SIZE)
    for k, node in enumerate(nodes):
        bad = np.flatnonzero(diverged[:, k])
        t_bad = t[bad[0]] if bad.size else None
        head = f"node {node}" + (f" (DIVERGED at t={t_bad:.4g} s)" if t_bad is not None else "")
        axes[0, k].set_title(head, fontsize=9, color=_BAD if t_bad is not None else "black")
        for i in range(n):
            ax = axes[i, k]
            e, s3 = err[:, k, i], 3.0 * sigma[:, k, i]
            ax.fill_between(t, -s3, s3, color=_BAND, alpha=0.6, linewidth=0)
            ax.plot(t, e, color=_ERR, linewidth=0.8)
            ax.axhline(0.0, color="0.5", linewidth=0.5)
            with np.errstate(invalid="ignore"):
                inside = np.abs(e) <= s3
            valid = np.isfinite(e) & np.isfinite(s3)
            share = 100.0 * inside[valid].mean() if valid.any() else float("nan")
            ax.text(
                0.01,
                0.97,
                f"{share:.0f}% inside ±3σ",
                transform=ax.transAxes,
                fontsize=7,
                va="top",
                ha="left",
                color="0.25",
                bbox=_LABEL_BOX,
            )
            _robust_ylim(ax, e, s3)
            if t_bad is not None:
                ax.axvline(t_bad, color=_BAD, linewidth=0.8)
            if k == 0:
                ax.set_ylabel(with_unit(f"{states[i]} error", units.get(states[i])), fontsize=8)
            ax.tick_params(labelsize=7)
        _nis_panel(axes[n, k], diag, k, node, t_bad)
        axes[n, k].set_xlabel("t [s]", fontsize=8)
    return fig


def _nis_panel(ax, diag: dict[str, np.ndarray], k: int, node: int, t_bad: float | None) -> None:
    ax.tick_params(labelsize=7)
    if k == 0:
        ax.set_ylabel("NIS", fontsize=8)
    if "nis" not in diag or diag["nis"].ndim != 2 or k >= diag["nis"].shape[1]:
        ax.text(0.5, 0.5, "no NIS logged", transform=ax.transAxes, ha="center", va="center", fontsize=8)
        return
    nis = diag["nis"][:, k]
    t = diag["t"]
    have = np.isfinite(nis)
    if not have.any():
        ax.text(0.5, 0.5, "no update at this node", transform=ax.transAxes, ha="center", va="center", fontsize=8)
        return
    dims = _innovation_dims(diag, k)
    judged = have & (dims > 0)
    ax.plot(t[have], nis[have], ".", color=_NIS, markersize=2.5)
    if judged.any():
        p = dims[judged]
        lo, hi = chi2.ppf(0.025, p), chi2.ppf(0.975, p)  # the band of each update's own dimension
        ps = np.unique(p)
        for level in (lo, hi):  # one p: dashed lines; p changing: a short bar at every update, none between
            if ps.size == 1:
                ax.axhline(level[0], color="0.3", linewidth=0.7, linestyle="--")
            else:
                ax.plot(t[judged], level, color="0.3", linestyle="none", marker="_", markersize=5, markeredgewidth=0.9)
        inside = (nis[judged] >= lo) & (nis[judged] <= hi)
        share = 100.0 * np.mean(inside)
        if ps.size == 1:
            what = f"mean {np.mean(nis[judged]):.3g} (E = {ps[0]}); {share:.0f}% in 95% χ²({ps[0]}) band"
        else:
            what = (
                f"mean {np.mean(nis[judged]):.3g} (E = {np.mean(p):.3g}); {share:.0f}% in 95% χ²(p) band,\n"
                f"p = the update's dimension ∈ {{{', '.join(map(str, ps))}}}"
            )
        ax.text(
            0.01, 0.97, what, transform=ax.transAxes, fontsize=7, va="top", ha="left", color="0.25", bbox=_LABEL_BOX
        )
        top = max(float(np.max(hi)) * 1.6, float(np.nanpercentile(nis[have], 99)) * 1.1)
        ax.set_ylim(0.0, top)
    if t_bad is not None:
        ax.axvline(t_bad, color=_BAD, linewidth=0.8)


def _innovation_dims(diag: dict[str, np.ndarray], k: int) -> np.ndarray:
    """Innovation dimension p of node k at every diagnostics tick: the finite components of its innovation
    (0 where none is logged). A multi-rate node's p changes with the sensors that sampled at the tick."""
    inn = diag.get("innovation")
    ticks = len(diag["nis"])
    if inn is None or inn.ndim != 3 or k >= inn.shape[1]:
        return np.zeros(ticks, dtype=int)
    return np.sum(np.isfinite(inn[:, k, :]), axis=-1).astype(int)


def _robust_ylim(ax, e: np.ndarray, s3: np.ndarray) -> None:
    """Limits that show the steady state: the 99th percentile of |error| and 3σ (an initial transient or a
    divergence would otherwise flatten everything)."""
    finite = np.concatenate([np.abs(e[np.isfinite(e)]), s3[np.isfinite(s3)]])
    if finite.size:
        top = float(np.percentile(finite, 99)) * 1.3
        if top > 0:
            ax.set_ylim(-top, top)


def _wrap(fig: Figure, pieces: Sequence[str], fontsize: float) -> str:
    """``pieces`` (each starting a new line) wrapped at plain spaces (not at no-break spaces) into lines that
    fit ``_TITLE_WIDTH`` of the
    figure's width, measured with the figure's renderer at ``fontsize`` points."""
    renderer = fig.canvas.get_renderer()
    font = FontProperties(size=fontsize)
    limit = _TITLE_WIDTH * fig.bbox.width

    def width(text: str) -> float:
        return renderer.get_text_width_height_descent(text, font, ismath=False)[0]

    lines = []
    for piece in pieces:
        line = ""
        for word in filter(None, piece.split(" ")):
            candidate = f"{line} {word}" if line else word
            if line and width(candidate) > limit:
                lines.append(line)
                line = word
            else:
                line = candidate
        lines.append(line)
    return "\n".join(lines)


def _state_names(data: LogData, n: int) -> list[str]:
    names = [s.strip() for s in data.metadata.get("states", "").split(",") if s.strip()]
    return names if len(names) == n else [f"x[{i}]" for i in range(n)]
