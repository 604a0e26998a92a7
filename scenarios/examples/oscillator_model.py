"""The filters' own model of the damped oscillator in ``oscillator_slave.py``, for ``model.kind = "python"``.

dcukf imports these two functions from the scenario's folder (``model.f = "oscillator_model:f"``). Both are
vectorized over leading axes (the batch of runs and the sigma points), and ``params`` holds the FMU's parameter
values (its start values, then ``plant.parameters``, then ``model.parameters``).
"""

import numpy as np


def f(x, u, w, params):
    """dx/dt for x = [p, v] (..., 2); u = [force] broadcastable to (..., 1) or None; w: None (noise enters
    through Q) -> (..., 2)."""
    p, v = x[..., 0], x[..., 1]
    omega, zeta = params["omega"], params["zeta"]
    a = -(omega**2) * p - 2.0 * zeta * omega * v
    if u is not None:
        a = a + u[..., 0]
    if w is not None:
        a = a + w[..., 0]
    return np.stack([v, a], axis=-1)


def h(x, params):
    """The FMU's outputs as functions of x (..., 2): {name: (...,)}."""
    p, v = x[..., 0], x[..., 1]
    return {"p": p, "v": v, "dist": np.hypot(p, params["d"])}
