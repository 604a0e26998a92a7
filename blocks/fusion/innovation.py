"""``innovation``: weights that adapt to each neighbour's recent normalized innovations.

Each node keeps its normalized innovation squared nu = e^T S^-1 e / p of its last ``window`` local updates
(p: the innovation dimension; a consistent filter has E[nu] = 1) and broadcasts their mean m_j (1 scalar;
m_j = 1 before its first update, and m_j = inf when it is not finite, e.g. in a diverged run). Receiver l
weighs slot j by

    w_jl = c'_jl g_j / sum_{i in S_l} c'_il g_i,   g_j = max(floor, exp(-gain * max(0, m_j - 1)))

with c'_jl the baseline weights (the combination weights renormalized over the delivered messages) and S_l
their support: a neighbour whose innovations are larger than its own covariance explains loses weight, but
never below ``floor`` times its baseline share, so no delivered neighbour is cut off.
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.fusion.base import FUSION_TYPES, FusionRule, normalize, register_fusion_rule
from dcukf.declare import Param


class NisWindow:
    """The last ``window`` normalized NIS values of every node and run: values (B, L, window), per node the
    number of updates seen (L,) (every run of a node updates at the same ticks)."""

    def __init__(self, window: int, batch: int, L: int):
        self.window = int(window)
        self.values = np.zeros((batch, L, self.window))
        self.count = np.zeros(L, dtype=np.int64)

    def observe(self, idx: np.ndarray | None, nis: np.ndarray) -> None:
        """Record nis (B, Lg) (normalized) of the nodes ``idx`` (all when None) at this update."""
        idx = np.arange(self.values.shape[1]) if idx is None else np.asarray(idx)
        slot = self.count[idx] % self.window
        V = self.values.copy()
        V[:, idx, slot] = nis
        self.values = V
        self.count[idx] += 1

    def mean(self) -> np.ndarray:
        """(B, L) mean over the recorded values (1 before the first update; inf where not finite)."""
        m = np.minimum(self.count, self.window)
        tot = self.values[..., 0].copy()
        for i in range(1, self.window):
            tot += np.where(i < m[None, :], self.values[..., i], 0.0)
        tot = np.where(m[None, :] > 0, tot, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(m[None, :] > 0, tot / np.maximum(m, 1)[None, :], 1.0)
        return np.where(np.isfinite(out), out, np.inf)


@register_fusion_rule
class Innovation(FusionRule):
    """Baseline weights scaled by max(floor, exp(-gain * excess)) of each neighbour's mean NIS (+1 scalar)."""

    name = "innovation"
    applies_to = frozenset(FUSION_TYPES)
    needs = ("nis",)
    params = (
        Param(
            "window", "integer", 10, "local updates over which each node averages its normalized NIS", lo=1, hi=10000
        ),
        Param("gain", "number", 1.0, "decay of the weight factor per unit of excess mean NIS", lo=0, lo_open=True),
        Param(
            "floor",
            "number",
            0.1,
            "smallest weight factor (share of the baseline weight kept)",
            lo=0,
            hi=1,
            lo_open=True,
        ),
    )

    def tracker(self, batch: int, L: int) -> NisWindow:
        return NisWindow(self.window, batch, L)

    def factor(self, m: np.ndarray) -> np.ndarray:
        """g(m) = max(floor, exp(-gain * max(0, m - 1))) of mean normalized NIS m (inf -> floor)."""
        with np.errstate(over="ignore", invalid="ignore"):
            g = np.exp(-self.gain * np.maximum(0.0, m - 1.0))
        return np.maximum(self.floor, np.where(np.isfinite(m), g, 0.0))

    def weights(self, inbox) -> np.ndarray:
        base = inbox.weights()
        g = np.stack([self.factor(inbox.field("nis", k)) for k in range(inbox.K)])
        return normalize(base * g)
