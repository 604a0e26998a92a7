"""The filter's process-noise covariance Q per base period, derived from the scenario's noise inputs (or
taken as given), and the built-in twins' optional linear functions."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dcukf.blocks.models.registry import ModelContext, plant_functions, process_model_kind
from dcukf.cosim.config.schema import ModelSpec, Plant
from dcukf.cosim.core.grid import Grid
from dcukf.cosim.errors import ScenarioError
from dcukf.declare import ParamError


def twin_functions(name: str) -> dict[str, Callable]:
    """The optional linear functions of a built-in twin (``matrices``, ``discretize``)."""
    from dcukf.plants.registry import get_plant

    return plant_functions(get_plant(name))


def process_noise(model: ModelSpec, plant: Plant, grid: Grid, ctx: ModelContext) -> tuple[np.ndarray, str]:
    """Q (n, n) per base period and how it was obtained: given; zero without noise; the kind's own rule (a
    continuous linear model: Γ G diag(σ²) Gᵀ Γᵀ); the built-in linear plant's exact ZOH Γ diag(σ²) Γᵀ; else
    Δ² diag(σ²) with noise input i on the derivative of state i. ``model``: resolved (its values checked)."""
    n = plant.n
    if model.Q is not None:
        return model.Q, model.Q_source
    if not plant.noise:
        return np.zeros((n, n)), "derived: zero (no process-noise inputs)"
    dt = float(grid.delta)
    spec = plant.spec
    sigma = plant.noise_std
    if spec is not None:  # built-ins: noise input w_i enters the derivative of state i
        G_default: np.ndarray | None = np.eye(n)[:, [spec.noise_names.index(nm) for nm in plant.noise]]
    else:
        G_default = np.eye(n) if len(sigma) == n else None
    try:
        own = process_model_kind(model.kind).noise(model.values, ctx, dt, sigma, G_default)
    except ParamError as exc:
        raise ScenarioError(exc.detail, key=f"model.{exc.key}" if exc.key else "model") from None
    if own is not None:
        return own
    if spec is not None and "discretize" in twin_functions(spec.name):
        full = np.zeros(n)
        full[[spec.noise_names.index(nm) for nm in plant.noise]] = sigma
        Q = twin_functions(spec.name)["discretize"](dt, full, model.parameters)[2]
        return Q, "derived: Gamma diag(sigma_w^2) Gamma^T (exact ZOH of the built-in linear plant)"
    if G_default is None:
        raise ScenarioError(
            f"cannot derive Q for this model ({len(sigma)} noise inputs, {n} states); give model.Q", key="model"
        )
    Q = dt**2 * (G_default * sigma**2) @ G_default.T
    return Q, "derived: Delta^2 diag(sigma_w^2), noise input i entering the derivative of state i"
