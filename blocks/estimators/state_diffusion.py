"""``state_diffusion`` (Algorithm 1): exchange psi, fuse x <- sum_j c_jl psi_j (eq. diffusion).

Fixed weights: the message carries psi (n scalars). Any other state fusion-weight rule of
:mod:`blocks.fusion` (option ``fusion_weights``) adds what it needs, e.g. ``"ci"`` (c_jl proportional to
1 / tr P_j over the delivered neighbourhood) tr P: n + 1 scalars. Covariances are not fused: P stays the
node's own P_{n|n}.
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.messages import Inbox, Outgoing, field_scalars
from dcukf.blocks.estimators.registry import register_estimator


class StateDiffusionGroup(NodeGroup):
    """Local CUKFs, then one round exchanging psi (and what the fusion rule needs) and the convex state
    combination."""

    kind = "state_diffusion"
    rounds = 1
    fusion_type = "state"

    def outgoing(self, tick: int, round: int) -> Outgoing:
        fields, sym = self._with_fusion_fields({"psi": self._x})
        k = field_scalars(fields, sym)
        return Outgoing(fields, np.ones(self.L, dtype=bool), np.full(self.L, k, dtype=np.int64), sym)

    def fuse(self, tick: int, round: int, inbox: Inbox) -> None:
        self._commit(tick, inbox.wsum(self.fusion_weights_of(inbox), "psi"), stage="fused")


@register_estimator("state_diffusion")
class StateDiffusionNode(FilterNode):
    """Local CUKF, then one exchange round of the intermediate estimate psi and its convex combination."""

    group_class = StateDiffusionGroup
