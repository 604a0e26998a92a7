"""``inverse_trace``: information fusion with w_jl = (1 / tr P_j) / sum_{i in S_l} 1 / tr P_i over the
support S_l (the delivered neighbourhood): the better-known neighbours count more in
P_l^-1 <- sum_j w_jl P_j^-1 (a cheap stand-in for optimized CI; ``info_diffusion`` receivers compute tr P_j
from the P_j^-1 they receive anyway). The same weights as ``ci``, for the other fusion type."""

from __future__ import annotations

from dcukf.blocks.fusion.base import register_fusion_rule
from dcukf.blocks.fusion.ci import InverseTraceCI


@register_fusion_rule
class InverseTrace(InverseTraceCI):
    """Information fusion with w_jl proportional to 1 / tr P_j over the delivered neighbourhood (needs tr P_j)."""

    name = "inverse_trace"
    applies_to = frozenset({"information"})
    summary = ""  # from this docstring, not the inherited one of ``ci``
