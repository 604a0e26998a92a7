"""A continuous-time numpy vector field (a plant's twin) integrated with RK4, m sub-steps per base period."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import ProcessModel, check_Q, rk4
from dcukf.blocks.models.comminution import check_comminution


class TwinModel(ProcessModel):
    """dx/dt = f(x, u) integrated over each base period ``dt`` [s] by ``m`` RK4 sub-steps of dt/m.

    f: (x (..., n), u (..., n_u) or None) -> dx/dt (..., n), vectorized over leading axes.
    Q: (n, n) discrete process-noise covariance per base period; comminution: ``"per_substep"`` or
    ``"per_period"`` (:mod:`blocks.models.comminution`).
    """

    def __init__(
        self,
        f: Callable[[np.ndarray, np.ndarray | None], np.ndarray],
        n: int,
        dt: float,
        Q,
        m: int = 1,
        n_u: int = 0,
        state_names: tuple[str, ...] | None = None,
        name: str = "twin",
        comminution: str = "per_substep",
    ):
        if not (isinstance(m, (int, np.integer)) and m >= 1):
            raise BlockError(f"twin model '{name}': sub-steps m = {m!r} must be an integer >= 1")
        if not (dt > 0 and np.isfinite(dt)):
            raise BlockError(f"twin model '{name}': base period dt = {dt!r} must be a positive finite number [s]")
        self.f, self.n, self.dt, self.m, self.n_u = f, int(n), float(dt), int(m), int(n_u)
        self.Q = check_Q(Q, self.n, f"twin model '{name}'")
        self.comminution = check_comminution(comminution, f"twin model '{name}'")
        self.state_names = state_names
        self.name = name

    def _rk4(self, X: np.ndarray, u: np.ndarray | None, dt: float, m: int) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        u = self._check_u(u)
        Xf = X.reshape(-1, self.n)
        if u is not None:
            u = np.broadcast_to(u, X.shape[:-1] + (u.shape[-1],)).reshape(-1, u.shape[-1])
        return rk4(self.f, Xf, u, dt, m).reshape(X.shape)

    def propagate(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """RK4 over one base period; the points are flattened to (M, n) (u broadcast to (M, n_u)) so a
        vector field written as x @ A.T runs as one matrix product."""
        return self._rk4(X, u, self.dt, self.m)

    def step(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """One RK4 sub-step of dt/m (the same step ``propagate`` takes m times)."""
        return self._rk4(X, u, self.dt / self.m, 1)

    @classmethod
    def from_plant(
        cls, spec, dt: float, Q, m: int = 1, params: Mapping[str, float] | None = None, comminution: str = "per_substep"
    ) -> "TwinModel":
        """Wrap a ``plants.spec.PlantSpec``'s vector field f(x, u, w=None, params) (noise-free)."""
        p = spec.default_params() if params is None else {**spec.default_params(), **params}
        unknown = set(p) - set(spec.default_params())
        if unknown:
            raise BlockError(
                f"twin model '{spec.name}': unknown parameters {sorted(unknown)}; valid: "
                f"{sorted(spec.default_params())}"
            )
        f = spec.f
        return cls(
            lambda x, u: f(x, u, None, p),
            spec.n,
            dt,
            Q,
            m=m,
            n_u=len(spec.inputs),
            state_names=spec.state_names,
            name=spec.name,
            comminution=comminution,
        )
