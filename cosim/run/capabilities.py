"""What an estimator kind's node group can do beyond the base protocol, asked in this one place: the
capability flags on the kind's registry entry (``blocks.estimators.registry``, no probing of the group).

``weights``: recompute its combination weights per tick (``supports_weights``; a time-varying graph);
``restart``: restart joining nodes from their prior (``supports_restart``; network membership); ``delays``:
keep late messages and fuse them by its stale policy, its history bounded to a delayed link model's largest
delay (``supports_delays``).
"""

from __future__ import annotations

from dcukf.blocks.estimators import estimator_kind

_FLAGS = {"weights": "supports_weights", "restart": "supports_restart", "delays": "supports_delays"}


def supports(kind: str, capability: str) -> bool:
    """Whether estimator ``kind`` has ``capability`` (one of 'weights', 'restart', 'delays')."""
    return bool(getattr(estimator_kind(kind), _FLAGS[capability]))
