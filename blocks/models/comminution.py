"""How the CUKF prediction uses the m sub-steps of a base period (the "comminution" of the paper's Appendix A),
and the process noise of one sub-step.

Two readings of one prediction over Δ with m sub-steps of Δ/m:

- ``per_substep`` (Appendix A, the default): m times, fresh sigma points from (x, P), one sub-step, recombine,
  P <- P_f^sigma + Q_s.
- ``per_period``: sigma points drawn once, carried through all m sub-steps, recombined once, P^- = P_f^sigma + Q.

At m = 1 both are the same computation (Q_s = Q). For m > 1 the sub-step noise Q_s is chosen so that both
readings add the same noise per base period on a linear model with sub-step transition A_s:

    sum_{i=0}^{m-1} A_s^i Q_s (A_s^i)^T = Q                                         (*)

(:func:`split_noise`, exact). The built-in noise model (noise held constant over each base period) is
correlated across the sub-steps of one period, so the same noise model taken over Δ/m with independent values
per sub-step does not give Q; Q_s solves (*) instead. Without a transition matrix (nonlinear models) Q_s = Q/m,
which satisfies (*) up to O(Δ |df/dx|) relative (:func:`substep_noise`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from dcukf.blocks.errors import BlockError

COMMINUTIONS = ("per_substep", "per_period")

#: above this state dimension (*) is solved through the Stein equation instead of the n^2 x n^2 system
_KRON_MAX_N = 40


def check_comminution(value, who: str) -> str:
    """The reading ``value`` checked against :data:`COMMINUTIONS`; a BlockError naming ``who`` otherwise."""
    if value not in COMMINUTIONS:
        raise BlockError(f"{who}: comminution = {value!r}; valid: {', '.join(repr(c) for c in COMMINUTIONS)}")
    return value


def noise_sum(A: np.ndarray, X: np.ndarray, m: int) -> np.ndarray:
    """sum_{i=0}^{m-1} A^i X (A^i)^T for A, X (n, n): the noise one base period collects from m sub-steps."""
    out = np.zeros_like(X, dtype=np.float64)
    T = np.asarray(X, dtype=np.float64)
    for i in range(m):
        out = out + T
        if i + 1 < m:
            T = A @ T @ A.T
    return 0.5 * (out + out.T)


def split_noise(A_s: np.ndarray, Q: np.ndarray, m: int, who: str = "process model") -> np.ndarray:
    """Q_s (n, n) with sum_{i<m} A_s^i Q_s (A_s^i)^T = Q (eq. (*) of this module) for the sub-step transition
    A_s (n, n) and the per-period noise Q (n, n).

    Solved as the n^2 x n^2 linear system sum_i (A_s^i kron A_s^i) vec(Q_s) = vec(Q) (n <= 40; nonsingular
    unless a product of two eigenvalues of A_s is an m-th root of unity other than 1), else through the
    equivalent Stein equation Q_s - A_d Q_s A_d^T = Q - A_s Q A_s^T (A_d = A_s^m; singular when two
    eigenvalues of A_d multiply to 1, e.g. a rigid-body mode). The residual of (*) is checked; Q_s may be
    indefinite when Q is singular (the sub-step noise then only exists as a signed correction; the sum over
    the period is Q).
    """
    A_s = np.asarray(A_s, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    n = Q.shape[0]
    if m == 1:
        return Q.copy()
    if not np.any(Q):
        return np.zeros_like(Q)
    try:
        if n <= _KRON_MAX_N:
            K = np.zeros((n * n, n * n))
            P = np.eye(n)
            for _ in range(m):
                K += np.kron(P, P)
                P = A_s @ P
            if np.linalg.cond(K) > 1e12:
                raise np.linalg.LinAlgError(f"condition number {np.linalg.cond(K):.3g}")
            Qs = np.linalg.solve(K, Q.reshape(-1)).reshape(n, n)
        else:
            A_d = np.linalg.matrix_power(A_s, m)
            Qs = scipy.linalg.solve_discrete_lyapunov(A_d, Q - A_s @ Q @ A_s.T)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise BlockError(
            f"{who}: cannot split Q over {m} sub-steps (sum_i A_s^i Q_s A_s^iT = Q is singular: "
            f"{exc}); use comminution = 'per_period'"
        ) from None
    Qs = 0.5 * (Qs + Qs.T)
    scale = max(float(np.abs(Q).max()), np.finfo(float).tiny)
    err = float(np.abs(noise_sum(A_s, Qs, m) - Q).max()) / scale
    if not (np.all(np.isfinite(Qs)) and err < 1e-8):
        raise BlockError(
            f"{who}: splitting Q over {m} sub-steps is ill-conditioned (relative residual "
            f"{err:.3g}); use comminution = 'per_period'"
        )
    return Qs


def substep_noise(Q: np.ndarray, m: int, A_s: np.ndarray | None = None, who: str = "process model") -> np.ndarray:
    """The noise of one sub-step: Q itself at m = 1, :func:`split_noise` with the sub-step transition A_s
    when the model has one (linear models: exact), else Q / m (nonlinear models: an approximation, exact to
    first order in Δ, the order of the derived Q = Δ^2 diag(sigma_w^2) itself)."""
    if m == 1:
        return Q
    if A_s is not None:
        return split_noise(A_s, Q, m, who)
    return np.asarray(Q, dtype=np.float64) / m
