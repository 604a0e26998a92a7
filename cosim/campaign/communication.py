"""Communication cost: scalars broadcast per node per tick."""

from __future__ import annotations

import numpy as np

from dcukf.cosim.campaign.arrays import as_array


# ---------------------------------------------------------------------------------------- communication
def scalars_per_node_per_tick(counts: np.ndarray) -> float:
    """Mean scalars broadcast per node per tick, counts (T, L) (scalars node l sent at tick t, summed over its
    exchange rounds) -> float. Leading run axes (..., T, L) are averaged too."""
    c = as_array("counts", counts, 2)
    if np.any(c < 0) or not np.all(np.isfinite(c)):
        raise ValueError("counts: scalar counts must be finite and >= 0")
    return float(np.mean(c))
