"""``centralized``: one UKF (node 0) that assimilates every sampled sensor sequentially, with fresh sigma
points from the current estimate before each sensor (the paper's centralized reference).

Diagnostics of a tick with several sensors stack the per-sensor quantities in assimilation order:
``H`` (B, p, n) and ``innovation`` (B, p) concatenated, ``S`` and ``Sigma`` block-diagonal (B, p, p),
``J`` the sum of the per-sensor increments, ``nis`` the sum of the per-sensor NIS.
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.signatures import SignatureGroup
from dcukf.blocks.estimators.registry import register_estimator


def _bdiag(mats: list[np.ndarray]) -> np.ndarray:
    lead = mats[0].shape[:-2]
    p = sum(m.shape[-1] for m in mats)
    out = np.zeros(lead + (p, p))
    i = 0
    for m in mats:
        k = m.shape[-1]
        out[..., i : i + k, i : i + k] = m
        i += k
    return out


class CentralizedGroup(NodeGroup):
    """Sequential per-sensor updates, sigma points regenerated per sensor (every node of the group: in
    practice the single centralized node)."""

    kind = "centralized"
    rounds = 0

    def update(self, tick: int, samples) -> None:
        self._check_tick(tick, "update")
        Y, sampled = self._frame(tick, samples)
        ext = np.append(sampled, False)
        smp = ext[self.slot]  # (L, S)
        parts: list[tuple[np.ndarray, dict]] = []
        for i in range(self.slot.shape[1]):
            idx = np.flatnonzero(smp[:, i])
            if len(idx) == 0:
                continue
            before = len(self._chunks)
            self._local_update(tick, Y, SignatureGroup(idx, self.slot[idx, i : i + 1]))
            parts.append(self._chunks.pop(before))
        if not parts:
            return
        if len(parts) == 1 or self.L != 1:
            self._chunks.extend(parts)
            return
        ds = [d for _, d in parts]
        d = dict(
            innovation=np.concatenate([c["innovation"] for c in ds], axis=-1),
            S=_bdiag([c["S"] for c in ds]),
            nis=sum(c["nis"] for c in ds),
        )
        if "H" in ds[0]:
            d.update(
                H=np.concatenate([c["H"] for c in ds], axis=-2),
                Sigma=_bdiag([c["Sigma"] for c in ds]),
                J=sum(c["J"] for c in ds),
            )
        self._diag(None, **d)


@register_estimator("centralized", centralized=True)
class CentralizedNode(FilterNode):
    """The centralized UKF: sequential per-sensor updates, sigma points regenerated per sensor."""

    group_class = CentralizedGroup
