"""Fusion-weight rules (the estimator option ``fusion_weights``): base class, registry, one module per rule.

Registered in this order: ``fixed`` (state, information), ``ci`` (state), ``inverse_trace`` (information),
``ci_trace`` and ``ci_det`` (state, information), ``innovation`` (state, information). See
:mod:`blocks.fusion.base` for the contract and :mod:`blocks.fusion.simplex` for the optimized CI.
"""

from __future__ import annotations

from dcukf.blocks.fusion.base import (
    FUSION_RULES,
    FUSION_TYPES,
    QUANTITIES,
    FusionRule,
    check_rule,
    fusion_rule,
    fusion_rule_names,
    make_rule,
    register_fusion_rule,
    rules_for,
    support,
)

# registration order is the listing order
from dcukf.blocks.fusion import fixed, ci, inverse_trace, ci_trace, ci_det, innovation  # noqa: F401,E402
from dcukf.blocks.fusion.innovation import NisWindow
from dcukf.blocks.fusion.simplex import ci_objective, optimize_ci

__all__ = [
    "FUSION_RULES",
    "FUSION_TYPES",
    "QUANTITIES",
    "FusionRule",
    "check_rule",
    "fusion_rule",
    "fusion_rule_names",
    "make_rule",
    "register_fusion_rule",
    "rules_for",
    "support",
    "NisWindow",
    "ci_objective",
    "optimize_ci",
]
