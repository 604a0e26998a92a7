"""The process-model interface of the filters and the fixed-step RK4 integrator they share."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from dcukf.blocks.errors import BlockError

VectorField = Callable[[np.ndarray, np.ndarray | None], np.ndarray]


def check_Q(Q, n: int, who: str) -> np.ndarray:
    """Validate a discrete process-noise covariance: finite, (n, n), symmetric, positive semidefinite."""
    Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
    if Q.shape != (n, n):
        raise BlockError(f"{who}: Q must be ({n}, {n}) (one base period), got shape {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise BlockError(f"{who}: Q has non-finite entries")
    if not np.allclose(Q, Q.T, rtol=1e-10, atol=1e-300):
        raise BlockError(f"{who}: Q must be symmetric")
    ev = np.linalg.eigvalsh(Q)
    if ev.min() < -1e-12 * max(1.0, ev.max()):
        raise BlockError(f"{who}: Q must be positive semidefinite (smallest eigenvalue {ev.min():.3g})")
    return 0.5 * (Q + Q.T)


def rk4(f: VectorField, x: np.ndarray, u: np.ndarray | None, dt: float, m: int) -> np.ndarray:
    """Integrate dx/dt = f(x, u) over dt with m classical RK4 steps of dt/m; u held constant. x (..., n)."""
    h = dt / m
    x = np.asarray(x, dtype=np.float64)
    # the textbook expression x + h/6 (k1 + 2 k2 + 2 k3 + k4), same operations in the same order (so the same
    # bits), evaluated into two reused buffers: at n = 96 with thousands of sigma points every fresh temporary is
    # megabytes of newly mapped memory, which cost as much as the vector field itself
    stage = np.empty(x.shape)
    acc = np.empty_like(stage)
    for _ in range(m):
        k = f(x, u)
        np.copyto(acc, k)
        for c, w in ((0.5 * h, 2.0), (0.5 * h, 2.0), (h, 1.0)):
            np.multiply(k, c, out=stage)
            np.add(x, stage, out=stage)
            k = f(stage, u)
            if w == 1.0:
                acc += k
            else:
                np.multiply(k, w, out=stage)
                acc += stage
        acc *= h / 6.0
        x = x + acc
    return x


class ProcessModel(ABC):
    """x_{k+1} = phi(x_k, u_k) over one base period ``dt`` [s], plus discrete noise covariance ``Q``.

    Attributes: ``n`` state dimension, ``n_u`` known-input dimension, ``dt`` base period [s], ``m``
    internal sub-steps per period, ``Q`` (n, n) process-noise covariance per base period,
    ``state_names`` (n names or None), ``comminution`` how the CUKF prediction uses the m sub-steps
    (``"per_substep"``: fresh sigma points and Q_s every sub-step, Appendix A; ``"per_period"``: points
    carried through all m sub-steps, Q once; see :mod:`blocks.models.comminution`).

    A model with m > 1 that is to be used per sub-step implements :meth:`step` (one sub-step of dt/m); a
    model that can propagate sigma-point deviations without forming x + dX (exact for linear models) sets
    :attr:`deviations` True and implements :meth:`propagate_deviations` / :meth:`step_deviations`.
    """

    n: int
    n_u: int
    dt: float
    m: int
    Q: np.ndarray
    state_names: tuple[str, ...] | None = None
    comminution: str = "per_substep"
    #: True where propagate_deviations / step_deviations are implemented (exact for linear maps)
    deviations: bool = False

    def step(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """Advance X (..., n) over one sub-step dt/m (what the ``per_substep`` reading propagates); a new
        array. The base implementation covers m = 1 only (one sub-step is the period)."""
        if self.m == 1:
            return self.propagate(X, u)
        raise BlockError(
            f"process model '{getattr(self, 'name', type(self).__name__)}': m = {self.m} sub-steps "
            f"with comminution = 'per_substep' needs step() (one sub-step); implement it or use "
            f"comminution = 'per_period'"
        )

    @property
    def substep_transition(self) -> np.ndarray | None:
        """A_s (n, n), the exact one-sub-step transition of a linear model; None for nonlinear models."""
        return None

    @property
    def Q_substep(self) -> np.ndarray:
        """Q_s (n, n), the process noise added after each sub-step by the ``per_substep`` reading: Q at m = 1;
        with a sub-step transition A_s the solution of sum_{i<m} A_s^i Q_s A_s^iT = Q (exact on linear
        models); else Q / m (:func:`blocks.models.comminution.substep_noise`). Computed once."""
        cached = self.__dict__.get("_Q_substep")
        if cached is None or cached[0] is not self.Q or cached[1] != self.m:
            from dcukf.blocks.models.comminution import substep_noise

            Qs = substep_noise(
                self.Q, self.m, self.substep_transition, f"process model '{getattr(self, 'name', type(self).__name__)}'"
            )
            cached = self.__dict__["_Q_substep"] = (self.Q, self.m, Qs)
        return cached[2]

    def propagate_deviations(
        self, x: np.ndarray, dX: np.ndarray, u: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(phi(x) (..., n), phi(x + dX) - phi(x) (..., N, n)) over one base period, for means x (..., n) and
        sigma-point deviations dX (..., N, n), computed without forming x + dX (models with
        ``deviations``); u broadcastable to (..., 1, n_u)."""
        raise NotImplementedError

    def step_deviations(
        self, x: np.ndarray, dX: np.ndarray, u: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`propagate_deviations` over one sub-step dt/m."""
        raise NotImplementedError

    @abstractmethod
    def propagate(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """Advance states X (..., n) over one base period; u (..., n_u) broadcastable to X's leading axes, or
        None for zero input. Returns a new (..., n) array (the filter reuses it in place)."""

    def linearize(self, x: np.ndarray) -> np.ndarray:
        """Discrete one-period Jacobian d phi / dx at x (..., n) -> (..., n, n) (central differences here;
        exact for linear models)."""
        return central_jacobian(self.propagate, x)

    def linearize_substep(self, x: np.ndarray) -> np.ndarray:
        """Jacobian (..., n, n) of one sub-step (:meth:`step`) at x (..., n): the sub-step transition A_s where
        the model has one (exact), else central differences of :meth:`step`; :meth:`linearize` at m = 1."""
        if self.m == 1:
            return self.linearize(x)
        A_s = self.substep_transition
        x = np.asarray(x, dtype=np.float64)
        if A_s is not None:
            return np.broadcast_to(A_s, x.shape[:-1] + A_s.shape).copy()
        return central_jacobian(self.step, x)

    def _check_u(self, u):
        if u is None:
            return None
        u = np.asarray(u, dtype=np.float64)
        if u.shape[-1] != self.n_u:
            raise BlockError(
                f"process model: input u has {u.shape[-1]} entries per run, the model takes n_u = {self.n_u}"
            )
        return u


def central_jacobian(fn, x: np.ndarray) -> np.ndarray:
    """d fn / dx at x (..., n) -> (..., n, n) by central differences (relative step 1e-6, at least 1e-6), for
    a map fn of states (..., N, n) -> (..., N, n)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[-1]
    step = 1e-6 * np.maximum(1.0, np.abs(x))
    E = np.eye(n) * step[..., None, :]
    Xp = fn(np.concatenate([x[..., None, :] + E, x[..., None, :] - E], axis=-2))
    d = (Xp[..., :n, :] - Xp[..., n:, :]) / (2.0 * step[..., :, None])  # row i: d fn / d x_i
    return np.swapaxes(d, -1, -2)
