"""The filters' model of the Van der Pol oscillator in ``vanderpol_slave.py`` (``model.kind = "python"``),
vectorized over leading axes; ``params`` holds the FMU's parameter values."""

import numpy as np


def f(x, u, w, params):
    """dx/dt for x = [x0, x1] (..., 2); u unused; w: None (noise enters through Q) -> (..., 2)."""
    a, b = x[..., 0], x[..., 1]
    db = params["mu"] * ((1.0 - a * a) * b) - a
    if w is not None:
        db = db + w[..., 0]
    return np.stack([b, db], axis=-1)


def h(x, params):
    """The FMU's outputs as functions of x (..., 2): {name: (...,)}."""
    return {"x0": x[..., 0], "x1": x[..., 1]}
