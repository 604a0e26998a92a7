"""Linear process models x_{k+1} = A_d x_k + B_d u_k (+ noise, covariance Q per base period).

Built from discrete matrices, from continuous matrices (exact zero-order-hold discretization), or from a
python-control ``StateSpace``. :func:`zoh` and :func:`noise_covariance` give the exact discretization of
benchmarks.md: x_{k+1} = A_d x_k + Gamma w_k, Gamma = int_0^dt e^{A tau} dtau B_w, Q = Gamma diag(sigma_w^2)
Gamma^T for noise held constant over each period.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import ProcessModel, check_Q
from dcukf.blocks.models.comminution import check_comminution


def zoh(A: np.ndarray, B: np.ndarray | None, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization: (A_d = e^{A dt} (n, n), B_d = int_0^dt e^{A tau} dtau B (n, n_u))."""
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    n = A.shape[0]
    B = np.zeros((n, 0)) if B is None else np.asarray(B, dtype=np.float64).reshape(n, -1)
    k = B.shape[1]
    M = np.zeros((n + k, n + k))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def noise_covariance(A: np.ndarray, dt: float, sigma_w, B_w: np.ndarray | None = None) -> np.ndarray:
    """Q = Gamma diag(sigma_w^2) Gamma^T with Gamma = int_0^dt e^{A tau} dtau B_w (B_w = I by default)."""
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    n = A.shape[0]
    B_w = np.eye(n) if B_w is None else np.asarray(B_w, dtype=np.float64).reshape(n, -1)
    _, Gamma = zoh(A, B_w, dt)
    s2 = np.broadcast_to(np.asarray(sigma_w, dtype=np.float64) ** 2, (B_w.shape[1],))
    Q = (Gamma * s2) @ Gamma.T
    return 0.5 * (Q + Q.T)


