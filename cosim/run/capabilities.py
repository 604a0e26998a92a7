"""What an estimator's node group can do beyond the base protocol, asked in this one place.

``weights``: recompute its combination weights per tick (``set_current_weights``; a time-varying graph);
``restart``: restart joining nodes from their prior (``restart``; network membership); ``history``: bound the
past messages it keeps to a delayed link model's largest delay (``limit_history``). Today the group's methods
are probed; capability flags on the estimator's registry entry replace the probe here alone.
"""

from __future__ import annotations

_METHODS = {"weights": "set_current_weights", "restart": "restart", "history": "limit_history"}


def supports(group: object, capability: str) -> bool:
    """Whether ``group`` has ``capability`` (one of 'weights', 'restart', 'history')."""
    return hasattr(group, _METHODS[capability])
