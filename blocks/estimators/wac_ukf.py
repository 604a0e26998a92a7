"""``wac_ukf``: the weighted-average-consensus UKF baseline (Li, Wei, Han, Liu, IEEE T-Cyb 2016) as the paper
compares against it: local UKF, then L rounds (default 5) of covariance-averaging consensus on (x, P) with
the combination weights, x <- sum_j c_jl x_j, P <- sum_j c_jl P_j. Each round carries x and P:
L (n + n(n+1)/2) scalars per tick. The weights are those of the state fusion-weight rule (option
``fusion_weights``, :mod:`blocks.fusion`; 'fixed': the combination weights), recomputed every round; the
receivers compute tr P and P^{-1} from the P they receive (no extra scalars), the mean NIS of
'innovation' is added to every round's message (+1 scalar).
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.messages import Inbox, Outgoing, field_scalars
from dcukf.blocks.estimators.registry import register_estimator
from dcukf.declare import Param


class WACGroup(NodeGroup):
    """Local UKFs followed by ``rounds`` consensus rounds on (x, P)."""

    kind = "wac_ukf"
    fusion_type = "state"

    def __init__(self, *, rounds: int = 5, **kw):
        super().__init__(**kw)
        if not (isinstance(rounds, (int, np.integer)) and not isinstance(rounds, bool) and rounds >= 1):
            raise BlockError(f"option 'rounds' = {rounds!r} must be an integer >= 1 (consensus rounds L)")
        self.rounds = int(rounds)

    def outgoing(self, tick: int, round: int) -> Outgoing:
        fields, sym = self._with_fusion_fields({"x": self._x, "P": self.P}, frozenset({"P"}))
        k = field_scalars(fields, sym)
        return Outgoing(fields, np.ones(self.L, dtype=bool), np.full(self.L, k, dtype=np.int64), sym)

    def fuse(self, tick: int, round: int, inbox: Inbox) -> None:
        w = self.fusion_weights_of(inbox)
        x = inbox.wsum(w, "x")
        P = inbox.wsum(w, "P")
        self._commit(tick, x, P.reshape(-1, self.n, self.n), stage=f"consensus{round}")


#: most consensus rounds per tick (each is one exchange of (x, P) with every neighbour; the paper compares
#: L = 1..10, and beyond a few dozen the nodes agree to rounding)
MAX_ROUNDS = 1000


@register_estimator(
    "wac_ukf",
    params=(Param("rounds", "integer", 5, "consensus rounds L per tick, each carrying (x, P)", lo=1, hi=MAX_ROUNDS),),
)
class WACNode(FilterNode):
    """Local UKF followed by ``rounds`` consensus rounds on (x, P)."""

    group_class = WACGroup