class LinearModel(ProcessModel):
    """x_{k+1} = A_d x_k + B_d u_k over one base period ``dt`` [s]; ``Q`` (n, n) per period.

    ``A_c`` (the continuous matrix) is kept when the model was built from continuous matrices; the
    observability decomposition uses it when present (better conditioned than A_d at small dt).
    ``m`` sub-steps (continuous models only): the ``per_substep`` reading advances by the exact sub-step
    transition A_s = e^{A_c dt/m} (B_s its ZOH input matrix) with the noise Q_s of
    :func:`blocks.models.comminution.split_noise`; ``propagate`` (the ``per_period`` reading) always uses A_d.
    Sigma points are propagated as deviations (``propagate_deviations``: A_d dX, exact whatever |x|).
    """

    deviations = True

    def __init__(
        self,
        A_d,
        Q,
        dt: float,
        B_d=None,
        A_c=None,
        state_names: tuple[str, ...] | None = None,
        name: str = "linear",
        m: int = 1,
        comminution: str = "per_substep",
        B_c=None,
    ):
        A_d = np.atleast_2d(np.asarray(A_d, dtype=np.float64))
        if A_d.ndim != 2 or A_d.shape[0] != A_d.shape[1] or not np.all(np.isfinite(A_d)):
            raise BlockError(f"linear model '{name}': A_d must be a finite square matrix, got shape {A_d.shape}")
        if not (dt > 0 and np.isfinite(dt)):
            raise BlockError(f"linear model '{name}': base period dt = {dt!r} must be a positive finite number [s]")
        n = A_d.shape[0]
        B_d = np.zeros((n, 0)) if B_d is None else np.asarray(B_d, dtype=np.float64).reshape(n, -1)
        if not (isinstance(m, (int, np.integer)) and m >= 1):
            raise BlockError(f"linear model '{name}': sub-steps m = {m!r} must be an integer >= 1")
        self.A_d, self.B_d, self.n, self.n_u, self.dt, self.m = A_d, B_d, n, B_d.shape[1], float(dt), int(m)
        self.A_c = None if A_c is None else np.asarray(A_c, dtype=np.float64)
        self.Q = check_Q(Q, n, f"linear model '{name}'")
        self.comminution = check_comminution(comminution, f"linear model '{name}'")
        self.state_names = state_names
        self.name = name
        self.A_s, self.B_s = A_d, B_d
        if self.m > 1 and self.A_c is None and self.comminution == "per_substep":
            raise BlockError(
                f"linear model '{name}': m = {self.m} sub-steps with comminution = 'per_substep' "
                f"need the continuous matrix A (a discrete one-period map has no sub-step); use "
                f"substeps = 1 or comminution = 'per_period'"
            )
        if self.m > 1 and self.A_c is not None:
            Bc = np.zeros((n, 0)) if B_c is None else np.asarray(B_c, dtype=np.float64).reshape(n, -1)
            if Bc.shape[1] != self.n_u:
                raise BlockError(
                    f"linear model '{name}': m = {self.m} sub-steps with known inputs need the "
                    f"continuous B ({n}, {self.n_u}), got {Bc.shape}"
                )
            self.A_s, self.B_s = zoh(self.A_c, Bc, self.dt / self.m)

    @property
    def substep_transition(self) -> np.ndarray:
        return self.A_s

    @staticmethod
    def _map(A: np.ndarray, X: np.ndarray) -> np.ndarray:
        # one small product per sigma-point set (stacked), not one tall GEMM over all points: a tall GEMM is
        # threaded by OpenBLAS and slows down by an order of magnitude on a loaded machine, and each set's
        # numbers stay those of a set alone whatever the batch
        n = A.shape[0]
        return np.matmul(X, A.T) if X.ndim >= 3 else (X.reshape(-1, n) @ A.T).reshape(X.shape)

    def _affine(self, A: np.ndarray, Bm: np.ndarray, X: np.ndarray, u) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        Y = self._map(A, X)
        u = self._check_u(u)
        if u is not None and self.n_u:
            Y = Y + np.matmul(u, Bm.T)
        return Y

    def _deviations(
        self, A: np.ndarray, Bm: np.ndarray, x: np.ndarray, dX: np.ndarray, u
    ) -> tuple[np.ndarray, np.ndarray]:
        x0 = self._affine(A, Bm, np.asarray(x, dtype=np.float64)[..., None, :], u)[..., 0, :]
        return x0, np.matmul(np.asarray(dX, dtype=np.float64), A.T)

    def propagate_deviations(
        self, x: np.ndarray, dX: np.ndarray, u: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(A_d x + B_d u (..., n), dX A_d^T (..., N, n)): the mean's image and the deviations' images, the
        latter free of any cancellation against a large x."""
        return self._deviations(self.A_d, self.B_d, x, dX, u)

    def step_deviations(
        self, x: np.ndarray, dX: np.ndarray, u: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`propagate_deviations` over one sub-step (A_s, B_s)."""
        return self._deviations(self.A_s, self.B_s, x, dX, u)

    def step(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """X A_s^T + u B_s^T: one sub-step of dt/m (A_d at m = 1)."""
        return self._affine(self.A_s, self.B_s, X, u)

    def propagate(self, X: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        return self._affine(self.A_d, self.B_d, X, u)

    def linearize(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return np.broadcast_to(self.A_d, x.shape[:-1] + self.A_d.shape).copy()

    @classmethod
    def from_continuous(
        cls,
        A,
        dt: float,
        Q=None,
        B=None,
        sigma_w=None,
        B_w=None,
        state_names: tuple[str, ...] | None = None,
        name: str = "linear",
        m: int = 1,
        comminution: str = "per_substep",
    ) -> "LinearModel":
        """Exact ZOH discretization of dx/dt = A x + B u. Give Q (n, n) per period, or sigma_w (with B_w,
        default I) for Q = Gamma diag(sigma_w^2) Gamma^T; m sub-steps for the ``per_substep`` reading."""
        A = np.atleast_2d(np.asarray(A, dtype=np.float64))
        if (Q is None) == (sigma_w is None):
            raise BlockError(f"linear model '{name}': give exactly one of Q (n, n) or sigma_w")
        A_d, B_d = zoh(A, B, dt)
        if Q is None:
            Q = noise_covariance(A, dt, sigma_w, B_w)
        return cls(A_d, Q, dt, B_d=B_d, A_c=A, state_names=state_names, name=name, m=m, comminution=comminution, B_c=B)

    @classmethod
    def from_statespace(
        cls,
        sys,
        dt: float,
        Q=None,
        known_inputs: Sequence[str | int] | None = None,
        noise_inputs: Sequence[str | int] | None = None,
        sigma_w=None,
        name: str = "linear",
    ) -> "LinearModel":
        """From a python-control ``StateSpace`` (continuous: exact ZOH at dt; discrete: its dt must equal dt).

        known_inputs: the columns of B that are known inputs u (names or indices; default all except
        noise_inputs); noise_inputs + sigma_w give Q = Gamma diag(sigma_w^2) Gamma^T (continuous systems),
        or pass Q directly.
        """
        A, B = np.asarray(sys.A, dtype=np.float64), np.asarray(sys.B, dtype=np.float64)
        labels = list(getattr(sys, "input_labels", [f"u[{i}]" for i in range(B.shape[1])]))

        def cols(sel, what):
            out = []
            for s in sel:
                if isinstance(s, (int, np.integer)):
                    if not 0 <= s < B.shape[1]:
                        raise BlockError(f"linear model '{name}': {what} index {s} out of range 0..{B.shape[1] - 1}")
                    out.append(int(s))
                elif s in labels:
                    out.append(labels.index(s))
                else:
                    raise BlockError(f"linear model '{name}': {what} '{s}' is not an input; valid: {labels}")
            return out

        nz = cols(noise_inputs or [], "noise input")
        ku = (
            cols(known_inputs, "known input")
            if known_inputs is not None
            else [i for i in range(B.shape[1]) if i not in nz]
        )
        states = tuple(getattr(sys, "state_labels", ())) or None
        sys_dt = getattr(sys, "dt", 0)
        if sys_dt in (0, None):
            if Q is None:
                if sigma_w is None or not nz:
                    raise BlockError(f"linear model '{name}': give Q, or noise_inputs and sigma_w")
                Q = noise_covariance(A, dt, sigma_w, B[:, nz])
            A_d, B_d = zoh(A, B[:, ku], dt)
            return cls(A_d, Q, dt, B_d=B_d, A_c=A, state_names=states, name=name)
        if sys_dt is True or not np.isclose(float(sys_dt), dt, rtol=1e-12):
            raise BlockError(f"linear model '{name}': discrete system has dt = {sys_dt!r}, the base period is {dt}")
        if Q is None:
            raise BlockError(f"linear model '{name}': a discrete system needs Q (n, n) per period")
        return cls(A, Q, dt, B_d=B[:, ku], state_names=states, name=name)
