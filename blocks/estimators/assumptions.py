"""What an estimator kind's own theoretical assumptions are checked on (``FilterNode.assumption_report``):
the bounds of the paper's Assumption 1 on the nominal pair, and a way to run the estimator over a prefix.

``dcukf check`` (``dcukf.studies.detectability``) fills :class:`NominalBounds` from the scenario and asks
every estimator kind in turn; a kind without assumptions of its own answers None (the default), ``hinf``
checks Assumption 2 (its constants and the finite-prefix margin).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NominalBounds:
    """The bounds of Assumption 1 on the nominal pair (the model linearized at the default estimate).

    ``P0_inv_max``: max_l λmax(P_{l,0}^{-1}); ``q_low`` / ``q_high``: the extreme eigenvalues of Q;
    ``f_check``: ||F^{-1}||; ``h_bar``: max_l ||H_l||; ``r_low``: min λ(R) over the sensors; ``d_bar``: the
    largest neighbourhood; ``window`` N and ``beta``: the window and full-space floor of the collective
    detectability Gramian. ``prefix(key)``: the estimator run alone over the first N ticks of run 0, its
    diagnostics ``key`` per node, node -> (N, B, ...).
    """

    P0_inv_max: float
    q_low: float
    q_high: float
    f_check: float
    h_bar: float
    r_low: float
    d_bar: int
    window: int
    beta: float
    prefix: Callable[[str], Mapping[int, np.ndarray]]
